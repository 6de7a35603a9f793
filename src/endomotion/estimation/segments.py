"""Still-camera segments for training the deep estimator.

Sources: a CSV (``video,start_frame,end_frame``, end exclusive), synthetic ``--camera still`` videos, or the
automatic selector below, which reads a motion table of a feature estimator (``endomotion estimate
--estimator sift``) and keeps runs of consecutive pairs whose motion is below a threshold. RANSAC fits the
dominant (background) motion, so tool and tissue motion does not count as camera motion.
"""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
import torch

from ..errors import EndomotionError
from ..geometry import corner_norm
from ..io.atomic import atomic_path
from ..io.motion_table import MotionTable

__all__ = ["Segment", "find_still_segments", "write_segments_csv", "segment_frame_mask"]

Segment = tuple[str, int, int]
"""``(video, start_frame, end_frame)``, end inclusive (as :func:`~endomotion.estimation.homography_data.read_segments_csv`)."""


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
