"""Still-camera segments for training the deep estimator: ``(video, start, end)``, ``end`` **inclusive**.

Sources: a CSV (``video,start_frame,end_frame``, :func:`read_segments_csv`), the synthetic ``--camera still``
videos of a frame store (:func:`still_segments_from_db`), or the automatic selector :func:`find_still_segments`,
which reads a motion table of a feature estimator (``endomotion estimate --estimator sift``) and keeps runs of
consecutive pairs whose motion is below a threshold. RANSAC fits the dominant (background) motion, so tool and
tissue motion does not count as camera motion. :func:`validate_segments` checks segments against a frame store,
:func:`split_segments` holds out the end of each for validation. Frame indices are those of the frame store.
"""

from __future__ import annotations

import csv
import math
import os
from pathlib import Path

import numpy as np
import torch

from ..errors import EndomotionError
from ..geometry import corner_norm
from ..io.atomic import atomic_path
from ..io.motion_table import MotionTable
from ..io.store import FrameStore

__all__ = ["Segment", "find_still_segments", "write_segments_csv", "read_segments_csv", "segment_frame_mask",
           "validate_segments", "still_segments_from_db", "split_segments"]

Segment = tuple[str, int, int]
"""``(video, start_frame, end_frame)``, ``end_frame`` inclusive."""


def find_still_segments(table: MotionTable, *, threshold: float = 1.0, min_length: int = 25) -> list[Segment]:
    """Runs of frames over which the camera stayed still.

    A pair ``(t, t+step)`` counts as still when it is valid and its mean corner norm is below ``threshold``
    pixels (at 240x320). Consecutive still pairs (``frame`` increasing by 1) cover frames ``t0 .. t1+step``
    (inclusive); runs shorter than ``min_length`` frames are dropped. Invalid pairs break runs.

    Args:
        table: motion table with every frame as ``t`` (``estimate`` output, Δc = 1).
        threshold: still if the mean corner norm is below this (pixels).
        min_length: shortest segment kept, in frames.
    """
    if len(table) == 0:
        return []
    norms = corner_norm(torch.from_numpy(np.nan_to_num(table.duv, nan=1e9))).numpy()
    still = table.valid & (norms < threshold)
    out: list[Segment] = []
    for vid in table.videos():
        rows = np.flatnonzero(table.video.astype(str) == vid)
        rows = rows[np.argsort(table.frame[rows], kind="stable")]
        f, s, st = table.frame[rows], still[rows], table.step[rows]
        start = None
        for k in range(len(rows) + 1):
            ok = k < len(rows) and s[k] and (start is None or f[k] == f[k - 1] + 1)
            if ok and start is None:
                start = k
            elif not ok and start is not None:
                a, b = int(f[start]), int(f[k - 1] + st[k - 1])
                if b - a + 1 >= min_length:
                    out.append((vid, a, b))
                start = k if (k < len(rows) and s[k]) else None
    return out


def segment_frame_mask(segments: list[Segment], video: str, n_frames: int) -> np.ndarray:
    """Bool ``(n_frames,)``: frames of ``video`` inside any segment."""
    m = np.zeros(n_frames, dtype=bool)
    for v, a, b in segments:
        if v == video:
            m[max(0, a) : min(n_frames, b + 1)] = True
    return m


def write_segments_csv(path: str | Path, segments: list[Segment]) -> None:
    """Write segments as CSV ``video,start_frame,end_frame`` (end inclusive) atomically."""
    if not segments:
        raise EndomotionError("no still segments to write")
    with atomic_path(path) as tmp:
        with open(tmp, "w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(["video", "start_frame", "end_frame"])
            w.writerows(segments)


def _open_db(db: FrameStore | str | os.PathLike) -> FrameStore:
    return db if isinstance(db, FrameStore) else FrameStore(db)


def validate_segments(db: FrameStore | str | os.PathLike, segments, *, where: str = "segments") -> list[Segment]:
    """Check ``(video, start, end)`` segments against a frame store; return them as a list of tuples.

    Raises:
        EndomotionError: a video not in the store, ``start > end`` or a frame outside the video.
    """
    store = _open_db(db)
    out: list[Segment] = []
    for i, seg in enumerate(segments):
        try:
            video, start, end = seg
            start, end = int(start), int(end)
        except (TypeError, ValueError):
            raise EndomotionError(f"{where}: segment {i} is not (video, start_frame, end_frame): {seg!r}") from None
        video = str(video)
        if video not in store:
            raise EndomotionError(f"{where}: segment {i}: video {video!r} is not in the database {store.root}")
        n = store.num_frames(video)
        if start < 0 or end < start or end >= n:
            raise EndomotionError(f"{where}: segment {i}: frames {start}..{end} outside {video!r} "
                                  f"(0..{n - 1}, end inclusive)")
        out.append((video, start, end))
    return out


def read_segments_csv(path: str | os.PathLike, db: FrameStore | str | os.PathLike | None = None) -> list[Segment]:
    """Still segments from a CSV with columns ``video,start_frame,end_frame`` (``end_frame`` inclusive).

    Other columns are ignored. With ``db``, segments are checked against the frame store.

    Raises:
        EndomotionError: missing file, missing columns, non-integer frames, segments outside the database.
    """
    p = Path(path)
    if not p.is_file():
        raise EndomotionError(f"{p}: no such segments file")
    need = ("video", "start_frame", "end_frame")
    with open(p, newline="", encoding="utf-8") as f:
        reader = csv.DictReader(f)
        cols = [c.strip() for c in (reader.fieldnames or [])]
        missing = [c for c in need if c not in cols]
        if missing:
            raise EndomotionError(f"{p}: missing column(s) {', '.join(missing)} (need {','.join(need)})")
        reader.fieldnames = cols
        segs = []
        for line, row in enumerate(reader, start=2):
            try:
                segs.append((str(row["video"]).strip(), int(str(row["start_frame"]).strip()),
                             int(str(row["end_frame"]).strip())))
            except (TypeError, ValueError):
                raise EndomotionError(f"{p}:{line}: start_frame/end_frame must be integers, got "
                                      f"{row.get('start_frame')!r}, {row.get('end_frame')!r}") from None
    if db is not None:
        return validate_segments(db, segs, where=str(p))
    for i, (v, s, e) in enumerate(segs):
        if s < 0 or e < s:
            raise EndomotionError(f"{p}: segment {i} ({v}): bad frame range {s}..{e}")
    return segs


def still_segments_from_db(db: FrameStore | str | os.PathLike, split: str | None = None) -> list[Segment]:
    """Whole videos whose manifest entry says ``extra["synth"]["camera"] == "still"`` (optionally of one split)."""
    store = _open_db(db)
    out = []
    for e in store.videos(split):
        synth = e.extra.get("synth", {}) if isinstance(e.extra, dict) else {}
        if isinstance(synth, dict) and synth.get("camera") == "still" and e.frames > 0:
            out.append((e.id, 0, e.frames - 1))
    return out


def split_segments(segments: list[Segment], val_fraction: float) -> tuple[list[Segment], list[Segment]]:
    """Hold out the last ``val_fraction`` of each segment's frames for validation (a temporal split).

    A segment too short to give both parts at least 2 frames stays whole in the training set; if that leaves
    no validation frames at all (and ``val_fraction > 0``), the tail of the longest segment is held out anyway.
    """
    if not 0.0 <= val_fraction < 1.0:
        raise ValueError(f"val_fraction must be in [0, 1), got {val_fraction}")
    train, val = [], []
    for v, s, e in segments:
        n = e - s + 1
        k = int(round(n * val_fraction))
        if val_fraction > 0 and k >= 2 and n - k >= 2:
            train.append((v, s, e - k))
            val.append((v, e - k + 1, e))
        else:
            train.append((v, s, e))
    if val_fraction > 0 and not val and segments:
        i = max(range(len(segments)), key=lambda j: segments[j][2] - segments[j][1])
        v, s, e = segments[i]
        n = e - s + 1
        k = max(1, min(n - 1, int(math.ceil(n * val_fraction)))) if n > 1 else 0
        if k:
            train[i] = (v, s, e - k)
            val.append((v, e - k + 1, e))
        else:
            val.append((v, s, e))
    return train, val
