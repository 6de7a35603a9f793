"""Rendering of a simulated trajectory into frames: the world through the camera, then object motion and optics.

:class:`_Renderer` renders frame ``i`` (uint8 RGB ``(H, W, 3)``) of a :class:`~.policy.Trajectory` from its
parts, each holding what it drew from the rendering stream at construction (in this order):
:class:`_Deformation` (breathing-like tissue motion), :class:`_Optics` (blur, vignetting in a circular field of
view, black border, flicker, noise), one :class:`_ToolPainter` per instrument (its look, and how to draw it)
and :class:`_Overlay` (burnt-in timestamp and grey box in the border). The world texture comes from
:mod:`.texture` (the texture stream). With ``config.flap > 0`` a :class:`_Flap` (a piece of tissue sliding and
turning over the background) draws from its own stream (``config._flap_stream``), so it changes nothing else.
With ``config.policy.cue > 0`` a :class:`_Cue` (a green ring around the followed tip while the camera
assistant's reaction clock runs, ``Trajectory.cue_on``) is painted over the tools; it draws nothing at random.
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from ...fov.crop import Circle
from .camera import _apply
from .config import SynthConfig, _flap_stream, _streams
from .policy import Trajectory
from .texture import _make_world

DEFORMATION_GRID = 16  # px between the image points the tissue deformation is evaluated at (then interpolated)
DEFORMATION_SHARES = (0.6, 0.3, 0.1)  # amplitude shares of the three waves: breathing, slow drift, heartbeat
NOISE_BANK = 6  # pre-drawn noise images, one picked at random per frame
JAW_OPENING_DEG = 22.0  # each jaw blade opens by up to this much
FLAP_VERTICES = 96  # vertices of the flap's outline
FLAP_EDGE_PX = 1.5  # softness (gaussian sigma) of the flap's edge, px at 1280 width
FLAP_SHADOW_PX = 5.0  # width of the flap's soft shadow on the background, px at 1280 width
FLAP_SHADOW = 0.45  # darkening at the flap's edge by its shadow
CUE_RADIUS = 0.03  # radius of the anticipation cue's ring (to the middle of its line), in frame widths
CUE_WIDTH = 0.006  # line width of the ring, in frame widths (at least 2 px)
CUE_COLOR = (40, 230, 70)  # RGB: a green no tissue, fat or instrument has


class _Deformation:
    """Three standing waves in world coordinates (tissue motion, not camera motion), evaluated on a coarse grid
    of image points and interpolated to the frame."""

    def __init__(self, config: SynthConfig, rng: np.random.Generator):
        h, w = config.size
        self.size, self.fps = (h, w), config.fps
        g = DEFORMATION_GRID
        hc, wc = max(2, int(math.ceil(h / g))), max(2, int(math.ceil(w / g)))
        cx = (np.arange(wc) + 0.5) * w / wc - 0.5
        cy = (np.arange(hc) + 0.5) * h / hc - 0.5
        CX, CY = np.meshgrid(cx, cy)
        self.coarse = np.stack([CX, CY], axis=-1).astype(np.float64)  # (hc, wc, 2) image points
        amp_total = config.deformation_px * (w / 1280.0)
        self.d_amp = amp_total * np.array(DEFORMATION_SHARES)
        self.d_f = np.array([rng.uniform(0.2, 0.3), rng.uniform(0.05, 0.12), rng.uniform(1.0, 1.4)])  # Hz
        self.d_ph = rng.uniform(0, 2 * math.pi, 3)
        lam = rng.uniform(0.5, 1.2, 3) * w  # wavelengths, px
        kang = rng.uniform(0, 2 * math.pi, 3)
        self.d_k = np.stack([np.cos(kang), np.sin(kang)], axis=1) * (2 * math.pi / lam)[:, None]
        self.d_psi = rng.uniform(0, 2 * math.pi, 3)
        pang = rng.uniform(0, 2 * math.pi, 3)
        self.d_e = np.stack([np.cos(pang), np.sin(pang)], axis=1)  # (3, 2) displacement directions

    def displacement(self, T: np.ndarray, i: int) -> np.ndarray:
        """float32 ``(H, W, 2)`` displacement in px of the world sampled at each pixel of frame ``i``."""
        wpts = _apply(T, self.coarse)  # (hc, wc, 2) world points
        ts = i / self.fps
        disp = np.zeros(wpts.shape, dtype=np.float64)
        for k in range(3):
            amp = self.d_amp[k] * math.sin(2 * math.pi * self.d_f[k] * ts + self.d_ph[k])
            wave = np.cos(wpts @ self.d_k[k] + self.d_psi[k]) * amp
            disp += wave[..., None] * self.d_e[k]
        return cv2.resize(disp.astype(np.float32), (self.size[1], self.size[0]), interpolation=cv2.INTER_LINEAR)


class _Optics:
    """Blur, the circular field of view (anti-aliased) with vignetting, the black border's level, brightness
    flicker and sensor noise. :meth:`apply` draws which pre-drawn noise image a frame gets."""

    def __init__(self, config: SynthConfig, circle: Circle, X: np.ndarray, Y: np.ndarray, rng: np.random.Generator):
        h, w = config.size
        self.cfg, self.rng = config, rng
        self.u = w / 1280.0
        c = circle
        rr = np.sqrt((X - c.center_x) ** 2 + (Y - c.center_y) ** 2)
        edge = np.clip((c.radius - rr) / max(1.0, 1.5 * self.u) + 0.5, 0.0, 1.0)
        vig = 1.0 - config.vignette * np.clip(rr / c.radius, 0, 1) ** 2.5
        self.mask = np.repeat((edge * vig * 255.0 + 0.5).astype(np.uint8)[..., None], 3, axis=2)
        outside = (1.0 - edge)
        black = (3.0 + rng.uniform(0, 3.0, (h, w))) * outside
        self.black = np.repeat(black.astype(np.uint8)[..., None], 3, axis=2)
        self.noise_bank: list[tuple[np.ndarray, np.ndarray]] = []  # (positive part, negative part) uint8
        if config.noise > 0:
            for _ in range(NOISE_BANK):
                nz = rng.standard_normal((h, w, 3), dtype=np.float32) * config.noise
                self.noise_bank.append((np.clip(nz, 0, 255).astype(np.uint8), np.clip(-nz, 0, 255).astype(np.uint8)))
        self.fl_f = rng.uniform(0.3, 2.5, 2)  # flicker frequencies, Hz
        self.fl_ph = rng.uniform(0, 2 * math.pi, 2)

    def apply(self, img: np.ndarray, i: int) -> np.ndarray:
        """Frame ``i`` ``(H, W, 3)`` uint8 through the optics (a new array)."""
        cfg = self.cfg
        sigma = cfg.blur * self.u
        if sigma >= 0.3:
            img = cv2.GaussianBlur(img, (0, 0), sigma)
        gain = 1.0
        if cfg.flicker > 0:
            ts = i / cfg.fps
            gain += cfg.flicker * (0.6 * math.sin(2 * math.pi * self.fl_f[0] * ts + self.fl_ph[0])
                                   + 0.4 * math.sin(2 * math.pi * self.fl_f[1] * ts + self.fl_ph[1]))
        img = cv2.multiply(img, self.mask, scale=gain / 255.0)
        img = cv2.add(img, self.black)
        if self.noise_bank:
            pos, neg = self.noise_bank[int(self.rng.integers(len(self.noise_bank)))]
            img = cv2.add(img, pos)
            img = cv2.subtract(img, neg)
        return img


class _ToolPainter:
    """One instrument's look (metallic or black insulated shaft, jaws, specular stripe) and its drawing: a shaft
    widening towards the trocar, a joint ring and two jaws, anti-aliased, projected with ``inv(T)``."""

    def __init__(self, config: SynthConfig, width: float, rng: np.random.Generator):
        self.size = config.size
        self.width = width  # shaft width at the tip, world px
        self.dark = rng.random() < config.tool_motion.dark_shaft_prob
        metal = np.clip(np.array([0.62, 0.64, 0.67]) * (1 + rng.normal(0, 0.05, 3)), 0, 1)
        self.shaft = np.array([0.10, 0.10, 0.11]) if self.dark else metal  # RGB in [0, 1]
        self.jaws = metal * 0.9 if self.dark else np.array([0.17, 0.17, 0.18])
        self.stripe = rng.uniform(-0.45, -0.2)  # specular stripe position across the shaft, in [-1, 1]

    @staticmethod
    def _poly(img: np.ndarray, Tinv: np.ndarray, pts_world: np.ndarray, color: np.ndarray) -> None:
        p = _apply(Tinv, pts_world)
        if not np.all(np.isfinite(p)) or np.abs(p).max() > 1e6:
            return
        col = tuple(float(v) for v in np.clip(color * 255.0, 0, 255))
        cv2.fillConvexPoly(img, (p * 16.0).round().astype(np.int32), col, cv2.LINE_AA, shift=4)

    def draw(self, img: np.ndarray, Tinv: np.ndarray, entry: np.ndarray, tip: np.ndarray, jaw: float) -> None:
        """Draw into ``img`` (in place) the tool from trocar ``entry`` to ``tip`` (world px), jaws open by ``jaw``."""
        wd = self.width
        d = tip - entry
        d = d / (np.linalg.norm(d) + 1e-9)
        nrm = np.array([-d[1], d[0]])
        L_jaw = 1.2 * wd
        J = tip - d * L_jaw
        far = J - d * min(np.linalg.norm(J - entry), 2.5 * math.hypot(*self.size))  # long enough to leave the view
        w_far = 1.5 * wd
        poly = self._poly
        shaft = self.shaft
        # shaft: base quad, then strips with a cylindrical shading profile and a specular stripe
        poly(img, Tinv, np.array([J + nrm * wd / 2, far + nrm * w_far / 2, far - nrm * w_far / 2, J - nrm * wd / 2]),
             shaft * 0.5)
        n_strips = 10
        edges = np.linspace(-1.0, 1.0, n_strips + 1)
        for a, b in zip(edges[:-1], edges[1:]):
            s = 0.5 * (a + b)
            lum = 0.35 + 0.65 * math.sqrt(max(0.0, 1 - s * s))
            spec = (0.9 if not self.dark else 0.5) * math.exp(-((s - self.stripe) / 0.13) ** 2)
            color = np.clip(shaft * lum + spec, 0, 1)
            poly(img, Tinv, np.array([J + nrm * wd / 2 * a, far + nrm * w_far / 2 * a, far + nrm * w_far / 2 * b,
                                      J + nrm * wd / 2 * b]), color)
        # joint ring
        ring = J - d * 0.3 * wd
        ring_quad = np.array([J + nrm * wd * 0.5, ring + nrm * wd * 0.5, ring - nrm * wd * 0.5, J - nrm * wd * 0.5])
        poly(img, Tinv, ring_quad, np.clip(self.jaws * 0.7 + 0.25, 0, 1))
        # jaws: two blunt tapered blades hinged at J
        alpha = math.radians(JAW_OPENING_DEG) * jaw
        for sgn in (-1.0, 1.0):
            ca, sa = math.cos(sgn * alpha), math.sin(sgn * alpha)
            dj = np.array([ca * d[0] - sa * d[1], sa * d[0] + ca * d[1]])
            mj = np.array([-dj[1], dj[0]]) * sgn  # points away from the other blade
            base = J + nrm * sgn * wd * 0.22
            tipc = base + dj * L_jaw
            blade = np.array([base + mj * wd * 0.26, tipc + mj * wd * 0.16, tipc + dj * wd * 0.1 - mj * wd * 0.02,
                              tipc - mj * wd * 0.2, base - mj * wd * 0.24])
            poly(img, Tinv, blade, self.jaws)
            hl = np.array([base + mj * wd * 0.2, tipc + mj * wd * 0.12, tipc + mj * wd * 0.05, base + mj * wd * 0.1])
            poly(img, Tinv, hl, np.clip(self.jaws * 1.5 + 0.15, 0, 1))


class _Flap:
    """One piece of tissue (a smooth blob of the world texture, taken from elsewhere in the world) lying over
    the background near the first crop centre and moving by itself: a translation (two sinusoids per axis,
    peak ``flap_px``) and a rotation about its centre (peak ``flap_deg``), in world coordinates, so it also
    moves with the camera. It occludes the background and casts a thin soft shadow around its edge.

    ``motion(i)`` is the 2x3 affine mapping flap rest coordinates (world) to world coordinates at frame ``i``.
    """

    def __init__(self, config: SynthConfig, traj: Trajectory, rng: np.random.Generator):
        self.fps = config.fps
        u = config.size[1] / 1280.0
        box = traj.crop_box
        area = float(config.flap) * box.w * box.h  # world px = image px at the start (zoom 1)
        # outline: a star-shaped blob, r(phi) = 1 + low harmonics, stretched and turned
        phi = np.linspace(0, 2 * math.pi, FLAP_VERTICES, endpoint=False)
        r = np.ones_like(phi)
        for k in (2, 3, 4, 5):
            r += rng.uniform(0.0, 0.22 / k) * np.cos(k * phi + rng.uniform(0, 2 * math.pi))
        aspect = rng.uniform(1.0, 1.6)
        ang = rng.uniform(0, math.pi)
        pts = np.stack([r * np.cos(phi) * math.sqrt(aspect), r * np.sin(phi) / math.sqrt(aspect)], axis=1)
        pts = pts @ np.array([[math.cos(ang), math.sin(ang)], [-math.sin(ang), math.cos(ang)]])
        a0 = 0.5 * abs(np.sum(pts[:, 0] * np.roll(pts[:, 1], -1) - np.roll(pts[:, 0], -1) * pts[:, 1]))
        pts *= math.sqrt(area / a0)
        c0 = np.array([box.x0 + (box.w - 1) / 2.0, box.y0 + (box.h - 1) / 2.0])
        self.center = _apply(traj.camera[0], c0) + rng.uniform(-0.08, 0.08, 2) * box.w
        # where its texture comes from: elsewhere in the world, inside it
        wh, ww = traj.world_size
        ext = np.abs(pts).max(axis=0)
        src_ang = rng.uniform(0, 2 * math.pi)
        src = self.center + rng.uniform(0.8, 1.2) * 2 * ext.max() * np.array([math.cos(src_ang), math.sin(src_ang)])
        lo, hi = ext + 2, np.array([ww, wh]) - 1 - ext - 2
        self.source = np.clip(src, lo, np.maximum(lo, hi)) - self.center  # texture offset from rest position
        self.gain = rng.uniform(0.92, 1.08)  # the flap is a little lighter or darker than its source
        # motion: per axis two sinusoids; rotation one
        f_lo, f_hi = config.flap_hz
        self.f = rng.uniform(f_lo, f_hi, (2, 2))  # (axis, component) Hz
        self.ph = rng.uniform(0, 2 * math.pi, (2, 2))
        self.amp = config.flap_px * u * np.array([0.65, 0.35])  # shares of the two components
        self.rot_f = rng.uniform(f_lo, f_hi)
        self.rot_ph = rng.uniform(0, 2 * math.pi)
        self.rot_amp = math.radians(config.flap_deg)
        # alpha (soft edge) and shadow in rest coordinates, on a patch around the centre
        edge, shw = FLAP_EDGE_PX * u, FLAP_SHADOW_PX * u
        m = int(math.ceil(3 * edge + 3 * shw + 4))
        self.origin = self.center - ext - m  # world point of patch pixel (0, 0)
        pw, ph = (np.ceil(2 * ext + 2 * m) + 1).astype(int)
        poly = ((pts + self.center - self.origin) * 16).round().astype(np.int32)
        hard = np.zeros((ph, pw), np.uint8)
        cv2.fillPoly(hard, [poly], 255, cv2.LINE_AA, shift=4)
        hard = hard.astype(np.float32) / 255.0
        self.alpha = cv2.GaussianBlur(hard, (0, 0), max(0.3, edge))
        dil = cv2.dilate(hard, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * int(shw) + 1,) * 2))
        self.shadow = cv2.GaussianBlur(dil, (0, 0), max(0.5, shw / 2)) * FLAP_SHADOW
        self.patch = np.array([[0, 0], [pw - 1, 0], [pw - 1, ph - 1], [0, ph - 1]], np.float64) + self.origin

    def motion(self, i: int) -> np.ndarray:
        """2x3 affine: flap rest coordinates (world) -> world at frame ``i``."""
        ts = i / self.fps
        d = (self.amp[None, :] * np.sin(2 * math.pi * self.f * ts + self.ph)).sum(axis=1)
        th = self.rot_amp * math.sin(2 * math.pi * self.rot_f * ts + self.rot_ph)
        c, s = math.cos(th), math.sin(th)
        R = np.array([[c, -s], [s, c]])
        return np.concatenate([R, (self.center + d - R @ self.center)[:, None]], axis=1)

    def draw(self, img: np.ndarray, world: np.ndarray, T: np.ndarray, mx: np.ndarray, my: np.ndarray, i: int) -> None:
        """Draw the flap of frame ``i`` into ``img`` (in place); ``mx, my`` are the world points of the pixels."""
        h, w = img.shape[:2]
        M = self.motion(i)
        corners = _apply(np.linalg.inv(T), self.patch @ M[:, :2].T + M[:, 2])
        if not np.all(np.isfinite(corners)):
            return
        x0, y0 = np.floor(corners.min(axis=0)).astype(int) - 8
        x1, y1 = np.ceil(corners.max(axis=0)).astype(int) + 9
        x0, y0, x1, y1 = max(x0, 0), max(y0, 0), min(x1, w), min(y1, h)
        if x0 >= x1 or y0 >= y1:
            return
        Ri = M[:, :2].T  # inverse rotation
        ti = -Ri @ M[:, 2]
        r00, r01, r10, r11 = (np.float32(v) for v in Ri.ravel())
        wx, wy = mx[y0:y1, x0:x1], my[y0:y1, x0:x1]
        qx = r00 * wx + r01 * wy + np.float32(ti[0])  # rest coordinates of the pixels (float32)
        qy = r10 * wx + r11 * wy + np.float32(ti[1])
        px, py = qx - np.float32(self.origin[0]), qy - np.float32(self.origin[1])
        a = cv2.remap(self.alpha, px, py, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=0)
        sh = cv2.remap(self.shadow, px, py, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=0)
        if not a.any() and not sh.any():
            return
        tex = cv2.remap(world, qx + np.float32(self.source[0]), qy + np.float32(self.source[1]), cv2.INTER_LINEAR,
                        borderMode=cv2.BORDER_REFLECT_101).astype(np.float32) * np.float32(self.gain)
        bg = img[y0:y1, x0:x1].astype(np.float32) * (np.float32(1.0) - sh * (np.float32(1.0) - a))[..., None]
        out = bg + a[..., None] * (tex - bg)
        img[y0:y1, x0:x1] = np.clip(out + 0.5, 0, 255).astype(np.uint8)


class _Cue:
    """The anticipation cue: while the reaction clock runs (``traj.cue_on[i]``), a ring of radius
    :data:`CUE_RADIUS` frame widths around the followed point (the active tip; the invisible target of a tool-free
    video) in :data:`CUE_COLOR`, anti-aliased, blended over the frame with opacity ``strength`` (1 = opaque).
    Drawn in frame pixels (its size does not change with the zoom) before the optics, so it is blurred, vignetted
    and noisy like the rest of the image. Only the ring's bounding square (plus a pixel) is touched."""

    def __init__(self, config: SynthConfig, traj: Trajectory):
        w = config.size[1]
        self.strength = float(config.policy.cue)
        self.radius = CUE_RADIUS * w
        self.width = max(2, int(round(CUE_WIDTH * w)))  # px (OpenCV draws whole-pixel line widths)
        self.half = int(math.ceil(self.radius + self.width)) + 2  # half side of the square it may touch
        self.color = np.array(CUE_COLOR, dtype=np.float32)
        self.on, self.where = traj.cue_on, traj.focus

    def draw(self, img: np.ndarray, i: int) -> None:
        """Draw frame ``i``'s cue into ``img`` (in place); nothing while the reaction clock is off."""
        if not self.on[i]:
            return
        h, w = img.shape[:2]
        cx, cy = (float(v) for v in self.where[i])
        if not (math.isfinite(cx) and math.isfinite(cy)):
            return
        x0, y0 = max(int(math.floor(cx)) - self.half, 0), max(int(math.floor(cy)) - self.half, 0)
        x1, y1 = min(int(math.floor(cx)) + self.half + 2, w), min(int(math.floor(cy)) + self.half + 2, h)
        if x0 >= x1 or y0 >= y1:
            return
        mask = np.zeros((y1 - y0, x1 - x0), np.uint8)
        c = (int(round((cx - x0) * 16)), int(round((cy - y0) * 16)))
        cv2.circle(mask, c, int(round(self.radius * 16)), 255, self.width, cv2.LINE_AA, shift=4)
        a = mask.astype(np.float32)[..., None] * np.float32(self.strength / 255.0)
        patch = img[y0:y1, x0:x1].astype(np.float32)
        img[y0:y1, x0:x1] = np.clip(patch + a * (self.color - patch) + 0.5, 0, 255).astype(np.uint8)


class _Overlay:
    """The burnt-in status overlay: a timestamp and a grey box, each in a frame corner fully outside the circle
    (left out where no corner is free). Always draws the start time; places the two only with ``overlay``."""

    def __init__(self, config: SynthConfig, circle: Circle, rng: np.random.Generator):
        self.size, self.circle, self.fps = config.size, circle, config.fps
        self.u = config.size[1] / 1280.0
        self.text: tuple[tuple[int, int], float, int] | None = None  # (origin, font scale, thickness)
        self.box: tuple[int, int, int, int, int] | None = None  # (x0, y0, x1, y1, grey level)
        self.t0 = int(rng.integers(0, 3 * 3600))  # start time, s
        if config.overlay:
            self._place(rng)

    def _outside(self, x0: float, y0: float, x1: float, y1: float) -> bool:
        c = self.circle
        qx = min(max(c.center_x, x0), x1)
        qy = min(max(c.center_y, y0), y1)
        return math.hypot(qx - c.center_x, qy - c.center_y) > c.radius + 3

    def _corner_rect(self, corner: int, bw: int, bh: int) -> tuple[int, int, int, int]:
        h, w = self.size
        m = int(round(12 * self.u)) + 2
        x0 = m if corner in (0, 3) else w - m - bw
        y0 = m if corner in (0, 1) else h - m - bh
        return x0, y0, x0 + bw, y0 + bh

    def _place(self, rng: np.random.Generator) -> None:
        scale = 0.75 * self.u * 1.0
        thick = max(1, int(round(2 * self.u)))
        (tw, th), base = cv2.getTextSize("00:00:00", cv2.FONT_HERSHEY_SIMPLEX, scale, thick)
        corners = list(rng.permutation(4))
        for k in corners:
            x0, y0, x1, y1 = self._corner_rect(int(k), tw, th + base)
            if self._outside(x0, y0, x1, y1):
                self.text = ((x0, y1 - base), scale, thick)
                corners.remove(k)
                break
        bw, bh = int(round(70 * self.u)) + 4, int(round(26 * self.u)) + 3
        for k in corners:
            x0, y0, x1, y1 = self._corner_rect(int(k), bw, bh)
            if self._outside(x0, y0, x1, y1):
                self.box = (x0, y0, x1, y1, int(rng.integers(90, 150)))
                break

    def draw(self, img: np.ndarray, i: int) -> None:
        """Draw frame ``i``'s overlay into ``img`` (in place)."""
        if self.text is not None:
            org, scale, thick = self.text
            s = self.t0 + int(i / self.fps)
            txt = f"{s // 3600:02d}:{s // 60 % 60:02d}:{s % 60:02d}"
            cv2.putText(img, txt, org, cv2.FONT_HERSHEY_SIMPLEX, scale, (235, 235, 235), thick, cv2.LINE_AA)
        if self.box is not None:
            x0, y0, x1, y1, g = self.box
            cv2.rectangle(img, (x0, y0), (x1 - 1, y1 - 1), (g, g, g), -1)


class _Renderer:
    """Renders frame ``i`` of a trajectory: world through the camera, deformation, flap, tools, cue, optics,
    overlay.

    Frames must be rendered in order ``0, 1, ...`` to reproduce a video (each frame draws its noise image).
    ``world`` is the world texture ``(H_w, W_w, 3)`` uint8.
    """

    def __init__(self, config: SynthConfig, traj: Trajectory, seed: int | np.random.SeedSequence):
        _, _, _, r_tex, r_ren = _streams(seed)
        self.cfg = config
        self.traj = traj
        h, w = config.size
        self.size = (h, w)
        self.world = _make_world(config, traj.world_size, r_tex)
        xs = np.arange(w, dtype=np.float32)
        ys = np.arange(h, dtype=np.float32)
        self.X, self.Y = np.meshgrid(xs, ys)
        self.mx = np.empty((h, w), dtype=np.float32)
        self.my = np.empty((h, w), dtype=np.float32)
        self.tmp = np.empty((h, w), dtype=np.float32)
        # the rendering stream, drawn in this order
        self.deformation = _Deformation(config, r_ren)
        self.optics = _Optics(config, traj.circle, self.X, self.Y, r_ren)
        self.tools = [_ToolPainter(config, traj.tool_width, r_ren) for _ in range(traj.n_tools)]
        self.overlay = _Overlay(config, traj.circle, r_ren)
        self.flap = _Flap(config, traj, _flap_stream(seed)) if config.flap > 0 else None
        self.cue = _Cue(config, traj) if config.policy.cue > 0 else None

    def _sample_map(self, T: np.ndarray) -> None:
        """``mx, my`` = world coordinates ``T @ (x, y, 1)`` of every pixel (float32, in place)."""
        Tf = T.astype(np.float32)
        mx, my, tmp = self.mx, self.my, self.tmp
        np.multiply(self.X, Tf[0, 0], out=mx)
        np.multiply(self.Y, Tf[0, 1], out=tmp)
        mx += tmp
        mx += Tf[0, 2]
        np.multiply(self.X, Tf[1, 0], out=my)
        np.multiply(self.Y, Tf[1, 1], out=tmp)
        my += tmp
        my += Tf[1, 2]
        if T[2, 0] != 0.0 or T[2, 1] != 0.0 or T[2, 2] != 1.0:
            np.multiply(self.X, Tf[2, 0], out=tmp)
            tmp += self.Y * Tf[2, 1]
            tmp += Tf[2, 2]
            mx /= tmp
            my /= tmp

    def render(self, i: int) -> np.ndarray:
        """Frame ``i``: uint8 RGB ``(H, W, 3)``."""
        cfg, traj = self.cfg, self.traj
        T = traj.camera[i]
        self._sample_map(T)
        if cfg.deformation and cfg.deformation_px > 0:
            full = self.deformation.displacement(T, i)
            self.mx += full[..., 0]
            self.my += full[..., 1]
        img = cv2.remap(self.world, self.mx, self.my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT_101)
        if self.flap is not None:
            self.flap.draw(img, self.world, T, self.mx, self.my, i)
        if traj.n_tools:
            Tinv = np.linalg.inv(T)
            # draw the assisting tool first, the active one on top
            order = sorted(range(traj.n_tools), key=lambda k: k == traj.active[i])
            for k in order:
                self.tools[k].draw(img, Tinv, traj.entries_world[k], traj.tips_world[i, k], float(traj.jaw[i, k]))
        if self.cue is not None:
            self.cue.draw(img, i)
        img = self.optics.apply(img, i)
        self.overlay.draw(img, i)
        return img
