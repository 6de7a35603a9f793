"""Camera geometry of the synthetic videos: camera matrices, the field of view, ground truth.

A camera is a 3x3 matrix ``T`` mapping image pixels to world pixels (:func:`camera_matrix`); the motion
between frames ``t`` and ``t+dn`` is ``inv(T_t) @ T_{t+dn}``, in crop pixels :func:`ground_truth_duv`.
:class:`_Geometry` holds the world plane's size, the tilt a pivoting laparoscope adds and the camera centres
that keep the view inside the world; :func:`min_jerk` is the profile of every camera and tool move.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from ...errors import ConfigError
from ...fov.crop import Circle, CropBox
from .config import SynthConfig

__all__ = ["camera_matrix", "min_jerk", "ground_truth_duv", "still_fraction"]

_CORNERS_CACHE: dict[tuple[int, int], np.ndarray] = {}


def min_jerk(tau: np.ndarray | float) -> np.ndarray | float:
    """Minimum-jerk profile ``10 t^3 - 15 t^4 + 6 t^5`` on ``[0, 1]`` (clipped outside)."""
    t = np.clip(tau, 0.0, 1.0)
    return t * t * t * (10.0 + t * (-15.0 + 6.0 * t))


def camera_matrix(
    center: Sequence[float],
    zoom: float,
    roll: float,
    size: tuple[int, int],
    tilt: Sequence[float] = (0.0, 0.0),
) -> np.ndarray:
    """Camera ``T`` (3x3 float64) mapping image pixels to world pixels.

    Args:
        center: world point ``(x, y)`` seen at the image centre ``((W-1)/2, (H-1)/2)``.
        zoom: magnification (image px per world px; > 1 is zoomed in).
        roll: rotation in radians; positive turns the world anticlockwise on screen (camera rolls clockwise).
        size: image ``(H, W)``.
        tilt: perspective ``(tx, ty)``: the homogeneous scale changes by ``tx`` across the half-width and ``ty``
            across the half-height (0 = a similarity).

    ``T = Tr(center) . R(roll) . S(1/zoom) . P(tilt) . Tr(-image_centre)``, so ``T(x) = center + L(x)`` with
    ``L`` independent of ``center``.
    """
    h, w = int(size[0]), int(size[1])
    cx, cy = (w - 1) / 2.0, (h - 1) / 2.0
    c, s = math.cos(roll), math.sin(roll)
    k = 1.0 / float(zoom)
    gx = float(tilt[0]) / (w / 2.0)
    gy = float(tilt[1]) / (h / 2.0)
    # R S P Tr(-ic): rows of the 2x2 part times (x - ic), last row is P's.
    M = np.array(
        [
            [c * k, -s * k, 0.0],
            [s * k, c * k, 0.0],
            [gx, gy, 1.0],
        ],
        dtype=np.float64,
    )
    M = M @ np.array([[1.0, 0.0, -cx], [0.0, 1.0, -cy], [0.0, 0.0, 1.0]])
    # Tr(center) applied after the projective part: x_world = L(x) + center (homogeneously: add center * w).
    Tc = np.array([[1.0, 0.0, float(center[0])], [0.0, 1.0, float(center[1])], [0.0, 0.0, 1.0]])
    return Tc @ M


def _apply(T: np.ndarray, pts: np.ndarray) -> np.ndarray:
    """Apply 3x3 ``T`` to points ``(..., 2)``; ``T`` may be batched ``(..., 3, 3)`` (broadcast with the points)."""
    p = np.asarray(pts, dtype=np.float64)
    if T.ndim == 2:
        v = p @ T[:2, :2].T + T[:2, 2]
        w = p @ T[2, :2] + T[2, 2]
    else:
        v = np.einsum("...ij,...j->...i", T[..., :2, :2], p) + T[..., :2, 2]
        w = np.einsum("...j,...j->...", T[..., 2, :2], p) + T[..., 2, 2]
    return v / w[..., None]


def _frame_corners(size: tuple[int, int]) -> np.ndarray:
    key = (int(size[0]), int(size[1]))
    if key not in _CORNERS_CACHE:
        h, w = key
        _CORNERS_CACHE[key] = np.array([[0, 0], [w - 1, 0], [w - 1, h - 1], [0, h - 1]], dtype=np.float64)
    return _CORNERS_CACHE[key]


def ground_truth_duv(T: np.ndarray, step: int, box: CropBox) -> np.ndarray:
    """Ground-truth four-point motion in crop pixels from per-frame cameras.

    Args:
        T: ``(n, 3, 3)`` cameras (image pixels -> world pixels) of the source frames.
        step: ``dn``.
        box: the crop of the source frames (``crop_box_for_circle``); ``duv`` is at ``box.out_size``.

    Returns:
        float64 ``(n - step, 4, 2)``: row ``t`` is the motion from frame ``t`` to ``t + step``,
        ``H_crop = A @ inv(T_t) @ T_{t+step} @ inv(A)``; exactly zero where ``T_t == T_{t+step}``.
    """
    import torch  # here, not at the top: the package (and its fov frames) import without torch

    from ...geometry import homography_to_duv

    T = np.asarray(T, dtype=np.float64)
    if T.ndim != 3 or T.shape[1:] != (3, 3):
        raise ValueError(f"T must have shape (n, 3, 3), got {T.shape}")
    step = int(step)
    if step < 1:
        raise ValueError(f"step must be >= 1, got {step}")
    m = T.shape[0] - step
    if m <= 0:
        return np.zeros((0, 4, 2), dtype=np.float64)
    Tt = torch.from_numpy(T[:m])
    Tn = torch.from_numpy(T[step:])
    A = torch.from_numpy(box.source_to_crop())
    Hs = torch.linalg.solve(Tt, Tn)  # inv(T_t) @ T_{t+dn}
    Hc = A @ Hs @ torch.linalg.inv(A)
    duv = homography_to_duv(Hc, box.out_size).numpy().astype(np.float64)
    same = np.all(T[:m] == T[step:], axis=(1, 2))
    duv[same] = 0.0
    return duv


def still_fraction(T: np.ndarray, step: int = 1) -> float:
    """Fraction of pairs ``(t, t+step)`` where the camera did not move at all (``T_t == T_{t+step}``)."""
    T = np.asarray(T)
    m = T.shape[0] - int(step)
    if m <= 0:
        return 1.0
    return float(np.mean(np.all(T[:m] == T[step:], axis=(1, 2))))


def _draw_circle(rng: np.random.Generator, config: SynthConfig) -> Circle:
    h, w = config.size
    lo, hi = config.circle_radius
    r_cap = 0.97 * 0.5 * math.hypot(w, h)  # keep some black in the corners
    r = min(rng.uniform(lo * h, hi * h), r_cap)
    j = config.circle_jitter * w
    cx = (w - 1) / 2.0 + rng.uniform(-j, j)
    cy = (h - 1) / 2.0 + rng.uniform(-j, j) * (h / w)
    return Circle(float(cx), float(cy), float(r))


class _Geometry:
    """World size, camera construction with tilt, and the feasible camera centres."""

    def __init__(self, config: SynthConfig, crop_center: np.ndarray):
        self.size = config.size
        h, w = config.size
        self.world_size = (int(round(h * config.world_scale)), int(round(w * config.world_scale)))
        self.wc = np.array([(self.world_size[1] - 1) / 2.0, (self.world_size[0] - 1) / 2.0])
        self.margin = 0.01 * self.world_size[1]
        self.policy = config.policy
        self.crop_center = crop_center
        self.reach = np.array([1.0, 1.0])
        # region where tool tips may go: the camera can put any of them at the crop centre
        zlo, zhi = self.policy.zoom_range
        rmax = math.radians(self.policy.roll_max_deg)
        lo, hi = np.array([-np.inf, -np.inf]), np.array([np.inf, np.inf])
        for z in (zlo, zhi):
            for r in (-rmax, 0.0, rmax):
                for tl in ((0.0, 0.0), (self.policy.tilt, self.policy.tilt), (-self.policy.tilt, -self.policy.tilt)):
                    T0 = camera_matrix((0.0, 0.0), z, r, self.size, tl)
                    blo, bhi = self._box(T0)
                    off = _apply(T0, crop_center)
                    lo = np.maximum(lo, blo + off)
                    hi = np.minimum(hi, bhi + off)
        shrink = 0.01 * w
        self.tip_lo, self.tip_hi = lo + shrink, hi - shrink
        if np.any(self.tip_lo >= self.tip_hi):
            raise ConfigError("synth world_scale is too small for the zoom and roll ranges")
        self.reach = np.maximum((self.tip_hi - self.tip_lo) / 2.0, 1.0)

    def _box(self, T0: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Feasible centres for the camera ``T0`` (built with centre 0): all frame corners inside the world."""
        L = _apply(T0, _frame_corners(self.size))
        wh = np.array([self.world_size[1] - 1.0, self.world_size[0] - 1.0])
        return self.margin - L.min(axis=0), wh - self.margin - L.max(axis=0)

    def tilt(self, center: np.ndarray) -> tuple[float, float]:
        # a laparoscope pivoting about its trocar sees the plane obliquely when it looks sideways
        t = self.policy.tilt
        off = np.clip((np.asarray(center) - self.wc) / self.reach, -1.0, 1.0)
        return (-t * float(off[0]), -t * float(off[1]))

    def T(self, center: np.ndarray, zoom: float, roll: float) -> np.ndarray:
        return camera_matrix(center, zoom, roll, self.size, self.tilt(center))

    def center_for(self, world_pt: np.ndarray, image_pt: np.ndarray, zoom: float, roll: float,
                   guess: np.ndarray) -> np.ndarray:
        """Camera centre that shows ``world_pt`` at ``image_pt`` (clamped to keep the view in the world)."""
        c = np.asarray(guess, dtype=np.float64)
        for _ in range(3):  # the tilt depends (slightly) on the centre
            T0 = camera_matrix((0.0, 0.0), zoom, roll, self.size, self.tilt(c))
            c = np.asarray(world_pt) - _apply(T0, image_pt)
            lo, hi = self._box(T0)
            c = np.where(lo <= hi, np.clip(c, lo, hi), (lo + hi) / 2.0)
        return c

    def clamp_center(self, center: np.ndarray, zoom: float, roll: float) -> np.ndarray:
        """``center`` clamped so that the camera ``(center, zoom, roll)`` (with its tilt) sees only the world."""
        c = np.asarray(center, dtype=np.float64)
        T0 = camera_matrix((0.0, 0.0), zoom, roll, self.size, self.tilt(c))
        lo, hi = self._box(T0)
        return np.where(lo <= hi, np.clip(c, lo, hi), (lo + hi) / 2.0)

    def clamp_tip(self, p: np.ndarray) -> np.ndarray:
        return np.clip(p, self.tip_lo, self.tip_hi)
