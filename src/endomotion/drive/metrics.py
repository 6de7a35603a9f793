"""The figures of a drive: how well the camera kept the active tip in view, and how it moved.

All image quantities are in the 240x320 view (the crop ``prepare`` and the predictor see, :class:`~endomotion.fov.
crop.CropBox`), the camera's motion as the four-point motion between consecutive frames (``docs/conventions.md``).

* ``tip_in_view``: share of frames whose active tip lies inside the view; ``tip_central``: inside the central
  rectangle of half the view's width and height; ``centring_error``: mean distance of the tip from the view's
  centre in view half-diagonals.
* ``path_px``: the summed per-frame camera motion (mean corner norm, px); ``shaking``: RMS over frames of the second
  difference of the camera's path (the change of the per-frame motion from one frame to the next, mean corner
  norm), px/frame^2: 0 for a camera at rest or moving uniformly, large for tremor and jerky starts and stops;
  ``moves_per_min``: camera moves per minute, a move being a run of frames faster than
  :data:`MOVE_SPEED_PX` px/frame (runs less than :data:`MOVE_GAP` frames apart merged, shorter than
  :data:`MOVE_MIN_FRAMES` frames dropped).
"""

from __future__ import annotations

import math

import numpy as np

from .. import WORK_SIZE
from ..fov.crop import CropBox

__all__ = ["per_frame_motion", "tip_figures", "motion_figures", "MOVE_SPEED_PX", "MOVE_GAP", "MOVE_MIN_FRAMES"]

MOVE_SPEED_PX = 2.0  # px/frame at 240x320 (50 px/s at 25 fps): faster is moving (a hand drifts at ~1)
MOVE_GAP = 5  # frames: moving runs closer than this are one move
MOVE_MIN_FRAMES = 3  # frames: shorter runs are no move


def _corners() -> np.ndarray:
    h, w = WORK_SIZE
    return np.array([[0, 0], [w - 1, 0], [w - 1, h - 1], [0, h - 1]], dtype=np.float64)


def per_frame_motion(camera: np.ndarray, box: CropBox) -> np.ndarray:
    """``(n - 1, 4, 2)`` the camera's motion from frame ``t`` to ``t + 1`` in px of the 240x320 view: ``H(corners) -
    corners`` with ``H = A inv(T_t) T_{t+1} inv(A)`` (exactly 0 where the camera did not change)."""
    T = np.asarray(camera, dtype=np.float64)
    if T.shape[0] < 2:
        return np.zeros((0, 4, 2))
    A = box.source_to_crop()
    H = A @ np.linalg.solve(T[:-1], T[1:]) @ np.linalg.inv(A)
    c = _corners()
    p = np.einsum("nij,kj->nki", H, np.concatenate([c, np.ones((4, 1))], axis=1))
    duv = p[..., :2] / p[..., 2:3] - c
    duv[np.all(T[:-1] == T[1:], axis=(1, 2))] = 0.0
    return duv


def tip_figures(tips_frame: np.ndarray, box: CropBox) -> tuple[dict, np.ndarray]:
    """``tip_in_view``, ``tip_central``, ``centring_error`` of the active tip ``(n, 2)`` in source-frame px, and the
    per-frame distance from the view centre (half-diagonals)."""
    t = np.asarray(tips_frame, dtype=np.float64)
    cx, cy = box.x0 + box.w / 2.0 - 0.5, box.y0 + box.h / 2.0 - 0.5
    dx, dy = np.abs(t[:, 0] - cx), np.abs(t[:, 1] - cy)
    inside = (dx <= box.w / 2.0) & (dy <= box.h / 2.0)
    central = (dx <= box.w / 4.0) & (dy <= box.h / 4.0)
    dist = np.hypot(dx, dy) / (0.5 * math.hypot(box.w, box.h))
    return {"tip_in_view": float(inside.mean()), "tip_central": float(central.mean()),
            "centring_error": float(dist.mean())}, dist


def _moves(speed: np.ndarray) -> int:
    idx = np.flatnonzero(speed > MOVE_SPEED_PX)
    if idx.size == 0:
        return 0
    runs = [[idx[0], idx[0]]]
    for k in idx[1:]:
        if k - runs[-1][1] < MOVE_GAP:
            runs[-1][1] = k
        else:
            runs.append([k, k])
    return sum(b - a + 1 >= MOVE_MIN_FRAMES for a, b in runs)


def motion_figures(duv: np.ndarray, fps: float) -> tuple[dict, np.ndarray]:
    """``path_px``, ``shaking``, ``moves_per_min`` of the per-frame motion ``(n - 1, 4, 2)``, and the per-frame speed
    (mean corner norm, px/frame)."""
    d = np.asarray(duv, dtype=np.float64)
    speed = np.linalg.norm(d, axis=-1).mean(axis=-1) if d.size else np.zeros(0)
    acc = np.linalg.norm(np.diff(d, axis=0), axis=-1).mean(axis=-1) if len(d) > 1 else np.zeros(0)
    minutes = (len(d) + 1) / fps / 60.0
    return {"path_px": float(speed.sum()), "shaking": float(np.sqrt(np.mean(acc ** 2))) if acc.size else 0.0,
            "moves_per_min": float(_moves(speed) / minutes) if minutes > 0 else 0.0}, speed
