"""Synthetic laparoscopic frames with a known circular field of view (for tests and benchmarks).

Single still frames with their exact circle, for the field-of-view detection tests and ``benchmarks/fov.py``
(the videos with camera motion are the rest of this package; the two share no code or random draws).

A frame is tissue-like texture (smooth random shading in pink/red/yellow tones, blobs, vessels and
specular highlights) inside a circle, and a black border with a little sensor noise (values 0-15)
outside it. Options add what real recorders burn in: white text and grey/coloured status boxes in the
border, a black status box drawn over the image, a darker exposure, a soft vignette near the rim.

The circle is anti-aliased with pixel centres at integer ``(x, y)``: a pixel is half tissue where its
centre lies exactly on the circle, so :class:`~endomotion.fov.crop.Circle` is the exact ground truth.
"""

from __future__ import annotations

import cv2
import numpy as np

from ...fov.crop import Circle

__all__ = ["render_fov_frame", "random_circle", "CIRCLE_KINDS"]

CIRCLE_KINDS = ("full", "clipped", "all")
"""``full``: whole circle inside the frame; ``clipped``: cut by the top and bottom frame edges;
``all``: larger than the frame, only the four corners are black."""

_TEXTS = ("12:34:56", "OLYMPUS", "ISO 800", "03/05/2024", "PT 0421", "REC")


def random_circle(rng: np.random.Generator, size: tuple[int, int] = (720, 1280), kind: str = "full") -> Circle:
    """A random plausible field of view for a frame of ``size`` ``(H, W)``, in source pixels.

    Args:
        rng: random generator.
        size: frame ``(H, W)``.
        kind: one of :data:`CIRCLE_KINDS`.
    """
    h, w = int(size[0]), int(size[1])
    if kind == "full":
        r = h * rng.uniform(0.40, 0.47)
        cy = h / 2 - 0.5 + rng.uniform(-1, 1) * max(0.0, h / 2 - r - 4) * 0.8
        cx = w / 2 - 0.5 + rng.uniform(-1, 1) * min(0.05 * w, max(0.0, w / 2 - r - 4))
    elif kind == "clipped":
        r = h * rng.uniform(0.55, 0.78)
        cy = h / 2 - 0.5 + rng.uniform(-0.03, 0.03) * h
        cx = w / 2 - 0.5 + rng.uniform(-1, 1) * min(0.03 * w, max(0.0, w / 2 - r - 8))
    elif kind == "all":
        r = float(np.hypot(w / 2, h / 2)) * rng.uniform(0.86, 0.92)
        cy = h / 2 - 0.5 + rng.uniform(-0.01, 0.01) * h
        cx = w / 2 - 0.5 + rng.uniform(-0.01, 0.01) * w
    else:
        raise ValueError(f"unknown circle kind {kind!r}; expected one of {CIRCLE_KINDS}")
    return Circle(float(cx), float(cy), float(r))


def _field(rng: np.random.Generator, shape: tuple[int, int], cell: int, out: tuple[int, int]) -> np.ndarray:
    """Smooth random field in about [-1, 1]: noise on a ``cell``-pixel grid upsampled to ``out`` ``(H, W)``."""
    gh, gw = max(2, shape[0] // cell + 2), max(2, shape[1] // cell + 2)
    f = cv2.resize(rng.standard_normal((gh, gw)).astype(np.float32), (out[1], out[0]), interpolation=cv2.INTER_CUBIC)
    return np.clip(f / 1.5, -1.0, 1.0)


def _texture(rng: np.random.Generator, h: int, w: int) -> np.ndarray:
    """Tissue-like float32 RGB ``(H, W, 3)`` in about [0, 255]."""
    lh, lw = max(8, h // 4), max(8, w // 4)  # most structure is drawn at quarter resolution, then upsampled
    low = (lh, lw)
    t = 0.5 + 0.5 * _field(rng, low, 24, low)  # red (0) .. pink (1)
    shade = 0.78 + 0.22 * _field(rng, low, 12, low) + 0.06 * _field(rng, low, 3, low)
    red = np.array([165, 38, 48], np.float32)
    pink = np.array([228, 130, 135], np.float32)
    img = red + t[..., None] * (pink - red)
    blobs = np.zeros((lh, lw, 3), np.float32)
    weight = np.zeros((lh, lw), np.float32)
    palette = np.array([[225, 195, 120], [150, 30, 40], [235, 160, 160], [120, 25, 35], [210, 175, 150]], np.float32)
    for _ in range(int(rng.integers(6, 14))):
        c = (int(rng.integers(0, lw)), int(rng.integers(0, lh)))
        ax = (int(rng.integers(lw // 20, lw // 6)), int(rng.integers(lh // 20, lh // 5)))
        m = np.zeros((lh, lw), np.uint8)
        cv2.ellipse(m, c, ax, float(rng.uniform(0, 180)), 0, 360, 255, -1)
        m = cv2.GaussianBlur(m, (0, 0), 3).astype(np.float32) / 255.0
        col = palette[int(rng.integers(0, len(palette)))]
        blobs += m[..., None] * col
        weight += m
    a = np.clip(weight, 0, 1)[..., None]
    img = img * (1 - a) + blobs / np.maximum(weight, 1e-6)[..., None] * a
    img *= shade[..., None]
    img = cv2.resize(img, (w, h), interpolation=cv2.INTER_LINEAR)
    # full-resolution detail: vessels, fine grain, specular highlights
    vessels = np.zeros((h, w), np.uint8)
    for _ in range(int(rng.integers(8, 16))):
        n = int(rng.integers(3, 7))
        p0 = rng.uniform([0, 0], [w, h])
        steps = rng.normal(0, 1, (n, 2)) * [w / 10, h / 10]
        pts = np.cumsum(np.vstack([p0, steps]), axis=0).astype(np.int32)
        cv2.polylines(vessels, [pts], False, 255, int(rng.integers(1, 4)), cv2.LINE_AA)
    vessel_rgb = np.array([120, 20, 30], np.float32)
    ys, xs = np.nonzero(vessels)
    v = vessels[ys, xs].astype(np.float32)[:, None] * (0.45 / 255.0)
    img[ys, xs] = img[ys, xs] * (1 - v) + vessel_rgb * v
    img += rng.standard_normal((h, w, 1), dtype=np.float32) * np.float32(4.0)
    spec = np.zeros((h, w), np.uint8)
    for _ in range(int(rng.integers(3, 10))):
        c = (int(rng.integers(0, w)), int(rng.integers(0, h)))
        axes = (int(rng.integers(2, 12)), int(rng.integers(2, 8)))
        cv2.ellipse(spec, c, axes, float(rng.uniform(0, 180)), 0, 360, 255, -1)
    spec = cv2.GaussianBlur(spec, (0, 0), 1.5)
    ys, xs = np.nonzero(spec)
    a = spec[ys, xs].astype(np.float32)[:, None] / 255.0
    img[ys, xs] = img[ys, xs] * (1 - a) + 250.0 * a
    return img


def render_fov_frame(
    rng: np.random.Generator,
    size: tuple[int, int] = (720, 1280),
    circle: Circle | None = None,
    *,
    overlay: bool = False,
    text: bool = False,
    dark: bool = False,
    full: bool = False,
    vignette: bool = True,
) -> np.ndarray:
    """Render one synthetic uint8 RGB frame ``(H, W, 3)``.

    Args:
        rng: random generator (texture, noise).
        size: frame ``(H, W)``.
        circle: field of view in source pixels; ``None`` is a centred circle of radius ``0.46 H``.
        overlay: grey/coloured status boxes in the black border, and a black status box (with white text)
            drawn over the top-left of the image, across the rim.
        text: white burnt-in text in the border (corners and mid-height left/right).
        dark: tissue brightness x 0.3 (the border stays black with noise 0-15; overlays are unaffected).
        full: no field of view: texture fills the frame (``circle`` and ``vignette`` are ignored; overlays
            and text are drawn over the texture).
        vignette: darken the tissue towards the rim (to about 55% at the rim).
    """
    h, w = int(size[0]), int(size[1])
    if h < 16 or w < 16:
        raise ValueError(f"size must be at least 16x16, got {size}")
    if circle is None:
        circle = Circle(w / 2 - 0.5, h / 2 - 0.5, 0.46 * h)
    tissue = _texture(rng, h, w)
    if dark:
        tissue *= 0.3
    if full:
        img = tissue
        outside = np.ones((h, w, 1), bool)  # overlays and text may go anywhere
    else:
        xs = np.arange(w, dtype=np.float64) - circle.center_x
        ys = np.arange(h, dtype=np.float64) - circle.center_y
        d = np.sqrt(xs[None, :] ** 2 + ys[:, None] ** 2).astype(np.float32)
        r = np.float32(circle.radius)
        alpha = np.clip(r - d + np.float32(0.5), 0, 1)
        if vignette:
            u = np.clip((d - np.float32(0.7) * r) / (np.float32(0.3) * r), 0, 1)
            alpha_t = alpha * (1 - np.float32(0.45) * u * u)
        else:
            alpha_t = alpha
        border = rng.integers(0, 16, (h, w), dtype=np.uint8).astype(np.float32) * (1 - alpha)
        img = tissue * alpha_t[..., None] + border[..., None]
        outside = (d > r + 3)[..., None]
    fs = h / 720.0  # font and box sizes scale with the frame
    if overlay:
        for (p0, p1, col) in [
            ((int(10 * fs), h - int(70 * fs)), (int(300 * fs), h - int(12 * fs)), (90, 90, 90)),
            ((w - int(160 * fs), int(12 * fs)), (w - int(20 * fs), int(62 * fs)), (30, 140, 220)),
            ((w - int(50 * fs), h // 2 - int(110 * fs)), (w - int(22 * fs), h // 2 + int(110 * fs)), (40, 180, 60)),
        ]:
            sl = (slice(max(p0[1], 0), p1[1]), slice(max(p0[0], 0), p1[0]))
            img[sl] = np.where(outside[sl], np.array(col, np.float32), img[sl])
        # black status box over the image (drawn on top of everything, across the rim)
        x1, y1 = int(0.30 * w), int(0.07 * h)
        img[:y1, :x1] = rng.integers(0, 8, (y1, x1, 1))
        t = np.zeros((h, w), np.uint8)
        cv2.putText(t, "CAM 1  AUTO", (int(12 * fs), int(0.05 * h)), cv2.FONT_HERSHEY_SIMPLEX, 0.8 * fs, 255,
                    max(1, int(round(2 * fs))), cv2.LINE_AA)
        ys, xs = np.nonzero(t)
        a = t[ys, xs].astype(np.float32)[:, None] / 255.0
        img[ys, xs] = img[ys, xs] * (1 - a) + 255.0 * a
    if text:
        t = np.zeros((h, w), np.uint8)
        spots = [
            (int(20 * fs), int(0.14 * h)), (w - int(230 * fs), int(0.14 * h)),
            (int(20 * fs), h - int(90 * fs)), (w - int(230 * fs), h - int(25 * fs)),
            (int(15 * fs), h // 2), (w - int(200 * fs), h // 2 + int(40 * fs)),
        ]
        for (x, y) in spots:
            s = _TEXTS[int(rng.integers(0, len(_TEXTS)))]
            cv2.putText(t, s, (x, y), cv2.FONT_HERSHEY_SIMPLEX, 0.9 * fs, 255, max(1, int(round(2 * fs))), cv2.LINE_AA)
        t[~outside[..., 0]] = 0
        ys, xs = np.nonzero(t)
        a = t[ys, xs].astype(np.float32)[:, None] / 255.0
        img[ys, xs] = img[ys, xs] * (1 - a) + 255.0 * a
    return np.clip(img, 0, 255).astype(np.uint8)
