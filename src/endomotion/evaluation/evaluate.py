"""Evaluate predictors against Taylor O(1)/O(2) on the sequences of a split (the paper's Table 2).

For every sequence of the split (start grid ``dc``, no augmentation): the predictors' motion, Taylor O(1) and
O(2) extrapolated from the recall motions, all compared (MPD, pixels at 240x320) with the target motion from
the last recall frame to the first preview frame. Targets come from the DB's offline motion table (the
estimator's pseudo ground truth, ``target="estimator"``) or, for synthetic DBs, from ``truth.parquet``
(``target="truth"``). Anchor sequences are those whose target moves more than sigma (from the predictor's
training split, stored in its checkpoint, or from this DB's training split).
"""

from __future__ import annotations

import copy
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import torch
from torch.utils.data import DataLoader

from .. import WORK_SIZE, __version__
from ..data.sequences import SequenceDataset, SequenceIndex, SequenceSpec, anchor_mask, sigma_from_table
from ..errors import EndomotionError, StoreError, UsageError
from ..geometry import compose_sequence, mean_pairwise_distance
from ..io.atomic import atomic_path, atomic_write_json, atomic_write_text
from ..io.motion_table import MotionTable, read_motion_table
from ..io.store import FrameStore
from ..prediction.checkpoint import load_predictor
from ..prediction.data import PairMotions
from ..prediction.model import predict
from ..prediction.module import needed_pairs
from ..prediction.taylor import taylor
from .results_table import format_results

__all__ = ["EvaluateConfig", "EvaluationResult", "evaluate", "summarize", "format_results", "write_outputs",
           "write_figures", "TARGETS", "INPUTS"]

TARGETS = ("estimator", "truth")   # what predictions are scored against
INPUTS = ("target", "estimator")   # where the recall motions of Taylor and history predictors come from


@dataclass
class EvaluateConfig:
    split: str = "test"
    target: str = "estimator"       # one of TARGETS: estimator (the offline motion table) | truth (synthetic DBs)
    inputs: str = "target"          # one of INPUTS: recall motions for Taylor and history predictors
    batch_size: int = 32
    num_workers: int = 2
    device: str = "cpu"
    checkpoint_names: list[str] = field(default_factory=list)  # names of the predictors (default: backbone)


@dataclass
class EvaluationResult:
    """What :func:`evaluate` measured, per sequence of the split (``S`` sequences, ``M`` preview pairs)."""

    per_sequence: dict[str, np.ndarray]  # video, frame (last recall frame), anchor, valid and one MPD column per method
    predictions: dict[str, torch.Tensor]  # method -> (S, M, 4, 2) predicted motions
    target: torch.Tensor                  # (S, M, 4, 2) the motions they are scored against
    index: SequenceIndex                  # the sequences (video, start) and their spec
    results: dict                         # the summary of :func:`summarize` plus ``inputs``: results.json

    @property
    def methods(self) -> list[str]:
        return list(self.predictions)

    def to_dict(self) -> dict:
        """The content of ``results.json`` (a copy)."""
        return copy.deepcopy(self.results)


def _pairs(motions: PairMotions, videos: np.ndarray, frames: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
    duv, valid = zip(*(motions(str(v), f) for v, f in zip(videos, frames)))
    return np.stack(duv)[:, :n], np.stack(valid)[:, :n]


def evaluate(db_root: str | Path, checkpoints: list[str | Path], *, motion: str | Path | MotionTable,
             config: EvaluateConfig | None = None, progress=None) -> EvaluationResult:
    """Per-sequence MPD of each predictor and of Taylor O(1)/O(2), and the summary (see :func:`summarize`).

    Returns:
        An :class:`EvaluationResult` (``.to_dict()``: the content of ``results.json``).

    Raises:
        StoreError: no videos in the split. UsageError: checkpoints that disagree on N/M/dn.
        EndomotionError: checkpoint problems, target table not matching.
    """
    cfg = config or EvaluateConfig()
    db = FrameStore(db_root)
    videos = [e.id for e in db.videos(cfg.split)]
    if not videos:
        raise StoreError(f"{db_root}: no videos in split {cfg.split!r} (prepare with a test split, or --split val)")
    table = motion if isinstance(motion, MotionTable) else read_motion_table(motion)
    models = [load_predictor(c, cfg.device) for c in checkpoints]
    if models:
        metas = [m for _, m in models]
        keys = {(m["recall"], m["preview"], m.get("dn")) for m in metas}
        if len(keys) > 1:
            raise UsageError(f"checkpoints disagree on (N, M, dn): {sorted(keys)}; evaluate them separately")
        n, mprev, dn = next(iter(keys))
        dn = int(dn or 5)
    else:
        n, mprev, dn = 14, 1, 5
    spec = SequenceSpec(int(n), int(mprev), dn, dn)
    index = SequenceIndex.build(db, videos, spec)
    if cfg.target == "truth":
        tp = Path(db_root) / "truth.parquet"
        if not tp.is_file():
            raise StoreError(f"{db_root}: target=truth needs truth.parquet (synthetic videos)")
        target_table = read_motion_table(tp)
    elif cfg.target == "estimator":
        target_table = table
    else:
        raise UsageError(f"target must be one of {', '.join(TARGETS)}, got {cfg.target!r}")
    if cfg.inputs not in INPUTS:
        raise UsageError(f"inputs must be one of {', '.join(INPUTS)}, got {cfg.inputs!r}")
    for name, t in ((cfg.target, target_table), ("estimator", table)):
        missing = sorted(set(videos) - set(t.videos()))
        if missing:
            raise EndomotionError(f"the {name} motion table has no pairs of {', '.join(missing[:3])}: "
                                  "it does not match the DB")
    sigma = next((float(m["sigma"]) for _, m in models if m.get("sigma")), None)
    if sigma is None:
        train = [e.id for e in db.videos("train")] or videos
        sigma = sigma_from_table(table, train)
    anchors = anchor_mask(index, table, sigma)
    uses_history = any(m.history for m, _ in models)
    k0 = needed_pairs(spec.recall, spec.preview, uses_history)[0]  # pairs whose validity a sequence needs
    frames = np.stack([index.frame_indices(i) for i in range(len(index))])
    duv_pairs, valid_pairs = _pairs(PairMotions(target_table, dn), index.video, frames, spec.length - 1)
    if cfg.inputs == "estimator" and target_table is not table:  # the recall pairs from the estimator's table
        r = spec.recall - 1
        duv_pairs[:, :r], valid_pairs[:, :r] = _pairs(PairMotions(table, dn), index.video, frames[:, : r + 1], r)
    recall_duv = torch.from_numpy(np.nan_to_num(duv_pairs[:, : spec.recall - 1]))  # what history models see
    hist = recall_duv[:, needed_pairs(spec.recall, spec.preview)[0]:]  # what Taylor O(2) needs
    target = torch.from_numpy(np.nan_to_num(duv_pairs[:, spec.recall - 1 :]))
    ok = valid_pairs[:, k0:].all(axis=1)
    if mprev > 1:
        target = compose_sequence(target, WORK_SIZE)
    predictions = {"taylor_o1": taylor(hist, 1, spec.preview), "taylor_o2": taylor(hist, 2, spec.preview)}
    cols: dict[str, np.ndarray] = {k: mean_pairwise_distance(v, target).mean(1).numpy() for k, v in predictions.items()}
    names = cfg.checkpoint_names or []
    for j, (model, meta) in enumerate(models):
        name = names[j] if j < len(names) else meta["backbone"]
        if name in cols:
            name = f"{name}_{j}"
        size = tuple(meta.get("input_size", WORK_SIZE))
        ds = SequenceDataset(db_root, index, anchors, input_size=size)
        preds = []
        with torch.inference_mode():
            done = 0
            for batch in DataLoader(ds, batch_size=cfg.batch_size, num_workers=cfg.num_workers):
                x = batch["recall"].to(cfg.device).float().div_(255.0)
                h = recall_duv[done : done + len(x)]
                done += len(x)
                preds.append(predict(model, x, h, size).float().cpu())
        pred = torch.cat(preds)
        predictions[name] = pred
        cols[name] = mean_pairwise_distance(pred, target).mean(1).numpy()
    per = {"video": index.video.astype(str), "frame": spec.last_recall(index.start).astype(np.int64),
           "anchor": anchors, "valid": ok, **cols}
    results = {**summarize(per, list(cols), target=cfg.target, sigma=sigma, split=cfg.split, db=str(db_root)),
               "inputs": cfg.inputs if cfg.target == "truth" else "estimator"}
    return EvaluationResult(per_sequence=per, predictions=predictions, target=target, index=index, results=results)


def summarize(per: dict, methods: list[str], *, target: str, sigma: float, split: str, db: str) -> dict:
    """``results.json``: per subset (``anchor``, ``all``) the count and, per method, mean/std MPD, the relative
    improvement over Taylor O(1), and paired Wilcoxon signed-rank tests between methods."""
    from scipy.stats import wilcoxon

    ok = per["valid"]
    out = {"target": target, "sigma": sigma, "split": split, "db": db, "library_version": __version__, "subsets": {}}
    for subset, mask in (("anchor", ok & per["anchor"]), ("all", ok)):
        entry = {"n": int(mask.sum()), "methods": {}, "wilcoxon": {}}
        base = float(np.mean(per["taylor_o1"][mask])) if mask.any() else float("nan")
        for m in methods:
            v = per[m][mask]
            mean = float(v.mean()) if v.size else float("nan")
            entry["methods"][m] = {"mean": mean, "std": float(v.std()) if v.size else float("nan"),
                                   "median": float(np.median(v)) if v.size else float("nan"),
                                   "vs_taylor_o1": (mean - base) / base if base and base == base else float("nan")}
        for i, a in enumerate(methods):
            for b in methods[i + 1 :]:
                d = per[a][mask] - per[b][mask]
                if d.size >= 10 and np.any(d != 0):
                    res = wilcoxon(per[a][mask], per[b][mask])
                    entry["wilcoxon"][f"{a} vs {b}"] = {"statistic": float(res.statistic), "p": float(res.pvalue)}
        out["subsets"][subset] = entry
    return out


def write_outputs(out: str | Path, evaluation: EvaluationResult) -> dict[str, Path]:
    """``results.json``, ``results.md`` and ``per_sequence.parquet`` in ``out``, atomically."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    per = evaluation.per_sequence
    atomic_write_json(out / "results.json", evaluation.to_dict())
    atomic_write_text(out / "results.md", format_results(evaluation.results) + "\n")
    cols = {k: pa.array(v) for k, v in per.items()}
    with atomic_path(out / "per_sequence.parquet") as tmp:
        pq.write_table(pa.table(cols), tmp)
    return {"json": out / "results.json", "md": out / "results.md", "parquet": out / "per_sequence.parquet"}


def write_figures(out: str | Path, evaluation: EvaluationResult, db_root: str | Path, *,
                  seconds: int = 4) -> list[Path]:
    """Figures of an evaluation in ``out/figures``: MPD bars, and blends of the most-moving anchor sequence
    (the view predicted from the last recall frame, yellow, over the actual next view, blue: the paper's
    Fig. 5) for every method side by side, plus an mp4 of the blends along that video."""
    from ..viz.blend import prediction_blend, side_by_side, write_blend_png, write_blend_video
    from ..viz.plots import plot_results_bars

    out = Path(out) / "figures"
    out.mkdir(parents=True, exist_ok=True)
    paths = [plot_results_bars(evaluation.results, out / "results_bars.png")]
    per, preds, index = evaluation.per_sequence, evaluation.predictions, evaluation.index
    norm = evaluation.target[:, 0].flatten(1).norm(dim=1).numpy()
    cand = np.flatnonzero(per["anchor"] & per["valid"])
    if cand.size == 0:
        cand = np.flatnonzero(per["valid"])
    if cand.size == 0:
        return paths
    db = FrameStore(db_root)
    dn = index.spec.dn
    methods = [m for m in preds if m != "taylor_o2"]

    def panel(i: int) -> np.ndarray:
        v, t = str(per["video"][i]), int(per["frame"][i])
        f = db.read(v, [t, t + dn])
        return side_by_side([prediction_blend(f[0], f[1], preds[m][i, 0]) for m in methods] +
                            [prediction_blend(f[0], f[1], evaluation.target[i, 0])],
                            [*methods, f"target ({evaluation.results['target']})"])

    best = int(cand[np.argmax(norm[cand])])
    paths.append(write_blend_png(out / "blend.png", panel(best)))
    same = np.flatnonzero(per["video"] == per["video"][best])
    around = same[np.abs(same - best) <= seconds * 5 // 2][: seconds * 5]
    if len(around) > 1:
        paths.append(write_blend_video(out / "blend.mp4", [panel(int(i)) for i in around], fps=5))
    return paths
