"""Typed configuration of the imitation-learning stage (``endomotion train``), filled from YAML presets."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from ..data.augment import GeometricConfig, PhotometricConfig
from ..errors import ConfigError
from .initialise import INITS

__all__ = ["PredictorTrainConfig", "TARGETS"]

TARGETS = ("online", "table", "truth")


RESIDUAL_FITS = ("ar", "auto")
"""Values of ``residual`` resolved on the training motions when a run starts (:mod:`.residual`)."""


@dataclass
class PredictorTrainConfig:
    """Options of :func:`~endomotion.prediction.train.train_predictor` (paper defaults where it has them)."""

    # model
    backbone: str = "resnet34"                 # resnet18 | resnet34 | resnet50
    input_size: tuple[int, int] = (240, 320)   # (H, W) the predictor sees (targets stay in 240x320 pixels)
    # also feed the N-1 recall motions to the predictor (ours, not the paper's)
    history: bool = False
    # with history (ours; null: off): predict a correction to a baseline's extrapolation of the history: a Taylor
    # order 0, 1, 2; "ar": the autoregression fitted on the training motions (the ar baseline of evaluate); "auto":
    # whichever of no motion, Taylor O(0)-O(2) and that fit errs least on the training motions (residual.json in
    # the run folder says which; the checkpoint holds the resolved order or coefficients)
    residual: int | str | list[float] | None = None
    # how the ResNet starts (docs/prediction.md#initialisation-init): scratch | imagenet (torchvision's ImageNet
    # weights, from its cache or init_weights; never downloaded) | estimator (a deep estimator's network, init_weights
    # or the shipped one; the backbone must match: images only, it starts at the last recall pair's motion)
    init: str = "scratch"
    init_weights: str | None = None            # imagenet: a torchvision ResNet state dict; estimator: its checkpoint
    # sequences
    recall: int = 14                           # N recall frames
    preview: int = 1                           # M preview frames (M > 1: cumulative multi-step targets)
    dn: int = 5                                # frames between sequence frames
    dc: int = 5                                # frames between sequence starts
    random_offset: bool = True                 # shift the start grid by a random offset in [0, dn) each epoch
    # sampling
    sampler: str = "anchors"                   # anchors (paper) | weighted | uniform
    anchor_weight: float = 5.0                 # weighted: anchors drawn this many times as often
    anchor_shift: int = 0                      # frames; only to reproduce the authors' misalignment (2*dn)
    samples_per_epoch: int | None = None       # weighted/uniform: sequences per epoch (default: all)
    # targets
    targets: str = "online"                    # online (frozen estimator on the augmented frames) | table | truth
    estimator: str = "guided"                  # online estimator: guided | deep | sift | magsac | orb | loftr
    estimator_weights: str | None = None       # its weights (deep: default the shipped checkpoint)
    # drop a sequence from the loss (as if a needed pair were invalid) when a needed pair's err_px, the estimator's
    # expected corner error, is above this many px: the table's err_px (table/truth targets) or the online
    # estimator's; unknown (NaN, or an estimator without err_px) is kept. None: off
    max_target_err_px: float | None = None
    # with history: fit the history MLP and the head on the training split's motions alone (every start, no frames)
    # for this many steps before the images are seen; the run starts at that fit (prediction/history_fit.py). 0: off
    history_fit_steps: int = 0
    history_fit_batch: int = 64                # sequences per history-fit step
    history_fit_lr: float = 1.0e-3             # its Adam learning rate (0.3x for the last fifth of the steps)
    # loss
    lam: float = 0.1                           # weight of the motion term
    lam_sign: float = -1.0                     # -1: loss = MPD - lam * E|pred| (paper's code); +1: + lam
    # optimisation
    epochs: int = 80
    batch_size: int = 64
    optimizer: str = "adam"                    # adam | adamw
    lr: float = 2.5e-5
    weight_decay: float = 0.0
    milestones: list[int] = field(default_factory=lambda: [50, 75])  # MultiStepLR epochs
    gamma: float = 0.5                         # MultiStepLR factor
    # exponential moving average of the weights (Lightning's EMAWeightAveraging): validation, the best checkpoint
    # and predictor.pt hold the average; null: off. ema_start_epoch: the average starts at this epoch
    ema_decay: float | None = None
    ema_start_epoch: int = 0
    # augmentation
    geometric: GeometricConfig = field(default_factory=GeometricConfig)
    photometric: PhotometricConfig = field(default_factory=PhotometricConfig)
    augment: bool = True                       # geometric + photometric augmentation in training
    # machinery
    num_workers: int = 4                       # DataLoader workers per device
    # the train/val frames at input_size, decoded once and held in memory when they take at most this (MiB; 0: off):
    # the same bytes as decoding them for every sample, at a fraction of the CPU time (data.sequences.ResizedFrames)
    frame_cache_mb: int = 1024
    precision: str = "auto"                    # auto: bf16-mixed on a GPU with bf16, else 32
    accelerator: str = "auto"
    devices: int | str = "auto"
    num_nodes: int = 1
    strategy: str = "auto"                     # DDP across GPUs/nodes: ddp
    limit_train_batches: float | int = 1.0     # Lightning: fraction or number of batches per epoch
    limit_val_batches: float | int = 1.0
    val_every: int = 1                         # validate every n epochs
    checkpoint_every: int = 1                  # save last.ckpt (what a rerun resumes from) every n epochs
    monitor: str = "val/mpd_anchor"            # best checkpoint by this (val/mpd: all sequences)
    seed: int = 0
    deterministic: bool = False
    progress_bar: bool = True
    out_dir: str = "runs/predictor"

    def __post_init__(self):
        if self.targets not in TARGETS:
            raise ConfigError(f"targets must be one of {', '.join(TARGETS)}, got {self.targets!r}")
        if self.init not in INITS:
            raise ConfigError(f"init must be one of {', '.join(INITS)}, got {self.init!r}")
        if self.init == "scratch" and self.init_weights is not None:
            raise ConfigError("init_weights is set but init is scratch: nothing would read it "
                              "(use init: imagenet or init: estimator, or init_weights: null)")
        if self.sampler not in ("anchors", "weighted", "uniform"):
            raise ConfigError(f"sampler must be anchors, weighted or uniform, got {self.sampler!r}")
        if self.recall < 4:
            raise ConfigError(f"recall N must be >= 4 (Taylor O(2) needs three past motions), got {self.recall}")
        if int(self.history_fit_steps) < 0 or int(self.history_fit_batch) < 1 or not self.history_fit_lr > 0:
            raise ConfigError("history_fit_steps must be >= 0, history_fit_batch >= 1 and history_fit_lr > 0")
        if int(self.history_fit_steps) > 0 and not self.history:
            raise ConfigError("history_fit_steps needs history: true (the fit trains the history path)")
        if self.checkpoint_every < 1 or self.val_every < 1:
            raise ConfigError("checkpoint_every and val_every must be >= 1")
        if self.preview < 1 or self.dn < 1 or self.dc < 1:
            raise ConfigError("preview, dn and dc must be >= 1")
        if self.ema_decay is not None and not (isinstance(self.ema_decay, (int, float)) and 0.0 < self.ema_decay < 1.0):
            raise ConfigError(f"ema_decay must be in (0, 1) or null (off), got {self.ema_decay!r}")
        if int(self.ema_start_epoch) < 0:
            raise ConfigError(f"ema_start_epoch must be >= 0, got {self.ema_start_epoch}")
        if self.optimizer not in ("adam", "adamw"):
            raise ConfigError(f"optimizer must be adam or adamw, got {self.optimizer!r}")
        thr = self.max_target_err_px
        number = isinstance(thr, (int, float)) and not isinstance(thr, bool)
        if thr is not None and not (number and math.isfinite(thr) and thr > 0):
            raise ConfigError(f"max_target_err_px must be a positive number of px or null (off), "
                              f"got {self.max_target_err_px}")
        if self.lam_sign not in (-1.0, 1.0):
            raise ConfigError(f"lam_sign must be -1 or +1, got {self.lam_sign}")
        res = self.residual
        known = (res in RESIDUAL_FITS or (isinstance(res, int) and not isinstance(res, bool) and res in (0, 1, 2))
                 or (isinstance(res, list) and 1 <= len(res) <= 3
                     and all(isinstance(c, float) and math.isfinite(c) for c in res)))
        if res is not None and (not known or not self.history):
            raise ConfigError(f"residual must be null, a Taylor order 0, 1 or 2, \"ar\" or \"auto\" (or 1-3 fitted "
                              f"coefficients) and needs history: true, got {res!r} (history {self.history})")
