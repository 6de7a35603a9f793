"""Training of the motion predictor as a plain function (``endomotion train`` calls it; tests call it too)."""

from __future__ import annotations

import os
import sys
from dataclasses import replace
from pathlib import Path

import lightning as L
import numpy as np
import torch

from ..config import from_dict, to_dict
from ..estimation.train import resolve_precision
from ..io.atomic import atomic_write_json, atomic_write_text
from ..models.checkpoint import load_state_dict_checked, read_checkpoint
from ..utils.resume import _rank_zero, claim_run_folder
from .checkpoint import save_predictor
from .config import RESIDUAL_FITS, PredictorTrainConfig
from .data import SequenceDataModule
from .module import PredictionModule

__all__ = ["train_predictor", "training_fps", "shipped_estimator_warning", "RESUME_IGNORED", "RUN_OUTPUTS"]

RESUME_IGNORED = ("epochs", "num_workers", "frame_cache_mb", "checkpoint_every", "progress_bar", "out_dir")
"""Options that may differ when a run folder is resumed: they do not change what is learned. ``epochs`` says
where to stop, not how an epoch trains (the learning-rate milestones count absolute epochs, the samplers are seeded
per epoch): a run resumed with more epochs is the longer run. Every other option must match (the learning rate,
the data and augmentation options, ``seed``, and the devices and precision, which change the batches and the
numerics)."""
RUN_OUTPUTS = ("checkpoints", "logs", "tb", "predictor.pt", "config.yaml", "history_fit.json", "residual.json")
"""What a run writes into its folder: all that ``restart`` removes."""


def _estimator(cfg: PredictorTrainConfig):
    if cfg.targets != "online":
        return None
    from ..estimation.registry import make_estimator

    device = "cuda" if (cfg.accelerator in ("auto", "gpu", "cuda") and torch.cuda.is_available()) else "cpu"
    return make_estimator(cfg.estimator, weights=cfg.estimator_weights, device=device)


def shipped_estimator_warning(db: str | os.PathLike, table_meta: dict, estimator=None) -> str | None:
    """The one-line warning ``train`` prints when its motions come from the shipped estimator network on a DB
    with real video, else None.

    The motions are the shipped network's when the motion table's metadata ``weights`` (what ``estimate``
    records) is the shipped checkpoint's digest, or when the online ``estimator`` runs the shipped network. Real
    video: a video of the DB without ``synth`` metadata in its manifest entry (``endomotion synth`` videos have
    it). A table without ``weights`` (a feature estimator's, the truth, or one written before ``estimate``
    recorded it) is not known to be the shipped network's and gives no warning.
    """
    from ..estimation.base import network_of
    from ..estimation.offline import weights_hash
    from ..estimation.registry import shipped_weights_hash
    from ..io.store import FrameStore

    if all(isinstance(e.extra, dict) and e.extra.get("synth") for e in FrameStore(db).videos()):
        return None  # synthetic only: the shipped network was trained on such video
    net = network_of(estimator) if estimator is not None else None
    online = net is not None and weights_hash(net) == shipped_weights_hash()
    table = table_meta.get("weights") is not None and table_meta["weights"] == shipped_weights_hash()
    if not (online or table):
        return None
    what = " and ".join(w for w, on in (("the motion table's motions", table), ("the online targets", online)) if on)
    return (f"{what} come from the shipped estimator network, trained on synthetic video and a few real stills only; "
            "train one on this dataset's still segments (docs/recipe-cholec80.md)")


def training_fps(db: str | os.PathLike, videos: list[str]) -> float | None:
    """The frame rate of the training videos (their median, in frames per second), which gives ``dn`` and ``dc``
    their meaning in time: a live stream at another rate is resampled to it (``docs/live.md``). None: unknown."""
    from ..io.store import FrameStore

    rates = [e.fps for e in FrameStore(db).videos() if e.id in set(videos) and e.fps and e.fps > 0]
    return float(np.median(rates)) if rates else None


def train_predictor(db: str | os.PathLike, motion: str | os.PathLike, config: PredictorTrainConfig | dict | None = None,
                    *, estimator=None, command: str | None = None, restart: bool = False) -> Path:
    """Train a :class:`~endomotion.prediction.model.MotionPredictor`; returns the run folder.

    The run folder holds ``config.yaml``, ``checkpoints/`` (``best.ckpt`` by ``cfg.monitor``, ``last.ckpt``
    every ``checkpoint_every`` epochs: a rerun resumes from it), ``logs/version_N`` (CSV, one per
    start) and ``tb/`` (TensorBoard), and
    ``predictor.pt`` (the best model, :func:`~endomotion.prediction.checkpoint.load_predictor`).

    A rerun resumes only a run of the same settings (all options but :data:`RESUME_IGNORED`); ``restart``
    removes the folder's earlier run (:data:`RUN_OUTPUTS`, nothing else) and starts afresh.

    Raises:
        UsageError: the folder holds a run of other settings (the message names the keys) and not ``restart``.
    """
    from lightning.pytorch.callbacks import LearningRateMonitor, ModelCheckpoint
    from lightning.pytorch.loggers import CSVLogger, TensorBoardLogger

    cfg = config if isinstance(config, PredictorTrainConfig) else from_dict(PredictorTrainConfig, dict(config or {}))
    resume_run = claim_run_folder(cfg.out_dir, to_dict(cfg), to_dict(PredictorTrainConfig()), restart=restart,
                                  outputs=RUN_OUTPUTS, ignored=RESUME_IGNORED)
    L.seed_everything(cfg.seed, workers=True, verbose=False)
    dm = SequenceDataModule(db, motion, cfg)
    est = estimator if estimator is not None else _estimator(cfg)
    if _rank_zero():  # once per run, not once per DDP process
        warning = shipped_estimator_warning(db, dm.table.metadata, est if cfg.targets == "online" else None)
        if warning:
            print(f"warning: {warning}", file=sys.stderr, flush=True)
    out = Path(cfg.out_dir)
    out.mkdir(parents=True, exist_ok=True)
    sequences = _training_motions(dm, cfg) if cfg.residual in RESIDUAL_FITS else None
    # the model gets the resolved residual (order or coefficients: the checkpoints hold it); config.yaml the setting
    model_cfg = replace(cfg, residual=_resolve_residual(sequences, cfg, out)) if cfg.residual in RESIDUAL_FITS else cfg
    module = PredictionModule(model_cfg, est, sigma=dm.sigma)
    ckdir = out / "checkpoints"
    import yaml
    atomic_write_text(out / "config.yaml", yaml.safe_dump(to_dict(cfg), sort_keys=False))
    monitor = cfg.monitor
    if monitor.endswith("_anchor") and not dm.val_anchors.any():
        monitor = monitor[: -len("_anchor")]  # no anchor sequences in validation: fall back to all
    best = ModelCheckpoint(ckdir, filename="best", monitor=monitor, mode="min", save_top_k=1, save_last=False,
                           enable_version_counter=False)
    last = ModelCheckpoint(ckdir, filename="last", save_top_k=1, every_n_epochs=cfg.checkpoint_every,
                           enable_version_counter=False,
                           save_on_train_epoch_end=True)
    # a new version folder per (re)start: a resumed run keeps the logs of its finished epochs
    loggers = [CSVLogger(out, name="logs")]
    try:
        loggers.append(TensorBoardLogger(out, name="tb"))
    except ModuleNotFoundError:
        pass
    trainer = L.Trainer(
        max_epochs=cfg.epochs, accelerator=cfg.accelerator, devices=cfg.devices, num_nodes=cfg.num_nodes,
        strategy=cfg.strategy, precision=resolve_precision(cfg.precision, cfg.accelerator),
        callbacks=[*_averaging(cfg), best, last, LearningRateMonitor("epoch")], logger=loggers,
        deterministic=cfg.deterministic,
        limit_train_batches=cfg.limit_train_batches, limit_val_batches=cfg.limit_val_batches,
        check_val_every_n_epoch=cfg.val_every,
        reload_dataloaders_every_n_epochs=1,  # per-epoch seeded samplers: exact resume
        enable_progress_bar=cfg.progress_bar, log_every_n_steps=10, enable_model_summary=False,
        num_sanity_val_steps=0)
    resume = ckdir / "last.ckpt"
    resuming = bool(resume_run and resume.is_file())
    if cfg.history_fit_steps > 0 and not resuming:  # a resumed run has the fit in its checkpoint
        _fit_history(module, sequences if sequences is not None else _training_motions(dm, cfg), cfg, out)
    trainer.fit(module, datamodule=dm, ckpt_path=str(resume) if resuming else None)
    if trainer.current_epoch % cfg.checkpoint_every:  # the last epochs fell between saves: last.ckpt is the end
        trainer.save_checkpoint(resume)
    if trainer.is_global_zero:
        src = best.best_model_path or str(resume)
        sd, state = read_checkpoint(src, "predictor")  # weights_only=True, as every checkpoint read
        load_state_dict_checked(module.model, sd, src)
        meta = {"dn": cfg.dn, "dc": cfg.dc, "input_size": list(cfg.input_size), "sigma": dm.sigma,
                "fps": training_fps(db, dm.train_videos),
                "trained_on": str(Path(db).resolve().name), "targets": cfg.targets, "estimator": cfg.estimator,
                "command": command or " ".join(sys.argv),
                "best": {"monitor": monitor, "value": float(best.best_model_score or float("nan"))},
                "epochs": int(state["epoch"]) + 1,
                **module.model.init_source}  # init, init_weights (the file's name), init_sha256
        save_predictor(out / "predictor.pt", module.model, meta)
    return out


def _training_motions(dm: SequenceDataModule, cfg: PredictorTrainConfig):
    """Every training sequence's motions and anchor flags (:func:`~endomotion.prediction.history_fit.
    history_sequences`) on the motions the run trains on (the offline table for online targets)."""
    from ..io.store import FrameStore
    from .data import PairMotions
    from .history_fit import history_sequences

    motions = dm.motions if dm.motions is not None else PairMotions(dm.table, cfg.dn)
    return history_sequences(FrameStore(dm.db_root), dm.train_videos, dm.table, motions, dm.sigma, cfg)


def _resolve_residual(sequences, cfg: PredictorTrainConfig, out: Path):
    """``residual: auto | ar`` resolved on the training motions (:mod:`~endomotion.prediction.residual`), recorded
    in ``residual.json``; the same data give the same choice, so a resumed run resolves it alike."""

    from .residual import choose_residual

    residual, info = choose_residual(sequences[0], cfg.recall, cfg.residual)
    if _rank_zero():
        mpd = ", ".join(f"{k} {v:.2f}" for k, v in info["mpd"].items())
        print(f"residual start: {info['choice']} {'' if residual is None else residual} (training MPD px: {mpd})",
              file=sys.stderr, flush=True)
        atomic_write_json(out / "residual.json", info, indent=1)
    return residual


def _fit_history(module: PredictionModule, sequences, cfg: PredictorTrainConfig, out: Path) -> None:
    """The history warm start (:mod:`~endomotion.prediction.history_fit`) on the training sequences' motions,
    recorded in ``history_fit.json``."""

    from ..utils.progress import Progress, RichProgress
    from .history_fit import fit_history

    duv, anchors = sequences
    with (RichProgress() if cfg.progress_bar and _rank_zero() else Progress()) as progress:
        info = fit_history(module.model, duv, anchors, cfg, progress=progress)
    if _rank_zero():
        print(f"history fit: {info['steps']} steps on {info['sequences']} sequences ({info['anchors']} anchors) in "
              f"{info['seconds']:.0f} s, training MPD {info['mpd_first']:.2f} -> {info['mpd_last']:.2f} px",
              file=sys.stderr, flush=True)
        atomic_write_json(out / "history_fit.json", info, indent=1)


def _averaging(cfg) -> list:
    """The weight average's callback (``cfg.ema_decay``), before the checkpoints so they save the average."""
    if cfg.ema_decay is None:
        return []
    from lightning.pytorch.callbacks import EMAWeightAveraging

    return [EMAWeightAveraging(decay=float(cfg.ema_decay), update_starting_at_epoch=int(cfg.ema_start_epoch))]
