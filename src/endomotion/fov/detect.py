"""Field-of-view circle detection without learned weights (after Budd et al. 2022).

The method follows the description of "Rapid and robust endoscopic content area estimation" (Budd,
Garcia-Peraza-Herrera, Huber, Ourselin, Vercauteren, 2022):

1. The frame is converted to grey and downscaled (``cv2.INTER_AREA``, longest side
   :attr:`FovConfig.working_size`) and lightly blurred.
2. A set of rows is scanned from the left and from the right frame edge inwards (and a few columns from
   the top and bottom; these only help when the circle's top or bottom is visible). Every position is an
   edge candidate, scored by the smoothed intensity gradient pointing inwards (darker outside), weighted by
   how dark the whole segment between the frame edge and the candidate is; a candidate is valid only
   when the segment just inside it is clearly brighter than the segment outside it (which rejects
   burnt-in white text and thin overlays in the black border). The best valid candidate per scan line is
   kept and localised to sub-pixel precision (parabola through the gradient peak).
3. A seeded RANSAC (3-point circle hypotheses, truncated-quadratic MSAC cost) fits a circle to the
   candidates; it is refined on its inliers by an algebraic (Kasa) fit and a few Gauss-Newton steps of
   the geometric distance.
4. Plausibility: enough inliers (count and fraction), radius and centre within bounds, and the frame
   outside the circle is dark relative to the inside. Otherwise there is no circle (``None``).

All points are ``(x, y)`` in source pixels with pixel centres at integers; the working image is mapped
with ``cv2.resize``'s pixel-centre convention, ``x_src = (x_work + 0.5) / s - 0.5``.

For a video, :func:`detect_video` fits sampled frames, rejects outlier fits by a robust z-score
(median/MAD of centre and radius), interpolates them and missing fits from their neighbours, smooths the
series with a running median (:func:`smooth_fits`) and reports the median of the inlier fits.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field

import cv2
import numpy as np
from scipy.ndimage import median_filter

from ..errors import VideoError
from ..io.video import iter_frames, probe
from .crop import Circle

__all__ = ["FovConfig", "VideoFov", "detect_circle", "detect_video", "smooth_fits"]


@dataclass
class FovConfig:
    """Parameters of :func:`detect_circle` and :func:`detect_video`.

    Intensities marked *relative* are fractions of the frame's reference brightness (90th percentile of
    the scanned lines' smoothed intensities); lengths marked *working px* are pixels of the downscaled image.
    """

    working_size: int = 320
    """Longest side (px) of the downscaled grey image the detector works on (no upscaling)."""
    n_rows: int = 20
    """Rows scanned from the left and from the right edge."""
    n_cols: int = 8
    """Columns scanned from the top and from the bottom edge (0 disables)."""
    scan_margin: float = 0.02
    """Fraction of the height/width left out at both ends when placing the scan rows/columns."""
    blur_sigma: float = 1.0
    """Gaussian blur (working px) before taking gradients."""
    min_gradient: float = 0.05
    """Least inward gradient of a candidate (relative intensity per working px)."""
    max_outside: float = 0.25
    """Largest mean relative intensity of the segment outside a candidate (frame edge to candidate)."""
    min_contrast: float = 0.12
    """Least relative brightness of the segment just inside a candidate over the outside segment."""
    inside_window: float = 0.05
    """Length of the inside segment, as a fraction of the scan line's length."""
    min_outside_px: int = 3
    """Least length (working px) of the outside segment: edges at the very frame border are ignored."""
    min_brightness: float = 20.0
    """Reference brightness (grey 0-255) below which a frame counts as black (no circle)."""
    ransac_iterations: int = 256
    """Number of 3-point hypotheses."""
    inlier_threshold: float = 1.5
    """RANSAC inlier distance (working px)."""
    min_inliers: int = 6
    """Least number of inlier edge points."""
    min_inlier_fraction: float = 0.5
    """Least fraction of the edge candidates that are inliers."""
    radius_range: tuple[float, float] = (0.25, 1.5)
    """Allowed radius as multiples of the frame height."""
    center_margin: float = 0.25
    """How far (fraction of the frame width/height) the centre may lie outside the frame."""
    max_dark_ratio: float = 0.4
    """Largest mean intensity outside the circle (inside the frame) as a fraction of the inside's."""
    min_dark_area: float = 0.005
    """Least fraction of the frame that must lie outside the circle (the evidence for a border)."""
    refine_iterations: int = 5
    """Gauss-Newton steps of the geometric refinement (0: algebraic fit only)."""
    seed: int = 0
    """RANSAC seed; equal inputs and seeds give equal results."""
    # video level
    outlier_z: float = 3.0
    """Robust z-score (median/MAD of centre x, y and radius) above which a frame's fit is an outlier."""
    smooth_window: int = 5
    """Running-median window (frames) of the smoothed per-frame series."""
    min_detection_rate: float = 0.3
    """Least fraction of sampled frames with a circle for the video to have one."""

    def __post_init__(self) -> None:
        if self.working_size < 32:
            raise ValueError(f"working_size must be >= 32, got {self.working_size}")
        if self.n_rows < 2 or self.n_cols < 0:
            raise ValueError(f"need n_rows >= 2 and n_cols >= 0, got {self.n_rows}, {self.n_cols}")
        if self.ransac_iterations < 1 or self.min_inliers < 3:
            raise ValueError("need ransac_iterations >= 1 and min_inliers >= 3")
        lo, hi = self.radius_range
        if not 0 < lo < hi:
            raise ValueError(f"radius_range must be 0 < lo < hi, got {self.radius_range}")
        if self.smooth_window < 1:
            raise ValueError(f"smooth_window must be >= 1, got {self.smooth_window}")


@dataclass
class VideoFov:
    """Field of view of a video (source pixels).

    Attributes:
        circle: the video-level answer (median of the inlier fits), ``None`` when too few frames have one.
        per_frame: raw fit of each sampled frame (``None`` where none was found).
        frame_indices: the sampled frame indices, aligned with ``per_frame``.
        smoothed: outliers and gaps interpolated, then running median; all ``None`` when ``circle`` is.
        inliers: per sampled frame, whether its fit exists and passed the outlier test.
        frame_size: source ``(H, W)``.
    """

    circle: Circle | None
    per_frame: list[Circle | None]
    frame_indices: list[int]
    smoothed: list[Circle | None] = field(default_factory=list)
    inliers: list[bool] = field(default_factory=list)
    frame_size: tuple[int, int] = (0, 0)

    @property
    def detection_rate(self) -> float:
        """Fraction of sampled frames with a fit."""
        return sum(c is not None for c in self.per_frame) / max(1, len(self.per_frame))


# ----------------------------------------------------------------------------------------------- frame


def _to_gray(frame: np.ndarray) -> np.ndarray:
    if not isinstance(frame, np.ndarray):
        raise ValueError(f"frame must be a numpy array, got {type(frame).__name__}")
    if frame.dtype != np.uint8:
        raise ValueError(f"frame must be uint8, got {frame.dtype}")
    if frame.ndim == 3 and frame.shape[2] == 3:
        gray = cv2.cvtColor(frame, cv2.COLOR_RGB2GRAY)
    elif frame.ndim == 2:
        gray = frame
    else:
        raise ValueError(f"frame must be (H, W, 3) RGB or (H, W) grey, got shape {frame.shape}")
    if gray.shape[0] < 16 or gray.shape[1] < 16:
        raise ValueError(f"frame must be at least 16x16, got {gray.shape[:2]}")
    return gray


def _scan(lines: np.ndarray, ref: float, cfg: FovConfig) -> tuple[np.ndarray, np.ndarray]:
    """Best edge per scan line, scanning from index 0 inwards.

    Args:
        lines: float32 ``(N, L)`` smoothed intensities; index 0 is the frame edge.
        ref: reference brightness the intensities are divided by.

    Returns:
        ``pos`` float64 ``(N,)`` sub-pixel edge position (NaN where no valid candidate) and ``score`` ``(N,)``.
    """
    n, length = lines.shape
    p = lines * np.float32(1.0 / ref)
    g = np.zeros_like(p)
    g[:, 1:-1] = 0.5 * (p[:, 2:] - p[:, :-2])
    cs = np.zeros((n, length + 1), np.float32)
    np.cumsum(p, axis=1, out=cs[:, 1:])
    x = np.arange(length)
    # outside: [0, x-1) (the pixel next to the edge is part of the blurred ramp); inside: [x+2, x+2+w)
    n_out = np.maximum(x - 1, 1)
    outside = cs[:, n_out] / n_out.astype(np.float32)
    w = max(2, int(round(cfg.inside_window * length)))
    a = np.minimum(x + 2, length)
    b = np.minimum(x + 2 + w, length)
    inside = (cs[:, b] - cs[:, a]) / np.maximum(b - a, 1).astype(np.float32)
    valid = (
        (g >= cfg.min_gradient)
        & (outside <= cfg.max_outside)
        & (inside - outside >= cfg.min_contrast)
        & ((x - 1 >= cfg.min_outside_px) & (x <= length - 3))[None, :]
    )
    score = np.where(valid, g * (1.0 - outside / cfg.max_outside), -1.0)
    best = np.argmax(score, axis=1)
    rows = np.arange(n)
    s = score[rows, best]
    ok = s > 0
    bc = np.clip(best, 1, length - 2)
    gm, g0, gp = g[rows, bc - 1], g[rows, bc], g[rows, bc + 1]
    den = gm - 2.0 * g0 + gp
    with np.errstate(divide="ignore", invalid="ignore"):
        delta = np.where(den < 0, 0.5 * (gm - gp) / den, 0.0)
    delta = np.clip(np.nan_to_num(delta), -0.5, 0.5)
    pos = np.where(ok, bc + delta, np.nan).astype(np.float64)
    return pos, s


def _edge_points(small: np.ndarray, cfg: FovConfig) -> tuple[np.ndarray, float]:
    """Edge candidates ``(N, 2)`` ``(x, y)`` in working px and the reference brightness."""
    hw, ww = small.shape
    sm = cv2.GaussianBlur(small, (0, 0), cfg.blur_sigma).astype(np.float32) if cfg.blur_sigma > 0 else small.astype(np.float32)
    ry = np.unique(np.round(np.linspace(cfg.scan_margin * (hw - 1), (1 - cfg.scan_margin) * (hw - 1), cfg.n_rows)).astype(int))
    rows = sm[ry]
    cols = None
    if cfg.n_cols > 0:
        cx = np.unique(np.round(np.linspace(cfg.scan_margin * (ww - 1), (1 - cfg.scan_margin) * (ww - 1), cfg.n_cols)).astype(int))
        cols = np.ascontiguousarray(sm[:, cx].T)
    sample = rows if cols is None else np.concatenate([rows.ravel(), cols.ravel()])
    ref = float(np.percentile(sample, 90))
    if ref < cfg.min_brightness:
        return np.zeros((0, 2)), ref
    pts = []
    lx, _ = _scan(rows, ref, cfg)
    rx, _ = _scan(rows[:, ::-1], ref, cfg)
    yy = ry.astype(np.float64)
    pts.append(np.stack([lx, yy], 1))
    pts.append(np.stack([ww - 1 - rx, yy], 1))
    if cols is not None:
        ty, _ = _scan(cols, ref, cfg)
        by, _ = _scan(cols[:, ::-1], ref, cfg)
        xx = cx.astype(np.float64)
        pts.append(np.stack([xx, ty], 1))
        pts.append(np.stack([xx, hw - 1 - by], 1))
    pts = np.concatenate(pts)
    return pts[np.isfinite(pts).all(1)], ref


def _circles_from_triples(p: np.ndarray, idx: np.ndarray) -> np.ndarray:
    """Circumcircles ``(K, 3)`` ``(cx, cy, r)`` of point triples ``idx`` ``(K, 3)``; NaN for collinear ones."""
    a, b, c = p[idx[:, 0]], p[idx[:, 1]], p[idx[:, 2]]
    bx, by = b[:, 0] - a[:, 0], b[:, 1] - a[:, 1]
    cx, cy = c[:, 0] - a[:, 0], c[:, 1] - a[:, 1]
    d = 2.0 * (bx * cy - by * cx)
    b2, c2 = bx * bx + by * by, cx * cx + cy * cy
    with np.errstate(divide="ignore", invalid="ignore"):
        ux = (cy * b2 - by * c2) / d
        uy = (bx * c2 - cx * b2) / d
    out = np.stack([ux + a[:, 0], uy + a[:, 1], np.hypot(ux, uy)], 1)
    out[np.abs(d) < 1e-9] = np.nan
    return out


def _fit_kasa(p: np.ndarray) -> np.ndarray:
    """Algebraic least-squares circle ``(cx, cy, r)`` through points ``(N, 2)``."""
    m = p.mean(0)
    u, v = p[:, 0] - m[0], p[:, 1] - m[1]
    A = np.stack([u, v, np.ones_like(u)], 1)
    sol, *_ = np.linalg.lstsq(A, u * u + v * v, rcond=None)
    ux, uy = sol[0] / 2.0, sol[1] / 2.0
    r2 = sol[2] + ux * ux + uy * uy
    return np.array([ux + m[0], uy + m[1], math.sqrt(max(r2, 0.0))])


def _fit_geometric(p: np.ndarray, c0: np.ndarray, iterations: int) -> np.ndarray:
    """Gauss-Newton on the geometric distances from ``c0`` ``(cx, cy, r)``."""
    c = c0.astype(np.float64).copy()
    for _ in range(iterations):
        dx, dy = p[:, 0] - c[0], p[:, 1] - c[1]
        d = np.maximum(np.hypot(dx, dy), 1e-9)
        res = d - c[2]
        J = np.stack([-dx / d, -dy / d, -np.ones_like(d)], 1)
        step, *_ = np.linalg.lstsq(J, -res, rcond=None)
        c += step
        if np.abs(step).max() < 1e-4:
            break
    return c


def _ransac(p: np.ndarray, cfg: FovConfig, r_lo: float, r_hi: float, bounds: tuple[float, float, float, float],
            thr: float) -> tuple[np.ndarray, np.ndarray] | None:
    """Best circle ``(cx, cy, r)`` and inlier mask, or ``None`` (all in working px)."""
    n = len(p)
    rng = np.random.default_rng(cfg.seed)
    idx = rng.integers(0, n, size=(cfg.ransac_iterations, 3))
    idx = idx[(idx[:, 0] != idx[:, 1]) & (idx[:, 0] != idx[:, 2]) & (idx[:, 1] != idx[:, 2])]
    if len(idx) == 0:
        return None
    hyp = _circles_from_triples(p, idx)
    x0, x1, y0, y1 = bounds
    ok = (np.isfinite(hyp).all(1) & (hyp[:, 2] >= r_lo) & (hyp[:, 2] <= r_hi)
          & (hyp[:, 0] >= x0) & (hyp[:, 0] <= x1) & (hyp[:, 1] >= y0) & (hyp[:, 1] <= y1))
    hyp = hyp[ok]
    if len(hyp) == 0:
        return None
    res = np.abs(np.hypot(p[None, :, 0] - hyp[:, :1], p[None, :, 1] - hyp[:, 1:2]) - hyp[:, 2:])
    cost = np.minimum(res, thr) ** 2
    best = hyp[int(np.argmin(cost.sum(1)))]
    inl = np.abs(np.hypot(p[:, 0] - best[0], p[:, 1] - best[1]) - best[2]) < thr
    for _ in range(2):
        if inl.sum() < 3:
            return None
        c = _fit_kasa(p[inl])
        if cfg.refine_iterations > 0:
            c = _fit_geometric(p[inl], c, cfg.refine_iterations)
        new = np.abs(np.hypot(p[:, 0] - c[0], p[:, 1] - c[1]) - c[2]) < thr
        best = c
        if np.array_equal(new, inl):
            break
        inl = new
    return best, inl


def _darkness_ok(small: np.ndarray, c: np.ndarray, ref: float, cfg: FovConfig) -> bool:
    """Whether the frame outside circle ``c`` (working px) is dark and the inside brighter."""
    sub = small[::2, ::2].astype(np.float32)
    ys = np.arange(0, small.shape[0], 2, dtype=np.float32) - np.float32(c[1])
    xs = np.arange(0, small.shape[1], 2, dtype=np.float32) - np.float32(c[0])
    d2 = xs[None, :] ** 2 + ys[:, None] ** 2
    band = 2.0
    inside = d2 < np.float32(max(c[2] - band, 0.0) ** 2)
    outside = d2 > np.float32((c[2] + band) ** 2)
    n_out, n_in = int(outside.sum()), int(inside.sum())
    if n_out < cfg.min_dark_area * sub.size or n_in < 0.05 * sub.size:
        return False
    m_out = float(sub[outside].mean())
    m_in = float(sub[inside].mean())
    return m_out <= cfg.max_dark_ratio * m_in and (m_in - m_out) >= cfg.min_contrast * ref


def detect_circle(frame: np.ndarray, *, config: FovConfig | None = None) -> Circle | None:
    """Find the circular field of view of one frame.

    Args:
        frame: uint8 RGB ``(H, W, 3)`` or grey ``(H, W)``.
        config: parameters (defaults: :class:`FovConfig`).

    Returns:
        The circle in source pixels (``(x, y)`` centre, radius; it may extend beyond the frame), or
        ``None`` when the frame shows no plausible circular field of view.

    Raises:
        ValueError: wrong dtype or shape.
    """
    cfg = config or FovConfig()
    gray = _to_gray(frame)
    h, w = gray.shape
    s = min(1.0, cfg.working_size / max(h, w))
    if s < 1.0:
        hw, ww = max(16, int(round(h * s))), max(16, int(round(w * s)))
        small = cv2.resize(gray, (ww, hw), interpolation=cv2.INTER_AREA)
    else:
        small, hw, ww = gray, h, w
    sx, sy = ww / w, hw / h
    pts, ref = _edge_points(small, cfg)
    if len(pts) < max(3, cfg.min_inliers):
        return None
    r_lo, r_hi = cfg.radius_range[0] * hw, cfg.radius_range[1] * hw
    m = cfg.center_margin
    bounds = (-m * ww, (1 + m) * ww, -m * hw, (1 + m) * hw)
    fit = _ransac(pts, cfg, r_lo, r_hi, bounds, cfg.inlier_threshold)
    if fit is None:
        return None
    c, inl = fit
    n_in = int(inl.sum())
    if n_in < cfg.min_inliers or n_in < cfg.min_inlier_fraction * len(pts):
        return None
    if not (r_lo <= c[2] <= r_hi and bounds[0] <= c[0] <= bounds[1] and bounds[2] <= c[1] <= bounds[3]):
        return None
    if not _darkness_ok(small, c, ref, cfg):
        return None
    return Circle(
        float((c[0] + 0.5) / sx - 0.5),
        float((c[1] + 0.5) / sy - 0.5),
        float(c[2] * 0.5 * (1.0 / sx + 1.0 / sy)),
    )


# ----------------------------------------------------------------------------------------------- video


def _robust_inliers(arr: np.ndarray, z: float, floor: float = 1.0) -> np.ndarray:
    """Rows of ``arr`` ``(N, 3)`` whose robust z-score (median/MAD, scale at least ``floor``) is <= ``z``."""
    med = np.median(arr, axis=0)
    mad = np.median(np.abs(arr - med), axis=0) * 1.4826
    scale = np.maximum(mad, floor)
    return (np.abs(arr - med) / scale <= z).all(axis=1)


def smooth_fits(fits: list[Circle | None], *, z: float = 3.0, window: int = 5) -> list[Circle | None]:
    """Reject outlier fits, fill gaps from neighbours, and smooth a per-frame series of circles.

    Outliers are fits whose centre x, centre y or radius lies more than ``z`` robust standard deviations
    (1.4826 x MAD, at least 1 px) from the median of all fits. Outliers and ``None`` entries are linearly
    interpolated from the nearest valid fits before and after (held constant beyond the ends), then each
    of ``(cx, cy, r)`` is smoothed by a running median of ``window`` entries (``'nearest'`` at the ends).

    Args:
        fits: per-frame circles (source pixels), ``None`` where a frame has none; equally spaced in time.
        z: outlier threshold.
        window: running-median length (1: no smoothing).

    Returns:
        A list as long as ``fits``; all ``None`` when no fit is valid.
    """
    if window < 1:
        raise ValueError(f"window must be >= 1, got {window}")
    if z <= 0:
        raise ValueError(f"z must be > 0, got {z}")
    n = len(fits)
    pos = np.array([i for i, c in enumerate(fits) if c is not None], dtype=np.int64)
    if len(pos) == 0:
        return [None] * n
    arr = np.array([[fits[i].center_x, fits[i].center_y, fits[i].radius] for i in pos], dtype=np.float64)
    keep = _robust_inliers(arr, z)
    pos, arr = pos[keep], arr[keep]
    t = np.arange(n, dtype=np.float64)
    full = np.stack([np.interp(t, pos.astype(np.float64), arr[:, k]) for k in range(3)], 1)
    if window > 1 and n > 1:
        full = median_filter(full, size=(window, 1), mode="nearest")
    return [Circle(float(a), float(b), float(c)) for a, b, c in full]


def detect_video(
    path: str | os.PathLike,
    *,
    frames: int | None = 32,
    config: FovConfig | None = None,
) -> VideoFov:
    """Find the field of view of a video from evenly spaced sample frames.

    Args:
        path: video file.
        frames: number of evenly spaced frames to fit (``None``: every frame).
        config: parameters (defaults: :class:`FovConfig`); the video-level ones are ``outlier_z``,
            ``smooth_window`` and ``min_detection_rate``.

    Returns:
        :class:`VideoFov`; its ``circle`` is the median of the inlier fits, ``None`` when fewer than
        ``min_detection_rate`` of the sampled frames have a circle.

    Raises:
        VideoError: the video cannot be opened or decoded.
        ValueError: ``frames < 1``.
    """
    cfg = config or FovConfig()
    if frames is not None and int(frames) < 1:
        raise ValueError(f"frames must be >= 1 or None, got {frames}")
    info = probe(path)
    want: set[int] | None = None
    stop = None
    if frames is not None and info.frame_count > frames:
        idx = np.unique(np.round(np.linspace(0, info.frame_count - 1, int(frames))).astype(np.int64))
        want = set(int(i) for i in idx)
        stop = int(idx[-1]) + 1
    per_frame: list[Circle | None] = []
    indices: list[int] = []
    size = (info.height, info.width)
    for i, frame in enumerate(iter_frames(path, stop=stop)):
        if want is not None and i not in want:
            continue
        size = frame.shape[:2]
        per_frame.append(detect_circle(frame, config=cfg))
        indices.append(i)
    if not indices:
        raise VideoError(f"{path}: no decodable video frame")
    fov = VideoFov(None, per_frame, indices, [None] * len(indices), [False] * len(indices), (int(size[0]), int(size[1])))
    valid = [k for k, c in enumerate(per_frame) if c is not None]
    if len(valid) < max(1, cfg.min_detection_rate * len(per_frame)):
        return fov
    arr = np.array([[per_frame[k].center_x, per_frame[k].center_y, per_frame[k].radius] for k in valid])
    keep = _robust_inliers(arr, cfg.outlier_z)
    for k, ok in zip(valid, keep):
        fov.inliers[k] = bool(ok)
    med = np.median(arr[keep], axis=0)
    fov.circle = Circle(float(med[0]), float(med[1]), float(med[2]))
    fov.smoothed = smooth_fits(per_frame, z=cfg.outlier_z, window=cfg.smooth_window)
    return fov
