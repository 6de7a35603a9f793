"""Synthetic laparoscopy videos with exact ground-truth camera motion.

A video is a camera looking at a large textured "world" plane. The camera at frame ``t`` is a 3x3 matrix
``T_t`` mapping image pixels to world pixels (a similarity - centre, zoom, roll - with an optional tiny
perspective), so the true camera motion between frames ``t`` and ``t+dn`` is the homography
``H_src = inv(T_t) @ T_{t+dn}`` (frame ``t+dn`` pixels -> frame ``t`` pixels) and, in the 240x320 crop that
``prepare`` takes, ``H_crop = A @ H_src @ inv(A)`` with ``A = CropBox.source_to_crop()``.

On top of the camera image: a smooth breathing-like tissue deformation (object motion, not part of the
ground truth), one or two instruments that move on their own (tip and trocar fixed in world coordinates, so
they move with the scene when the camera moves), vignetting, flicker, noise, a circular field of view with a
black border and a burnt-in status overlay.

The camera follows a simulated camera assistant (:class:`CameraPolicy`, described in ``docs/synth.md``):
mostly still, it re-centres on the active instrument's tip after the tip has been off-centre for a reaction
delay, zooms in on a tool that works in one place for a while, zooms out after big relocations and rarely
rolls. ``camera="still"`` keeps the camera fixed while tools and tissue keep moving.

Everything is seeded: the same ``(config, seed)`` gives the same trajectory and the same frames.

Outputs of :func:`synthesize_video` (``out_dir/{video_id}``): ``.mp4`` (written first, atomically),
``.motion.parquet`` (ground truth motion table), ``.camera.npy`` (``T_t``, float64 ``(n, 3, 3)``) and the
``.json`` sidecar, written last: a video is complete when its sidecar exists and matches.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import queue
import threading
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import torch

from .. import WORK_SIZE
from ..config import from_dict, to_dict
from ..errors import ConfigError, VideoError
from ..fov.crop import Circle, CropBox, crop_box_for_circle
from ..geometry import homography_to_duv
from ..io.atomic import atomic_path, atomic_write_json
from ..io.motion_table import MotionTable, write_motion_table
from ..io.video import VIDEO_SUFFIXES, VideoWriter, iter_frames, probe

__all__ = [
    "SIDECAR_KEY",
    "SIDECAR_VERSION",
    "CameraPolicy",
    "ToolMotion",
    "SynthConfig",
    "Trajectory",
    "SynthVideo",
    "camera_matrix",
    "min_jerk",
    "simulate",
    "ground_truth_duv",
    "still_fraction",
    "synthesize_video",
    "synthesize",
    "video_seeds",
    "is_complete",
]

SIDECAR_KEY = "endomotion_synth"
SIDECAR_VERSION = 1
_CORNERS_CACHE: dict[tuple[int, int], np.ndarray] = {}


# --------------------------------------------------------------------------------------------------------
# configuration
# --------------------------------------------------------------------------------------------------------


@dataclass
class CameraPolicy:
    """The simulated camera assistant (``docs/synth.md``). Durations in seconds, distances as fractions of the
    half-diagonal of the crop region (the 4:3 box that ``prepare`` takes) unless noted."""

    recenter_threshold: float = 0.35  # tip farther than this from the crop centre starts the reaction clock
    reaction_delay: tuple[float, float] = (0.3, 0.8)  # s the tip must stay off-centre before the camera moves (per event)
    pan_duration: tuple[float, float] = (0.6, 1.6)  # s of a re-centring move (minimum-jerk); longer pans take longer
    recenter_residual: float = 0.08  # the tip ends up within this distance of the centre after re-centring
    min_move: float = 0.04  # a re-centring that would move the tip by less than this is not done
    zoom_in_after: tuple[float, float] = (1.5, 4.0)  # s of still camera with the active tool working before a zoom-in may come
    zoom_in_prob: float = 0.5  # probability that such an opportunity is taken (else wait again)
    zoom_out_distance: float = 0.6  # a re-centring from farther than this may also zoom out ...
    zoom_out_prob: float = 0.6  # ... with this probability when zoomed in (magnification > 1) ...
    wide_zoom_out_prob: float = 0.15  # ... and with this one otherwise
    zoom_factor: tuple[float, float] = (1.15, 1.4)  # magnification change of one zoom step
    zoom_range: tuple[float, float] = (0.85, 1.7)  # allowed magnification (1 = the start)
    zoom_duration: tuple[float, float] = (0.8, 1.6)  # s of a zoom-in move
    roll_prob: float = 0.1  # probability that a move also rolls the camera
    roll_deg: tuple[float, float] = (2.0, 6.0)  # size of one roll change, degrees
    roll_max_deg: float = 10.0  # |roll| limit, degrees
    initial_roll_deg: float = 3.0  # the start roll is drawn in +-this, degrees
    tilt: float = 0.02  # perspective: relative scale change across the half-width when panned fully sideways (0 = similarity)


@dataclass
class ToolMotion:
    """How the instruments move (durations in s; distances as for :class:`CameraPolicy`; sizes in frame widths)."""

    work_duration: tuple[float, float] = (1.2, 4.0)  # working phase of the active (dominant-hand) tool
    assist_work_duration: tuple[float, float] = (5.0, 14.0)  # working phase of the second (assisting) tool
    relocate_duration: tuple[float, float] = (0.5, 1.3)  # relocation move (minimum-jerk)
    far_prob: float = 0.75  # probability that a relocation of the active tool goes off-centre
    assist_far_prob: float = 0.25  # the same for the assisting tool
    far_distance: tuple[float, float] = (0.45, 0.9)  # distance of an off-centre target from the crop centre
    near_distance: tuple[float, float] = (0.05, 0.2)  # step of a local relocation
    switch_prob: float = 0.3  # probability that a far relocation of the assisting tool makes it the active one
    jitter: float = 0.01  # working jitter amplitude (frame widths)
    stroke: float = 0.015  # back-and-forth working stroke along the shaft (frame widths)
    width: float = 0.042  # shaft width at the tip at zoom 1 (frame widths)
    jaw_rate: tuple[float, float] = (0.15, 0.6)  # jaw open/close cycles per second
    dark_shaft_prob: float = 0.3  # probability of a black (insulated) shaft with metallic jaws instead of a metallic one


_CAMERA_MODES = ("policy", "still")


@dataclass
class SynthConfig:
    """Everything a synthetic video depends on besides its seed. Plain types only (YAML/JSON friendly)."""

    size: tuple[int, int] = (720, 1280)  # frame (H, W) in pixels
    fps: float = 25.0  # frame rate
    seconds: float = 10.0  # duration of a video
    step: int = 5  # dn of the ground-truth motion table (pairs (t, t+step))
    camera: str = "policy"  # "policy" (camera assistant) or "still" (camera never moves)
    n_tools: int | None = None  # instruments 0, 1 or 2; None draws 1 or 2 per video
    overlay: bool = True  # burnt-in timestamp and a grey box in the black border
    deformation: bool = True  # breathing-like tissue deformation (object motion)
    deformation_px: float = 3.0  # peak tissue displacement in px at 1280 width
    noise: float = 2.0  # gaussian noise sigma in grey levels (0 = off)
    blur: float = 0.6  # gaussian blur sigma in px at 1280 width (0 = off)
    vignette: float = 0.35  # relative darkening at the rim of the field of view (0 = off)
    flicker: float = 0.02  # brightness flicker amplitude (0 = off)
    texture: list[str] = field(default_factory=list)  # images/videos/.npy to build the world from; [] = procedural
    world_scale: float = 3.0  # world plane size in frame sizes
    circle_radius: tuple[float, float] = (0.46, 0.92)  # field-of-view radius range, in frame heights
    circle_jitter: float = 0.02  # field-of-view centre jitter, in frame widths
    crf: int = 18  # H.264 quality
    store_camera: bool = True  # also write {video}.camera.npy
    policy: CameraPolicy = field(default_factory=CameraPolicy)  # camera assistant parameters
    tool_motion: ToolMotion = field(default_factory=ToolMotion)  # instrument parameters

    def __post_init__(self) -> None:
        if isinstance(self.policy, dict):
            self.policy = from_dict(CameraPolicy, self.policy, where="policy")
        if isinstance(self.tool_motion, dict):
            self.tool_motion = from_dict(ToolMotion, self.tool_motion, where="tool_motion")
        self.size = (int(self.size[0]), int(self.size[1]))
        self.texture = [str(p) for p in (self.texture or [])]
        if self.size[0] < 64 or self.size[1] < 64:
            raise ConfigError(f"synth size must be at least 64x64, got {self.size[1]}x{self.size[0]}")
        if self.camera not in _CAMERA_MODES:
            raise ConfigError(f"synth camera must be one of {', '.join(_CAMERA_MODES)}, got {self.camera!r}")
        if self.n_tools is not None and self.n_tools not in (0, 1, 2):
            raise ConfigError(f"synth n_tools must be 0, 1, 2 or null, got {self.n_tools!r}")
        if not self.fps > 0 or not self.seconds > 0:
            raise ConfigError("synth fps and seconds must be positive")
        if int(self.step) < 1:
            raise ConfigError(f"synth step must be >= 1, got {self.step}")
        if self.world_scale < 2.0:
            raise ConfigError(f"synth world_scale must be >= 2, got {self.world_scale}")
        lo, hi = self.policy.zoom_range
        if not 0.5 <= lo <= 1.0 <= hi <= 3.0:
            raise ConfigError(f"synth policy.zoom_range must contain 1 within [0.5, 3], got {self.policy.zoom_range}")

    @property
    def n_frames(self) -> int:
        return max(1, int(round(self.seconds * self.fps)))

    def to_dict(self) -> dict[str, Any]:
        """Plain nested dict (lists instead of tuples), ``from_dict(to_dict())`` round-trips."""
        return to_dict(self)

    @classmethod
    def from_dict(cls, d: dict[str, Any] | None) -> "SynthConfig":
        """Build from a plain (YAML/JSON) dict; unknown keys raise :class:`ConfigError`."""
        return from_dict(cls, d or {}, where="synth")


# --------------------------------------------------------------------------------------------------------
# camera geometry
# --------------------------------------------------------------------------------------------------------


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


# --------------------------------------------------------------------------------------------------------
# simulation: field of view, camera assistant, instruments
# --------------------------------------------------------------------------------------------------------


@dataclass
class Trajectory:
    """What happens in a video, frame by frame (no pixels). All positions in pixels.

    Attributes:
        size: frame ``(H, W)``; world_size: world plane ``(H, W)``.
        circle, crop_box: the field of view and the crop ``prepare`` takes from it.
        camera: ``(n, 3, 3)`` float64 ``T_t`` (image -> world).
        params: ``(n, 4)`` camera centre x, y (world), zoom, roll (radians).
        tips_world, tips: ``(n, k, 2)`` instrument tips in world / frame pixels.
        entries_world: ``(k, 2)`` trocar points (outside the world plane, never in view).
        jaw: ``(n, k)`` jaw opening in ``[0, 1]``.
        active: ``(n,)`` index of the tool the camera follows (-1 without tools).
        focus_world, focus: ``(n, 2)`` the point the camera follows (the active tip, or an invisible target
            that moves like a tool when there are no instruments) in world / frame pixels.
        events: camera moves: dicts with kind ("recenter" or "zoom_in"), start/end frames, tool, trigger frame,
            offset (tip distance from the crop centre in half-diagonals at the start), zoom [z0, z1], roll_deg.
    """

    size: tuple[int, int]
    world_size: tuple[int, int]
    circle: Circle
    crop_box: CropBox
    camera: np.ndarray
    params: np.ndarray
    tips_world: np.ndarray
    tips: np.ndarray
    entries_world: np.ndarray
    jaw: np.ndarray
    active: np.ndarray
    events: list[dict]
    tool_width: float
    focus_world: np.ndarray
    focus: np.ndarray

    @property
    def n_frames(self) -> int:
        return int(self.camera.shape[0])

    @property
    def n_tools(self) -> int:
        return int(self.entries_world.shape[0])

    @property
    def crop_center(self) -> np.ndarray:
        b = self.crop_box
        return np.array([b.x0 + b.w / 2.0 - 0.5, b.y0 + b.h / 2.0 - 0.5])

    @property
    def crop_half_diagonal(self) -> float:
        return 0.5 * math.hypot(self.crop_box.w, self.crop_box.h)

    def tip_offsets(self) -> np.ndarray:
        """``(n, k)`` distance of each tip from the crop centre in crop half-diagonals."""
        return np.linalg.norm(self.tips - self.crop_center, axis=-1) / self.crop_half_diagonal


def _streams(seed: int | np.random.SeedSequence) -> list[np.random.Generator]:
    ss = seed if isinstance(seed, np.random.SeedSequence) else np.random.SeedSequence(int(seed))
    # 0 layout, 1 camera policy, 2 tools, 3 world texture, 4 rendering
    return [np.random.default_rng(s) for s in ss.spawn(5)]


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

    def clamp_tip(self, p: np.ndarray) -> np.ndarray:
        return np.clip(p, self.tip_lo, self.tip_hi)


@dataclass
class _Tool:
    entry: np.ndarray
    assist: bool
    a0: np.ndarray
    a1: np.ndarray
    move_start: int = 0
    move_len: int = 0
    next_change: int = 0
    work_start: int = 0
    jit_f: np.ndarray = None  # type: ignore[assignment]
    jit_ph: np.ndarray = None  # type: ignore[assignment]
    jit_a: np.ndarray = None  # type: ignore[assignment]
    stroke_f: float = 0.5
    stroke_ph: float = 0.0
    jaw_f: float = 0.3
    jaw_ph: float = 0.0

    def anchor(self, i: int) -> np.ndarray:
        if self.move_len > 0 and i < self.move_start + self.move_len:
            s = float(min_jerk((i - self.move_start) / self.move_len))
            return self.a0 + (self.a1 - self.a0) * s
        return self.a1

    def moving_weight(self, i: int) -> float:
        if self.move_len > 0 and self.move_start <= i < self.move_start + self.move_len:
            return math.sin(math.pi * (i - self.move_start) / self.move_len)
        return 0.0


def simulate(
    config: SynthConfig,
    seed: int | np.random.SeedSequence,
    *,
    camera_path: np.ndarray | Callable[[int], np.ndarray] | None = None,
) -> Trajectory:
    """Run the camera assistant and the instruments for one video (cheap: no rendering).

    Args:
        config: the video's configuration.
        seed: the video's seed.
        camera_path: optional scripted camera instead of the policy: ``(n, 3, 3)`` cameras ``T_t`` (image ->
            world pixels, see :func:`camera_matrix`; world centre at ``world_size/2``) or a callable
            ``frame -> T``. The caller keeps it inside the world.
    """
    r_layout, r_cam, r_tool, _, _ = _streams(seed)
    h, w = config.size
    fps = float(config.fps)
    n = config.n_frames
    pol, tm = config.policy, config.tool_motion

    circle = _draw_circle(r_layout, config)
    box = crop_box_for_circle(circle, config.size, out_size=WORK_SIZE)
    crop_c = np.array([box.x0 + box.w / 2.0 - 0.5, box.y0 + box.h / 2.0 - 0.5])
    hd = 0.5 * math.hypot(box.w, box.h)
    geo = _Geometry(config, crop_c)
    n_tools = int(config.n_tools) if config.n_tools is not None else int(r_layout.integers(1, 3))
    n_visible = n_tools
    n_tools = max(1, n_tools)  # without instruments the camera follows an invisible target that moves like one

    # ---- camera state
    cam_c = geo.wc.copy()
    cam_z = 1.0
    cam_r = math.radians(r_layout.uniform(-pol.initial_roll_deg, pol.initial_roll_deg))
    scripted = None
    if camera_path is not None:
        if callable(camera_path):
            scripted = np.stack([np.asarray(camera_path(i), dtype=np.float64) for i in range(n)])
        else:
            scripted = np.asarray(camera_path, dtype=np.float64)
        if scripted.shape != (n, 3, 3):
            raise ValueError(f"camera_path must give ({n}, 3, 3) cameras, got {scripted.shape}")
    T_now = scripted[0] if scripted is not None else geo.T(cam_c, cam_z, cam_r)

    # ---- tools
    tools: list[_Tool] = []
    R_entry = 0.5 * math.hypot(*geo.world_size) * 1.05  # outside the world plane: never in view
    base_dirs = [r_layout.uniform(-0.6, 1.2), r_layout.uniform(math.pi - 1.2, math.pi + 0.6)]
    if r_layout.random() < 0.5:
        base_dirs = [base_dirs[1], base_dirs[0]]
    for k in range(n_tools):
        phi = base_dirs[k]
        entry = geo.wc + R_entry * np.array([math.cos(phi), math.sin(phi)])
        rho = r_tool.uniform(0.05, 0.3) if k == 0 else r_tool.uniform(0.3, 0.6)
        ang = phi + r_tool.uniform(-0.8, 0.8)
        start_img = crop_c + rho * hd * np.array([math.cos(ang), math.sin(ang)])
        start = geo.clamp_tip(_apply(T_now, start_img))
        t = _Tool(entry=entry, assist=k > 0, a0=start.copy(), a1=start.copy())
        wd = tm.assist_work_duration if t.assist else tm.work_duration
        t.next_change = int(round(r_tool.uniform(0.3, 1.0) * r_tool.uniform(*wd) * fps))
        t.jit_f = r_tool.uniform(0.15, 1.2, 3)
        t.jit_ph = r_tool.uniform(0, 2 * math.pi, (3, 2))
        t.jit_a = r_tool.dirichlet(np.ones(3)) * tm.jitter * w
        t.stroke_f = r_tool.uniform(0.2, 0.8)
        t.stroke_ph = r_tool.uniform(0, 2 * math.pi)
        t.jaw_f = r_tool.uniform(*tm.jaw_rate)
        t.jaw_ph = r_tool.uniform(0, 2 * math.pi)
        tools.append(t)

    camera = np.empty((n, 3, 3), dtype=np.float64)
    params = np.empty((n, 4), dtype=np.float64)
    tips_w = np.zeros((n, n_tools, 2), dtype=np.float64)
    jaw = np.zeros((n, n_tools), dtype=np.float64)
    active_arr = np.full(n, -1 if n_tools == 0 else 0, dtype=np.int64)
    events: list[dict] = []

    active = 0
    move: dict | None = None  # current camera move
    off_since: int | None = None
    delay = 0
    zoom_clock = 0  # frame from which "working still" is counted
    zoom_wait = int(round(r_cam.uniform(*pol.zoom_in_after) * fps))
    zlo, zhi = pol.zoom_range
    rmax = math.radians(pol.roll_max_deg)

    def tip_pos(t: _Tool, i: int) -> np.ndarray:
        ts = i / fps
        a = t.anchor(i)
        j = np.array([
            np.sum(t.jit_a * np.sin(2 * math.pi * t.jit_f * ts + t.jit_ph[:, 0])),
            np.sum(t.jit_a * np.sin(2 * math.pi * t.jit_f * ts + t.jit_ph[:, 1])),
        ])
        d = a - t.entry
        d = d / (np.linalg.norm(d) + 1e-9)
        stroke = tm.stroke * w * math.sin(2 * math.pi * t.stroke_f * ts + t.stroke_ph)
        return a + j + d * stroke

    def relocate(k: int, i: int, T_i: np.ndarray) -> None:
        nonlocal active
        t = tools[k]
        Tinv = np.linalg.inv(T_i)
        cur_img = _apply(Tinv, tip_pos(t, i))
        entry_img = _apply(Tinv, t.entry)
        far = r_tool.random() < (tm.assist_far_prob if t.assist else tm.far_prob)
        side = math.atan2(entry_img[1] - crop_c[1], entry_img[0] - crop_c[0])
        if far:
            # prefer targets the camera can centre on (inside the tip region of the world)
            best, best_d = None, -1.0
            for _ in range(8):
                rho = r_tool.uniform(*tm.far_distance)
                ang = side + r_tool.uniform(-1.4, 1.4)
                cand = crop_c + rho * hd * np.array([math.cos(ang), math.sin(ang)])
                cw = _apply(T_i, cand)
                dist = float(np.linalg.norm(_apply(Tinv, geo.clamp_tip(cw)) - crop_c))
                if np.array_equal(geo.clamp_tip(cw), cw):
                    best = cand
                    break
                if dist > best_d:
                    best, best_d = cand, dist
            target = best
            if k == 0 or r_tool.random() < tm.switch_prob:
                active = k
        else:
            step_ = r_tool.uniform(*tm.near_distance) * hd
            ang = r_tool.uniform(0, 2 * math.pi)
            target = cur_img + step_ * np.array([math.cos(ang), math.sin(ang)])
            off = target - crop_c
            lim = 0.8 * pol.recenter_threshold * hd if not t.assist else 0.75 * hd
            nrm = np.linalg.norm(off)
            if nrm > lim:
                target = crop_c + off * (lim / nrm)
        t.a0 = t.anchor(i)
        t.a1 = geo.clamp_tip(_apply(T_i, target))
        t.move_start = i
        t.move_len = max(2, int(round(r_tool.uniform(*tm.relocate_duration) * fps)))
        wd = tm.assist_work_duration if t.assist else tm.work_duration
        t.work_start = i + t.move_len
        t.next_change = t.work_start + max(1, int(round(r_tool.uniform(*wd) * fps)))

    def start_move(i: int, kind: str, c1: np.ndarray, z1: float, r1: float, dur_s: float, trigger: int,
                   offset: float) -> dict:
        d = max(2, int(round(dur_s * fps)))
        ev = {"kind": kind, "tool": int(active), "trigger": int(trigger), "start": int(i), "end": int(i + d),
              "offset": float(offset), "zoom": [float(cam_z), float(z1)],
              "roll_deg": [math.degrees(cam_r), math.degrees(r1)]}
        events.append(ev)
        return {"start": i, "len": d, "c0": cam_c.copy(), "c1": c1, "z0": cam_z, "z1": z1, "r0": cam_r, "r1": r1}

    def draw_roll() -> float:
        if r_cam.random() >= pol.roll_prob:
            return cam_r
        dr = math.radians(r_cam.uniform(*pol.roll_deg))
        sign = -np.sign(cam_r) if (abs(cam_r) > math.radians(3) and r_cam.random() < 0.7) else r_cam.choice([-1, 1])
        return float(np.clip(cam_r + sign * dr, -rmax, rmax))

    for i in range(n):
        # ---- camera at frame i (moves decided at frame i start changing frame i+1)
        if scripted is not None:
            T_i = scripted[i]
        else:
            if move is not None:
                tau = (i - move["start"]) / move["len"]
                if tau >= 1.0:
                    cam_c, cam_z, cam_r = move["c1"], move["z1"], move["r1"]
                    move = None
                    zoom_clock = i
                    off_since = None
                else:
                    s = float(min_jerk(tau))
                    cam_c = move["c0"] + (move["c1"] - move["c0"]) * s
                    cam_z = float(math.exp(math.log(move["z0"]) + (math.log(move["z1"]) - math.log(move["z0"])) * s))
                    cam_r = move["r0"] + (move["r1"] - move["r0"]) * s
            T_i = geo.T(cam_c, cam_z, cam_r)
        camera[i] = T_i
        params[i] = (cam_c[0], cam_c[1], cam_z, cam_r)

        # ---- tools at frame i
        for k, t in enumerate(tools):
            if i >= t.next_change and i >= t.move_start + t.move_len:
                relocate(k, i, T_i)
            tips_w[i, k] = tip_pos(t, i)
            osc = 0.5 + 0.75 * math.sin(2 * math.pi * t.jaw_f * i / fps + t.jaw_ph)
            jaw[i, k] = float(np.clip(osc, 0.0, 1.0)) * (1.0 - t.moving_weight(i))
        active_arr[i] = active

        # ---- camera assistant decides
        if scripted is not None or config.camera == "still" or move is not None:
            continue
        tip_img = _apply(np.linalg.inv(T_i), tips_w[i, active])
        rho = float(np.linalg.norm(tip_img - crop_c) / hd)
        if rho > pol.recenter_threshold:
            if off_since is None:
                off_since = i
                delay = int(round(r_cam.uniform(*pol.reaction_delay) * fps))
            if i - off_since >= delay:
                z1 = cam_z
                p_out = pol.zoom_out_prob if cam_z > 1.02 else pol.wide_zoom_out_prob
                if rho > pol.zoom_out_distance and r_cam.random() < p_out:
                    z1 = max(cam_z / r_cam.uniform(*pol.zoom_factor), zlo)
                r1 = draw_roll()
                resid = pol.recenter_residual * hd * math.sqrt(r_cam.random())
                ang = r_cam.uniform(0, 2 * math.pi)
                target_img = crop_c + resid * np.array([math.cos(ang), math.sin(ang)])
                c1 = geo.center_for(tips_w[i, active], target_img, z1, r1, cam_c)
                T1 = geo.T(c1, z1, r1)
                moved = np.linalg.norm(_apply(np.linalg.inv(T1), tips_w[i, active]) - tip_img) / hd
                if moved < pol.min_move and abs(z1 - cam_z) < 1e-9 and r1 == cam_r:
                    off_since = i  # cannot help (world edge): wait again
                    delay = int(round(r_cam.uniform(*pol.reaction_delay) * fps))
                    continue
                lo_d, hi_d = pol.pan_duration
                frac = min(1.0, rho) * 0.5 + 0.5 * r_cam.random()
                move = start_move(i, "recenter", c1, z1, r1, lo_d + (hi_d - lo_d) * frac, off_since, rho)
                off_since = None
        else:
            off_since = None
            t = tools[active]
            working_since = max(zoom_clock, t.work_start)
            if i >= t.move_start + t.move_len and i - working_since >= zoom_wait:
                zoom_clock = i
                zoom_wait = int(round(r_cam.uniform(*pol.zoom_in_after) * fps))
                if cam_z * 1.05 < zhi and r_cam.random() < pol.zoom_in_prob:
                    z1 = min(cam_z * r_cam.uniform(*pol.zoom_factor), zhi)
                    r1 = draw_roll()
                    resid = 0.5 * pol.recenter_residual * hd * math.sqrt(r_cam.random())
                    ang = r_cam.uniform(0, 2 * math.pi)
                    target_img = crop_c + resid * np.array([math.cos(ang), math.sin(ang)])
                    c1 = geo.center_for(tips_w[i, active], target_img, z1, r1, cam_c)
                    move = start_move(i, "zoom_in", c1, z1, r1, r_cam.uniform(*pol.zoom_duration), i, rho)

    focus = tips_w[np.arange(n), active_arr]
    tips_w, jaw = tips_w[:, :n_visible], jaw[:, :n_visible]
    tips = _apply(np.linalg.inv(camera)[:, None], tips_w) if n_visible else np.zeros((n, 0, 2))
    for ev in events:
        ev["end"] = min(ev["end"], n - 1)
        if not n_visible:
            ev["tool"] = -1
    entries = np.stack([t.entry for t in tools])[:n_visible].reshape(-1, 2)
    return Trajectory(
        size=config.size, world_size=geo.world_size, circle=circle, crop_box=box, camera=camera, params=params,
        tips_world=tips_w, tips=tips, entries_world=entries, jaw=jaw, active=active_arr if n_visible else
        np.full(n, -1, dtype=np.int64), events=events, tool_width=tm.width * w,
        focus_world=focus, focus=_apply(np.linalg.inv(camera), focus[:, None])[:, 0],
    )


# --------------------------------------------------------------------------------------------------------
# the world texture
# --------------------------------------------------------------------------------------------------------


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
    jit = lambda c, s=0.05: np.clip(np.asarray(c) * (1 + rng.normal(0, s, 3)), 0, 1).astype(np.float32)  # noqa: E731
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
            ax = max(1, int(round(rng.uniform(0.8, 4.0) * u * (rng.uniform(2, 5) if big_spot and rng.random() < 0.3 else 1))))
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
    for s in range(steps):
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
    """uint8 RGB images from images, videos (up to 12 frames each) and .npy arrays ((N,)H,W,3)."""
    out: list[np.ndarray] = []
    for p in paths:
        path = Path(p)
        if not path.exists():
            raise ConfigError(f"synth texture {path}: no such file")
        suf = path.suffix.lower()
        if suf == ".npy":
            arr = np.load(path, mmap_mode="r")
            if arr.ndim == 3:
                arr = arr[None]
            if arr.ndim != 4 or arr.shape[-1] != 3:
                raise ConfigError(f"synth texture {path}: expected (N, H, W, 3) or (H, W, 3), got {arr.shape}")
            out.extend(np.ascontiguousarray(_to_uint8(a)) for a in arr)
        elif suf in VIDEO_SUFFIXES:
            try:
                count = probe(path).frame_count
                want = set(np.linspace(0, max(0, count - 1), min(12, max(1, count))).round().astype(int).tolist())
                for i, fr in enumerate(iter_frames(path, stop=max(want) + 1)):
                    if i in want:
                        out.append(_inner_region(fr))
            except VideoError as e:
                raise ConfigError(f"synth texture: {e}") from None
        else:
            img = cv2.imread(str(path), cv2.IMREAD_COLOR)
            if img is None:
                raise ConfigError(f"synth texture {path}: not a readable image")
            out.append(_inner_region(cv2.cvtColor(img, cv2.COLOR_BGR2RGB)))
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


def _mosaic_world(images: list[np.ndarray], shape: tuple[int, int], rng: np.random.Generator, frame_w: int) -> np.ndarray:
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


# --------------------------------------------------------------------------------------------------------
# rendering
# --------------------------------------------------------------------------------------------------------


class _Renderer:
    """Renders frame ``i`` of a trajectory: world through the camera, deformation, tools, optics, overlay."""

    def __init__(self, config: SynthConfig, traj: Trajectory, seed: int | np.random.SeedSequence):
        _, _, _, r_tex, r_ren = _streams(seed)
        self.cfg = config
        self.traj = traj
        h, w = config.size
        self.size = (h, w)
        self.u = w / 1280.0
        self.world = _make_world(config, traj.world_size, r_tex)
        self.rng = r_ren
        fps = config.fps

        xs = np.arange(w, dtype=np.float32)
        ys = np.arange(h, dtype=np.float32)
        self.X, self.Y = np.meshgrid(xs, ys)
        self.mx = np.empty((h, w), dtype=np.float32)
        self.my = np.empty((h, w), dtype=np.float32)
        self.tmp = np.empty((h, w), dtype=np.float32)

        # deformation: standing waves in world coordinates, evaluated on a coarse grid of image points
        g = 16
        self.hc, self.wc = max(2, int(math.ceil(h / g))), max(2, int(math.ceil(w / g)))
        cx = (np.arange(self.wc) + 0.5) * w / self.wc - 0.5
        cy = (np.arange(self.hc) + 0.5) * h / self.hc - 0.5
        CX, CY = np.meshgrid(cx, cy)
        self.coarse = np.stack([CX, CY], axis=-1).astype(np.float64)
        amp_total = config.deformation_px * self.u
        shares = np.array([0.6, 0.3, 0.1])
        self.d_amp = amp_total * shares
        self.d_f = np.array([r_ren.uniform(0.2, 0.3), r_ren.uniform(0.05, 0.12), r_ren.uniform(1.0, 1.4)])
        self.d_ph = r_ren.uniform(0, 2 * math.pi, 3)
        lam = r_ren.uniform(0.5, 1.2, 3) * w
        kang = r_ren.uniform(0, 2 * math.pi, 3)
        self.d_k = np.stack([np.cos(kang), np.sin(kang)], axis=1) * (2 * math.pi / lam)[:, None]
        self.d_psi = r_ren.uniform(0, 2 * math.pi, 3)
        pang = r_ren.uniform(0, 2 * math.pi, 3)
        self.d_e = np.stack([np.cos(pang), np.sin(pang)], axis=1)

        # optics: circle (anti-aliased) x vignetting, black level outside, noise bank, flicker
        c = traj.circle
        rr = np.sqrt((self.X - c.center_x) ** 2 + (self.Y - c.center_y) ** 2)
        edge = np.clip((c.radius - rr) / max(1.0, 1.5 * self.u) + 0.5, 0.0, 1.0)
        vig = 1.0 - config.vignette * np.clip(rr / c.radius, 0, 1) ** 2.5
        self.mask = np.repeat((edge * vig * 255.0 + 0.5).astype(np.uint8)[..., None], 3, axis=2)
        outside = (1.0 - edge)
        black = (3.0 + r_ren.uniform(0, 3.0, (h, w))) * outside
        self.black = np.repeat(black.astype(np.uint8)[..., None], 3, axis=2)
        self.noise_bank: list[tuple[np.ndarray, np.ndarray]] = []
        if config.noise > 0:
            for _ in range(6):
                nz = r_ren.standard_normal((h, w, 3), dtype=np.float32) * config.noise
                self.noise_bank.append((np.clip(nz, 0, 255).astype(np.uint8), np.clip(-nz, 0, 255).astype(np.uint8)))
        self.fl_f = r_ren.uniform(0.3, 2.5, 2)
        self.fl_ph = r_ren.uniform(0, 2 * math.pi, 2)

        # instruments' looks
        self.tool_looks = []
        for _ in range(traj.n_tools):
            dark = r_ren.random() < config.tool_motion.dark_shaft_prob
            metal = np.clip(np.array([0.62, 0.64, 0.67]) * (1 + r_ren.normal(0, 0.05, 3)), 0, 1)
            shaft = np.array([0.10, 0.10, 0.11]) if dark else metal
            jaws = metal * 0.9 if dark else np.array([0.17, 0.17, 0.18])
            self.tool_looks.append({"shaft": shaft, "jaws": jaws, "dark": dark,
                                    "stripe": r_ren.uniform(-0.45, -0.2)})

        # overlay: timestamp text and a grey box, each in a corner fully outside the circle
        self.overlay_text = None
        self.overlay_box = None
        self.t0 = int(r_ren.integers(0, 3 * 3600))
        self.fps = fps
        if config.overlay:
            self._place_overlay(r_ren)

    # -- overlay ------------------------------------------------------------------------------------------
    def _place_overlay(self, rng: np.random.Generator) -> None:
        h, w = self.size
        c = self.traj.circle
        scale = 0.75 * self.u * 1.0
        thick = max(1, int(round(2 * self.u)))
        (tw, th), base = cv2.getTextSize("00:00:00", cv2.FONT_HERSHEY_SIMPLEX, scale, thick)
        m = int(round(12 * self.u)) + 2

        def outside(x0: float, y0: float, x1: float, y1: float) -> bool:
            qx = min(max(c.center_x, x0), x1)
            qy = min(max(c.center_y, y0), y1)
            return math.hypot(qx - c.center_x, qy - c.center_y) > c.radius + 3

        def corner_rect(corner: int, bw: int, bh: int) -> tuple[int, int, int, int]:
            x0 = m if corner in (0, 3) else w - m - bw
            y0 = m if corner in (0, 1) else h - m - bh
            return x0, y0, x0 + bw, y0 + bh

        corners = list(rng.permutation(4))
        for k in corners:
            x0, y0, x1, y1 = corner_rect(int(k), tw, th + base)
            if outside(x0, y0, x1, y1):
                self.overlay_text = ((x0, y1 - base), scale, thick)
                corners.remove(k)
                break
        bw, bh = int(round(70 * self.u)) + 4, int(round(26 * self.u)) + 3
        for k in corners:
            x0, y0, x1, y1 = corner_rect(int(k), bw, bh)
            if outside(x0, y0, x1, y1):
                self.overlay_box = (x0, y0, x1, y1, int(rng.integers(90, 150)))
                break

    def _draw_overlay(self, img: np.ndarray, i: int) -> None:
        if self.overlay_text is not None:
            org, scale, thick = self.overlay_text
            s = self.t0 + int(i / self.fps)
            txt = f"{s // 3600:02d}:{s // 60 % 60:02d}:{s % 60:02d}"
            cv2.putText(img, txt, org, cv2.FONT_HERSHEY_SIMPLEX, scale, (235, 235, 235), thick, cv2.LINE_AA)
        if self.overlay_box is not None:
            x0, y0, x1, y1, g = self.overlay_box
            cv2.rectangle(img, (x0, y0), (x1 - 1, y1 - 1), (g, g, g), -1)

    # -- tools --------------------------------------------------------------------------------------------
    def _draw_tool(self, img: np.ndarray, Tinv: np.ndarray, entry: np.ndarray, tip: np.ndarray, jaw: float,
                   look: dict) -> None:
        wd = self.traj.tool_width
        d = tip - entry
        d = d / (np.linalg.norm(d) + 1e-9)
        nrm = np.array([-d[1], d[0]])
        L_jaw = 1.2 * wd
        J = tip - d * L_jaw
        far = J - d * min(np.linalg.norm(J - entry), 2.5 * math.hypot(*self.size))  # long enough to leave the view
        w_far = 1.5 * wd

        def poly(pts_world: np.ndarray, color: np.ndarray) -> None:
            p = _apply(Tinv, pts_world)
            if not np.all(np.isfinite(p)) or np.abs(p).max() > 1e6:
                return
            col = tuple(float(v) for v in np.clip(color * 255.0, 0, 255))
            cv2.fillConvexPoly(img, (p * 16.0).round().astype(np.int32), col, cv2.LINE_AA, shift=4)

        shaft = look["shaft"]
        stripe = look["stripe"]
        # shaft: base quad, then strips with a cylindrical shading profile and a specular stripe
        poly(np.array([J + nrm * wd / 2, far + nrm * w_far / 2, far - nrm * w_far / 2, J - nrm * wd / 2]), shaft * 0.5)
        n_strips = 10
        edges = np.linspace(-1.0, 1.0, n_strips + 1)
        for a, b in zip(edges[:-1], edges[1:]):
            s = 0.5 * (a + b)
            lum = 0.35 + 0.65 * math.sqrt(max(0.0, 1 - s * s))
            spec = (0.9 if not look["dark"] else 0.5) * math.exp(-((s - stripe) / 0.13) ** 2)
            color = np.clip(shaft * lum + spec, 0, 1)
            poly(np.array([J + nrm * wd / 2 * a, far + nrm * w_far / 2 * a, far + nrm * w_far / 2 * b,
                           J + nrm * wd / 2 * b]), color)
        # joint ring
        ring = J - d * 0.3 * wd
        poly(np.array([J + nrm * wd * 0.5, ring + nrm * wd * 0.5, ring - nrm * wd * 0.5, J - nrm * wd * 0.5]),
             np.clip(look["jaws"] * 0.7 + 0.25, 0, 1))
        # jaws: two blunt tapered blades hinged at J, opening by up to 22 degrees each
        alpha = math.radians(22.0) * jaw
        for sgn in (-1.0, 1.0):
            ca, sa = math.cos(sgn * alpha), math.sin(sgn * alpha)
            dj = np.array([ca * d[0] - sa * d[1], sa * d[0] + ca * d[1]])
            mj = np.array([-dj[1], dj[0]]) * sgn  # points away from the other blade
            base = J + nrm * sgn * wd * 0.22
            tipc = base + dj * L_jaw
            blade = np.array([base + mj * wd * 0.26, tipc + mj * wd * 0.16, tipc + dj * wd * 0.1 - mj * wd * 0.02,
                              tipc - mj * wd * 0.2, base - mj * wd * 0.24])
            poly(blade, look["jaws"])
            hl = np.array([base + mj * wd * 0.2, tipc + mj * wd * 0.12, tipc + mj * wd * 0.05, base + mj * wd * 0.1])
            poly(hl, np.clip(look["jaws"] * 1.5 + 0.15, 0, 1))

    # -- frame --------------------------------------------------------------------------------------------
    def render(self, i: int) -> np.ndarray:
        cfg = self.cfg
        T = self.traj.camera[i]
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
        if cfg.deformation and cfg.deformation_px > 0:
            wpts = _apply(T, self.coarse)  # (hc, wc, 2) world points
            ts = i / cfg.fps
            disp = np.zeros(wpts.shape, dtype=np.float64)
            for k in range(3):
                amp = self.d_amp[k] * math.sin(2 * math.pi * self.d_f[k] * ts + self.d_ph[k])
                wave = np.cos(wpts @ self.d_k[k] + self.d_psi[k]) * amp
                disp += wave[..., None] * self.d_e[k]
            full = cv2.resize(disp.astype(np.float32), (self.size[1], self.size[0]), interpolation=cv2.INTER_LINEAR)
            mx += full[..., 0]
            my += full[..., 1]
        img = cv2.remap(self.world, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT_101)

        if self.traj.n_tools:
            Tinv = np.linalg.inv(T)
            # draw the assisting tool first, the active one on top
            order = sorted(range(self.traj.n_tools), key=lambda k: k == self.traj.active[i])
            for k in order:
                self._draw_tool(img, Tinv, self.traj.entries_world[k], self.traj.tips_world[i, k],
                                float(self.traj.jaw[i, k]), self.tool_looks[k])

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
        self._draw_overlay(img, i)
        return img


# --------------------------------------------------------------------------------------------------------
# files
# --------------------------------------------------------------------------------------------------------


@dataclass
class SynthVideo:
    """One synthetic video: its files and what happened in it.

    ``camera`` is ``T_t`` (image -> world, float64 ``(n, 3, 3)``), ``tips`` the instrument tips in frame pixels
    ``(n, k, 2)`` (``tips_crop()`` in 240x320 crop pixels), ``events`` the camera moves (see :class:`Trajectory`).
    ``skipped`` is true when :func:`synthesize` found the video complete and did not render it again
    (the arrays are then re-simulated, which is exact).
    """

    video_id: str
    video_path: Path
    motion_path: Path
    sidecar_path: Path
    camera_path: Path | None
    seed: int | np.random.SeedSequence
    config: SynthConfig
    trajectory: Trajectory
    skipped: bool = False

    @property
    def n_frames(self) -> int:
        return self.trajectory.n_frames

    @property
    def circle(self) -> Circle:
        return self.trajectory.circle

    @property
    def crop_box(self) -> CropBox:
        return self.trajectory.crop_box

    @property
    def camera(self) -> np.ndarray:
        return self.trajectory.camera

    @property
    def tips(self) -> np.ndarray:
        return self.trajectory.tips

    @property
    def events(self) -> list[dict]:
        return self.trajectory.events

    def tips_crop(self) -> np.ndarray:
        """Tips in crop pixels ``(n, k, 2)``."""
        return _apply(self.crop_box.source_to_crop(), self.tips)

    def still_fraction(self, step: int | None = None) -> float:
        """Fraction of pairs ``(t, t+step)`` (default ``config.step``) with exactly zero camera motion."""
        return still_fraction(self.camera, self.config.step if step is None else step)


def _paths(out_dir: Path, video_id: str) -> dict[str, Path]:
    return {
        "video": out_dir / f"{video_id}.mp4",
        "motion": out_dir / f"{video_id}.motion.parquet",
        "camera": out_dir / f"{video_id}.camera.npy",
        "sidecar": out_dir / f"{video_id}.json",
    }


def _seed_json(seed: int | np.random.SeedSequence) -> Any:
    if isinstance(seed, np.random.SeedSequence):
        return {"entropy": int(seed.entropy), "spawn_key": [int(k) for k in seed.spawn_key]}  # type: ignore[arg-type]
    return int(seed)


def is_complete(out_dir: str | os.PathLike, video_id: str, config: SynthConfig,
                seed: int | np.random.SeedSequence) -> bool:
    """Whether ``out_dir/{video_id}`` was fully written by :func:`synthesize_video` with this config and seed."""
    p = _paths(Path(out_dir), video_id)
    need = [p["video"], p["motion"], p["sidecar"]] + ([p["camera"]] if config.store_camera else [])
    if not all(q.is_file() and q.stat().st_size > 0 for q in need):
        return False
    try:
        meta = json.loads(p["sidecar"].read_text())[SIDECAR_KEY]
    except (OSError, ValueError, KeyError, TypeError):
        return False
    want_cfg = json.loads(json.dumps(config.to_dict()))
    return (meta.get("version") == SIDECAR_VERSION and meta.get("video") == video_id
            and meta.get("seed") == _seed_json(seed) and meta.get("frames") == config.n_frames
            and meta.get("config") == want_cfg)


def _progress_fn(progress: Any, total: int, description: str = "synthesize") -> Callable[[int], None] | None:
    """``done_frames -> None`` for a callable(done, total), an ``endomotion.utils.progress.Progress``
    (``task``/``advance``) or a rich ``Progress`` (``add_task``/``update``)."""
    if progress is None:
        return None
    if hasattr(progress, "task") and hasattr(progress, "advance"):  # endomotion.utils.progress.Progress
        tid = progress.task(description, total=total)
        state = [0]

        def advance(done: int) -> None:
            if done > state[0]:
                progress.advance(tid, done - state[0])
                state[0] = done

        return advance
    if hasattr(progress, "add_task") and hasattr(progress, "update"):  # rich.progress.Progress
        task = progress.add_task(description, total=total)
        return lambda done: progress.update(task, completed=done)
    if callable(progress):
        return lambda done: progress(done, total)
    raise TypeError("progress must be a callable(done, total), an endomotion Progress or a rich Progress")


def synthesize_video(
    out_dir: str | os.PathLike,
    video_id: str,
    config: SynthConfig | None = None,
    seed: int | np.random.SeedSequence = 0,
    *,
    camera_path: np.ndarray | Callable[[int], np.ndarray] | None = None,
    progress: Any = None,
) -> SynthVideo:
    """Render one synthetic video with its ground truth.

    Writes ``out_dir/{video_id}.mp4`` (atomically, first), ``.motion.parquet`` (one row per frame ``t`` with
    ``t + step < n``: duv in 240x320 crop pixels of ``crop_box_for_circle(circle, size)``), ``.camera.npy``
    (``T_t``, if ``config.store_camera``) and the ``.json`` sidecar (last).

    Args:
        config: defaults to :class:`SynthConfig()`.
        seed: the video's seed (the same seed and config give the same video).
        camera_path: scripted camera instead of the policy (see :func:`simulate`).
        progress: optional ``callable(done_frames, total_frames)``, an ``endomotion.utils.progress.Progress``
            or a rich ``Progress``.
    """
    config = config or SynthConfig()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    p = _paths(out, video_id)
    for key in ("sidecar", "motion", "camera"):  # a stale sidecar must never describe a new video
        p[key].unlink(missing_ok=True)
    traj = simulate(config, seed, camera_path=camera_path)
    renderer = _Renderer(config, traj, seed)
    n = traj.n_frames
    tick = _progress_fn(progress, n)
    with VideoWriter(p["video"], config.fps, crf=config.crf) as writer:
        _encode_pipelined(writer, (renderer.render(i) for i in range(n)), tick)
    _write_ground_truth(p, video_id, config, seed, traj)
    return SynthVideo(video_id, p["video"], p["motion"], p["sidecar"], p["camera"] if config.store_camera else None,
                      seed, config, traj)


def _encode_pipelined(writer: VideoWriter, frames: Any, tick: Callable[[int], None] | None) -> None:
    """Render (this thread) and encode (a worker thread) in parallel; OpenCV and FFmpeg release the GIL.

    An error on either side stops both and is raised here (the writer then discards its temporary file).
    """
    q: queue.Queue = queue.Queue(maxsize=4)
    errors: list[BaseException] = []

    def work() -> None:
        try:
            while (item := q.get()) is not None:
                writer.write(item)
        except BaseException as e:  # noqa: BLE001 - re-raised in the caller's thread
            errors.append(e)
            while q.get() is not None:  # keep the producer from blocking
                pass

    th = threading.Thread(target=work, name="endomotion-synth-encode", daemon=True)
    th.start()
    try:
        for i, frame in enumerate(frames):
            if errors:
                break
            q.put(frame)
            if tick is not None:
                tick(i + 1)
    finally:
        q.put(None)
        th.join()
    if errors:
        raise errors[0]


def _write_ground_truth(p: dict[str, Path], video_id: str, config: SynthConfig, seed: Any, traj: Trajectory) -> None:
    step = int(config.step)
    duv = ground_truth_duv(traj.camera, step, traj.crop_box)
    m = duv.shape[0]
    h, w = config.size
    meta = {
        "producer": "endomotion synth",
        "estimator": "truth",
        "resolution": f"{WORK_SIZE[0]}x{WORK_SIZE[1]}",
        "seed": json.dumps(_seed_json(seed)),
        "camera": config.camera,
        "source_size": f"{h}x{w}",
        "fps": f"{config.fps:g}",
    }
    table = MotionTable(np.full(m, video_id, dtype=object), np.arange(m, dtype=np.int64), step, duv, None, meta)
    write_motion_table(p["motion"], table)
    if config.store_camera:
        with atomic_path(p["camera"]) as tmp, open(tmp, "wb") as fh:
            np.save(fh, traj.camera.astype(np.float64))
    sidecar = {
        SIDECAR_KEY: {
            "version": SIDECAR_VERSION,
            "video": video_id,
            "seed": _seed_json(seed),
            "size": [h, w],
            "fps": float(config.fps),
            "frames": traj.n_frames,
            "step": step,
            "circle": traj.circle.to_dict(),
            "crop_box": traj.crop_box.to_dict(),
            "camera": config.camera,
            "world_size": list(traj.world_size),
            "n_tools": traj.n_tools,
            "still_fraction": {"step_1": still_fraction(traj.camera, 1), f"step_{step}": still_fraction(traj.camera, step)},
            "events": traj.events,
            "config": config.to_dict(),
        }
    }
    atomic_write_json(p["sidecar"], sidecar)


def video_seeds(seed: int, videos: int) -> list[int]:
    """Per-video seeds: ``SeedSequence(seed).spawn(videos)``, each turned into a 63-bit int."""
    kids = np.random.SeedSequence(int(seed)).spawn(int(videos))
    return [int(k.generate_state(1, np.uint64)[0] >> np.uint64(1)) for k in kids]


def synthesize(
    out_dir: str | os.PathLike,
    *,
    videos: int,
    seconds: float,
    seed: int,
    config: SynthConfig | None = None,
    prefix: str = "synth",
    progress: Any = None,
) -> list[SynthVideo]:
    """Render ``videos`` synthetic videos ``{prefix}_{k:03d}`` of ``seconds`` each into ``out_dir`` (resumable).

    Videos whose files are complete for the same config and seed are skipped (their arrays re-simulated).

    Args:
        seed: base seed; per-video seeds come from :func:`video_seeds` (different seeds give disjoint videos).
        config: defaults to :class:`SynthConfig()`; ``seconds`` overrides ``config.seconds``.
        progress: optional ``callable(done_frames, total_frames)`` over all videos, an
            ``endomotion.utils.progress.Progress`` (one task) or a rich ``Progress``.
    """
    if videos < 0:
        raise ConfigError(f"videos must be >= 0, got {videos}")
    config = dataclasses.replace(config or SynthConfig(), seconds=float(seconds))
    out = Path(out_dir)
    seeds = video_seeds(seed, videos)
    n = config.n_frames
    tick = _progress_fn(progress, n * videos, f"synthesize {prefix}")
    results: list[SynthVideo] = []
    for k, s in enumerate(seeds):
        vid = f"{prefix}_{k:03d}"
        if is_complete(out, vid, config, s):
            p = _paths(out, vid)
            traj = simulate(config, s)
            results.append(SynthVideo(vid, p["video"], p["motion"], p["sidecar"],
                                      p["camera"] if config.store_camera else None, s, config, traj, skipped=True))
        else:
            sub = None if tick is None else (lambda done, total, base=k * n: tick(base + done))
            results.append(synthesize_video(out, vid, config, s, progress=sub))
        if tick is not None:
            tick((k + 1) * n)
    return results
