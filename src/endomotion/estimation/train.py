"""Training of the deep homography estimator on synthetic pairs from still-camera clips (Huber et al. 2022).

:func:`train_estimator` is a plain function (in the manner of lightning-hydra-template's ``train.py``): it
builds the data module, the :class:`EstimatorModule` and the Lightning ``Trainer`` (best checkpoint by
validation MPD, CSV logs, progress bar, seeding), fits (resuming from ``<out_dir>/checkpoints/last.ckpt`` if
present) and exports the best network with :func:`~endomotion.estimation.deep.save_estimator` to
``<out_dir>/estimator.pt``.

Loss (:func:`estimator_loss`), all in pixels at the network's input size:

* forward: ``MPD(net(a, b), duv)``;
* backward: ``MPD(net(b, a), invert_duv(duv))`` -- the exact inverse motion, not ``-duv``;
* consistency: ``MPD(net(a, b), invert_duv(net(b, a)))``, computed in float64 through
  :mod:`endomotion.geometry` (autocast off), gradients flowing into both predictions.

The pairs (homography, flips, photometric augmentation) are synthesised on the device in the training step
(:func:`~endomotion.estimation.pairs.make_batch`) from uint8 frame pairs read by the workers: two frames of a
still-camera segment of a frame store, or one real still image twice (``textures``,
:mod:`~endomotion.estimation.textures`), ``texture_share`` of each batch when both are there.
"""

from __future__ import annotations

import os
import shlex
import sys
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import lightning as L
import torch
from torch import Tensor

from .. import WORK_SIZE
from ..config import from_dict, to_dict
from ..errors import ConfigError, EndomotionError, UsageError
from ..geometry import Size, invert_duv, mean_pairwise_distance
from ..io.atomic import atomic_write_text
from ..io.store import FrameStore
from ..models.checkpoint import load_state_dict_checked, read_checkpoint
from ..utils.resume import claim_run_folder
from .deep import AMP_CHOICES, BACKBONES, CONVENTION, HomographyNet, load_weights_into, save_estimator
from .pair_dataset import MixedPairDataset, PairSampler, StillPairDataset
from .pairs import PairPhotometricConfig, PairSynthesisConfig, make_batch
from .segments import Segment, read_segments_csv, split_segments, still_segments_from_db, validate_segments
from .textures import TexturePairDataset, TextureSet, load_textures

__all__ = ["EstimatorTrainConfig", "estimator_loss", "EstimatorModule", "EstimatorDataModule", "train_estimator",
           "resolve_precision", "RESUME_IGNORED", "RUN_OUTPUTS"]

ESTIMATOR_FILE = "estimator.pt"
RESUME_IGNORED = ("epochs", "num_workers", "progress_bar", "log_every_n_steps", "half_export", "inference_amp",
                  "inference_refine", "out_dir")
"""Options that may differ when a run folder is resumed: they do not change what is learned (``epochs`` says
where to stop: StepLR counts absolute epochs; the ``half_export``/``inference_*`` options only shape the exported
file; the rest is machinery and logging). Every other option must match."""
RUN_OUTPUTS = ("checkpoints", "logs", ESTIMATOR_FILE, "config.yaml")
"""What a run writes into its folder: all that ``restart`` removes."""


@dataclass
class EstimatorTrainConfig:
    """Options of ``train-estimator`` (YAML/CLI via :func:`endomotion.config.from_dict`)."""

    backbone: str = "resnet34"                # resnet18 / resnet34 (the paper's) / resnet50
    input_size: tuple[int, int] = (240, 320)  # (H, W) the network sees; pairs are synthesised at this size
    rho: float = 48.0                         # max corner perturbation in px at 240x320 (scaled with input_size)
    canvas_scale: float = 408 / 320           # frames are resized to input_size * this before cropping (306x408)
    camera_prior: float = 0.0                 # fraction of pairs with a camera-like motion (ours; 0: the paper's)
    prior_zoom: float = 0.1                   # camera prior: relative scale change range [-z, z]
    prior_rotate_deg: float = 5.0             # camera prior: roll range [-r, r] degrees
    prior_jitter: float = 8.0                 # camera prior: independent corner jitter in px at 240x320
    camera_shading: float = 0.0               # fraction of pairs with a camera-fixed vignette/gradient (ours)
    max_gap: int = 25                         # the two frames of a pair are at most this many frames apart
    batch_size: int = 32                      # pairs per step and device (forward and backward: 2x through the net)
    epochs: int = 50                          # training epochs
    steps_per_epoch: int = 1000               # optimiser steps per epoch (pairs are drawn afresh every epoch)
    val_steps: int = 50                       # validation batches per epoch (the same pairs every epoch)
    val_fraction: float = 0.1                 # fraction of each segment's frames (its end) held out for validation
    lr: float = 1e-4                          # AdamW learning rate
    weight_decay: float = 1e-4                # AdamW weight decay
    betas: tuple[float, float] = (0.9, 0.999)  # AdamW betas
    lr_step: int = 20                         # StepLR: multiply the learning rate by lr_gamma every lr_step epochs
    lr_gamma: float = 0.5                     # StepLR factor
    w_forward: float = 1.0                    # weight of the forward MPD loss
    w_backward: float = 1.0                   # weight of the backward MPD loss (frames swapped, exact inverse target)
    w_consistency: float = 0.1                # weight of the forward/backward consistency MPD
    hflip: float = 0.5                        # probability of flipping a pair horizontally
    vflip: float = 0.5                        # probability of flipping a pair vertically
    # photometric augmentation (kornia, the same draw for both frames of a pair; null: off), as the predictor's
    # data.augment.PhotometricConfig with the pair defaults of estimation.pairs.PairPhotometricConfig
    photometric: PairPhotometricConfig | None = field(default_factory=PairPhotometricConfig)
    seed: int = 0                             # seeds Lightning, the pair sampler and the homography generator
    num_workers: int = 4                      # data-loader workers per device (0: load in the main process)
    # Lightning precision: "32", "bf16-mixed", "16-mixed"; auto: bf16-mixed on a GPU with bf16, else 32
    precision: str = "auto"
    accelerator: str = "auto"                 # Lightning accelerator: auto / cpu / gpu / cuda
    devices: int | str = "auto"               # devices: auto, a count, or a list such as "0,1"
    strategy: str = "auto"                    # Lightning strategy: auto / ddp / ddp_find_unused_parameters_false ...
    deterministic: str = "warn"               # torch deterministic algorithms: "true", "false" or "warn" (warn only)
    channels_last: bool = True                # channels-last memory format for the network and its inputs
    gradient_clip: float = 0.0                # clip the gradient norm to this (0: off)
    log_every_n_steps: int = 50               # logging interval in steps
    progress_bar: bool = True                 # show Lightning's progress bar
    db_split: str | None = "train"            # without explicit segments: still videos of this DB split (None: all)
    # real still images as texture sources (each pair: one image twice): folders, images, .npy stacks (N, H, W, 3)
    # uint8, videos (field of view cropped as prepare does); paths relative to the working directory
    textures: list[str] = field(default_factory=list)
    texture_share: float = 0.5                # fraction of each batch from textures when there are segments too
    texture_frame_step: int = 1               # keep every n-th frame of a video texture
    half_export: bool = False                 # store the exported estimator in float16 (half the size)
    init_weights: str | None = None           # start from this estimator checkpoint (fine-tuning; same backbone)
    inference_amp: str | None = None          # recommended inference autocast stored in the export (meta "inference")
    inference_refine: int = 0                 # recommended refinement passes stored in the export (meta "inference")
    out_dir: str = "runs/estimator"           # checkpoints/, logs/ and estimator.pt go here

    def __post_init__(self):
        if self.backbone not in BACKBONES:
            raise ConfigError(f"backbone must be one of {', '.join(BACKBONES)}, got {self.backbone!r}")
        if len(self.input_size) != 2 or min(self.input_size) < 32:
            raise ConfigError(f"input_size must be (H, W) with H, W >= 32, got {self.input_size}")
        if self.batch_size < 1 or self.epochs < 1 or self.steps_per_epoch < 1 or self.val_steps < 0:
            raise ConfigError("batch_size, epochs and steps_per_epoch must be >= 1 and val_steps >= 0")
        if not 0.0 <= self.camera_prior <= 1.0:
            raise ConfigError(f"camera_prior must be in [0, 1], got {self.camera_prior}")
        if not 0.0 <= self.camera_shading <= 1.0:
            raise ConfigError(f"camera_shading must be in [0, 1], got {self.camera_shading}")
        if self.inference_amp not in (None, *AMP_CHOICES) or int(self.inference_refine) < 0:
            raise ConfigError(f"inference_amp must be one of {', '.join(AMP_CHOICES)} or null and inference_refine "
                              f">= 0, got {self.inference_amp!r}, {self.inference_refine!r}")
        if not 0.0 < self.texture_share <= 1.0 or int(self.texture_frame_step) < 1:
            raise ConfigError(f"texture_share must be in (0, 1] and texture_frame_step >= 1, got "
                              f"{self.texture_share!r}, {self.texture_frame_step!r}")
        self.textures = [str(p) for p in (self.textures or [])]
        if self.deterministic not in ("true", "false", "warn"):
            raise ConfigError(f"deterministic must be true, false or warn, got {self.deterministic!r}")

    def synthesis(self) -> PairSynthesisConfig:
        """The :class:`PairSynthesisConfig` of these options."""
        return PairSynthesisConfig(out_size=tuple(self.input_size), rho=self.rho, canvas_scale=self.canvas_scale,
                                   hflip=self.hflip, vflip=self.vflip, photometric=self.photometric,
                                   camera_prior=self.camera_prior, prior_zoom=self.prior_zoom,
                                   prior_rotate_deg=self.prior_rotate_deg, prior_jitter=self.prior_jitter,
                                   camera_shading=self.camera_shading)


def resolve_precision(precision: str, accelerator: str = "auto") -> str:
    """``auto`` -> ``bf16-mixed`` where a CUDA device with bf16 is used, else ``32``; other values unchanged."""
    if precision != "auto":
        return precision
    if accelerator in ("auto", "gpu", "cuda") and torch.cuda.is_available() and torch.cuda.is_bf16_supported():
        return "bf16-mixed"
    return "32"


# ------------------------------------------------------------------------------------------------ loss
def estimator_loss(pred_fwd: Tensor, pred_bwd: Tensor, duv: Tensor, size: Size, *, w_forward: float = 1.0,
                   w_backward: float = 1.0, w_consistency: float = 0.1) -> dict[str, Tensor]:
    """Forward, backward and consistency corner-distance losses (mean over the batch, pixels).

    Args:
        pred_fwd: ``net(a, b)`` ``(B, 4, 2)``, the predicted motion a -> b.
        pred_bwd: ``net(b, a)`` ``(B, 4, 2)``, the predicted motion b -> a.
        duv: the true motion a -> b ``(B, 4, 2)``.
        size: ``(H, W)`` of the images (for the exact inverses).

    Returns:
        ``{"loss", "mpd" (forward), "mpd_backward", "consistency"}``; ``consistency`` is
        ``MPD(pred_fwd, invert_duv(pred_bwd))`` in float64 (non-finite values of degenerate predictions count 0).
    """
    dev = pred_fwd.device.type
    with torch.autocast(dev, enabled=False):
        pf, pb, t = pred_fwd.float(), pred_bwd.float(), duv.float()
        t_b = invert_duv(duv.to(torch.float64), size).float()
        mpd_f = mean_pairwise_distance(pf, t).mean()
        mpd_b = mean_pairwise_distance(pb, t_b).mean()
        if w_consistency:
            inv_b = invert_duv(pred_bwd.to(torch.float64), size)
            c = mean_pairwise_distance(pred_fwd.to(torch.float64), inv_b)
            c = torch.where(torch.isfinite(c), c, torch.zeros_like(c))
            cons = c.mean().float()
        else:
            cons = pf.new_zeros(())
        loss = w_forward * mpd_f + w_backward * mpd_b + w_consistency * cons
    return {"loss": loss, "mpd": mpd_f, "mpd_backward": mpd_b, "consistency": cons}


# ------------------------------------------------------------------------------------------------ module
class EstimatorModule(L.LightningModule):
    """Lightning orchestration around a :class:`HomographyNet` (``self.model``, a plain ``nn.Module``).

    Batches are uint8 frame pairs ``(B, 2, 3, H, W)``; the step synthesises training pairs on the device,
    runs the net on ``[a, b]`` and ``[b, a]`` in one pass and applies :func:`estimator_loss`. Logged:
    ``train/loss``, ``train/mpd``, ``train/mpd_backward``, ``train/consistency``, ``val/mpd``, ``val/loss``.
    """

    def __init__(self, config: dict | EstimatorTrainConfig):
        super().__init__()
        cfg = config if isinstance(config, EstimatorTrainConfig) else from_dict(EstimatorTrainConfig, dict(config))
        self.cfg = cfg
        self.save_hyperparameters({"config": to_dict(cfg)})
        self.model = HomographyNet(cfg.backbone)
        if cfg.init_weights:
            load_weights_into(self.model, cfg.init_weights)
        if cfg.channels_last:
            self.model = self.model.to(memory_format=torch.channels_last)
        self.synth = cfg.synthesis()
        self.size: Size = (int(cfg.input_size[0]), int(cfg.input_size[1]))
        self._train_gen: torch.Generator | None = None
        self._val_gen: torch.Generator | None = None

    def forward(self, img_t: Tensor, img_tn: Tensor) -> Tensor:
        return self.model(img_t, img_tn)

    def _gen(self, offset: int) -> torch.Generator:
        g = torch.Generator(device=self.device)
        g.manual_seed(int(self.cfg.seed) * 1_000_003 + offset + 7919 * int(self.global_rank))
        return g

    def on_fit_start(self) -> None:
        self._train_gen = self._gen(1)

    def on_validation_epoch_start(self) -> None:
        self._val_gen = self._gen(2)  # the same validation homographies every epoch

    def shared_step(self, batch: Tensor, gen: torch.Generator) -> dict[str, Tensor]:
        with torch.autocast(batch.device.type, enabled=False):   # pair synthesis in float32/64
            a, b, duv = make_batch(batch[:, 0], batch[:, 1], gen, self.synth)
        x1, x2 = torch.cat([a, b]), torch.cat([b, a])
        if self.cfg.channels_last:
            x1 = x1.contiguous(memory_format=torch.channels_last)
            x2 = x2.contiguous(memory_format=torch.channels_last)
        pred = self.model(x1, x2)
        n = a.shape[0]
        return estimator_loss(pred[:n], pred[n:], duv, self.size, w_forward=self.cfg.w_forward,
                              w_backward=self.cfg.w_backward, w_consistency=self.cfg.w_consistency)

    def training_step(self, batch: Tensor, batch_idx: int) -> Tensor:
        if self._train_gen is None:
            self._train_gen = self._gen(1)
        out = self.shared_step(batch, self._train_gen)
        n = batch.shape[0]
        self.log("train/loss", out["loss"], prog_bar=True, batch_size=n)
        self.log("train/mpd", out["mpd"], prog_bar=True, batch_size=n)
        self.log("train/mpd_backward", out["mpd_backward"], batch_size=n)
        self.log("train/consistency", out["consistency"], batch_size=n)
        return out["loss"]

    def validation_step(self, batch: Tensor, batch_idx: int) -> None:
        if self._val_gen is None:
            self._val_gen = self._gen(2)
        out = self.shared_step(batch, self._val_gen)
        n = batch.shape[0]
        self.log("val/mpd", out["mpd"], prog_bar=True, on_epoch=True, sync_dist=True, batch_size=n)
        self.log("val/loss", out["loss"], on_epoch=True, sync_dist=True, batch_size=n)
        self.log("val/consistency", out["consistency"], on_epoch=True, sync_dist=True, batch_size=n)

    def configure_optimizers(self):
        opt = torch.optim.AdamW(self.model.parameters(), lr=self.cfg.lr, betas=tuple(self.cfg.betas),
                                weight_decay=self.cfg.weight_decay, foreach=True)
        sched = torch.optim.lr_scheduler.StepLR(opt, step_size=max(1, self.cfg.lr_step), gamma=self.cfg.lr_gamma)
        return {"optimizer": opt, "lr_scheduler": {"scheduler": sched, "interval": "epoch"}}


class EstimatorDataModule(L.LightningDataModule):
    """Frame-pair loaders over train/validation still segments and texture images (keys drawn per rank by
    :class:`PairSampler`; ``texture_share`` of each batch from the textures when there are both)."""

    def __init__(self, db: str | os.PathLike | None, train_segments: list[Segment], val_segments: list[Segment],
                 config: EstimatorTrainConfig, textures: TextureSet | None = None):
        super().__init__()
        self.db = str(db) if db is not None else None
        self.train_segments, self.val_segments = list(train_segments), list(val_segments)
        self.cfg = config
        self.tex_train = textures.train() if textures is not None else None
        self.tex_val = textures.val() if textures is not None else None

    def has_val(self) -> bool:
        return self.cfg.val_steps > 0 and (bool(self.val_segments) or
                                           (self.tex_val is not None and len(self.tex_val) > 0))

    def _rank_world(self) -> tuple[int, int]:
        t = self.trainer
        return (int(t.global_rank), int(t.world_size)) if t is not None else (0, 1)

    def _loader(self, segments, textures, num_samples: int, seed: int, fixed: bool):
        rank, world = self._rank_world()
        still = (StillPairDataset(self.db, segments, max_gap=self.cfg.max_gap, seed=seed)
                 if self.db is not None and segments else None)
        tex = TexturePairDataset(textures, seed=seed) if textures is not None and len(textures) else None
        share = None
        if still is not None and tex is not None:
            ds, share = MixedPairDataset(still, tex), float(self.cfg.texture_share)
        else:
            ds = still if still is not None else tex
        if ds is None:
            raise EndomotionError("no training pairs: no still segments and no texture images")
        sampler = PairSampler(num_samples, seed=seed, rank=rank, world_size=world, fixed=fixed, share=share,
                              batch_size=self.cfg.batch_size)
        nw = int(self.cfg.num_workers)
        return torch.utils.data.DataLoader(ds, batch_size=self.cfg.batch_size, sampler=sampler, num_workers=nw,
                                           pin_memory=torch.cuda.is_available(), drop_last=True,
                                           persistent_workers=nw > 0)

    def train_dataloader(self):
        return self._loader(self.train_segments, self.tex_train, self.cfg.steps_per_epoch * self.cfg.batch_size,
                            self.cfg.seed, fixed=False)

    def val_dataloader(self):
        if not self.has_val():
            return []
        return self._loader(self.val_segments, self.tex_val, self.cfg.val_steps * self.cfg.batch_size,
                            self.cfg.seed + 1, fixed=True)


# ------------------------------------------------------------------------------------------------ entry point
def _segments(db: FrameStore, segments, cfg: EstimatorTrainConfig, *, optional: bool = False) -> list[Segment]:
    if segments is None:
        segs = still_segments_from_db(db, split=cfg.db_split)
        if not segs:
            where = f"split {cfg.db_split!r} of " if cfg.db_split else ""
            if optional:
                warnings.warn(f"{db.root}: no still-camera videos in {where}the database; training on the "
                              "textures only", stacklevel=3)
                return []
            raise EndomotionError(f"{db.root}: no still-camera videos in {where}the database "
                                  "(give a segments CSV with video,start_frame,end_frame, or textures)")
        return segs
    if isinstance(segments, (str, os.PathLike)):
        return read_segments_csv(segments, db)
    segs = validate_segments(db, segments)
    if not segs:
        raise EndomotionError("no still segments given")
    return segs


def _portable(path: str | os.PathLike) -> str:
    """``path`` relative to the working directory where it lies below it, else its name (no absolute paths)."""
    p = Path(os.path.abspath(path))  # not resolve(): keep the path's own name through symlinks
    try:
        return p.relative_to(Path.cwd()).as_posix()
    except ValueError:
        return p.name


def _as_given(path: str) -> str:
    """A texture path as given where it is relative (``../shared/data/endo.mp4``), else :func:`_portable`."""
    return path if not os.path.isabs(path) else _portable(path)


def _texture_summary(textures: TextureSet, share: float) -> dict:
    sources = [s.summary(_as_given(s.path)) for s in textures.sources]
    return {"share": share, "images": sum(s["images"] for s in sources), "train": sum(s["train"] for s in sources),
            "val": sum(s["val"] for s in sources), "size": list(textures.size), "sources": sources}


def _summary(segs: list[Segment]) -> dict:
    videos = sorted({v for v, _, _ in segs})
    return {"segments": len(segs), "frames": int(sum(e - s + 1 for _, s, e in segs)), "videos": len(videos),
            "video_ids": videos[:50]}


def train_estimator(db_path: str | os.PathLike | None, segments: list[Segment] | str | os.PathLike | None = None,
                    config: EstimatorTrainConfig | dict | None = None, *, command: str | None = None,
                    restart: bool = False) -> Path:
    """Train a :class:`HomographyNet` on synthetic pairs from still segments and real stills, and export it.

    Args:
        db_path: frame store (``endomotion prepare`` output), or None to train on ``config.textures`` only.
        segments: ``(video, start, end)`` list (``end`` inclusive), a CSV path
            (:func:`~endomotion.estimation.segments.read_segments_csv`), or None for the still videos
            of the database (:func:`~endomotion.estimation.segments.still_segments_from_db`,
            ``config.db_split``; with textures, a DB without still videos gives none and a warning).
            ``config.textures`` (:func:`~endomotion.estimation.textures.load_textures`) add pairs of one still
            image twice, ``config.texture_share`` of each batch when there are segments too, else all of it.
        config: :class:`EstimatorTrainConfig` or a mapping of its options.
        command: the command line recorded in the checkpoint (default ``sys.argv``).
        restart: remove the run folder's earlier run (:data:`RUN_OUTPUTS`, nothing else) and start afresh;
            otherwise a rerun resumes only a run of the same settings (all options but :data:`RESUME_IGNORED`).

    Returns:
        Path of the exported estimator, ``<out_dir>/estimator.pt`` (:func:`~endomotion.estimation.deep.load_estimator`).
        Lightning checkpoints are in ``<out_dir>/checkpoints`` (``last.ckpt`` resumes an interrupted run),
        CSV logs in ``<out_dir>/logs``.

    Raises:
        EndomotionError: no pairs at all, invalid segments, unreadable database, a texture path that is missing,
            empty or unreadable (one line naming it).
        UsageError: the run folder holds a run of other settings (the message names the keys) and not ``restart``.
    """
    from lightning.pytorch.callbacks import LearningRateMonitor, ModelCheckpoint
    from lightning.pytorch.loggers import CSVLogger

    cfg = config if isinstance(config, EstimatorTrainConfig) else from_dict(EstimatorTrainConfig, dict(config or {}))
    if db_path is None and not cfg.textures:
        raise UsageError("no training pairs: give a frame store (DB) with still-camera videos or segments, "
                         "or --textures")
    if db_path is None and segments is not None:
        raise UsageError("segments need the frame store (DB) they index")
    resume = claim_run_folder(cfg.out_dir, to_dict(cfg), to_dict(EstimatorTrainConfig()), restart=restart,
                              outputs=RUN_OUTPUTS, ignored=RESUME_IGNORED)
    db = FrameStore(db_path) if db_path is not None else None
    segs = _segments(db, segments, cfg, optional=bool(cfg.textures)) if db is not None else []
    textures = None
    if cfg.textures:
        textures = load_textures(cfg.textures, db.size if db is not None else WORK_SIZE,
                                 val_fraction=cfg.val_fraction, frame_step=cfg.texture_frame_step)
        if not any(len(s.train) for s in textures.sources):
            raise EndomotionError(f"textures {', '.join(cfg.textures)}: no image left for training")
    train_segs, val_segs = split_segments(segs, cfg.val_fraction)
    share = 0.0 if textures is None else (float(cfg.texture_share) if segs else 1.0)
    out = Path(cfg.out_dir)
    ckpt_dir = out / "checkpoints"
    out.mkdir(parents=True, exist_ok=True)
    import yaml
    atomic_write_text(out / "config.yaml", yaml.safe_dump(to_dict(cfg), sort_keys=False))  # what a rerun compares

    det_state = (torch.are_deterministic_algorithms_enabled(), torch.is_deterministic_algorithms_warn_only_enabled())
    try:
        L.seed_everything(cfg.seed, workers=True, verbose=False)
        precision = resolve_precision(cfg.precision, cfg.accelerator)
        module = EstimatorModule(cfg)
        dm = EstimatorDataModule(db.root if db is not None else None, train_segs, val_segs, cfg, textures)
        has_val = dm.has_val()
        ckpt_cb = ModelCheckpoint(dirpath=ckpt_dir, filename="best-epoch{epoch:03d}", auto_insert_metric_name=False,
                                  monitor="val/mpd" if has_val else None, mode="min", save_top_k=1)
        # last.ckpt after every epoch (Lightning's save_last only writes it when a top-k checkpoint was saved)
        last_cb = ModelCheckpoint(dirpath=ckpt_dir, filename="last", monitor=None, save_top_k=1,
                                  enable_version_counter=False)
        # without validation there is no "best": last.ckpt alone (two unmonitored checkpoint callbacks would clash)
        callbacks: list[Any] = [*([ckpt_cb] if has_val else []), last_cb, LearningRateMonitor(logging_interval="epoch")]
        deterministic = {"true": True, "false": False, "warn": "warn"}[cfg.deterministic]
        devices = cfg.devices
        if isinstance(devices, str) and devices not in ("auto", "-1") and "," in devices:
            devices = [int(d) for d in devices.split(",") if d.strip()]
        trainer = L.Trainer(
            max_epochs=cfg.epochs, accelerator=cfg.accelerator, devices=devices, strategy=cfg.strategy,
            precision=precision, deterministic=deterministic, callbacks=callbacks,
            logger=CSVLogger(out, name="logs"), default_root_dir=out,
            log_every_n_steps=max(1, min(cfg.log_every_n_steps, cfg.steps_per_epoch)),
            enable_progress_bar=cfg.progress_bar, enable_model_summary=cfg.progress_bar,
            gradient_clip_val=cfg.gradient_clip or None, use_distributed_sampler=False,
            num_sanity_val_steps=1 if has_val else 0, **({} if has_val else {"limit_val_batches": 0}),
        )
        last = ckpt_dir / "last.ckpt"
        trainer.fit(module, datamodule=dm, ckpt_path=str(last) if resume and last.is_file() else None)

        path = out / ESTIMATOR_FILE
        if trainer.is_global_zero:
            best = (ckpt_cb.best_model_path if has_val else "") or (str(last) if last.is_file() else "")
            if best:
                sd, _ = read_checkpoint(best, "estimator")
                load_state_dict_checked(module.model, sd, best)
            score = ckpt_cb.best_model_score if has_val else None
            meta = {
                "backbone": cfg.backbone,
                "init_weights": _portable(cfg.init_weights) if cfg.init_weights else None,
                "input_size": list(cfg.input_size),
                "rho": cfg.rho,
                "convention": CONVENTION,
                "trained_on": {"db": _portable(db.root) if db is not None else None, **_summary(segs),
                               "train": _summary(train_segs), "val": _summary(val_segs),
                               **({"textures": _texture_summary(textures, share)} if textures is not None else {})},
                "command": command if command is not None else " ".join(shlex.quote(a) for a in sys.argv),
                "metrics": {"val_mpd": float(score) if score is not None else None,
                            "epochs": int(trainer.current_epoch), "global_step": int(trainer.global_step),
                            "checkpoint": Path(best).name if best else None},
                "precision": precision,
                "inference": {"amp": cfg.inference_amp, "refine": int(cfg.inference_refine)},
                "config": to_dict(cfg),
            }
            save_estimator(path, module.model, meta, half=cfg.half_export)
        if trainer.world_size > 1:
            trainer.strategy.barrier("export")
        return path
    finally:
        torch.use_deterministic_algorithms(det_state[0], warn_only=det_state[1])
