"""The evaluation protocol's subsets, threshold and summary (the content of ``results.json``).

Subsets, all defined from the **scored target** (the motion table the predictions are compared with) and a
threshold σ from the **training split of that same table** (:func:`sigma_for`):

* ``anchor``: the target motion (last recall frame -> first preview frame) has mean corner norm > σ;
* ``onset``: an anchor whose last observed step (recall frame N-2 -> N-1) has norm < σ/2 in the target's table:
  the camera starts to move, the moment a camera assistant decides to move;
* ``still``: target norm <= σ;
* ``all``: every scored sequence.

Every mean gets a 95 % interval from a moving-block bootstrap within videos (:mod:`.bootstrap`), and every learned
method its relative difference ``model / baseline - 1`` (negative is better) to Taylor O(1) and to the subset's
best baseline (:data:`~endomotion.evaluation.baselines.BASELINES`), each with its interval from the same
replicates. Below :data:`~endomotion.evaluation.bootstrap.MIN_SEQUENCES` sequences an interval is ``null``. No
value in the summary is NaN: what cannot be computed is ``null`` (:func:`~endomotion.io.atomic.finite_json`). A
baseline whose mean over a non-empty subset is not finite is an error (:class:`~endomotion.errors.EvaluationError`),
never a silent gap in the best-baseline ranking.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import torch

from .. import __version__
from ..data.sequences import sigma_from_table
from ..errors import EvaluationError, UsageError
from ..geometry import corner_norm
from ..io.atomic import finite_json
from ..io.motion_table import MotionTable
from ..io.store import FrameStore
from .bootstrap import MIN_SEQUENCES, BlockBootstrap, percentile_interval

__all__ = ["SUBSETS", "SUBSET_DEFINITIONS", "sigma_for", "subset_masks", "summarize", "table_name"]

SUBSETS: tuple[str, ...] = ("anchor", "onset", "still", "all")
SUBSET_DEFINITIONS = {
    "anchor": "target mean corner norm > sigma",
    "onset": "anchor whose last observed step (recall frame N-2 -> N-1) has norm < sigma/2 in the target's table",
    "still": "target mean corner norm <= sigma",
    "all": "every scored sequence",
}


def sigma_for(db: FrameStore, table: MotionTable, step: int, *, name: str, given: float | None = None
              ) -> tuple[float, str]:
    """σ and where it came from: ``given`` (``--sigma``) if set, else the population std of the mean corner norm
    of ``table``'s valid pairs at ``step`` over the DB's training videos.

    Raises:
        UsageError: no σ given and the DB has no training split.
    """
    if given is not None:
        if not (math.isfinite(given) and given > 0):
            raise UsageError(f"--sigma must be a positive number, got {given}")
        return float(given), "given (--sigma)"
    train = [e.id for e in db.videos("train")]
    if not train:
        raise UsageError(f"{db.root}: no train split to take the static threshold sigma from; give --sigma")
    return sigma_from_table(table, train, step=step), f"train split of {name}"


def subset_masks(target: np.ndarray, last: np.ndarray, last_valid: np.ndarray, sigma: float) -> dict[str, np.ndarray]:
    """The subsets of :data:`SUBSETS` as bool ``(S,)`` masks over scored sequences.

    Args:
        target: ``(S, 4, 2)`` the scored target motion of each sequence (first preview step).
        last: ``(S, 4, 2)`` the target table's last recall step (frame N-2 -> N-1).
        last_valid: ``(S,)`` whether that step is valid.
        sigma: the threshold, pixels.
    """
    tn = corner_norm(torch.as_tensor(np.asarray(target, np.float64))).numpy()
    ln = corner_norm(torch.as_tensor(np.nan_to_num(np.asarray(last, np.float64)))).numpy()
    anchor = tn > sigma
    return {"anchor": anchor, "onset": anchor & np.asarray(last_valid, bool) & (ln < sigma / 2),
            "still": ~anchor, "all": np.ones(len(tn), bool)}


def _rel(a: float, b: float) -> float | None:
    return float(a / b - 1.0) if b and math.isfinite(b) and b != 0 else None


def _ratio_interval(a: np.ndarray, b: np.ndarray) -> list[float] | None:
    """Interval of ``a / b - 1`` over paired replicate means."""
    with np.errstate(invalid="ignore", divide="ignore"):
        return percentile_interval(a / b - 1.0)


def summarize(per: dict[str, np.ndarray], *, baselines: list[str], models: list[str], sigma: float,
              sigma_source: str, block: int, replicates: int = 2000, seed: int = 0, **meta) -> dict:
    """``results.json``: per subset of :data:`SUBSETS` the count, the best baseline and per method the mean, std,
    median and ``ci95`` of the MPD, ``vs_taylor_o1`` ``{rel, ci95}`` and, for ``models``, ``vs_best_baseline``
    ``{baseline, rel, ci95}``.

    Args:
        per: per scored sequence ``video``, ``frame`` (its time order), the subset masks and one MPD column per
            method.
        baselines, models: the method columns (``baselines`` a subset of :data:`BASELINES`).
        block: sequences per bootstrap block; replicates, seed: of the bootstrap.
        meta: further top-level fields (target, inputs, split, db, ...).

    Raises:
        EvaluationError: a baseline's mean over a non-empty subset is NaN or infinite.
    """
    methods = [*baselines, *models]
    values = np.stack([np.asarray(per[m], np.float64) for m in methods], axis=1)  # (S, C)
    masks = np.stack([np.asarray(per[s], bool) for s in SUBSETS])                    # (K, S)
    boot = BlockBootstrap(per["video"], per["frame"], block, replicates, seed).means(values, masks) \
        if len(values) else np.zeros((0, len(SUBSETS), len(methods)))             # (R, K, C)
    col = {m: j for j, m in enumerate(methods)}
    out = {**meta, "sigma": float(sigma), "sigma_source": sigma_source, "library_version": __version__,
           "baselines": list(baselines), "models": list(models), "definitions": dict(SUBSET_DEFINITIONS),
           "intervals": {"method": "moving-block bootstrap within videos", "level": 0.95,
                         "block_sequences": int(block), "replicates": int(replicates), "seed": int(seed),
                         "min_sequences": MIN_SEQUENCES},
           "subsets": {}}
    for k, s in enumerate(SUBSETS):
        mask = masks[k]
        n = int(mask.sum())
        with_ci = n >= MIN_SEQUENCES
        means = {m: float(values[mask, col[m]].mean()) if n else math.nan for m in methods}
        bad = [b for b in baselines if n and not math.isfinite(means[b])]
        if bad:
            raise EvaluationError(f"baseline {bad[0]!r} has a non-finite mean MPD ({means[bad[0]]}) over the {n} "
                                  f"{s!r} sequences: its predictions hold NaN or infinity")
        best = min(baselines, key=lambda b: means[b]) if n and baselines else None
        entry = {"n": n, "best_baseline": best, "methods": {}}

        rel_ci = (lambda m, b, k=k: _ratio_interval(boot[:, k, col[m]], boot[:, k, col[b]])) if with_ci else \
            (lambda m, b: None)
        for m in methods:
            v = values[mask, col[m]]
            e = {"mean": means[m], "std": float(v.std()) if n else None,
                 "median": float(np.median(v)) if n else None,
                 "ci95": percentile_interval(boot[:, k, col[m]]) if with_ci else None}
            if "taylor_o1" in col:
                e["vs_taylor_o1"] = {"rel": _rel(means[m], means["taylor_o1"]),
                                     "ci95": rel_ci(m, "taylor_o1") if n else None}
            if m in models:
                e["vs_best_baseline"] = {"baseline": best, "rel": _rel(means[m], means[best]) if best else None,
                                         "ci95": rel_ci(m, best) if best else None}
            entry["methods"][m] = e
        out["subsets"][s] = entry
    return finite_json(out)


def table_name(motion) -> str:
    """How a motion table is named in ``sigma_source``: its file name, or a description of an in-memory table."""
    if isinstance(motion, (str, Path)):
        return Path(motion).name
    est = getattr(motion, "metadata", {}).get("estimator")
    return f"the {est} motion table" if est else "the given motion table"

