"""Frame pairs for training the deep estimator: uint8 pairs from still-camera segments, keys drawn per epoch.

:class:`StillPairDataset` only reads uint8 frame pairs in the data-loader workers; the training pairs with a
known motion are synthesised from them on the device in the training step (:func:`.pairs.make_batch`).
:class:`PairSampler` draws the dataset keys of an epoch (per rank of a distributed run).
"""

from __future__ import annotations

import os

import numpy as np
import torch
from torch import Tensor

from ..errors import EndomotionError
from ..io.store import FrameStore
from .segments import Segment, validate_segments

__all__ = ["StillPairDataset", "PairSampler", "MixedPairDataset"]


class StillPairDataset(torch.utils.data.Dataset):
    """uint8 frame pairs ``(2, 3, H, W)`` from still-camera segments of a frame store.

    Item ``key`` (any non-negative int) is a deterministic function of ``(seed, key)``: a segment chosen in
    proportion to its length, a first frame, a gap of ``1..max_gap`` frames (within the segment; 0 for a
    one-frame segment) and a random order of the two. ``len()`` is the number of frames in the segments;
    :class:`PairSampler` draws fresh keys each epoch. The store is reopened in each worker process.

    Args:
        db: frame store or its path.
        segments: ``(video, start, end)`` with ``end`` inclusive (checked against the store).
        max_gap: the two frames are at most this many frames apart (the paper samples within 25 frames).
        seed: dataset seed.
    """

    def __init__(self, db: FrameStore | str | os.PathLike, segments: list[Segment], *, max_gap: int = 25,
                 seed: int = 0):
        self.db = db if isinstance(db, FrameStore) else FrameStore(db)
        self.segments = validate_segments(self.db, segments)
        if not self.segments:
            raise EndomotionError("no still segments to sample training pairs from")
        if max_gap < 1:
            raise ValueError(f"max_gap must be >= 1, got {max_gap}")
        self.max_gap = int(max_gap)
        self.seed = int(seed)
        self._lengths = np.array([e - s + 1 for _, s, e in self.segments], dtype=np.int64)
        self._cum = np.cumsum(self._lengths)

    def __len__(self) -> int:
        return int(self._cum[-1])

    def pair_indices(self, key: int) -> tuple[str, int, int]:
        """``(video, frame_1, frame_2)`` of item ``key``."""
        rng = np.random.default_rng([self.seed, int(key)])
        pos = int(rng.integers(0, self._cum[-1]))
        i = int(np.searchsorted(self._cum, pos, side="right"))
        video, s, e = self.segments[i]
        n = e - s + 1
        gmax = min(self.max_gap, n - 1)
        gap = int(rng.integers(1, gmax + 1)) if gmax >= 1 else 0
        first = s + int(rng.integers(0, n - gap))
        f1, f2 = first, first + gap
        if rng.random() < 0.5:
            f1, f2 = f2, f1
        return video, f1, f2

    def __getitem__(self, key: int) -> Tensor:
        video, f1, f2 = self.pair_indices(int(key))
        return self.db.read_tensor(video, [f1, f2], dtype=torch.uint8)   # (2, 3, H, W) uint8


class MixedPairDataset(torch.utils.data.Dataset):
    """Two pair datasets behind one key: the key's lowest bit picks ``second`` (1) or ``first`` (0), the rest
    is the key passed on. :class:`PairSampler` with ``share`` sets the bit."""

    def __init__(self, first: torch.utils.data.Dataset, second: torch.utils.data.Dataset):
        self.first, self.second = first, second

    def __len__(self) -> int:
        return len(self.first) + len(self.second)

    def __getitem__(self, key: int) -> Tensor:
        key = int(key)
        return (self.second if key & 1 else self.first)[key >> 1]


class PairSampler(torch.utils.data.Sampler):
    """Yields ``num_samples`` random dataset keys per epoch, a function of ``(seed, epoch, rank)``.

    Each rank of a distributed run gets its own keys (pass ``rank``/``world_size``); ``set_epoch`` (called by
    Lightning) changes the draw, ``fixed=True`` keeps the same keys every epoch (validation).

    With ``share`` (for :class:`MixedPairDataset`) every key gets a lowest bit: 1 for ``share`` of the keys of each
    run of ``batch_size`` (the first of the batch), 0 for the others. A batch's count is rounded so that the
    counts of batch ``j`` sum to ``floor((j + 1) * share * batch_size)``: whole pairs per batch, ``share`` exactly
    over the epoch.
    """

    def __init__(self, num_samples: int, *, seed: int = 0, rank: int = 0, world_size: int = 1, fixed: bool = False,
                 share: float | None = None, batch_size: int = 1):
        self.num_samples = int(num_samples)
        self.seed, self.rank, self.world_size = int(seed), int(rank), int(world_size)
        self.fixed = bool(fixed)
        self.epoch = 0
        if share is not None and not 0.0 <= share <= 1.0:
            raise ValueError(f"share must be in [0, 1], got {share}")
        self.share, self.batch_size = share, max(1, int(batch_size))

    def set_epoch(self, epoch: int) -> None:
        self.epoch = int(epoch)

    def __len__(self) -> int:
        return self.num_samples

    def __iter__(self):
        epoch = 0 if self.fixed else self.epoch
        rng = np.random.default_rng([self.seed, epoch, self.rank, self.world_size])
        keys = rng.integers(0, 2**62, size=self.num_samples)
        if self.share is None:
            return iter(keys.tolist())
        pos = np.arange(self.num_samples)
        batch, slot = pos // self.batch_size, pos % self.batch_size
        per = self.share * self.batch_size
        count = np.floor((batch + 1) * per + 1e-9) - np.floor(batch * per + 1e-9)
        return iter(((keys << 1) | (slot < count)).tolist())
