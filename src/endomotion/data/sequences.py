"""Sequences of N recall + M preview frames and the samplers of the imitation-learning stage.

A sequence starting at frame ``s`` holds frames ``s, s+dn, ..., s+(N+M-1)*dn``. Its *target* is the motion from
the last recall frame ``t = s+(N-1)*dn`` to the first preview frame ``t+dn`` (for ``M > 1`` also on to the
further preview frames). Starts lie on a grid ``dc`` apart; for training, a random offset in ``[0, dn)`` per
epoch shifts the grid (:meth:`SequenceIndex.shifted`).

Anchors (the paper's importance sampling) are sequences whose target motion, looked up in an offline motion
table (``endomotion estimate`` with ``step == dn``), is a real motion: mean corner norm above ``sigma``, with
``sigma`` computed on the training split only (:func:`sigma_from_table`). The authors' code aligns the anchor
2*dn off the predicted step and lets test videos into sigma; ``anchor_shift`` reproduces the former if wanted.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
import torch
from torch.utils.data import Dataset, Sampler, WeightedRandomSampler

from ..errors import MotionTableError, UsageError
from ..geometry import corner_norm
from ..io.frames import frames_to_tensor
from ..io.motion_table import MotionTable
from ..io.store import FrameStore

__all__ = ["SequenceSpec", "SequenceIndex", "SequenceDataset", "ResizedFrames", "resize_frames", "sigma_from_table",
           "anchor_mask", "make_sampler", "SAMPLERS"]

SAMPLERS = ("anchors", "weighted", "uniform")


@dataclass(frozen=True)
class SequenceSpec:
    """Shape of a sequence (paper defaults)."""

    recall: int = 14     # N
    preview: int = 1     # M
    dn: int = 5          # frames between sequence frames
    dc: int = 5          # frames between sequence starts

    def __post_init__(self):
        for k in ("recall", "preview", "dn", "dc"):
            if getattr(self, k) < 1:
                raise UsageError(f"sequence {k} must be >= 1, got {getattr(self, k)}")
        if self.recall < 2:
            raise UsageError("recall N must be >= 2 (the Taylor baselines need past motion)")

    @property
    def length(self) -> int:
        """Frames per sequence, ``N + M``."""
        return self.recall + self.preview

    @property
    def span(self) -> int:
        """Source frames covered: ``(N+M-1)*dn + 1``."""
        return (self.length - 1) * self.dn + 1

    def offsets(self) -> np.ndarray:
        return np.arange(self.length, dtype=np.int64) * self.dn

    def last_recall(self, start) -> np.ndarray:
        return np.asarray(start) + (self.recall - 1) * self.dn


@dataclass
class SequenceIndex:
    """All sequences of some videos: parallel arrays ``video`` (str) and ``start`` (int)."""

    spec: SequenceSpec
    video: np.ndarray
    start: np.ndarray
    frames: dict[str, int]

    @classmethod
    def build(cls, db: FrameStore, videos: list[str], spec: SequenceSpec, offset: int = 0) -> SequenceIndex:
        vs, ss, frames = [], [], {}
        for v in videos:
            n = db.num_frames(v)
            frames[v] = n
            starts = np.arange(offset, n - spec.span + 1, spec.dc, dtype=np.int64)
            vs.append(np.full(len(starts), v, dtype=object))
            ss.append(starts)
        if not vs or sum(len(s) for s in ss) == 0:
            longest = max(frames.values(), default=0)
            raise UsageError(f"no sequences: N+M={spec.length} frames dn={spec.dn} apart "
                             f"span {spec.span} source frames, "
                             f"but the longest video has {longest}")
        return cls(spec, np.concatenate(vs), np.concatenate(ss), frames)

    def __len__(self) -> int:
        return len(self.start)

    def shifted(self, offset: int) -> SequenceIndex:
        """The same videos with the start grid shifted by ``offset`` (``0 <= offset < dn``)."""
        keep = self.start + offset + self.spec.span <= np.array([self.frames[v] for v in self.video])
        return SequenceIndex(self.spec, self.video[keep], self.start[keep] + offset, self.frames)

    def frame_indices(self, i: int) -> np.ndarray:
        return self.start[i] + self.spec.offsets()


def sigma_from_table(table: MotionTable, videos: list[str], *, step: int | None = None) -> float:
    """The paper's static threshold: std of the mean corner norm over the valid pairs of ``videos`` (training split).

    Args:
        table: the offline motion table.
        videos: the video ids whose pairs count (the training split).
        step: only the pairs ``(t, t + step)`` count (the sequences' ``dn``); ``None``: every row of ``videos``,
            whatever its step.

    Returns:
        σ in pixels at the table's resolution: the population standard deviation (``ddof=0``).

    Raises:
        MotionTableError: no valid pair of ``videos`` (at ``step``).
    """
    m = np.isin(table.video.astype(str), list(videos)) & table.valid
    if step is not None:
        m &= table.step == int(step)
    if not m.any():
        at = f" with step {int(step)}" if step is not None else ""
        raise MotionTableError(f"the motion table has no valid pairs{at} of the training videos: it does not match "
                               f"the DB" + (f" (run `endomotion estimate --step {int(step)}`)" if step is not None
                                            else ""))
    return float(corner_norm(torch.from_numpy(table.duv[m])).std(unbiased=False))


def anchor_mask(index: SequenceIndex, table: MotionTable, sigma: float, *, anchor_shift: int = 0) -> np.ndarray:
    """Bool ``(len(index),)``: the sequence's target pair ``(t, t+dn)`` moves more than ``sigma``.

    ``anchor_shift`` (frames) moves the looked-up pair, only to reproduce the authors' misalignment.
    """
    dn = index.spec.dn
    out = np.zeros(len(index), dtype=bool)
    if not (table.step == dn).any():
        raise MotionTableError(f"the motion table has no pairs with step {dn} "
                               f"(its steps: {sorted(set(table.step.tolist()))}); "
                               f"run `endomotion estimate --step {dn}`")
    norms = corner_norm(torch.from_numpy(np.nan_to_num(table.duv))).numpy()
    moving = table.valid & (norms > sigma)
    for v in np.unique(index.video.astype(str)):
        rows = np.flatnonzero(index.video == v)
        t = index.spec.last_recall(index.start[rows]) + anchor_shift
        hit = table.lookup(v, t, dn)
        if (hit < 0).all():
            raise MotionTableError(f"the motion table has no pairs of video {v!r}: it does not match the DB")
        out[rows] = np.where(hit >= 0, moving[np.maximum(hit, 0)], False)
    return out


def resize_frames(frames: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """uint8 ``(T, H, W, 3)`` -> uint8 ``(T, h, w, 3)`` with ``cv2.INTER_AREA`` (the predictor's input
    resampling, in training and at inference alike)."""
    if frames.shape[1:3] == tuple(size):
        return frames
    return np.stack([cv2.resize(f, (int(size[1]), int(size[0])), interpolation=cv2.INTER_AREA) for f in frames])


class ResizedFrames:
    """Every frame of some videos of a store, decoded and resized once (:func:`resize_frames`) and held in memory:
    ``frames[video]`` is uint8 ``(T, h, w, 3)``.

    A training run reads each frame many times (the demo: each train frame ~50 times in 360 steps); at a small
    input size the JPEG decoding and the resampling were ~40 % of a training step's CPU time on 2 cores. Built in
    the main process, the arrays reach forked DataLoader workers without a copy. The bytes are those of
    :meth:`SequenceDataset.__getitem__` without the cache (tested)."""

    def __init__(self, frames: dict[str, np.ndarray], size: tuple[int, int]):
        self.frames = frames
        self.size = (int(size[0]), int(size[1]))

    @property
    def nbytes(self) -> int:
        return sum(a.nbytes for a in self.frames.values())

    @staticmethod
    def bytes_needed(store: FrameStore, videos, size: tuple[int, int]) -> int:
        """Memory the frames of ``videos`` at ``size`` (H, W) take."""
        return sum(store.entries[v].frames for v in videos) * int(size[0]) * int(size[1]) * 3

    @classmethod
    def build(cls, store: FrameStore, videos, size: tuple[int, int], *, chunk: int = 64) -> ResizedFrames:
        """Decode and resize all frames of ``videos`` (in chunks of ``chunk`` frames: the full-size frames of a
        chunk are the only other memory)."""
        out = {}
        for v in dict.fromkeys(videos):
            n = store.entries[v].frames
            arr = np.empty((n, int(size[0]), int(size[1]), 3), np.uint8)
            for lo in range(0, n, chunk):
                idx = np.arange(lo, min(n, lo + chunk))
                arr[idx] = resize_frames(store.read(v, idx), size)
            out[v] = arr
        return cls(out, size)


class SequenceDataset(Dataset):
    """Sequences from a frame store.

    Item: ``{"video": int, "frames": (T,) int64, "anchor": bool}`` plus, as uint8 ``(t, 3, h, w)`` tensors,

    * ``"clip"``: all ``T = N + M`` frames at the store's 240x320 (when ``input_size`` is None), or
    * ``"recall"``: the ``N`` recall frames resized to ``input_size`` (:func:`resize_frames`), and
      ``"pairs"``: the frames ``pair_range[0] .. pair_range[1]`` (inclusive) at 240x320, the ones an online
      estimator must see (``pair_range`` None: none).

    ``cache``: the recall frames of the videos it holds come from this :class:`ResizedFrames` (of
    ``input_size``) instead of the store.
    """

    def __init__(self, db_root, index: SequenceIndex, anchors: np.ndarray | None = None, *,
                 input_size: tuple[int, int] | None = None, pair_range: tuple[int, int] | None = None,
                 cache: ResizedFrames | None = None):
        self.db = FrameStore(db_root)
        self.index = index
        self.anchors = np.zeros(len(index), dtype=bool) if anchors is None else anchors
        self.video_ids = sorted(set(index.video.astype(str)))
        self._vid = {v: k for k, v in enumerate(self.video_ids)}
        self.input_size = tuple(input_size) if input_size is not None else None
        self.pair_range = pair_range
        n = index.spec.recall
        lo, hi = pair_range if pair_range is not None else (n, n - 1)
        self._pair_pos = list(range(lo, hi + 1))  # sequence positions of the frames of the needed pairs
        self._want = sorted(set(range(n)) | set(self._pair_pos))  # positions read per item
        if cache is not None and cache.size != self.input_size:
            raise UsageError(f"the frame cache is at {cache.size}, the dataset's input size {self.input_size}")
        self.cache = cache

    def __len__(self) -> int:
        return len(self.index)

    def __getitem__(self, i: int) -> dict:
        v = str(self.index.video[i])
        idx = self.index.frame_indices(i)
        item = {"video": self._vid[v], "frames": torch.from_numpy(idx), "anchor": bool(self.anchors[i])}
        if self.input_size is None:
            item["clip"] = self.db.read_tensor(v, idx, dtype=torch.uint8)
            return item
        n = self.index.spec.recall
        cached = self.cache.frames.get(v) if self.cache is not None else None
        if cached is not None:
            item["recall"] = frames_to_tensor(cached[idx[:n]], dtype=torch.uint8)
            if self.pair_range is not None:
                item["pairs"] = self.db.read_tensor(v, idx[self._pair_pos], dtype=torch.uint8)
            return item
        got = dict(zip(self._want, self.db.read(v, idx[self._want])))
        recall = resize_frames(np.stack([got[k] for k in range(n)]), self.input_size)
        item["recall"] = frames_to_tensor(recall, dtype=torch.uint8)
        if self.pair_range is not None:
            item["pairs"] = frames_to_tensor(np.stack([got[k] for k in self._pair_pos]), dtype=torch.uint8)
        return item


def make_sampler(kind: str, anchors: np.ndarray, *, weight: float = 5.0, num_samples: int | None = None,
                 seed: int = 0) -> Sampler | list[int]:
    """Training sampler.

    ``anchors``: only anchor sequences (the paper); ``weighted``: all sequences, anchors drawn ``weight`` times
    as often (beyond the paper); ``uniform``: all sequences alike.
    """
    g = torch.Generator().manual_seed(seed)
    n = len(anchors)
    if kind == "anchors":
        idx = np.flatnonzero(anchors)
        if idx.size == 0:
            raise UsageError("no anchor sequences: no target motion exceeds sigma (use --sampler uniform)")
        return torch.utils.data.SubsetRandomSampler(idx.tolist(), generator=g)
    if kind == "weighted":
        w = np.where(anchors, weight, 1.0)
        return WeightedRandomSampler(torch.from_numpy(w), num_samples or n, replacement=True, generator=g)
    if kind == "uniform":
        return torch.utils.data.RandomSampler(range(n), num_samples=num_samples, generator=g)
    raise UsageError(f"unknown sampler {kind!r} (choose from {', '.join(SAMPLERS)})")
