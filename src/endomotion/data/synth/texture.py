"""The world plane's texture: procedural tissue, or a mosaic of given images, videos or ``.npy`` crops.

:func:`_make_world` is the entry point (``(H, W, 3)`` uint8 RGB of the world size, drawn from the texture
stream); :func:`_procedural_world` builds organs, creases, vessels and specular spots from value noise,
:func:`_mosaic_world` tiles loaded images with random scale, flip and rotation and feathered blending.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path

import cv2
import numpy as np

from ...errors import ConfigError, VideoError
from ...fov.crop import Circle, crop_box_for_circle
from ...io.frames import evenly_spaced
from ...io.textures import read_image, read_npy
from ...io.video import VIDEO_SUFFIXES, iter_frames, probe
from .config import SynthConfig


def _noise(rng: np.random.Generator, shape: tuple[int, int], cell: float) -> np.ndarray:
    """Smooth value noise (zero mean, ~unit std) with features of about ``cell`` px."""
    h, w = shape
    cell = max(1.5, float(cell))
    gh, gw = int(math.ceil(h / cell)) + 2, int(math.ceil(w / cell)) + 2
    g = rng.standard_normal((gh, gw)).astype(np.float32)
    big = cv2.resize(g, (int(round(gw * cell)), int(round(gh * cell))), interpolation=cv2.INTER_CUBIC)
    oy = int(rng.integers(0, max(1, big.shape[0] - h + 1)))
    ox = int(rng.integers(0, max(1, big.shape[1] - w + 1)))
    return big[oy : oy + h, ox : ox + w]


def _fbm(rng: np.random.Generator, shape: tuple[int, int], cells: Sequence[float], gain: float = 0.55) -> np.ndarray:
    acc = np.zeros(shape, dtype=np.float32)
    amp = 1.0
    for c in cells:
        acc += amp * _noise(rng, shape, c)
        amp *= gain
    acc -= acc.mean()
    acc /= acc.std() + 1e-6
    return acc


def _smoothstep(e0: float, e1: float, x: np.ndarray) -> np.ndarray:
    t = np.clip((x - e0) / (e1 - e0), 0.0, 1.0)
    return t * t * (3.0 - 2.0 * t)


def _procedural_world(shape: tuple[int, int], rng: np.random.Generator, u: float) -> np.ndarray:
    """Tissue-like RGB uint8 texture: organs (dark liver red, pink tissue, pale fat), creases, vessels, specular spots.

    The organ layout and shading are computed at half resolution for large worlds (they are smooth); fine
    granularity, vessels and specular spots are drawn at full resolution.
    """
    h, w = shape
    gs = 0.5 if u > 0.6 else 1.0  # generation scale of the smooth part
    hg, wg = int(round(h * gs)), int(round(w * gs))
    ug = u * gs
    big = 1280 * ug
    jit = lambda c, s=0.05: np.clip(np.asarray(c) * (1 + rng.normal(0, s, 3)), 0, 1).astype(np.float32)
    tissue = jit((0.55, 0.22, 0.23))
    liver = jit((0.42, 0.12, 0.13))
    conn = jit((0.84, 0.64, 0.66))
    fat = jit((0.92, 0.82, 0.56))

    sh = (hg, wg)
    f_liver = _fbm(rng, sh, [0.6 * big, 0.3 * big, 0.12 * big], gain=0.4)
    f_fat = _fbm(rng, sh, [0.5 * big, 0.22 * big, 0.1 * big], gain=0.4)
    f_conn = _fbm(rng, sh, [0.35 * big, 0.15 * big], gain=0.4)
    m_liver = _smoothstep(-0.1, 0.1, f_liver)
    m_fat = _smoothstep(0.45, 0.7, f_fat) * (1.0 - 0.7 * m_liver)
    m_conn = _smoothstep(0.7, 1.2, f_conn) * (1.0 - m_liver) * (1.0 - m_fat)

    col = np.empty((hg, wg, 3), dtype=np.float32)
    col[:] = tissue
    col += (liver - tissue)[None, None, :] * m_liver[..., None]
    col += (conn - col) * (0.8 * m_conn)[..., None]
    col += (fat - col) * m_fat[..., None]

    # organs bulge: light from the camera and a little from the top left, dark creases where surfaces meet
    height = 1.0 * m_liver + 0.8 * m_fat + 0.4 * m_conn
    hb = cv2.GaussianBlur(height, (0, 0), 30 * ug)
    gx = cv2.Sobel(hb, cv2.CV_32F, 1, 0, ksize=3)
    gy = cv2.Sobel(hb, cv2.CV_32F, 0, 1, ksize=3)
    shade = 1.0 - (gx * 0.6 + gy * 0.8) * (30.0 * ug)
    crease = np.clip(cv2.GaussianBlur(height, (0, 0), 10 * ug) - height, 0.0, 1.0)
    shade *= 1.0 - 1.6 * crease
    shade *= 1.0 + 0.12 * _fbm(rng, sh, [0.4 * big, 0.2 * big])  # uneven illumination / tissue thickness
    shade *= 1.0 + 0.05 * _fbm(rng, sh, [40 * ug, 20 * ug])  # mottling
    lob = _noise(rng, sh, 16 * ug)
    shade *= 1.0 + 0.07 * lob * m_fat  # fat lobules
    shade = np.clip(shade, 0.35, 1.4)[..., None]
    col *= shade ** np.array([1.0, 1.5, 1.4], dtype=np.float32)  # shadows turn redder, not grey

    # vessels: branching random walks, more visible on fat and connective tissue
    vmask = np.zeros(sh, dtype=np.uint8)
    n_vessels = int(round(140 * (hg * wg) / (9 * 720 * 1280 * ug * ug)))
    for _ in range(max(4, n_vessels)):
        _draw_vessel(vmask, rng, ug, rng.uniform([0, 0], [wg, hg]), rng.uniform(0, 2 * math.pi),
                     rng.uniform(0.08, 0.35) * big, rng.uniform(1.0, 2.6), depth=0)
    vm = cv2.GaussianBlur(vmask, (0, 0), 0.6 * ug + 0.3).astype(np.float32) / 255.0
    vis = (0.2 + 0.4 * np.maximum(m_fat, m_conn)) * vm
    vcol = jit((0.42, 0.08, 0.20), 0.08)
    col += (vcol - col) * vis[..., None]

    img = (np.clip(col, 0, 1) * 255.0 + 0.5).astype(np.uint8)
    del col, vm, vis, vmask, shade, height, hb, gx, gy, crease, lob, f_liver, f_fat, f_conn, m_liver, m_fat, m_conn
    if gs != 1.0:
        img = cv2.resize(img, (w, h), interpolation=cv2.INTER_CUBIC)

    # full-resolution granularity (multiplicative, around 1)
    fine = _fbm(rng, shape, [8 * u, 4 * u, 2 * u], gain=0.7)
    fine = np.clip(128.0 * (1.0 + 0.04 * fine), 0, 255).astype(np.uint8)
    img = cv2.multiply(img, cv2.merge([fine, fine, fine]), scale=1.0 / 128.0)
    del fine

    # specular spots in clusters (wet surface), screen-blended
    smask = np.zeros(shape, dtype=np.uint8)
    n_clusters = int(round(30 * (h * w) / (9 * 720 * 1280 * u * u)))
    for _ in range(max(3, n_clusters)):
        cc = rng.uniform([0, 0], [w, h])
        spread = rng.uniform(8, 40) * u
        big_spot = rng.random() < 0.3
        for _ in range(int(rng.integers(3, 16))):
            p = cc + rng.normal(0, spread, 2)
            ax = max(1, int(round(rng.uniform(0.8, 4.0) * u
                                  * (rng.uniform(2, 5) if big_spot and rng.random() < 0.3 else 1))))
            ay = max(1, int(round(ax * rng.uniform(0.4, 1.0))))
            cv2.ellipse(smask, (int(p[0]), int(p[1])), (ax, ay), float(rng.uniform(0, 180)), 0, 360, 255, -1,
                        cv2.LINE_AA)
    spec = cv2.GaussianBlur(smask, (0, 0), 0.6 * u + 0.3)
    halo = cv2.GaussianBlur(smask, (0, 0), 7 * u)
    spec = cv2.addWeighted(spec, 1.0, halo, 0.5, 0.0)
    spec3 = cv2.merge([spec, spec, spec])
    img = cv2.add(img, cv2.multiply(cv2.subtract(np.full_like(img, 255), img), spec3, scale=0.95 / 255.0))
    return img


def _draw_vessel(mask: np.ndarray, rng: np.random.Generator, u: float, p: np.ndarray, ang: float, length: float,
                 width: float, depth: int) -> None:
    seg = 6.0 * u
    steps = max(2, int(length / seg))
    pts = [p.copy()]
    dang = 0.0
    for _ in range(steps):
        dang = 0.5 * dang + rng.normal(0, 0.08)
        ang += dang
        p = p + seg * np.array([math.cos(ang), math.sin(ang)])
        pts.append(p.copy())
        if depth < 2 and rng.random() < 0.04:
            _draw_vessel(mask, rng, u, p.copy(), ang + rng.choice([-1, 1]) * rng.uniform(0.5, 1.2),
                         length * rng.uniform(0.2, 0.5), width * 0.6, depth + 1)
    arr = (np.array(pts) * 16).astype(np.int32).reshape(-1, 1, 2)
    th = max(1, int(round(width * u)))
    cv2.polylines(mask, [arr], False, 255, th, cv2.LINE_AA, shift=4)


def _load_texture_images(paths: Sequence[str]) -> list[np.ndarray]:
    """uint8 RGB images from images, videos (up to 12 frames each) and .npy arrays ((N,)H,W,3), the files read by
    :mod:`endomotion.io.textures` (as the estimator's training textures are); a video here is any of
    :data:`endomotion.io.video.VIDEO_SUFFIXES`, any other suffix an image."""
    out: list[np.ndarray] = []
    for p in paths:
        path = Path(p)
        if not path.exists():
            raise ConfigError(f"synth texture {path}: no such file")
        suf = path.suffix.lower()
        if suf == ".npy":
            arr = read_npy(path, uint8=False, what="synth texture", error=ConfigError)
            out.extend(np.ascontiguousarray(_to_uint8(a)) for a in arr)
        elif suf in VIDEO_SUFFIXES:
            try:
                count = probe(path).frame_count
                want = set(evenly_spaced(max(1, count), 12).tolist())
                for i, fr in enumerate(iter_frames(path, stop=max(want) + 1)):
                    if i in want:
                        out.append(_inner_region(fr))
            except VideoError as e:
                raise ConfigError(f"synth texture: {e}") from None
        else:
            out.append(_inner_region(read_image(path, what="synth texture", error=ConfigError)))
    out = [a for a in out if a.shape[0] >= 16 and a.shape[1] >= 16]
    if not out:
        raise ConfigError("synth texture: no usable image in " + ", ".join(map(str, paths)))
    return out


def _to_uint8(a: np.ndarray) -> np.ndarray:
    a = np.asarray(a)
    if a.dtype == np.uint8:
        return a
    a = a.astype(np.float32)
    if a.max() <= 1.0 + 1e-6:
        a = a * 255.0
    return np.clip(a, 0, 255).astype(np.uint8)


def _inner_region(img: np.ndarray) -> np.ndarray:
    """Drop a dark circular-field-of-view border: the largest 4:3 box inside the bright region's circle."""
    h, w = img.shape[:2]
    k = max(2, min(h, w) // 20)
    corners = [img[:k, :k], img[:k, -k:], img[-k:, :k], img[-k:, -k:]]
    if np.mean([c.mean() for c in corners]) > 25:
        return img
    bright = img.max(axis=2) > 30
    ys, xs = np.nonzero(bright)
    if len(xs) < 0.1 * h * w:
        return img
    r = math.sqrt(len(xs) / math.pi)  # under-estimates a clipped circle: conservative
    try:
        b = crop_box_for_circle(Circle(float(xs.mean()), float(ys.mean()), r), (h, w), margin=0.05)
    except ValueError:
        return img
    return np.ascontiguousarray(img[b.y0 : b.y0 + b.h, b.x0 : b.x0 + b.w])


def _mosaic_world(images: list[np.ndarray], shape: tuple[int, int], rng: np.random.Generator,
                  frame_w: int) -> np.ndarray:
    """Tile images (random scale, flip, rotation) with feathered blending over a world of ``shape``."""
    h, w = shape
    acc = np.zeros((h, w, 3), dtype=np.float32)
    wsum = np.zeros((h, w), dtype=np.float32)
    tile = 0.6 * frame_w
    spacing = 0.5 * tile
    ny, nx = int(math.ceil(h / spacing)) + 1, int(math.ceil(w / spacing)) + 1
    order = [(iy, ix) for iy in range(ny) for ix in range(nx)]
    rng.shuffle(order)
    for iy, ix in order:
        src = images[int(rng.integers(len(images)))]
        if rng.random() < 0.5:
            src = src[:, ::-1]
        if rng.random() < 0.5:
            src = src[::-1]
        sh, sw = src.shape[:2]
        scale = tile * rng.uniform(0.85, 1.25) / sw
        ang = rng.uniform(-180, 180)
        cx = ix * spacing + rng.uniform(-0.2, 0.2) * spacing
        cy = iy * spacing + rng.uniform(-0.2, 0.2) * spacing
        half = 0.5 * math.hypot(sw, sh) * scale
        x0, y0 = int(max(0, cx - half)), int(max(0, cy - half))
        x1, y1 = int(min(w, cx + half + 1)), int(min(h, cy + half + 1))
        if x1 <= x0 or y1 <= y0:
            continue
        M = cv2.getRotationMatrix2D(((sw - 1) / 2.0, (sh - 1) / 2.0), ang, scale)
        M[0, 2] += cx - x0 - (sw - 1) / 2.0
        M[1, 2] += cy - y0 - (sh - 1) / 2.0
        fy = np.minimum(np.arange(sh), np.arange(sh)[::-1]) / (0.25 * sh)
        fx = np.minimum(np.arange(sw), np.arange(sw)[::-1]) / (0.25 * sw)
        feather = (_smoothstep(0, 1, fy)[:, None] * _smoothstep(0, 1, fx)[None, :]).astype(np.float32)
        dsize = (x1 - x0, y1 - y0)
        warped = cv2.warpAffine(np.ascontiguousarray(src), M, dsize, flags=cv2.INTER_LINEAR, borderValue=0)
        wt = cv2.warpAffine(feather, M, dsize, flags=cv2.INTER_LINEAR, borderValue=0)
        wt *= rng.uniform(0.7, 1.3)
        acc[y0:y1, x0:x1] += warped.astype(np.float32) * wt[..., None]
        wsum[y0:y1, x0:x1] += wt
    mean = np.mean([im.reshape(-1, 3).mean(axis=0) for im in images], axis=0).astype(np.float32)
    out = acc + mean[None, None, :] * 1e-3
    out /= (wsum + 1e-3)[..., None]
    return np.clip(out + 0.5, 0, 255).astype(np.uint8)


def _make_world(config: SynthConfig, world_size: tuple[int, int], rng: np.random.Generator) -> np.ndarray:
    u = config.size[1] / 1280.0
    if config.texture:
        return _mosaic_world(_load_texture_images(config.texture), world_size, rng, config.size[1])
    return _procedural_world(world_size, rng, u)
