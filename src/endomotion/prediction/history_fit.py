"""Warm start of a history predictor: its motion path fitted on the training split's motions alone, before the
images are seen (``history_fit_steps``; ours, not the paper's).

A predictor with ``history`` reads the ``N - 1`` recall motions through a small MLP whose features meet the ResNet's
in a two-layer head (:class:`~endomotion.prediction.model.MotionPredictor`). In a normal run every step of that MLP
costs a ResNet pass over ``N`` frames plus their augmentation, so on a CPU budget it sees a few thousand sequences:
far fewer than it needs (``benchmarks/learnability.py``: the same MLP on 4 trajectories is worse than Taylor O(1),
on 100 it is 67 % below it). The motions alone cost nothing to read. :func:`fit_history` trains the MLP and the head
on every sequence of the training videos (every start, not only the ``dc`` grid), each drawn with its own geometric
augmentation conjugated exactly into its motions (:func:`~endomotion.data.augment.conjugate_duv`), with the image
features held at zero; then it zeroes the head's weights on the image features, so the full training starts at the
fitted history predictor and the images add what they can from there (as the residual start does for Taylor O(1)).

Nothing here reads a frame: 2000 steps of 64 sequences take about 30 s on 2 CPU cores.
"""

from __future__ import annotations

import time

import numpy as np
import torch

from .. import WORK_SIZE
from ..data.augment import SequenceGeometric, conjugate_duv
from ..data.sequences import SequenceIndex, SequenceSpec, anchor_mask
from ..errors import UsageError
from ..geometry import compose_sequence, rescale_duv
from ..io.motion_table import MotionTable
from ..io.store import FrameStore
from ..models.resnet import FEATURES
from ..utils.progress import as_progress
from .config import PredictorTrainConfig
from .data import PairMotions
from .loss import prediction_loss
from .model import MotionPredictor

__all__ = ["history_sequences", "fit_history"]


def history_sequences(store: FrameStore, videos: list[str], table: MotionTable, motions: PairMotions, sigma: float,
                      cfg: PredictorTrainConfig) -> tuple[torch.Tensor, np.ndarray]:
    """The motions of every sequence of ``videos`` (starts one frame apart) whose pairs are all valid (and, with
    ``cfg.max_target_err_px``, none above it): ``(S, N + M - 1, 4, 2)`` float32 px at 240x320, and whether each is an
    anchor (its target pair, in ``table``, moves more than ``sigma``) ``(S,)`` bool.

    Raises:
        UsageError: no sequence of ``videos`` has all its motions.
    """
    spec = SequenceSpec(cfg.recall, cfg.preview, cfg.dn, 1)
    index = SequenceIndex.build(store, videos, spec)
    anchors = anchor_mask(index, table, sigma, anchor_shift=cfg.anchor_shift)
    duv, keep = [], np.zeros(len(index), bool)
    for i in range(len(index)):
        v, frames = str(index.video[i]), index.frame_indices(i)
        d, ok = motions(v, frames)
        good = ok.all()
        if good and cfg.max_target_err_px is not None:
            good = not (motions.err(v, frames) > cfg.max_target_err_px).any()
        if good:
            duv.append(d)
            keep[i] = True
    if not duv:
        raise UsageError("history fit: no training sequence has all its motions valid")
    return torch.from_numpy(np.stack(duv)), anchors[keep]


def fit_history(model: MotionPredictor, duv: torch.Tensor, anchors: np.ndarray, cfg: PredictorTrainConfig, *,
                progress=None) -> dict:
    """Fit ``model``'s history MLP and head (not its ResNet) on motions alone; ``model`` is changed in place.

    Args:
        model: a predictor with ``history`` (its ResNet is left as it is; its image features are held at zero).
        duv: ``(S, N + M - 1, 4, 2)`` the sequences' pair motions, px at 240x320 (:func:`history_sequences`).
        anchors: ``(S,)`` bool. Sequences are drawn as the run's ``sampler`` draws them (anchors only, anchors
            ``anchor_weight`` times as often, or uniformly).
        cfg: ``history_fit_steps``, ``history_fit_batch``, ``history_fit_lr`` (Adam; the rate drops to 0.3x for
            the last fifth of the steps), ``lam``/``lam_sign`` (the run's loss), ``augment``/``geometric``, ``seed``.
        progress: a :class:`~endomotion.utils.progress.Progress` (one task, advanced per step); None: silent.

    Returns:
        ``{"steps", "sequences", "anchors", "seconds", "mpd_first", "mpd_last"}``: the training MPD (px) over the
        first and the last tenth of the steps.
    """
    if not model.history:
        raise ValueError("history fit needs a predictor with history")
    steps, batch = int(cfg.history_fit_steps), int(cfg.history_fit_batch)
    anchors = np.asarray(anchors, bool)
    if cfg.sampler == "anchors":
        if not anchors.any():
            raise UsageError("history fit: no anchor sequences (use the weighted or uniform sampler)")
        weights = torch.from_numpy(anchors.astype(np.float64))
    elif cfg.sampler == "weighted":
        weights = torch.from_numpy(np.where(anchors, float(cfg.anchor_weight), 1.0))
    else:
        weights = torch.ones(len(anchors), dtype=torch.float64)
    params = list(model.history_net.parameters()) + list(model.head.parameters())
    opt = torch.optim.Adam(params, lr=float(cfg.history_fit_lr))
    sched = torch.optim.lr_scheduler.MultiStepLR(opt, [max(1, int(0.8 * steps))], gamma=0.3)
    geometric = SequenceGeometric(cfg.geometric)
    g = torch.Generator().manual_seed(int(cfg.seed))
    size = (int(cfg.input_size[0]), int(cfg.input_size[1]))
    features = FEATURES[model.backbone_name]
    k = cfg.recall - 1
    was_training = model.training
    model.train()
    bar = as_progress(progress)
    task = bar.task("history fit", total=steps)
    losses, t0 = [], time.perf_counter()
    for _ in range(steps):
        j = torch.multinomial(weights, batch, replacement=True, generator=g)
        d = duv[j]
        if cfg.augment:
            A = geometric.sample(batch, WORK_SIZE, generator=g)
            d = conjugate_duv(d, A, WORK_SIZE).float()
        hist, target = d[:, :k], d[:, k:]
        if cfg.preview > 1:
            target = compose_sequence(target, WORK_SIZE)
        pred = model.from_features(torch.zeros(batch, features), rescale_duv(hist, WORK_SIZE, size), size)
        terms = prediction_loss(rescale_duv(pred, size, WORK_SIZE), target, lam=cfg.lam, sign=cfg.lam_sign)
        opt.zero_grad(set_to_none=True)
        terms["loss"].backward()
        opt.step()
        sched.step()
        losses.append(float(terms["mpd"].detach()))
        bar.advance(task)
    with torch.no_grad():  # the images start with no say: the run starts at the fitted history predictor
        model.head[0].weight[:, :features] = 0.0
    model.train(was_training)
    tenth = max(1, steps // 10)
    return {"steps": steps, "sequences": int(len(duv)), "anchors": int(anchors.sum()),
            "seconds": round(time.perf_counter() - t0, 2),
            "mpd_first": float(np.mean(losses[:tenth])) if losses else float("nan"),
            "mpd_last": float(np.mean(losses[-tenth:])) if losses else float("nan")}
