"""Lightning module of the imitation-learning stage. It only orchestrates: the pure
:class:`~endomotion.prediction.model.MotionPredictor`, a frozen estimator for the online targets, the
per-sequence augmentation, the loss and the Taylor baselines, with one shared step for train and val."""

from __future__ import annotations

import lightning as L
import torch
from torch import Tensor

from .. import WORK_SIZE
from ..data.augment import SequenceGeometric, build_photometric, conjugate_duv
from ..geometry import compose_sequence, corner_norm, mean_pairwise_distance, rescale_homography
from .config import PredictorTrainConfig
from .loss import prediction_loss
from .model import MotionPredictor, predict
from .taylor import taylor

__all__ = ["PredictionModule", "needed_pairs", "reliable_pairs"]


def needed_pairs(recall: int, preview: int, history: bool = False) -> tuple[int, int]:
    """First and one-past-last index of the consecutive pairs a step needs: three recall pairs for Taylor
    O(2) (all ``recall - 1`` for a predictor with ``history``) and the ``preview`` target pairs (pair ``k`` is
    frame ``k`` -> ``k+1`` of the sequence)."""
    return 0 if history else max(0, recall - 4), recall + preview - 1


def reliable_pairs(err_px: Tensor, max_err_px: float) -> Tensor:
    """``(B,)`` bool: no pair of the sequence has an ``err_px`` ``(B, k)`` above ``max_err_px`` (NaN, unknown,
    counts as reliable)."""
    return ~(err_px.float() > max_err_px).any(dim=1)


class PredictionModule(L.LightningModule):
    """Args:
        cfg: training configuration. estimator: the frozen online estimator (an
            :class:`~endomotion.estimation.base.Estimator`), required when ``cfg.targets == "online"``.
    """

    def __init__(self, cfg: PredictorTrainConfig, estimator=None, sigma: float | None = None):
        super().__init__()
        self.cfg = cfg
        self.model = MotionPredictor(cfg.backbone, cfg.recall, cfg.preview, history=cfg.history,
                                     residual=cfg.residual, init=cfg.init, init_weights=cfg.init_weights)
        if cfg.targets == "online" and estimator is None:
            raise ValueError("targets='online' needs an estimator")
        self._estimator = [estimator]  # a list: not a submodule, so it stays out of the checkpoint
        self.geometric = SequenceGeometric(cfg.geometric)
        self.photometric = build_photometric(cfg.photometric)
        from ..config import to_dict
        self.save_hyperparameters({"config": to_dict(cfg), "sigma": sigma})

    @property
    def estimator(self):
        return self._estimator[0]

    def _move_estimator(self) -> None:
        if self.estimator is not None and hasattr(self.estimator, "to"):
            self.estimator.to(self.device)

    def on_fit_start(self) -> None:
        self._move_estimator()

    def on_validation_start(self) -> None:
        self._move_estimator()

    # ---------------------------------------------------------------------------------------------
    def targets(self, A: Tensor, batch: dict) -> tuple[Tensor, Tensor, Tensor]:
        """Motions of the needed pairs in the augmented frames' coordinates: ``(history (B, k, 4, 2), target
        steps (B, M, 4, 2), valid (B,))`` in pixels at 240x320.

        ``online``: the frozen estimator on the geometrically augmented (photometrically clean) 240x320 frames
        ``batch["pairs"]``; ``table``/``truth``: the looked-up motions, conjugated exactly by ``A``.
        A sequence is valid when all its needed pairs are, and, with ``cfg.max_target_err_px``, none of them
        has an ``err_px`` above it (the estimator's output, or ``batch["pair_err"]`` from the table; unknown
        err_px, NaN or absent, is kept).
        """
        cfg = self.cfg
        k0, k1 = needed_pairs(cfg.recall, cfg.preview, cfg.history)
        if cfg.targets == "online":
            frames = batch["pairs"].float().div_(255.0)
            frames = self.geometric.apply(frames, A)
            b, k = frames.shape[0], frames.shape[1] - 1
            out = self.estimator.estimate(frames[:, :-1].flatten(0, 1), frames[:, 1:].flatten(0, 1))
            duv = out.duv.clone().view(b, k, 4, 2).to(frames.device)
            valid = out.valid.view(b, k).to(frames.device).all(dim=1)
            err = None if out.err_px is None else out.err_px.view(b, k)
            duv = torch.nan_to_num(duv)
        else:
            duv = batch["pair_duv"][:, k0:k1].to(A.device)
            valid = batch["pair_valid"][:, k0:k1].all(dim=1).to(A.device)
            err = batch["pair_err"][:, k0:k1] if "pair_err" in batch else None
            duv = conjugate_duv(torch.nan_to_num(duv), A, WORK_SIZE).float()
        if cfg.max_target_err_px is not None and err is not None:
            valid = valid & reliable_pairs(err, cfg.max_target_err_px).to(valid.device)
        split = cfg.recall - 1 - k0
        return duv[:, :split], duv[:, split:], valid

    def forward(self, recall: Tensor, history: Tensor | None = None) -> Tensor:
        """Predicted cumulative motions ``(B, M, 4, 2)`` in pixels at 240x320 from the recall frames
        ``(B, N, 3, h, w)`` at the predictor's input size (float in [0, 1]) and, for a predictor with history,
        the recall motions ``(B, N - 1, 4, 2)`` in pixels at 240x320."""
        return predict(self.model, recall, history, tuple(self.cfg.input_size))

    def _step(self, batch: dict, stage: str) -> Tensor:
        cfg = self.cfg
        recall = batch["recall"].float().div_(255.0)  # (B, N, 3, h, w)
        b = recall.shape[0]
        train = stage == "train" and cfg.augment
        eye = torch.eye(3, dtype=torch.float64, device=recall.device).expand(b, 3, 3)
        if train:  # seeded per step, so a resumed run draws the same transforms
            seed = hash((cfg.seed, self.current_epoch, self.global_step, self.global_rank)) % 2**62
            g = torch.Generator().manual_seed(seed)
            A = self.geometric.sample(b, WORK_SIZE, generator=g, device=recall.device)
        else:
            A = eye
        with torch.no_grad():
            hist, steps, valid = self.targets(A, batch)
            target = steps if cfg.preview == 1 else compose_sequence(steps, WORK_SIZE)
        if train:
            recall = self.geometric.apply(recall, rescale_homography(A, WORK_SIZE, tuple(cfg.input_size)))
            # kornia draws from the global RNG: fork it and seed it per step too, or a resumed run would replay the
            # first steps' photometric draws instead of continuing
            with torch.random.fork_rng(devices=[recall.device.index or 0] if recall.is_cuda else [],
                                       device_type=recall.device.type):
                torch.manual_seed(seed ^ 0x9E3779B97F4A7C15 % 2**62)
                recall = self.photometric(recall)
        pred = self(recall, hist if cfg.history else None)
        if valid.any():
            terms = prediction_loss(pred, target, lam=cfg.lam, sign=cfg.lam_sign, mask=valid)
        else:
            zero = pred.sum() * 0.0
            terms = {"loss": zero, "mpd": zero.detach(), "norm": zero.detach()}
        with torch.no_grad():
            per = torch.stack([mean_pairwise_distance(pred, target).mean(1),
                               mean_pairwise_distance(taylor(hist, 1, cfg.preview, WORK_SIZE), target).mean(1),
                               mean_pairwise_distance(taylor(hist, 2, cfg.preview, WORK_SIZE), target).mean(1),
                               corner_norm(pred).mean(1)], dim=1)  # (B, 4): mpd, o1, o2, |pred|
        if stage == "train":
            n = int(valid.sum().clamp(min=1))
            logs = {"train/loss": terms["loss"], "train/mpd": terms["mpd"], "train/pred_norm": terms["norm"]}
            if valid.any():
                logs.update({"train/taylor_o1": per[valid, 1].mean(), "train/taylor_o2": per[valid, 2].mean()})
            self.log_dict(logs, on_step=True, on_epoch=True, batch_size=n)
        else:  # sums and counts, reduced over ranks at the end of the epoch (no per-rank conditional syncs)
            anchor = batch["anchor"].to(valid.device) & valid
            for row, m in ((0, valid), (1, anchor)):
                self._val_acc[row, :4] += per[m].sum(0).to(self._val_acc)
                self._val_acc[row, 4] += m.sum()
        return terms["loss"]

    def on_validation_epoch_start(self) -> None:
        self._val_acc = torch.zeros(2, 5, dtype=torch.float64, device=self.device)

    def on_validation_epoch_end(self) -> None:
        acc = self._val_acc
        if self.trainer.world_size > 1:
            acc = self.all_gather(acc).sum(0)
        names = ("mpd", "taylor_o1", "taylor_o2", "pred_norm")
        logs = {}
        for row, suffix in ((0, ""), (1, "_anchor")):
            n = acc[row, 4]
            if n > 0:
                logs.update({f"val/{k}{suffix}": (acc[row, j] / n).float() for j, k in enumerate(names)})
        if "val/mpd" in logs:
            logs["val/loss"] = logs["val/mpd"] + self.cfg.lam_sign * self.cfg.lam * logs["val/pred_norm"]
        self.log_dict(logs, prog_bar=True, sync_dist=False)

    def training_step(self, batch, batch_idx):
        return self._step(batch, "train")

    def validation_step(self, batch, batch_idx):
        self._step(batch, "val")

    def configure_optimizers(self):
        cfg = self.cfg
        opt_cls = torch.optim.Adam if cfg.optimizer == "adam" else torch.optim.AdamW
        # foreach: the multi-tensor update, half the time of the per-tensor loop on a CPU (the same update)
        opt = opt_cls(self.model.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay, foreach=True)
        sched = torch.optim.lr_scheduler.MultiStepLR(opt, milestones=list(cfg.milestones), gamma=cfg.gamma)
        return {"optimizer": opt, "lr_scheduler": {"scheduler": sched, "interval": "epoch"}}
