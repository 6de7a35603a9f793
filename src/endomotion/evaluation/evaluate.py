"""Evaluate predictors against the baselines on the sequences of a split (the paper's Table 2, made publishable).

For every sequence of the split (start grid ``dc = dn``, no augmentation): the predictors' motion and the five
baselines of :mod:`.baselines` (zero, Taylor O(0)/O(1)/O(2), constant-velocity Kalman), all fed the same recall
motions, compared (MPD, pixels at 240x320) with the target motion from the last recall frame to the first preview
frame. Targets come from the DB's offline motion table (the estimator's pseudo ground truth,
``target="estimator"``) or, for synthetic DBs, from ``truth.parquet`` (``target="truth"``); the recall motions
from the estimator's table (``inputs="estimator"``, as deployed) or, with the truth target only, from the truth
(``inputs="target"``: perfect perception). Subsets, σ and intervals: :mod:`.summary`.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass, field
from pathlib import Path
from typing import NamedTuple

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import torch
from torch.utils.data import DataLoader

from .. import WORK_SIZE
from ..data.sequences import SequenceDataset, SequenceIndex, SequenceSpec
from ..errors import EndomotionError, StoreError, UsageError
from ..geometry import compose_sequence, mean_pairwise_distance
from ..io.atomic import atomic_path, atomic_write_json, atomic_write_text
from ..io.motion_table import MotionTable, read_motion_table
from ..io.store import FrameStore
from ..prediction.checkpoint import load_predictor
from ..prediction.data import PairMotions
from ..prediction.model import predict
from ..prediction.module import needed_pairs
from ..viz.tables import format_results
from .baselines import BASELINES, ARMotion, KalmanCV, baseline_predictions, fit_ar, fit_kalman
from .bootstrap import block_length
from .summary import SUBSETS, sigma_for, subset_masks, summarize, table_name

__all__ = ["EvaluateConfig", "EvaluationResult", "evaluate", "fit_baselines", "format_results", "write_outputs",
           "write_figures", "TARGETS", "INPUTS"]

TARGETS = ("estimator", "truth")   # what predictions are scored against
INPUTS = ("estimator", "target")   # where the recall motions of the baselines and history predictors come from

_KALMAN_FIT_MAX = 20000            # training sequences the Kalman noise fit uses at most (a seeded random subset)


@dataclass
class EvaluateConfig:
    split: str = "test"
    target: str = "estimator"       # one of TARGETS: estimator (the offline motion table) | truth (synthetic DBs)
    inputs: str = "estimator"       # one of INPUTS: recall motions for baselines and history predictors
    sigma: float | None = None      # static threshold; None: from the target table's training split
    recall: int = 14                # N, M and dn when no checkpoint gives them
    preview: int = 1
    dn: int = 5
    bootstrap: int = 2000           # moving-block bootstrap replicates of the intervals
    seed: int = 0                   # seed of the bootstrap and of the Kalman fit's subset
    batch_size: int = 32
    num_workers: int = 2
    device: str = "cpu"
    checkpoint_names: list[str] = field(default_factory=list)  # names of the predictors (default: backbone)


@dataclass
class EvaluationResult:
    """What :func:`evaluate` measured, per scored sequence (``S`` sequences, ``M`` preview pairs)."""

    per_sequence: dict[str, np.ndarray]  # video, frame (last recall frame), anchor, onset, still, MPD per method
    predictions: dict[str, torch.Tensor]  # method -> (S, M, 4, 2) predicted motions
    target: torch.Tensor                  # (S, M, 4, 2) the motions they are scored against
    index: SequenceIndex                  # the scored sequences (video, start) and their spec
    results: dict                         # the summary of :func:`~endomotion.evaluation.summary.summarize`

    @property
    def methods(self) -> list[str]:
        return list(self.predictions)

    def to_dict(self) -> dict:
        """The content of ``results.json`` (a copy)."""
        return copy.deepcopy(self.results)


def _pairs(motions: PairMotions, videos: np.ndarray, frames: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
    if len(videos) == 0:
        return np.zeros((0, n, 4, 2), np.float32), np.zeros((0, n), bool)
    duv, valid = zip(*(motions(str(v), f) for v, f in zip(videos, frames)))
    return np.stack(duv)[:, :n], np.stack(valid)[:, :n]


def _sequence_pairs(index: SequenceIndex, table: MotionTable) -> tuple[np.ndarray, np.ndarray]:
    """``(S, N + M - 1, 4, 2)`` motions of each sequence's consecutive frame pairs in ``table`` and their validity."""
    frames = np.stack([index.frame_indices(i) for i in range(len(index))]) if len(index) else np.zeros((0, 1), int)
    return _pairs(PairMotions(table, index.spec.dn), index.video, frames, index.spec.length - 1)


def _spec(models: list, cfg: EvaluateConfig) -> SequenceSpec:
    if models:
        keys = {(int(m["recall"]), int(m["preview"]), int(m.get("dn") or 5)) for _, m in models}
        if len(keys) > 1:
            raise UsageError(f"checkpoints disagree on (N, M, dn): {sorted(keys)}; evaluate them separately")
        n, mprev, dn = next(iter(keys))
    else:
        n, mprev, dn = cfg.recall, cfg.preview, cfg.dn
    if n < 4:
        raise UsageError(f"the baselines need at least 4 recall frames (3 past motions), got N = {n}")
    return SequenceSpec(int(n), int(mprev), int(dn), int(dn))


def _training_sequences(db: FrameStore, spec: SequenceSpec, inputs: MotionTable, inputs_name: str, seed: int):
    """The training split's sequences of the inputs table that the fitted baselines learn from: ``(recall (S, N-1,
    4, 2), valid (S, N-1), target (S, 4, 2))`` tensors of the sequences whose target and last 3 recall motions are
    valid (at most ``_KALMAN_FIT_MAX``, a seeded subset), or ``(None, why)``. Never the evaluated split: its recall
    motions hold the neighbouring scored sequences' targets (``dc = dn``)."""
    r = spec.recall - 1
    train = [e.id for e in db.videos("train") if e.id in set(inputs.videos())]
    if not train:
        return None, f"no train-split video in {inputs_name}"
    try:
        idx = SequenceIndex.build(db, train, spec)
    except UsageError:
        return None, f"no train-split sequence of {inputs_name}"
    duv, valid = _sequence_pairs(idx, inputs)
    keep = np.flatnonzero(valid[:, r] & valid[:, r - 3 : r].all(1))
    if not keep.size:
        return None, f"no train-split sequence of {inputs_name} with 4 valid motions"
    if keep.size > _KALMAN_FIT_MAX:
        keep = np.sort(np.random.default_rng(seed).choice(keep, _KALMAN_FIT_MAX, replace=False))
    return (torch.from_numpy(np.nan_to_num(duv[keep, :r])), torch.from_numpy(valid[keep, :r]),
            torch.from_numpy(duv[keep, r])), None


class FittedBaselines(NamedTuple):
    """The baselines :func:`fit_baselines` fits, each with its ``results.json`` entry."""

    kalman: KalmanCV
    kalman_info: dict
    ar: ARMotion
    ar_info: dict



def fit_baselines(db: FrameStore, spec: SequenceSpec, inputs: MotionTable, inputs_name: str,
                  seed: int = 0) -> FittedBaselines:
    """The fitted baselines, ``(kalman, kalman_info, ar, ar_info)``: the Kalman filter's noise ratio and the AR
    coefficients fitted on the training split's sequences of the inputs table (predicting its next motion).
    Without training sequences (no train split, or none of its videos in the inputs table, or none long enough)
    each keeps its fixed default (the filter's noise ratio q/r = 0.1; the AR predicts no motion): neither is ever
    fitted on the evaluated split. ``info["default"]`` says which; ``info["fitted_on"]`` says it in words
    (results.json and the caption)."""
    data, why = _training_sequences(db, spec, inputs, inputs_name, seed)
    if data is not None:
        kf, kinfo = fit_kalman(*data)
        coef, ainfo = fit_ar(*data)
        ar = ARMotion(coef)
        where = f"train split of {inputs_name}"
        return FittedBaselines(kf, {**kinfo, "default": False, "fitted_on": where},
                               ar, {**ainfo, "default": False, "fitted_on": where})
    kf, ar = KalmanCV(), ARMotion()
    ratio = kf.q / kf.r
    return FittedBaselines(
        kf, {"ratio": ratio, "q": kf.q, "r": kf.r, "sequences": 0, "train_mpd": None, "default": True,
             "fitted_on": f"not fitted ({why}): the fixed default ratio q/r = {ratio:g}, never the evaluated split"},
        ar, {"coef": list(ar.coef), "order": len(ar.coef), "sequences": 0, "train_mpd": None, "default": True,
             "fitted_on": f"not fitted ({why}): no motion, never the evaluated split"})


def _table_predictions(name: str, table: MotionTable, index: SequenceIndex) -> torch.Tensor:
    """``(S, 1, 4, 2)`` predictions looked up in a motion table: the row of each sequence's last recall frame at
    step dn, which every scored sequence must have."""
    spec = index.spec
    if spec.preview != 1:
        raise UsageError(f"predictions from a table ({name}) need M = 1, got M = {spec.preview}")
    last = spec.last_recall(index.start)
    duv, valid = _pairs(PairMotions(table, spec.dn), index.video, np.stack([last, last + spec.dn], 1), 1)
    missing = np.flatnonzero(~valid[:, 0])
    if missing.size:
        i = int(missing[0])
        raise EndomotionError(f"predictions {name!r} have no valid motion for {missing.size} of {len(index)} scored "
                              f"sequences (first: video {index.video[i]} frame {int(last[i])}, step {spec.dn})")
    return torch.from_numpy(np.nan_to_num(duv))


def _reused_predictions(reuse: EvaluationResult | None, name: str, keys: list[tuple[str, int]], inputs: str,
                        history: bool) -> tuple[torch.Tensor | None, np.ndarray]:
    """``name``'s predictions for the sequences ``keys`` ``(video, last recall frame)`` that an earlier evaluation
    has, and the positions in ``keys`` of those it lacks (all of them when nothing can be reused). A model with
    ``history`` is reused only from an evaluation with the same recall ``inputs``; one without sees frames only."""
    everything = np.arange(len(keys))
    if reuse is None or name not in reuse.predictions or (history and reuse.results.get("inputs") != inputs):
        return None, everything
    per = reuse.per_sequence
    row = {(str(v), int(f)): i for i, (v, f) in enumerate(zip(per["video"], per["frame"]))}
    idx = [row.get(k, -1) for k in keys]
    found = torch.as_tensor([max(i, 0) for i in idx], dtype=torch.long)
    return reuse.predictions[name][found], np.flatnonzero(np.asarray(idx) < 0)


def _run_model(model, meta: dict, db_root, index: SequenceIndex, recall: torch.Tensor,
               cfg: EvaluateConfig) -> torch.Tensor:
    """``(S, M, 4, 2)`` predictions of ``model`` for the sequences of ``index`` (their recall motions ``recall``)."""
    size = tuple(meta.get("input_size", WORK_SIZE))
    ds = SequenceDataset(db_root, index, np.zeros(len(index), bool), input_size=size)
    preds = []
    with torch.inference_mode():
        done = 0
        for batch in DataLoader(ds, batch_size=cfg.batch_size, num_workers=cfg.num_workers):
            x = batch["recall"].to(cfg.device).float().div_(255.0)
            h = recall[done : done + len(x)]
            done += len(x)
            preds.append(predict(model, x, h, size).float().cpu())
    return torch.cat(preds)


def evaluate(db_root: str | Path, checkpoints: list[str | Path], *, motion: str | Path | MotionTable,
             config: EvaluateConfig | None = None, tables: dict[str, str | Path | MotionTable] | None = None,
             motion_name: str | None = None, progress=None, reuse: EvaluationResult | None = None,
             fitted: FittedBaselines | None = None) -> EvaluationResult:
    """Per-sequence MPD of each predictor and baseline, and the summary (:func:`~.summary.summarize`).

    Args:
        db_root: the frame store. checkpoints: predictor files of ``train``.
        motion: the estimator's offline motion table (step ``dn``); ``motion_name`` names it in ``sigma_source``
            (default: its file name).
        tables: further methods given as motion tables (name -> table): the prediction for a sequence is the table's
            motion from its last recall frame at step ``dn`` (e.g. an external method's output, or an oracle).
        reuse: an earlier evaluation of the same checkpoints on the same DB (another target, say): a model's
            predictions of the sequences it scored (matched by video and last recall frame, under the same name)
            are taken from it, and the model runs only on the sequences it lacks; a model with history only when
            the recall inputs are the same (one without history sees frames only).
        fitted: the Kalman filter and the AR baseline fitted elsewhere (:func:`fit_baselines` on the DB the
            predictors were trained on: the demo's real-footage check, whose clip has no training split), used
            instead of a fit on this DB's training split.

    Returns:
        An :class:`EvaluationResult` over the scored sequences (target and needed recall motions valid).

    Raises:
        StoreError: no videos in the split. UsageError: checkpoints that disagree on N/M/dn, no σ (no train split
        and no ``sigma``). EndomotionError: checkpoint problems, tables not matching the DB.
    """
    cfg = config or EvaluateConfig()
    if cfg.target not in TARGETS:
        raise UsageError(f"target must be one of {', '.join(TARGETS)}, got {cfg.target!r}")
    if cfg.inputs not in INPUTS:
        raise UsageError(f"inputs must be one of {', '.join(INPUTS)}, got {cfg.inputs!r}")
    db = FrameStore(db_root)
    videos = [e.id for e in db.videos(cfg.split)]
    if not videos:
        raise StoreError(f"{db_root}: no videos in split {cfg.split!r} (prepare with a test split, or --split val)")
    table = motion if isinstance(motion, MotionTable) else read_motion_table(motion)
    table_label = motion_name or table_name(motion)
    models = [load_predictor(c, cfg.device) for c in checkpoints]
    spec = _spec(models, cfg)
    if cfg.target == "truth":
        tp = Path(db_root) / "truth.parquet"
        if not tp.is_file():
            raise StoreError(f"{db_root}: target=truth needs truth.parquet (synthetic videos)")
        target_table, target_label = read_motion_table(tp), tp.name
    else:
        target_table, target_label = table, table_label
    inputs = cfg.inputs if cfg.target == "truth" else "estimator"
    in_table, in_label = (table, table_label) if inputs == "estimator" else (target_table, target_label)
    for name, t in ((cfg.target, target_table), ("estimator", table)):
        missing = sorted(set(videos) - set(t.videos()))
        if missing:
            raise EndomotionError(f"the {name} motion table has no pairs of {', '.join(missing[:3])}: "
                                  "it does not match the DB")
    sigma, sigma_source = sigma_for(db, target_table, spec.dn, name=target_label, given=cfg.sigma)
    index = SequenceIndex.build(db, videos, spec)
    r = spec.recall - 1
    tgt_duv, tgt_valid = _sequence_pairs(index, target_table)
    in_duv, in_valid = (tgt_duv, tgt_valid) if in_table is target_table else _sequence_pairs(index, in_table)
    recall, recall_valid = in_duv[:, :r], in_valid[:, :r]
    uses_history = any(m.history for m, _ in models)
    k0 = needed_pairs(spec.recall, spec.preview, uses_history)[0]
    ok = tgt_valid[:, r:].all(1) & recall_valid[:, k0:].all(1)
    kalman, kalman_info, ar, ar_info = fitted or fit_baselines(db, spec, in_table, in_label, cfg.seed)
    # from here on only the scored sequences
    index = SequenceIndex(spec, index.video[ok], index.start[ok], index.frames)
    if len(index) == 0:
        raise EndomotionError(f"split {cfg.split!r}: no sequence has a valid target and valid recall motions")
    tgt_duv, tgt_valid, recall, recall_valid = tgt_duv[ok], tgt_valid[ok], recall[ok], recall_valid[ok]
    target = torch.from_numpy(np.nan_to_num(tgt_duv[:, r:]))
    if spec.preview > 1:
        target = compose_sequence(target, WORK_SIZE)
    recall_t = torch.from_numpy(np.nan_to_num(recall))
    predictions = baseline_predictions(recall_t, torch.from_numpy(recall_valid), spec.preview, kalman, ar=ar)
    names = cfg.checkpoint_names or []
    model_names: list[str] = []

    def add(name: str, pred: torch.Tensor) -> None:
        if name in predictions:
            name = f"{name}_{len(predictions)}"
        predictions[name] = pred.float()
        model_names.append(name)

    keys = list(zip(index.video.astype(str).tolist(), spec.last_recall(index.start).astype(int).tolist()))
    for j, (model, meta) in enumerate(models):
        name = names[j] if j < len(names) else meta["backbone"]
        pred, missing = _reused_predictions(reuse, name, keys, inputs, bool(model.history))
        if missing.size:  # run the model on the sequences no earlier evaluation has, once each
            sub = SequenceIndex(spec, index.video[missing], index.start[missing], index.frames)
            fresh = _run_model(model, meta, db_root, sub, recall_t[torch.from_numpy(missing)], cfg)
            if pred is None:
                pred = fresh
            else:
                pred = pred.float().clone()
                pred[torch.from_numpy(missing)] = fresh
        add(name, pred)
    for name, t in (tables or {}).items():
        t = t if isinstance(t, MotionTable) else read_motion_table(t)
        add(name, _table_predictions(name, t, index))
    masks = subset_masks(tgt_duv[:, r], tgt_duv[:, r - 1], tgt_valid[:, r - 1], sigma)
    cols = {k: mean_pairwise_distance(v.float(), target.float()).mean(1).numpy().astype(np.float64)
            for k, v in predictions.items()}
    per = {"video": index.video.astype(str), "frame": spec.last_recall(index.start).astype(np.int64),
           **{s: masks[s] for s in SUBSETS if s != "all"}, **cols}
    results = summarize({**per, "all": masks["all"]}, baselines=list(BASELINES), models=model_names, sigma=sigma,
                        sigma_source=sigma_source, block=block_length((spec.length - 1) * spec.dn, spec.dc),
                        replicates=cfg.bootstrap, seed=cfg.seed, target=cfg.target, inputs=inputs,
                        perfect_inputs=inputs == "target" and cfg.target == "truth", split=cfg.split, db=str(db_root),
                        spec={"recall": spec.recall, "preview": spec.preview, "dn": spec.dn, "dc": spec.dc,
                              "history": uses_history},
                        kalman=kalman_info, ar=ar_info)
    return EvaluationResult(per_sequence=per, predictions=predictions, target=target, index=index, results=results)


def write_outputs(out: str | Path, evaluation: EvaluationResult) -> dict[str, Path]:
    """``results.json``, ``results.md`` and ``per_sequence.parquet`` in ``out``, atomically.

    ``per_sequence.parquet`` columns: ``video``, ``frame`` (the last recall frame; the target is the motion from
    ``frame`` to ``frame + dn``), ``anchor``, ``onset``, ``still`` and one MPD column (px) per method.
    """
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
    """Figures of an evaluation in ``out/figures``: MPD bars with their intervals, and blends of the most-moving
    anchor sequence (the view predicted from the last recall frame, yellow, over the actual next view, blue: the
    paper's Fig. 5) for the learned methods, Taylor O(1) and the best anchor baseline side by side, plus an mp4 of
    the blends along that video."""
    from ..viz.blend import prediction_blend, side_by_side, write_blend_png, write_blend_video
    from ..viz.plots import plot_results_bars

    out = Path(out) / "figures"
    out.mkdir(parents=True, exist_ok=True)
    paths = [plot_results_bars(evaluation.results, out / "results_bars.png")]
    per, preds, index = evaluation.per_sequence, evaluation.predictions, evaluation.index
    norm = evaluation.target[:, 0].flatten(1).norm(dim=1).numpy()
    cand = np.flatnonzero(per["anchor"])
    if cand.size == 0:
        cand = np.arange(len(norm))
    if cand.size == 0:
        return paths
    db = FrameStore(db_root)
    dn = index.spec.dn
    res = evaluation.results
    shown = [*res.get("models", []), "taylor_o1", res["subsets"]["anchor"].get("best_baseline")]
    methods = [m for m in dict.fromkeys(shown) if m in preds]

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
