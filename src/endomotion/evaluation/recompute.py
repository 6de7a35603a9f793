"""An independent recomputation of an evaluation's figures, to check the files ``endomotion evaluate`` wrote.

It never reads the sequence set from ``per_sequence.parquet``: it rebuilds it from the DB (``manifest.json``: the
split's videos and their frame counts) and the sequence spec of ``results.json`` (N recall, M preview, Δn, Δc,
whether a history predictor needed all N-1 recall motions), reading the motion tables as raw Parquet (truth,
estimator). From those alone it recomputes σ (population std of the mean corner norm over the target table's
valid pairs at step Δn of the training videos, unless σ was given), the subsets, and the per-sequence MPD of
zero, Taylor O(0), O(1), O(2) and the Kalman filter (refitted on the training split's sequences of the inputs
table, or the default without them). The baselines' arithmetic is the library's
(:func:`~endomotion.prediction.taylor.taylor`, :func:`~.baselines.fit_kalman`): what is independent is which
sequences are scored and what goes into them.

Then it checks ``results.json`` and ``per_sequence.parquet`` against that: σ, every subset's count, every
baseline's mean per subset and value per sequence, the Kalman fit, the subsets per sequence, and that every
learned method's rows cover exactly the rebuilt sequences with finite values (their means must be those of their
column). Any disagreement raises :class:`RecomputeMismatch` listing them. ``benchmarks/recompute.py`` runs it on a
demo folder or an evaluation folder.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import torch

from .. import WORK_SIZE
from ..errors import EvaluationError

__all__ = ["Recomputed", "RecomputeMismatch", "recompute_evaluation", "check_evaluation", "BASELINE_NAMES"]

BASELINE_NAMES = ("zero", "taylor_o0", "taylor_o1", "taylor_o2", "kalman", "ar")
_COLS = ("tl_x", "tl_y", "tr_x", "tr_y", "br_x", "br_y", "bl_x", "bl_y")
_KALMAN_FIT_MAX = 20000   # as evaluate: at most this many training sequences, a seeded random subset


class RecomputeMismatch(EvaluationError):
    """An evaluation's files disagree with the independent recomputation (the message lists where)."""


@dataclass
class Recomputed:
    """The rebuilt scored sequences (in DB order) and what was recomputed for them."""

    video: np.ndarray                      # (S,) str
    frame: np.ndarray                      # (S,) last recall frame
    sigma: float
    subsets: dict[str, np.ndarray]         # anchor, onset, still, all: (S,) bool
    mpd: dict[str, np.ndarray]             # baseline -> (S,) MPD px
    kalman: dict                           # ratio, sequences, default
    ar: dict                               # coef, sequences, default
    checks: list[str] = field(default_factory=list)  # what was compared (filled by check_evaluation)

    def keys(self) -> list[tuple[str, int]]:
        return list(zip(self.video.tolist(), self.frame.astype(int).tolist()))


def _pairs_by_video(path: Path, dn: int, frames: dict[str, int]) -> dict[str, np.ndarray]:
    """Per video a ``(frames, 4, 2)`` float32 array: the table's valid motion of pair ``(f, f + dn)`` at row
    ``f``, NaN where the table has none."""
    t = pq.read_table(path)
    names = set(t.column_names)
    video = np.asarray(t.column("video").to_pylist(), dtype=object).astype(str)
    frame = t.column("frame").to_numpy().astype(np.int64)
    step = t.column("step").to_numpy().astype(np.int64)
    duv = np.stack([t.column(c).to_numpy(zero_copy_only=False).astype(np.float32) for c in _COLS], 1).reshape(-1, 4, 2)
    ok = (step == dn) & np.isfinite(duv).all(axis=(1, 2))
    if "valid" in names:
        ok &= t.column("valid").to_numpy(zero_copy_only=False).astype(bool)
    out = {}
    for v, n in frames.items():
        arr = np.full((n, 4, 2), np.nan, np.float32)
        m = ok & (video == v) & (frame >= 0) & (frame < n)
        arr[frame[m]] = duv[m]
        out[v] = arr
    return out


def _sequences(videos: dict[str, int], recall: int, preview: int, dn: int, dc: int) -> tuple[np.ndarray, np.ndarray]:
    """``(video, start)`` of every sequence: starts ``0, dc, 2 dc, ...`` while the ``N + M`` frames ``dn`` apart
    fit in the video."""
    span = (recall + preview - 1) * dn + 1
    vs, ss = [], []
    for v, n in videos.items():
        for s in range(0, n - span + 1, dc):
            vs.append(v)
            ss.append(s)
    return np.array(vs, dtype=object).astype(str), np.array(ss, dtype=np.int64)


def _motions(table: dict[str, np.ndarray], video: np.ndarray, start: np.ndarray, count: int, dn: int) -> np.ndarray:
    """``(S, count, 4, 2)``: pair ``k`` of each sequence (frame ``start + k dn`` -> ``+ dn``), NaN where missing."""
    if len(video) == 0:
        return np.zeros((0, count, 4, 2), np.float32)
    return np.stack([table[v][s + dn * np.arange(count)] for v, s in zip(video, start)])


def _norm(d: np.ndarray) -> np.ndarray:
    return np.linalg.norm(np.asarray(d, np.float64), axis=-1).mean(-1)


def _mpd(pred: torch.Tensor, target: np.ndarray) -> np.ndarray:
    """Mean over preview steps of the mean corner distance, ``(S,)``."""
    return np.linalg.norm(pred.double().numpy() - np.asarray(target, np.float64), axis=-1).mean(-1).mean(-1)


def _fit_baselines(inputs: dict[str, np.ndarray], train: dict[str, int], recall: int, preview: int, dn: int, dc: int,
                   seed: int):
    """The Kalman filter and the AR baseline refitted on the rebuilt training sequences, with what to compare."""
    from .baselines import ARMotion, KalmanCV, fit_ar, fit_kalman

    r = recall - 1
    video, start = _sequences(train, recall, preview, dn, dc)
    duv = _motions(inputs, video, start, recall + preview - 1, dn)
    valid = np.isfinite(duv).all(axis=(2, 3))
    keep = np.flatnonzero(valid[:, r] & valid[:, r - 3 : r].all(1)) if len(duv) else np.zeros(0, int)
    if keep.size == 0:
        kf, ar = KalmanCV(), ARMotion()
        return (kf, {"ratio": kf.q / kf.r, "sequences": 0, "default": True},
                ar, {"coef": list(ar.coef), "sequences": 0, "default": True})
    if keep.size > _KALMAN_FIT_MAX:
        keep = np.sort(np.random.default_rng(seed).choice(keep, _KALMAN_FIT_MAX, replace=False))
    data = (torch.from_numpy(np.nan_to_num(duv[keep, :r])), torch.from_numpy(valid[keep, :r]),
            torch.from_numpy(duv[keep, r]))
    kf, info = fit_kalman(*data)
    coef, ainfo = fit_ar(*data)
    ar = ARMotion(coef)
    return (kf, {"ratio": info["ratio"], "sequences": info["sequences"], "default": False},
            ar, {"coef": ainfo["coef"], "sequences": ainfo["sequences"], "default": False})


def _motion_path(eval_dir: Path, db: Path, motion) -> Path:
    if motion is not None:
        return Path(motion)
    cfg = eval_dir / "config.yaml"
    if cfg.is_file():
        import yaml

        name = (yaml.safe_load(cfg.read_text()) or {}).get("motion")
        if name and (db / str(name)).is_file():
            return db / str(name)
    raise EvaluationError(f"{eval_dir}: cannot tell which estimator table it used; give --motion TABLE")


def recompute_evaluation(eval_dir: str | Path, *, db: str | Path | None = None, motion: str | Path | None = None,
                         history: bool | None = None, fit_db: str | Path | None = None,
                         fit_motion: str | Path | None = None) -> Recomputed:
    """Rebuild the scored sequences of the evaluation in ``eval_dir`` and recompute σ, the subsets and the
    baselines (module docstring). Reads ``eval_dir/results.json`` for the settings only (spec, split, target,
    inputs, a given σ, the seed).

    Args:
        db: the frame store (default: ``db`` of ``results.json``). motion: the estimator's table (default: the
            ``motion`` of ``config.yaml`` in the DB folder). history: whether the scored sequences needed all
            recall motions (default: ``spec.history`` of ``results.json``). fit_db, fit_motion: where the Kalman
            and AR baselines were fitted when not on ``db``'s own training split (the demo's real-footage check:
            the demo DB and its estimator table, the predictor's training videos).

    Raises:
        EvaluationError: a missing setting or file.
    """
    from ..geometry import compose_sequence
    from ..prediction.taylor import taylor

    eval_dir = Path(eval_dir)
    res = json.loads((eval_dir / "results.json").read_text())
    spec = res["spec"]
    n_rec, n_pre, dn, dc = (int(spec[k]) for k in ("recall", "preview", "dn", "dc"))
    if history is None:
        if "history" not in spec:
            raise EvaluationError(f"{eval_dir}/results.json has no spec.history (an older evaluation): "
                                  "give --history or --no-history")
        history = bool(spec["history"])
    db = Path(db if db is not None else res["db"])
    manifest = json.loads((db / "manifest.json").read_text())
    frames = {e["id"]: int(e["frames"]) for e in manifest["videos"]}
    split = {e["id"]: int(e["frames"]) for e in manifest["videos"] if e.get("split") == res["split"]}
    train = [e["id"] for e in manifest["videos"] if e.get("split") == "train"]
    est_path = _motion_path(eval_dir, db, motion)
    tgt_path = db / "truth.parquet" if res["target"] == "truth" else est_path
    in_path = est_path if res.get("inputs", "estimator") == "estimator" else tgt_path
    tgt_tab = _pairs_by_video(tgt_path, dn, frames)
    in_tab = tgt_tab if in_path == tgt_path else _pairs_by_video(in_path, dn, frames)

    if str(res.get("sigma_source", "")).startswith("given"):
        sigma = float(res["sigma"])
    else:
        pairs = np.concatenate([tgt_tab[v].reshape(-1, 8) for v in train]).reshape(-1, 4, 2) if train else \
            np.zeros((0, 4, 2))
        pairs = pairs[np.isfinite(pairs).all(axis=(1, 2))]
        if len(pairs) == 0:
            raise EvaluationError(f"{tgt_path}: no valid pair of the training videos at step {dn} for sigma")
        sigma = float(np.std(_norm(pairs)))

    r = n_rec - 1
    video, start = _sequences(split, n_rec, n_pre, dn, dc)
    tgt = _motions(tgt_tab, video, start, n_rec + n_pre - 1, dn)
    inp = tgt if in_tab is tgt_tab else _motions(in_tab, video, start, n_rec + n_pre - 1, dn)
    tgt_ok, in_ok = np.isfinite(tgt).all(axis=(2, 3)), np.isfinite(inp).all(axis=(2, 3))
    k0 = 0 if history else max(0, n_rec - 4)
    ok = tgt_ok[:, r:].all(1) & in_ok[:, k0:r].all(1)
    video, start, tgt, tgt_ok, inp, in_ok = video[ok], start[ok], tgt[ok], tgt_ok[ok], inp[ok], in_ok[ok]

    recall = torch.from_numpy(np.nan_to_num(inp[:, :r]))
    target = torch.from_numpy(np.nan_to_num(tgt[:, r:]))
    if n_pre > 1:
        target = compose_sequence(target, WORK_SIZE)
    target = target.numpy()
    first, last = tgt[:, r], tgt[:, r - 1]
    anchor = _norm(first) > sigma
    onset = anchor & tgt_ok[:, r - 1] & (_norm(np.nan_to_num(last)) < sigma / 2)
    subsets = {"anchor": anchor, "onset": onset, "still": ~anchor, "all": np.ones(len(anchor), bool)}

    seed = int(res.get("intervals", {}).get("seed", 0))
    if fit_db is not None:  # fitted on another DB's training split (its estimator table)
        fman = json.loads((Path(fit_db) / "manifest.json").read_text())
        fframes = {e["id"]: int(e["frames"]) for e in fman["videos"]}
        ftrain = {e["id"]: fframes[e["id"]] for e in fman["videos"] if e.get("split") == "train"}
        fit_tab = _pairs_by_video(Path(fit_motion), dn, fframes)
    else:
        fit_tab, ftrain = in_tab, {v: frames[v] for v in train}
    kf, kinfo, ar, ainfo = _fit_baselines(fit_tab, ftrain, n_rec, n_pre, dn, dc, seed)
    mpd = {"zero": _mpd(torch.zeros(len(target), n_pre, 4, 2), target)}
    for order in range(3):
        mpd[f"taylor_o{order}"] = _mpd(taylor(recall[:, -(order + 1):], order, n_pre, WORK_SIZE), target)
    mpd["kalman"] = _mpd(kf.predict(recall, torch.from_numpy(in_ok[:, :r]), n_pre, WORK_SIZE), target)
    mpd["ar"] = _mpd(ar.predict(recall, n_pre, WORK_SIZE), target)
    return Recomputed(video, _last(start, n_rec, dn), sigma, subsets, mpd, kinfo, ainfo)


def _last(start: np.ndarray, recall: int, dn: int) -> np.ndarray:
    """The last recall frame of sequences starting at ``start``."""
    return np.asarray(start, np.int64) + (recall - 1) * dn


def _close(a: float, b: float, atol: float, rtol: float) -> bool:
    return math.isfinite(a) and math.isfinite(b) and abs(a - b) <= atol + rtol * abs(b)


def check_evaluation(eval_dir: str | Path, *, db: str | Path | None = None, motion: str | Path | None = None,
                     history: bool | None = None, atol: float = 1e-3, rtol: float = 1e-4,
                     fit_db: str | Path | None = None, fit_motion: str | Path | None = None) -> Recomputed:
    """:func:`recompute_evaluation`, then compare it with ``eval_dir``'s ``results.json`` and
    ``per_sequence.parquet`` (module docstring). Returns the recomputation with ``checks`` filled in.

    Raises:
        RecomputeMismatch: anything disagrees (every disagreement listed, one per line).
    """
    eval_dir = Path(eval_dir)
    rec = recompute_evaluation(eval_dir, db=db, motion=motion, history=history, fit_db=fit_db, fit_motion=fit_motion)
    res = json.loads((eval_dir / "results.json").read_text())
    per = pq.read_table(eval_dir / "per_sequence.parquet").to_pydict()
    bad: list[str] = []
    checks = rec.checks

    if not _close(float(res["sigma"]), rec.sigma, 0.0, 1e-5):
        bad.append(f"sigma: results.json {res['sigma']}, recomputed {rec.sigma}")
    checks.append(f"sigma {rec.sigma:.4f} px")

    keys = rec.keys()
    row = {(str(v), int(f)): i for i, (v, f) in enumerate(zip(per["video"], per["frame"]))}
    missing = [k for k in keys if k not in row]
    extra = sorted(set(row) - set(keys))
    if len(row) != len(per["video"]):
        bad.append(f"per_sequence.parquet: {len(per['video']) - len(row)} duplicated (video, frame) rows")
    if missing:
        bad.append(f"per_sequence.parquet lacks {len(missing)} of the {len(keys)} rebuilt sequences "
                   f"(first: video {missing[0][0]} frame {missing[0][1]})")
    if extra:
        bad.append(f"per_sequence.parquet has {len(extra)} sequences the rebuild does not score "
                   f"(first: video {extra[0][0]} frame {extra[0][1]})")
    checks.append(f"{len(keys)} sequences rebuilt from the DB; per_sequence.parquet has {len(per['video'])}")
    both = [i for i, k in enumerate(keys) if k in row]
    at = np.array([row[keys[i]] for i in both], dtype=np.int64)
    both = np.array(both, dtype=np.int64)

    for s in ("anchor", "onset", "still"):
        if s in per and len(both):
            differ = np.flatnonzero(np.asarray(per[s], bool)[at] != rec.subsets[s][both])
            if differ.size:
                i = int(both[differ[0]])
                bad.append(f"{s}: {differ.size} sequences differ (first: video {rec.video[i]} frame {rec.frame[i]})")
    for b, v in rec.mpd.items():
        if b not in per:
            bad.append(f"per_sequence.parquet has no {b} column")
            continue
        col = np.asarray(per[b], np.float64)
        if len(both):
            diff = np.abs(col[at] - v[both])
            worst = int(np.nanargmax(np.where(np.isfinite(diff), diff, np.inf)))
            if not (diff[worst] <= atol + rtol * abs(v[both][worst])):
                i = int(both[worst])
                bad.append(f"{b}: per_sequence.parquet {col[at][worst]:.6g} px, recomputed {v[i]:.6g} px "
                           f"(video {rec.video[i]} frame {rec.frame[i]})")
    checks.append(f"per-sequence subsets and {', '.join(rec.mpd)} MPD within {atol:g} px")

    k = res.get("kalman") or {}
    same_fit = (bool(k.get("default", False)) == rec.kalman["default"]
                and int(k.get("sequences", -1)) == rec.kalman["sequences"]
                and _close(float(k.get("ratio", math.nan)), rec.kalman["ratio"], 0.0, 1e-9))
    if not same_fit:
        bad.append(f"kalman fit: results.json ratio {k.get('ratio')} on {k.get('sequences')} sequences "
                   f"(default {k.get('default')}), recomputed ratio {rec.kalman['ratio']:g} on "
                   f"{rec.kalman['sequences']} (default {rec.kalman['default']})")
    checks.append(f"kalman ratio {rec.kalman['ratio']:g} on {rec.kalman['sequences']} training sequences")
    a = res.get("ar") or {}
    coef = [float(c) for c in a.get("coef", [])]
    same_ar = (bool(a.get("default", False)) == rec.ar["default"]
               and int(a.get("sequences", -1)) == rec.ar["sequences"] and len(coef) == len(rec.ar["coef"])
               and all(_close(c, d, 1e-9, 1e-7) for c, d in zip(coef, rec.ar["coef"])))
    if not same_ar:
        bad.append(f"ar fit: results.json coef {a.get('coef')} on {a.get('sequences')} sequences (default "
                   f"{a.get('default')}), recomputed {rec.ar['coef']} on {rec.ar['sequences']} "
                   f"(default {rec.ar['default']})")
    checks.append(f"ar coefficients {[round(c, 4) for c in rec.ar['coef']]} on {rec.ar['sequences']} "
                  "training sequences")

    models = list(res.get("models", []))
    for m in models:
        if m not in per:
            bad.append(f"per_sequence.parquet has no column of the learned method {m!r}")
            continue
        col = np.asarray(per[m], np.float64)
        if not np.isfinite(col).all():
            bad.append(f"{m}: {int((~np.isfinite(col)).sum())} non-finite MPD values in per_sequence.parquet")
    for s, mask in rec.subsets.items():
        entry = res["subsets"].get(s)
        if entry is None:
            bad.append(f"results.json has no subset {s!r}")
            continue
        n = int(mask.sum())
        if int(entry["n"]) != n:
            bad.append(f"{s}: results.json n = {entry['n']}, rebuilt {n}")
        for b, v in rec.mpd.items():
            got = (entry["methods"].get(b) or {}).get("mean")
            if n and (got is None or not _close(float(got), float(v[mask].mean()), atol, rtol)):
                bad.append(f"{s}: {b} mean {got} in results.json, recomputed {float(v[mask].mean()):.6g}")
        if n and entry.get("best_baseline") is not None:
            means = {b: float(v[mask].mean()) for b, v in rec.mpd.items()}
            ours = min(means, key=means.get)
            theirs = entry["best_baseline"]
            if theirs not in means or means[theirs] > means[ours] + atol:
                bad.append(f"{s}: best baseline {theirs} in results.json, recomputed {ours}")
        sub = [row[kk] for kk, inside in zip(keys, mask) if inside and kk in row]
        for m in models:
            got = (entry["methods"].get(m) or {}).get("mean")
            if m in per and n and sub:
                mean = float(np.mean(np.asarray(per[m], np.float64)[sub]))
                if got is None or not _close(float(got), mean, atol, rtol):
                    bad.append(f"{s}: {m} mean {got} in results.json, {mean:.6g} over its rebuilt rows")
    checks.append(f"results.json: n and means of {len(rec.mpd)} baselines and {len(models)} learned methods in "
                  f"{len(rec.subsets)} subsets")
    if bad:
        raise RecomputeMismatch(f"{eval_dir}: {len(bad)} disagreement(s) with the independent recomputation:\n  "
                                + "\n  ".join(bad))
    return rec
