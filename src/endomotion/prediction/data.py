"""Datamodule of the imitation-learning stage: sequences of the train/val(/test) videos of a frame store,
anchors from an offline motion table, and (for table/truth targets) the motions of each sequence's pairs."""

from __future__ import annotations

from pathlib import Path

import lightning as L
import numpy as np
import torch
from torch.utils.data import DataLoader

from ..data.sequences import (
    ResizedFrames,
    SequenceDataset,
    SequenceIndex,
    SequenceSpec,
    anchor_mask,
    make_sampler,
    sigma_from_table,
)
from ..errors import MotionTableError, StoreError
from ..io.motion_table import MotionTable, read_motion_table
from ..io.store import FrameStore
from .config import PredictorTrainConfig

__all__ = ["PairMotions", "SequenceDataModule"]


class PairMotions:
    """Motions ``(T-1, 4, 2)`` of a sequence's consecutive frame pairs, looked up in a motion table, and their
    ``err_px`` (:meth:`err`)."""

    def __init__(self, table: MotionTable, step: int):
        if not (table.step == step).any():
            raise MotionTableError(f"the motion table has no pairs with step {step} (its steps: "
                                   f"{sorted(set(table.step.tolist()))}); it must match dn")
        self.step = step
        self.by_video: dict[str, tuple[np.ndarray, np.ndarray]] = {}
        self.err_by_video: dict[str, np.ndarray] = {}  # NaN (unknown) where the table has no err_px
        for v in table.videos():
            t = table.for_video(v)
            t = t.select(t.step == step)
            n = int(t.frame.max()) + 1 if len(t) else 0
            duv = np.full((n, 4, 2), np.nan, np.float32)
            valid = np.zeros(n, bool)
            duv[t.frame] = t.duv
            valid[t.frame] = t.valid
            self.by_video[v] = (duv, valid)
            err = np.full(n, np.nan, np.float32)
            if t.err_px is not None:
                err[t.frame] = t.err_px
            self.err_by_video[v] = err

    def __call__(self, video: str, frames: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        duv, valid = self.by_video.get(video, (np.zeros((0, 4, 2), np.float32), np.zeros(0, bool)))
        f = frames[:-1]
        ok = f < len(duv)
        out = np.full((len(f), 4, 2), np.nan, np.float32)
        out[ok] = duv[f[ok]]
        v = np.zeros(len(f), bool)
        v[ok] = valid[f[ok]]
        return out, v

    def err(self, video: str, frames: np.ndarray) -> np.ndarray:
        """``err_px`` ``(T-1,)`` float32 of the same pairs as :meth:`__call__`; NaN where unknown (a table
        without err_px, a pair it lacks)."""
        err = self.err_by_video.get(video, np.zeros(0, np.float32))
        f = frames[:-1]
        ok = f < len(err)
        out = np.full(len(f), np.nan, np.float32)
        out[ok] = err[f[ok]]
        return out


class _WithMotions(SequenceDataset):
    def __init__(self, db_root, index, anchors, motions: PairMotions | None, cfg: PredictorTrainConfig,
                 cache: ResizedFrames | None = None):
        from .module import needed_pairs

        k0, k1 = needed_pairs(cfg.recall, cfg.preview, cfg.history)
        super().__init__(db_root, index, anchors, input_size=tuple(cfg.input_size),
                         pair_range=(k0, k1) if cfg.targets == "online" else None, cache=cache)
        self.motions = motions

    def __getitem__(self, i: int) -> dict:
        item = super().__getitem__(i)
        if self.motions is not None:
            duv, valid = self.motions(str(self.index.video[i]), item["frames"].numpy())
            item["pair_duv"] = torch.from_numpy(duv)
            item["pair_valid"] = torch.from_numpy(valid)
            item["pair_err"] = torch.from_numpy(self.motions.err(str(self.index.video[i]), item["frames"].numpy()))
        return item


class SequenceDataModule(L.LightningDataModule):
    """Train/val sequences of a DB.

    Args:
        db: frame store. motion: offline motion table (``estimate`` output, ``step == dn``) for anchors and
            sigma (training split only), and the targets when ``cfg.targets == "table"``.
        cfg: training configuration.
    """

    def __init__(self, db: str | Path, motion: str | Path | MotionTable, cfg: PredictorTrainConfig):
        super().__init__()
        self.db_root = Path(db)
        self.cfg = cfg
        self.spec = SequenceSpec(cfg.recall, cfg.preview, cfg.dn, cfg.dc)
        store = FrameStore(self.db_root)
        self.table = motion if isinstance(motion, MotionTable) else read_motion_table(motion)
        self.train_videos = [e.id for e in store.videos("train")]
        self.val_videos = [e.id for e in store.videos("val")]
        if not self.train_videos:
            raise StoreError(f"{db}: no training videos (split 'train' is empty)")
        if not self.val_videos:
            raise StoreError(f"{db}: no validation videos (split 'val' is empty); prepare with more videos or a "
                             f"--split-file (the test split is never used to choose checkpoints)")
        missing = sorted(set(self.train_videos + self.val_videos) - set(self.table.videos()))
        if missing:
            raise MotionTableError(f"the motion table has no pairs of {', '.join(missing[:3])}"
                                   f"{' ...' if len(missing) > 3 else ''}: it does not match the DB")
        self.sigma = sigma_from_table(self.table, self.train_videos)
        self.train_index = SequenceIndex.build(store, self.train_videos, self.spec)
        self.val_index = SequenceIndex.build(store, self.val_videos, self.spec)
        self.val_anchors = anchor_mask(self.val_index, self.table, self.sigma, anchor_shift=cfg.anchor_shift)
        motions_src = None
        if cfg.targets == "table":
            motions_src = self.table
        elif cfg.targets == "truth":
            p = self.db_root / "truth.parquet"
            if not p.is_file():
                raise StoreError(f"{db}: targets=truth needs truth.parquet (synthetic videos)")
            motions_src = read_motion_table(p)
        self.motions = PairMotions(motions_src, cfg.dn) if motions_src is not None else None

    def frame_cache(self) -> ResizedFrames | None:
        """The train and val frames at the input size (:class:`ResizedFrames`), built at the first call, if they
        fit ``frame_cache_mb``; else None (every sample decodes its frames)."""
        if not hasattr(self, "_cache"):
            self._cache = None
            store = FrameStore(self.db_root)
            videos = self.train_videos + self.val_videos
            size = tuple(self.cfg.input_size)
            need = ResizedFrames.bytes_needed(store, videos, size)
            if 0 < need <= self.cfg.frame_cache_mb * 2**20:
                self._cache = ResizedFrames.build(store, videos, size)
        return self._cache

    def _loader(self, ds, *, sampler=None, shuffle=False) -> DataLoader:
        w = self.cfg.num_workers
        return DataLoader(ds, batch_size=self.cfg.batch_size, sampler=sampler, shuffle=shuffle, num_workers=w,
                          persistent_workers=False, pin_memory=torch.cuda.is_available(), drop_last=False)

    def train_dataloader(self) -> DataLoader:
        epoch = self.trainer.current_epoch if self.trainer is not None else 0
        index = self.train_index
        if self.cfg.random_offset and self.spec.dn > 1:
            offset = int(np.random.default_rng([self.cfg.seed, epoch]).integers(self.spec.dn))
            index = index.shifted(offset)
        anchors = anchor_mask(index, self.table, self.sigma, anchor_shift=self.cfg.anchor_shift)
        ds = _WithMotions(self.db_root, index, anchors, self.motions, self.cfg, self.frame_cache())
        sampler = make_sampler(self.cfg.sampler, anchors, weight=self.cfg.anchor_weight,
                               num_samples=self.cfg.samples_per_epoch, seed=self.cfg.seed + epoch)
        return self._loader(ds, sampler=sampler)

    def val_dataloader(self) -> DataLoader:
        return self._loader(_WithMotions(self.db_root, self.val_index, self.val_anchors, self.motions, self.cfg,
                                         self.frame_cache()))
