"""``camera="human"``: the camera assistant's decisions executed by a person's hand, on a breathing patient.

:class:`HumanAssistant` decides like :class:`~.policy.CameraAssistant` (the same reaction to an off-centre tip,
zoom-ins on a tool working in place, zoom-outs after far relocations, drawn from the camera stream) and differs
in how the camera then moves (:class:`~.config.HandMotion`, drawn from the hand stream ``_hand_stream``):

* a decided move is a :class:`HandMove`: one or two fast minimum-jerk sub-moves (stop-and-go, with a pause), the
  last overshooting or falling short of the target, a pause, and a short correction onto it; each sub-move
  strays a little sideways (a hand's curved path); zoom moves come in bursts;
* an idle hand makes small corrective moves now and then (Poisson ``fidget_rate``);
* on top of the pose, always: hand tremor (band-limited noise), a slow drift (Ornstein-Uhlenbeck), breathing
  (a slow periodic motion of the camera over the tissue, with a small magnification change) and heartbeat
  (a faster, smaller pulsation). These are camera motion relative to the tissue, so the ground truth holds them.

The camera stays inside the world: every pose is clamped to the feasible centres (:meth:`_Geometry.clamp_center`).
The ``policy`` mode does not use this module, so its draws are unchanged.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .camera import _apply, min_jerk
from .config import CameraPolicy, HandMotion
from .policy import MIN_MOVE_FRAMES, CameraAssistant, Scene

__all__ = ["HandMove", "HumanAssistant", "hand_perturbation"]

FIDGET_COMFORT = 0.6  # an idle hand only fidgets while the followed tip is within this share of recenter_threshold
HEART_HARMONIC = 0.4  # the pulse's second harmonic, relative to its first (a sharper beat than a sinusoid)
BREATH_DEPTH_JITTER = 0.15  # breath-to-breath variation of the breathing amplitude (relative, slow)


@dataclass
class _Pulse:
    """One submovement: a minimum-jerk displacement ``dc`` (world px), ``dz`` (log zoom), ``dr`` (radians)."""

    start: int
    length: int
    dc: np.ndarray
    dz: float
    dr: float


@dataclass
class HandMove:
    """A move as a hand makes it: from ``c0, z0, r0`` a sum of (possibly overlapping, possibly pausing)
    minimum-jerk pulses; their displacements add up to the move's."""

    c0: np.ndarray
    z0: float
    r0: float
    pulses: list[_Pulse] = field(default_factory=list)

    @property
    def start(self) -> int:
        return min(p.start for p in self.pulses)

    @property
    def end(self) -> int:
        return max(p.start + p.length for p in self.pulses)

    def done(self, i: int) -> bool:
        return i >= self.end

    def pose(self, i: int) -> tuple[np.ndarray, float, float]:
        """Centre ``(2,)``, zoom and roll at frame ``i``."""
        c, lz, r = self.c0.copy(), math.log(self.z0), self.r0
        for p in self.pulses:
            s = float(min_jerk((i - p.start) / p.length))
            c += p.dc * s
            lz += p.dz * s
            r += p.dr * s
        return c, math.exp(lz), r


def _band_noise(rng: np.random.Generator, n: int, fps: float, band: tuple[float, float], dims: int) -> np.ndarray:
    """``(n, dims)`` gaussian noise band-limited to ``band`` Hz (FFT mask), unit rms per column."""
    m = max(n, 2)
    spec = np.fft.rfft(rng.standard_normal((m, dims)), axis=0)
    f = np.fft.rfftfreq(m, 1.0 / fps)
    spec[(f < band[0]) | (f > band[1])] = 0.0
    x = np.fft.irfft(spec, n=m, axis=0)[:n]
    rms = np.sqrt(np.mean(x * x, axis=0, keepdims=True))
    return x / np.where(rms > 0, rms, 1.0)


def hand_perturbation(hand: HandMotion, rng: np.random.Generator, n: int, fps: float) -> dict[str, np.ndarray]:
    """The continuous perturbations of ``n`` frames, drawn from ``rng`` (the hand stream), in this order: tremor,
    drift, breathing, heartbeat.

    Returns:
        ``offset`` ``(n, 2)`` image displacement in half-diagonals (tremor + drift + breathing + heartbeat, and
        each part apart: ``tremor``, ``drift``, ``breathing``, ``heartbeat``), ``zoom`` ``(n,)`` log magnification
        (breathing), and the drawn ``breathing_hz`` and ``heartbeat_hz`` (``(1,)`` arrays).
    """
    t = np.arange(n) / fps
    tremor = hand.tremor * _band_noise(rng, n, fps, hand.tremor_hz, 2) / math.sqrt(2.0)
    # Ornstein-Uhlenbeck drift, stationary from the first frame
    a = math.exp(-1.0 / (fps * max(hand.drift_time, 1e-6)))
    drift = np.empty((n, 2))
    sd = hand.drift / math.sqrt(2.0)
    drift[0] = rng.normal(0.0, sd, 2)
    eps = rng.normal(0.0, sd * math.sqrt(1 - a * a), (n, 2))
    for i in range(1, n):
        drift[i] = a * drift[i - 1] + eps[i]
    # breathing: along a drawn direction (mostly one axis, some of the other), depth varying slowly
    bf = rng.uniform(*hand.breathing_hz)
    ba = rng.uniform(*hand.breathing)
    ang = rng.uniform(0, 2 * math.pi)
    ph = rng.uniform(0, 2 * math.pi)
    depth = 1.0 + BREATH_DEPTH_JITTER * np.sin(2 * math.pi * bf / 5.3 * t + rng.uniform(0, 2 * math.pi))
    wave = np.sin(2 * math.pi * bf * t + ph) * depth
    breathing = ba * wave[:, None] * np.array([math.cos(ang), math.sin(ang)])[None]
    zoom = hand.breathing_zoom * wave * rng.choice([-1.0, 1.0])
    hf = rng.uniform(*hand.heartbeat_hz)
    ha = rng.uniform(*hand.heartbeat)
    hang = rng.uniform(0, 2 * math.pi)
    hph = rng.uniform(0, 2 * math.pi)
    pulse = np.sin(2 * math.pi * hf * t + hph) + HEART_HARMONIC * np.sin(4 * math.pi * hf * t + 2 * hph)
    heartbeat = ha * pulse[:, None] / (1 + HEART_HARMONIC) * np.array([math.cos(hang), math.sin(hang)])[None]
    return {"offset": tremor + drift + breathing + heartbeat, "zoom": zoom, "tremor": tremor, "drift": drift,
            "breathing": breathing, "heartbeat": heartbeat, "breathing_hz": np.array([bf]),
            "heartbeat_hz": np.array([hf])}


class HumanAssistant(CameraAssistant):
    """The camera assistant with a human hand (module docstring). ``center``, ``zoom`` and ``roll`` are the
    hand's intended pose; :attr:`params` and the camera add the perturbations.

    Args:
        scene, policy, rng, roll: as :class:`CameraAssistant` (``rng`` the camera stream: the decisions).
        hand: the hand's parameters.
        rng_hand: the hand stream (perturbations first, then how each move is executed and the fidgets).
        n_frames: the video's length (the perturbations are drawn for all frames at once).
    """

    def __init__(self, scene: Scene, policy: CameraPolicy, rng: np.random.Generator, roll: float, hand: HandMotion,
                 rng_hand: np.random.Generator, n_frames: int):
        self.hand, self.rng_hand, self.scene = hand, rng_hand, scene
        self.perturb = hand_perturbation(hand, rng_hand, n_frames, scene.fps)
        self.next_fidget = self._fidget_wait(0)
        self.actual = (scene.geo.wc.copy(), 1.0, roll)
        self._frame = 0
        self._was_moving = False
        super().__init__(scene, policy, rng, roll)

    def _fidget_wait(self, i: int) -> int:
        rate = self.hand.fidget_rate
        if rate <= 0:
            return 1 << 62
        return i + max(1, self.scene.frames(self.rng_hand.exponential(1.0 / rate)))

    def camera(self) -> np.ndarray:
        """The camera of the intended pose plus the perturbations of the current frame, inside the world."""
        sc = self.scene
        i = min(self._frame, len(self.perturb["zoom"]) - 1) if hasattr(self, "perturb") else 0
        zoom = self.zoom * math.exp(float(self.perturb["zoom"][i]))
        off_img = self.perturb["offset"][i] * sc.half_diagonal                     # image px
        c, s = math.cos(self.roll), math.sin(self.roll)
        off_w = np.array([c * off_img[0] - s * off_img[1], s * off_img[0] + c * off_img[1]]) / zoom
        center = sc.geo.clamp_center(self.center + off_w, zoom, self.roll)
        self.actual = (center, zoom, self.roll)
        return sc.geo.T(center, zoom, self.roll)

    @property
    def params(self) -> tuple[float, float, float, float]:
        c, z, r = self.actual
        return (float(c[0]), float(c[1]), float(z), float(r))

    def advance(self, i: int) -> np.ndarray:
        self._frame = i
        return super().advance(i)

    def step(self, i: int, tip: np.ndarray, tool: int, working_since: int | None) -> None:
        super().step(i, tip, tool, working_since)
        if self.move is not None or self.off_since is not None:
            self._was_moving = True
            return
        if self._was_moving:  # the idle clock starts when the hand comes to rest
            self._was_moving = False
            self.next_fidget = self._fidget_wait(i)
        elif i >= self.next_fidget:
            self._fidget(i, tip)

    def _pulses(self, t: int, dc: np.ndarray, dz: float, dr: float, dur_s: float, aside: bool = True
                ) -> tuple[list[_Pulse], int]:
        """One sub-move of ``dur_s`` from frame ``t``: minimum-jerk pulses whose displacements sum to ``(dc, dz,
        dr)``, each straying sideways (the strays cancel). Returns the pulses and the frame the last one ends."""
        sc, h, rng = self.scene, self.hand, self.rng_hand
        n_total = max(MIN_MOVE_FRAMES, sc.frames(dur_s))
        lens = []
        while sum(lens) < n_total:
            lens.append(max(MIN_MOVE_FRAMES, sc.frames(rng.uniform(*h.pulse_duration))))
        k = len(lens)
        w = rng.dirichlet(np.full(k, 2.0)) if k > 1 else np.ones(1)
        perp = np.array([-dc[1], dc[0]])
        e = rng.normal(0.0, h.aside, k) if (aside and k > 1) else np.zeros(k)
        e -= e.mean()
        out, start, end = [], t, t
        for j in range(k):
            out.append(_Pulse(int(start), lens[j], dc * w[j] + perp * e[j], dz * w[j], dr * w[j]))
            end = max(end, start + lens[j])
            start += max(1, int(round(lens[j] * rng.uniform(*h.pulse_spacing))))
        return out, end

    def _fidget(self, i: int, tip: np.ndarray) -> None:
        """A small corrective move of an idle hand (only while the tip is comfortably central)."""
        sc, h, rng = self.scene, self.hand, self.rng_hand
        self.next_fidget = self._fidget_wait(i)
        tip_img = _apply(np.linalg.inv(self.T), tip)
        rho = float(np.linalg.norm(tip_img - sc.crop_center) / sc.half_diagonal)
        if rho > FIDGET_COMFORT * self.policy.recenter_threshold:
            return
        size = rng.uniform(*h.fidget_size) * sc.half_diagonal / self.zoom
        ang = rng.uniform(0, 2 * math.pi)
        c1 = sc.geo.clamp_center(self.center + size * np.array([math.cos(ang), math.sin(ang)]), self.zoom, self.roll)
        pulses, end = self._pulses(i, c1 - self.center, 0.0, 0.0, rng.uniform(*h.fidget_duration))
        self.events.append({"kind": "fidget", "tool": -1, "trigger": int(i), "start": int(i), "end": int(end),
                            "offset": rho, "zoom": [float(self.zoom)] * 2, "roll_deg": [math.degrees(self.roll)] * 2})
        self.move = HandMove(self.center.copy(), self.zoom, self.roll, pulses)

    def _start(self, i: int, kind: str, c1: np.ndarray, z1: float, r1: float, dur_s: float, trigger: int,
               offset: float, tool: int) -> None:
        """The decided move (to ``c1, z1, r1``) as a hand makes it; ``dur_s`` (the smooth policy's duration)
        is replaced by the hand's sub-move durations."""
        sc, h, rng, geo = self.scene, self.hand, self.rng_hand, self.scene.geo
        c0, z0, r0 = self.center.copy(), self.zoom, self.roll
        pulses: list[_Pulse] = []
        t = i

        def add(ca, cb, za, zb, ra, rb, dur, aside=True):
            nonlocal t
            ps, t = self._pulses(t, cb - ca, math.log(zb) - math.log(za), rb - ra, dur, aside)
            pulses.extend(ps)

        def pause(rng_range):
            nonlocal t
            t += max(1, sc.frames(rng.uniform(*rng_range)))

        def sub_dur(frac_len):
            lo, hi = h.sub_duration
            return lo + (hi - lo) * (0.5 * min(1.0, frac_len) + 0.5 * rng.random())

        way = float(np.linalg.norm((c1 - c0) * z0) / sc.half_diagonal)  # image half-diagonals
        zoom_only = kind == "zoom_in"
        bursts = int(rng.integers(h.zoom_bursts[0], h.zoom_bursts[1] + 1)) if zoom_only else 1
        if not zoom_only and rng.random() < h.split_prob:
            bursts = 2
        # waypoints along the way: intermediate stops (bursts / stop-and-go), then the overshoot, then the target
        shares = np.sort(rng.uniform(*h.split_share, bursts - 1)) if bursts > 1 else np.zeros(0)
        if zoom_only and bursts > 1:
            shares = np.cumsum(rng.dirichlet(np.ones(bursts)))[:-1]
        over = rng.uniform(*h.overshoot)
        ca, za, ra = c0, z0, r0
        for k, sh in enumerate([*shares.tolist(), 1.0 + over]):
            lz = math.log(z0) + (math.log(z1) - math.log(z0)) * sh
            zb = float(np.clip(math.exp(lz), *self.policy.zoom_range))
            rb = r0 + (r1 - r0) * min(sh, 1.0)
            cb = geo.clamp_center(c0 + (c1 - c0) * sh, zb, rb)
            add(ca, cb, za, zb, ra, rb, sub_dur(way * (sh - (shares[k - 1] if k else 0.0))))
            ca, za, ra = cb, zb, rb
            if k < len(shares):
                pause(h.zoom_burst_pause if zoom_only else h.split_pause)
        pause(h.settle_pause)
        add(ca, c1, za, z1, ra, r1, rng.uniform(*h.correction_duration), aside=False)
        self.events.append({
            "kind": kind, "tool": int(tool), "trigger": int(trigger), "start": int(i), "end": int(t),
            "offset": float(offset), "zoom": [float(z0), float(z1)], "roll_deg": [math.degrees(r0), math.degrees(r1)],
            "pulses": len(pulses), "overshoot": float(over),
        })
        self.move = HandMove(c0, z0, r0, pulses)

