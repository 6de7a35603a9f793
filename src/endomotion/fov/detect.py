"""Field-of-view circle detection without learned weights (after Budd et al. 2022).

The approach follows the description of "Rapid and robust endoscopic content area estimation" (Budd,
Garcia-Peraza-Herrera, Huber, Ourselin, Vercauteren, 2022): edge candidates on a few scan lines, then a
robust circle fit with plausibility checks. This implementation:

1. Converts the frame to grey, downscales it (``cv2.INTER_AREA``, longest side
   :attr:`FovConfig.working_size`) and blurs it lightly.
2. Scans ``n_rows`` rows from the left and from the right frame edge inwards, and ``n_cols`` columns from
   the top and bottom (those only help where the circle's top or bottom is visible; rows alone suffice
   for a circle clipped at the top and bottom). A position is a candidate when the smoothed gradient
   points inwards (darker outside), the pixels just outside are mostly dark, the segment just inside is
   brighter and smooth (burnt-in text is rough at working scale, which rejects it); candidates are scored
   by gradient x the dark fraction of the whole segment between the frame edge and the candidate. The
   ``candidates_per_line`` best per line are kept (a status box in the border may win a line, the rim
   is then the second) and localised to sub-pixel precision by a parabola through the gradient peak.
3. Fits a circle by seeded RANSAC (3-point hypotheses from distinct lines; a line supports a hypothesis
   through its nearest candidate; truncated-L1 cost), then refines it on the inliers by an algebraic
   (Kasa) fit and Gauss-Newton steps on the geometric distances.
4. Accepts it only when plausible: enough inlier lines (count and fraction), inliers spread over at
   least ``min_arc`` degrees, radius and centre within bounds, the frame outside the circle mostly dark
   (median and dark fraction, robust to bright overlays) and darker than the inside, and at least
   ``min_boundary_support`` of the visible circle boundary dark outside / brighter inside. Otherwise
   there is no circle (``None``).

All points are ``(x, y)`` in source pixels with pixel centres at integers; the working image is mapped
with ``cv2.resize``'s pixel-centre convention, ``x_src = (x_work + 0.5) / s - 0.5``.

For a video, :func:`detect_video` fits evenly spaced sample frames, rejects outlier fits by a robust
z-score (median/MAD of centre and radius), and reports the median of the inlier fits
(:func:`combine_fits`); :func:`smooth_fits` interpolates outliers and missing fits from their neighbours
and smooths the per-frame series with a running median.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field

import cv2
import numpy as np

from ..errors import VideoError
from ..io.frames import evenly_spaced
from ..io.video import iter_frames, probe
from .crop import Circle

__all__ = ["FovConfig", "VideoFov", "detect_circle", "detect_video", "smooth_fits", "combine_fits"]


@dataclass(frozen=True)
class FovConfig:
    """Parameters of :func:`detect_circle` and :func:`detect_video`.

    Intensities marked *relative* are fractions of the frame's reference brightness ``ref`` (90th
    percentile of the scanned lines' smoothed intensities); *working px* are pixels of the downscaled
    image.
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
    dark_level: float = 0.2
    """A pixel is dark (border) below ``black + dark_level * (ref - black)``, ``black`` the 1st
    percentile of the scanned lines' smoothed intensities."""
    outside_window: float = 0.02
    """Length of the segment just outside a candidate, as a fraction of the scan line's length."""
    min_outside_dark: float = 0.8
    """Least fraction of dark pixels in that segment (half of it for the whole frame-edge segment)."""
    min_contrast: float = 0.12
    """Least relative brightness of the segment just inside a candidate over the one just outside."""
    inside_window: float = 0.05
    """Length of the segment just inside a candidate, as a fraction of the scan line's length."""
    max_scan: float = 0.75
    """How far along a scan line (fraction of its length) candidates are looked for."""
    max_inside_roughness: float = 0.25
    """Largest mean absolute neighbour difference (relative) inside: rejects burnt-in text."""
    min_outside_px: int = 3
    """Least length (working px) of the outside segment: edges at the very frame border are ignored."""
    candidates_per_line: int = 2
    """Best candidates kept per scan line; RANSAC uses the one nearest each hypothesis."""
    min_brightness: float = 20.0
    """Reference brightness (grey 0-255) below which a frame counts as black (no circle)."""
    ransac_iterations: int = 256
    """Number of 3-point hypotheses."""
    inlier_threshold: float = 1.5
    """RANSAC inlier distance (working px)."""
    min_inliers: int = 6
    """Least number of inlier edge points."""
    min_inlier_fraction: float = 0.4
    """Least fraction of the scan lines with candidates whose candidate is an inlier (overlays in the
    border and dark rims make the rest)."""
    min_arc: float = 120.0
    """Least angular span (degrees) of the inliers around the centre: a circle needs support on more
    than one short arc."""
    radius_range: tuple[float, float] = (0.25, 1.5)
    """Allowed radius as multiples of the frame height."""
    center_margin: float = 0.25
    """How far (fraction of the frame width/height) the centre may lie outside the frame."""
    min_boundary_support: float = 0.5
    """Least fraction of the circle's visible boundary with dark outside and brighter inside."""
    boundary_samples: int = 90
    """Points sampled on the circle for that test."""
    boundary_offset: float = 2.0
    """Distance (working px) from the circle of the outside/inside samples of that test."""
    max_dark_ratio: float = 0.4
    """Largest median intensity outside the circle (inside the frame) as a fraction of the inside's mean."""
    min_dark_fraction: float = 0.6
    """Least fraction of dark pixels outside the circle (inside the frame)."""
    min_dark_area: float = 0.005
    """Least fraction of the frame that must lie outside the circle (the evidence for a border)."""
    refine_iterations: int = 5
    """Gauss-Newton steps of the geometric refinement (0: algebraic fit only)."""
    seed: int = 0
    """RANSAC seed; equal inputs and seeds give equal results."""
    # video level
    outlier_z: float = 3.0
    """Robust z-score (median/MAD of centre x, y and radius; scale at least 1% of the radius) above which a
    frame's fit is an outlier."""
    smooth_window: int = 5
    """Running-median window (frames) of the smoothed per-frame series."""
    min_detection_rate: float = 0.3
    """Least fraction of sampled frames with a circle for the video to have one."""

    def __post_init__(self) -> None:
        if self.working_size < 32:
            raise ValueError(f"working_size must be >= 32, got {self.working_size}")
        if self.n_rows < 2 or self.n_cols < 0:
            raise ValueError(f"need n_rows >= 2 and n_cols >= 0, got {self.n_rows}, {self.n_cols}")
        if self.candidates_per_line < 1:
            raise ValueError(f"candidates_per_line must be >= 1, got {self.candidates_per_line}")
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
        gray = cv2.cvtColor(np.ascontiguousarray(frame), cv2.COLOR_RGB2GRAY)
    elif frame.ndim == 2:
        gray = np.ascontiguousarray(frame)
    else:
        raise ValueError(f"frame must be (H, W, 3) RGB or (H, W) grey, got shape {frame.shape}")
    if gray.shape[0] < 16 or gray.shape[1] < 16:
        raise ValueError(f"frame must be at least 16x16, got {gray.shape[:2]}")
    return gray


def _scan(smooth: np.ndarray, raw: np.ndarray, ref: float, dark_level: float, cfg: FovConfig) -> np.ndarray:
    """Best edge candidates per scan line, scanning from index 0 (the frame edge) inwards.

    A position ``x`` is a candidate when the smoothed inward gradient is at least ``min_gradient``, the
    ``outside_window`` pixels just outside it are mostly dark, the ``inside_window`` segment just inside it
    is brighter than those by ``min_contrast`` and smooth (text and graphics are rough at working scale),
    and the outside segment is long enough. Candidates are scored by gradient x fraction of dark pixels
    between the frame edge and the candidate; the ``candidates_per_line`` best (non-adjacent) are kept.

    Args:
        smooth: float32 ``(N, L)`` blurred intensities; index 0 is the frame edge.
        raw: float32 ``(N, L)`` the same lines unblurred.
        ref: reference brightness (relative intensities are divided by it).
        dark_level: grey level below which a raw pixel counts as dark border.

    Returns:
        float64 ``(N, K)`` sub-pixel positions along the lines (NaN where no candidate).
    """
    n, length = smooth.shape
    kk = cfg.candidates_per_line
    out = np.full((n, kk), np.nan)
    wo = max(2, int(round(cfg.outside_window * length)))
    wi = max(3, int(round(cfg.inside_window * length)))
    x0 = max(cfg.min_outside_px + 1, 1)  # candidates x0 <= x < x1
    x1 = min(length - wi - 2, int(cfg.max_scan * length))
    if x1 <= x0:
        return out
    inv = np.float32(1.0 / ref)
    p = smooth * inv
    tv = np.zeros_like(raw)
    np.abs(raw[:, 1:] - raw[:, :-1], out=tv[:, 1:])
    # row-wise cumulative sums with a leading 0 (cs[:, j] = sum of [:, :j]); cv2.integral is much faster
    # than np.cumsum along rows
    integ = cv2.integral(np.concatenate([p, (raw < dark_level).astype(np.float32), tv]), sdepth=cv2.CV_64F)
    cs = (integ[1:] - integ[:-1]).astype(np.float32)
    cs_p, cs_d, cs_tv = cs[:n], cs[n : 2 * n], cs[2 * n :]
    cs_tv = cs_tv[:, 1:]  # cs_tv[:, j] = sum of |raw[i+1] - raw[i]| for i < j
    # x in [x0, x1): gradient at x, outside window [max(x-1-wo, 0), x-1), whole outside [0, x-1),
    # inside window [x+2, x+2+wi)
    g = 0.5 * (p[:, x0 + 1 : x1 + 1] - p[:, x0 - 1 : x1 - 1])
    xs = np.arange(x0, x1)
    lo = np.maximum(xs - 1 - wo, 0)
    n_loc = (xs - 1 - lo).astype(np.float32)
    sl_hi = slice(x0 - 1, x1 - 1)
    dark_loc = (cs_d[:, sl_hi] - cs_d[:, lo]) / n_loc
    mean_loc = (cs_p[:, sl_hi] - cs_p[:, lo]) / n_loc
    dark_all = cs_d[:, sl_hi] / (xs - 1).astype(np.float32)
    mean_in = (cs_p[:, x0 + 2 + wi : x1 + 2 + wi] - cs_p[:, x0 + 2 : x1 + 2]) * np.float32(1.0 / wi)
    tv_in = (cs_tv[:, x0 + 1 + wi : x1 + 1 + wi] - cs_tv[:, x0 + 2 : x1 + 2]) * (inv / np.float32(wi - 1))
    valid = (g >= cfg.min_gradient) & (dark_loc >= cfg.min_outside_dark)
    valid &= dark_all >= 0.5 * cfg.min_outside_dark
    valid &= mean_in - mean_loc >= cfg.min_contrast
    valid &= tv_in <= cfg.max_inside_roughness
    score = np.where(valid, g * dark_all, np.float32(0.0))
    rows = np.arange(n)
    span = x1 - x0
    for k in range(kk):
        best = np.argmax(score, axis=1)
        ok = score[rows, best] > 0
        if not ok.any():
            break
        j = best + x0  # position on the line; the parabola through g at j-1, j, j+1
        gm, g0, gp = (0.5 * (p[rows, j + d + 1] - p[rows, j + d - 1]) for d in (-1, 0, 1))
        den = gm - 2.0 * g0 + gp
        safe = np.where(den < 0, den, -1.0)
        delta = np.where(den < 0, np.clip(0.5 * (gm - gp) / safe, -0.5, 0.5), 0.0)
        out[:, k] = np.where(ok, j + delta, np.nan)
        if k + 1 < kk:  # non-maximum suppression around the pick
            sup = np.clip(best[:, None] + np.arange(-3, 4)[None, :], 0, span - 1)
            score[rows[:, None], sup] = 0.0
    return out


def _edge_points(small: np.ndarray, sm: np.ndarray, cfg: FovConfig) -> tuple[np.ndarray, float, float]:
    """Edge candidates of the working image ``small`` (``sm``: blurred) and its reference and dark level.

    Returns:
        ``(N_lines, K, 2)`` ``(x, y)`` working px, only lines with a candidate (NaN: none), ``ref``,
        ``dark_level``.
    """
    hw, ww = small.shape
    m = cfg.scan_margin
    ry = np.unique(np.round(np.linspace(m * (hw - 1), (1 - m) * (hw - 1), cfg.n_rows)).astype(int))
    s_rows, r_rows = sm[ry].astype(np.float32), small[ry].astype(np.float32)
    if cfg.n_cols > 0:
        cx = np.unique(np.round(np.linspace(m * (ww - 1), (1 - m) * (ww - 1), cfg.n_cols)).astype(int))
        s_cols, r_cols = sm[:, cx].T.astype(np.float32), small[:, cx].T.astype(np.float32)
        sample = np.concatenate([s_rows.ravel(), s_cols.ravel()])
    else:
        cx = np.zeros(0, int)
        sample = s_rows.ravel()
    k1, k90 = int(0.01 * (sample.size - 1)), int(0.90 * (sample.size - 1))
    part = np.partition(sample, (k1, k90))
    black, ref = float(part[k1]), float(part[k90])
    dark_level = black + cfg.dark_level * (ref - black)
    if ref < cfg.min_brightness:
        return np.zeros((0, cfg.candidates_per_line, 2)), ref, dark_level
    k = cfg.candidates_per_line
    yy = np.broadcast_to(ry.astype(np.float64)[:, None], (len(ry), k))
    # left and right scans in one batch: the right scan is the reversed rows
    lr = _scan(np.concatenate([s_rows, s_rows[:, ::-1]]), np.concatenate([r_rows, r_rows[:, ::-1]]),
               ref, dark_level, cfg)
    nr = len(ry)
    pts = [np.stack([lr[:nr], yy], -1), np.stack([ww - 1 - lr[nr:], yy], -1)]
    if len(cx):
        xx = np.broadcast_to(cx.astype(np.float64)[:, None], (len(cx), k))
        tb = _scan(np.concatenate([s_cols, s_cols[:, ::-1]]), np.concatenate([r_cols, r_cols[:, ::-1]]),
                   ref, dark_level, cfg)
        nc = len(cx)
        pts += [np.stack([xx, tb[:nc]], -1), np.stack([xx, hw - 1 - tb[nc:]], -1)]
    pts = np.concatenate(pts)
    bad = np.isnan(pts[:, :, 0]) | np.isnan(pts[:, :, 1])
    pts[bad] = np.nan
    return pts[~bad.all(axis=1)], ref, dark_level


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


def _solve3(A: np.ndarray, b: np.ndarray) -> np.ndarray | None:
    """Least squares of ``A`` ``(N, 3)`` ``x = b`` by the normal equations; ``None`` when singular."""
    M = A.T @ A
    if abs(np.linalg.det(M)) < 1e-12 * max(1.0, float(np.abs(M).max())) ** 3:
        return None
    return np.linalg.solve(M, A.T @ b)


def _fit_kasa(p: np.ndarray) -> np.ndarray | None:
    """Algebraic least-squares circle ``(cx, cy, r)`` through points ``(N, 2)``; ``None`` when degenerate."""
    m = p.mean(0)
    u, v = p[:, 0] - m[0], p[:, 1] - m[1]
    sol = _solve3(np.stack([u, v, np.ones_like(u)], 1), u * u + v * v)
    if sol is None:
        return None
    ux, uy = sol[0] / 2.0, sol[1] / 2.0
    r2 = sol[2] + ux * ux + uy * uy
    return np.array([ux + m[0], uy + m[1], math.sqrt(max(r2, 0.0))])


def _fit_geometric(p: np.ndarray, c0: np.ndarray, iterations: int) -> np.ndarray:
    """Gauss-Newton on the geometric distances, from ``c0`` ``(cx, cy, r)``."""
    c = c0.astype(np.float64).copy()
    for _ in range(iterations):
        dx, dy = p[:, 0] - c[0], p[:, 1] - c[1]
        d = np.maximum(np.hypot(dx, dy), 1e-9)
        step = _solve3(np.stack([dx / d, dy / d, np.ones_like(d)], 1), d - c[2])
        if step is None:
            break
        c += step
        if np.abs(step).max() < 1e-4:
            break
    return c


def _ransac(pts: np.ndarray, cfg: FovConfig, r_lo: float, r_hi: float, bounds: tuple[float, float, float, float],
            thr: float) -> tuple[np.ndarray, np.ndarray] | None:
    """Best circle ``(cx, cy, r)`` and its inlier points ``(M, 2)`` (one per line), or ``None`` (working px).

    Args:
        pts: ``(N, K, 2)`` candidates of ``N`` scan lines (NaN: none); a line supports a circle through
            its candidate nearest to it.
    """
    n, k, _ = pts.shape
    flat = pts.reshape(-1, 2)
    ok_pt = np.isfinite(flat[:, 0])  # _edge_points sets both coordinates NaN together
    cand = flat[ok_pt]
    line = np.repeat(np.arange(n), k)[ok_pt]
    m = len(cand)
    if m < 3:
        return None
    rng = np.random.default_rng(cfg.seed)
    idx = rng.integers(0, m, size=(cfg.ransac_iterations, 3))
    li = line[idx]
    idx = idx[(li[:, 0] != li[:, 1]) & (li[:, 0] != li[:, 2]) & (li[:, 1] != li[:, 2])]
    if len(idx) == 0:
        return None
    hyp = _circles_from_triples(cand, idx)
    x0, x1, y0, y1 = bounds
    with np.errstate(invalid="ignore"):
        ok = ((hyp[:, 2] >= r_lo) & (hyp[:, 2] <= r_hi)
              & (hyp[:, 0] >= x0) & (hyp[:, 0] <= x1) & (hyp[:, 1] >= y0) & (hyp[:, 1] <= y1))
    hyp = hyp[ok]
    if len(hyp) == 0:
        return None
    px = [np.where(np.isfinite(pts[:, j, 0]), pts[:, j, 0], 1e9) for j in range(k)]  # missing: far away
    py = [np.where(np.isfinite(pts[:, j, 1]), pts[:, j, 1], 1e9) for j in range(k)]
    hx, hy, hr = hyp[:, 0, None], hyp[:, 1, None], hyp[:, 2, None]
    d = np.minimum.reduce([np.abs(np.hypot(px[j] - hx, py[j] - hy) - hr) for j in range(k)])
    cost = np.minimum(d, thr).sum(1)  # truncated L1 (MSAC-like) over lines; ties -> first
    best = hyp[int(np.argmin(cost))]
    rows = np.arange(n)

    def inliers(c: np.ndarray) -> np.ndarray:
        dd = np.stack([np.abs(np.hypot(px[j] - c[0], py[j] - c[1]) - c[2]) for j in range(k)])
        j = np.argmin(dd, axis=0)
        keep = dd[j, rows] < thr
        return pts[rows[keep], j[keep]]

    sel = inliers(best)
    for _ in range(2):  # algebraic refit and inlier update
        if len(sel) < 3:
            return None
        c = _fit_kasa(sel)
        if c is None:
            return None
        new = inliers(c)
        same = len(new) == len(sel) and np.array_equal(new, sel)
        best, sel = c, new
        if same:
            break
    if len(sel) < 3:
        return None
    if cfg.refine_iterations > 0:
        best = _fit_geometric(sel, best, cfg.refine_iterations)
        sel = inliers(best)
    return best, sel


def _arc_span(p: np.ndarray, c: np.ndarray) -> float:
    """Angular span (degrees) of points ``(M, 2)`` around centre ``c``: 360 minus the largest gap."""
    if len(p) < 2:
        return 0.0
    ang = np.sort(np.degrees(np.arctan2(p[:, 1] - c[1], p[:, 0] - c[0])))
    gaps = np.diff(np.append(ang, ang[0] + 360.0))
    return float(360.0 - gaps.max())


def _boundary_support(sm: np.ndarray, c: np.ndarray, ref: float, dark_level: float, cfg: FovConfig) -> float:
    """Fraction of the visible boundary of circle ``c`` (working px) that looks like a rim.

    Samples ``boundary_samples`` points on the circle inside the frame; a point supports the circle when
    the smoothed image ``boundary_offset`` px outside it is dark and ``boundary_offset`` px inside it is
    brighter by half of ``min_contrast``. Returns 0 with fewer than 8 visible points.
    """
    hw, ww = sm.shape
    t = np.linspace(0.0, 2.0 * np.pi, cfg.boundary_samples, endpoint=False)
    ct, st = np.cos(t), np.sin(t)
    o = cfg.boundary_offset
    xo, yo = np.rint(c[0] + (c[2] + o) * ct), np.rint(c[1] + (c[2] + o) * st)
    xi, yi = np.rint(c[0] + (c[2] - o) * ct), np.rint(c[1] + (c[2] - o) * st)
    vis = (xo >= 0) & (xo < ww) & (yo >= 0) & (yo < hw) & (xi >= 0) & (xi < ww) & (yi >= 0) & (yi < hw)
    if vis.sum() < 8:
        return 0.0
    vo = sm[yo[vis].astype(np.intp), xo[vis].astype(np.intp)].astype(np.float32)
    vi = sm[yi[vis].astype(np.intp), xi[vis].astype(np.intp)].astype(np.float32)
    ok = (vo < dark_level) & (vi - vo >= 0.5 * cfg.min_contrast * ref)
    return float(ok.mean())


def _darkness_ok(small: np.ndarray, c: np.ndarray, ref: float, dark_level: float, cfg: FovConfig) -> bool:
    """Whether the frame outside circle ``c`` (working px) is mostly dark and the inside brighter.

    Robust to bright burnt-in overlays in the border: the outside is summarised by its median and its
    fraction of dark pixels.
    """
    sub = small[::2, ::2]
    ys = np.arange(0, small.shape[0], 2, dtype=np.float32) - np.float32(c[1])
    xs = np.arange(0, small.shape[1], 2, dtype=np.float32) - np.float32(c[0])
    d2 = xs[None, :] ** 2 + ys[:, None] ** 2
    band = 2.0
    inside = d2 < np.float32(max(c[2] - band, 0.0) ** 2)
    outside = d2 > np.float32((c[2] + band) ** 2)
    n_out, n_in = int(outside.sum()), int(inside.sum())
    if n_out < max(4, cfg.min_dark_area * sub.size) or n_in < 0.05 * sub.size:
        return False
    vo = sub[outside]
    m_out = float(np.median(vo))
    f_dark = float((vo < dark_level).mean())
    m_in = float(sub[inside].mean())
    return (f_dark >= cfg.min_dark_fraction and m_out <= cfg.max_dark_ratio * m_in
            and (m_in - m_out) >= cfg.min_contrast * ref)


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
    sm = cv2.GaussianBlur(small, (0, 0), cfg.blur_sigma) if cfg.blur_sigma > 0 else small
    pts, ref, dark_level = _edge_points(small, sm, cfg)
    if len(pts) < max(3, cfg.min_inliers):
        return None
    r_lo, r_hi = cfg.radius_range[0] * hw, cfg.radius_range[1] * hw
    m = cfg.center_margin
    bounds = (-m * ww, (1 + m) * ww, -m * hw, (1 + m) * hw)
    fit = _ransac(pts, cfg, r_lo, r_hi, bounds, cfg.inlier_threshold)
    if fit is None:
        return None
    c, inl = fit
    n_in = len(inl)
    if n_in < cfg.min_inliers or n_in < cfg.min_inlier_fraction * len(pts):
        return None
    if _arc_span(inl, c) < cfg.min_arc:
        return None
    if not (r_lo <= c[2] <= r_hi and bounds[0] <= c[0] <= bounds[1] and bounds[2] <= c[1] <= bounds[3]):
        return None
    if not _darkness_ok(small, c, ref, dark_level, cfg):
        return None
    if _boundary_support(sm, c, ref, dark_level, cfg) < cfg.min_boundary_support:
        return None
    return Circle(
        float((c[0] + 0.5) / sx - 0.5),
        float((c[1] + 0.5) / sy - 0.5),
        float(c[2] * 0.5 * (1.0 / sx + 1.0 / sy)),
    )


# ----------------------------------------------------------------------------------------------- video


def _robust_inliers(arr: np.ndarray, z: float) -> np.ndarray:
    """Rows of ``arr`` ``(N, 3)`` ``(cx, cy, r)`` whose robust z-scores are all <= ``z``.

    The scale is 1.4826 x MAD per column, at least 1% of the median radius and 1 px, so that the
    sub-pixel agreement of a static field of view does not turn a few pixels of real motion into outliers.
    """
    med = np.median(arr, axis=0)
    mad = np.median(np.abs(arr - med), axis=0) * 1.4826
    scale = np.maximum(mad, max(1.0, 0.01 * abs(float(med[2]))))
    return (np.abs(arr - med) / scale <= z).all(axis=1)


def _combine(fits: list[Circle | None], z: float, min_rate: float) -> tuple[Circle | None, list[bool]]:
    valid = [k for k, c in enumerate(fits) if c is not None]
    keep = [False] * len(fits)
    if not valid or len(valid) < min_rate * len(fits):
        return None, keep
    arr = np.array([[fits[k].center_x, fits[k].center_y, fits[k].radius] for k in valid], dtype=np.float64)
    ok = _robust_inliers(arr, z)
    for k, o in zip(valid, ok):
        keep[k] = bool(o)
    med = np.median(arr[ok], axis=0)
    return Circle(float(med[0]), float(med[1]), float(med[2])), keep


def combine_fits(fits: list[Circle | None], *, z: float = 3.0, min_rate: float = 0.3) -> Circle | None:
    """One circle from several frames' fits: the component-wise median of the inlier fits.

    Inliers are the fits whose centre x, centre y and radius lie within ``z`` robust standard deviations
    (1.4826 x MAD, at least 1% of the median radius and 1 px) of the median.

    Args:
        fits: per-frame circles (source pixels), ``None`` where a frame has none.
        z: outlier threshold.
        min_rate: least fraction of ``fits`` that must be circles.

    Returns:
        The circle, or ``None`` when fewer than ``min_rate`` of the fits (or none at all) are circles.
    """
    return _combine(list(fits), z, min_rate)[0]


def smooth_fits(fits: list[Circle | None], *, z: float = 3.0, window: int = 5) -> list[Circle | None]:
    """Reject outlier fits, fill gaps from neighbours, and smooth a per-frame series of circles.

    Outliers are fits whose centre x, centre y or radius lies more than ``z`` robust standard deviations
    (1.4826 x MAD, at least 1% of the median radius and 1 px) from the median of all fits. Outliers and
    ``None`` entries are linearly interpolated from the nearest valid fits before and after (held
    constant beyond the ends), then each of ``(cx, cy, r)`` is smoothed by a centred running median of
    ``window`` entries (rounded up to an odd number; the series is extended by its end values).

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
    half = window // 2  # an even window is rounded up to the next odd length
    if half > 0 and n > 1:
        padded = np.concatenate([np.repeat(full[:1], half, 0), full, np.repeat(full[-1:], half, 0)])
        win = np.lib.stride_tricks.sliding_window_view(padded, 2 * half + 1, axis=0)  # (n, 3, w)
        full = np.median(win, axis=2)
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
        idx = evenly_spaced(info.frame_count, int(frames))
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
    n = len(indices)
    fov = VideoFov(None, per_frame, indices, [None] * n, [False] * n, (int(size[0]), int(size[1])))
    fov.circle, keep = _combine(per_frame, cfg.outlier_z, cfg.min_detection_rate)
    if fov.circle is not None:
        fov.inliers = keep
        fov.smoothed = smooth_fits(per_frame, z=cfg.outlier_z, window=cfg.smooth_window)
    return fov
