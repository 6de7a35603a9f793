"""The parts of the simulation of one synthetic video, frame by frame and without pixels: camera assistant and
instruments.

:func:`~.simulate.simulate` lays a video out (field of view, number of tools, trocars, start roll) and then runs a short
loop over the frames. Per frame ``i``:

1. :meth:`CameraAssistant.advance` gives the camera ``T_i`` (the current move's pose; a move decided at frame
   ``i`` changes the camera from frame ``i+1`` on);
2. :meth:`Instruments.step` moves every :class:`Instrument` (working jitter, stroke and jaws, or a minimum-jerk
   relocation) and says which tool the camera follows;
3. :meth:`CameraAssistant.step` decides from the followed tip: start a re-centring after the reaction delay,
   zoom in on a tool that works in one place, or stay still (the policy of ``docs/synth.md``).

Each object holds its own state and draws from its own stream (``_streams``: layout, camera, tools), so the
order of the draws - which the golden tests pin, and every documented figure depends on - is the order of
these calls. Distances are in crop half-diagonals and durations in seconds unless noted; the constants below
are the policy's fixed choices (the tunable ones are fields of :class:`CameraPolicy` and :class:`ToolMotion`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ...fov.crop import Circle, CropBox
from .camera import _apply, _Geometry, min_jerk
from .config import CameraPolicy, SynthConfig, ToolMotion

__all__ = ["Trajectory", "Scene", "Instrument", "Instruments", "CameraMove", "CameraAssistant"]

# ---- layout (layout stream)
TROCAR_RADIUS = 1.05  # trocars lie this many world half-diagonals from the world centre: off the plane, never in view
TROCAR_DIRECTIONS = ((-0.6, 1.2), (math.pi - 1.2, math.pi + 0.6))  # radians from the world centre: right, left ...
TROCAR_SWAP_PROB = 0.5  # ... the two swapped with this probability (the active tool then enters from the left)

# ---- instruments (tool stream)
START_DISTANCE = ((0.05, 0.3), (0.3, 0.6))  # start tip distance from the crop centre: active tool, assisting tool
START_SPREAD = 0.8  # start tip direction: its trocar's direction +- this, radians
FIRST_WORK_FRACTION = (0.3, 1.0)  # the first working phase is this part of a drawn one (tools start mid-work)
JITTER_COMPONENTS = 3  # sinusoids summed into the working jitter (amplitudes: ToolMotion.jitter split at random)
JITTER_FREQUENCY = (0.15, 1.2)  # Hz of each jitter sinusoid
STROKE_FREQUENCY = (0.2, 0.8)  # Hz of the back-and-forth stroke along the shaft
FAR_CANDIDATES = 8  # off-centre targets tried per far relocation: the first the camera can centre on is taken
FAR_SPREAD = 1.4  # a far target lies on the tool's trocar side, within +- this of its direction, radians
NEAR_LIMIT = 0.8  # local steps keep the active tip within this fraction of recenter_threshold (no re-centring) ...
ASSIST_NEAR_LIMIT = 0.75  # ... and the assisting tip within this distance
MIN_MOVE_FRAMES = 2  # the shortest relocation or camera move, frames
JAW_MEAN, JAW_SWING = 0.5, 0.75  # jaw opening: clip(mean + swing sin(...), 0, 1): fully open or shut part of a cycle

# ---- camera assistant (camera stream)
ZOOMED_IN = 1.02  # above this magnification a far re-centring zooms out with zoom_out_prob, else wide_zoom_out_prob
ZOOM_HEADROOM = 1.05  # a zoom-in is only considered while magnification x this is below zoom_range[1]
ZOOM_IN_RESIDUAL = 0.5  # a zoom-in re-centres to within this fraction of recenter_residual
LEVEL_ROLL_DEG = 3.0  # a roll change from beyond this roll (degrees) ...
LEVEL_PROB = 0.7  # ... turns back towards level with this probability (else either way)
PAN_DISTANCE_SHARE = 0.5  # a pan's place in pan_duration: this share set by the tip distance, the rest random
SAME_ZOOM = 1e-9  # zoom changes below this count as none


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
        cue_on: ``(n,)`` bool: the camera assistant's reaction clock runs after frame ``i``'s decision
            (:attr:`CameraAssistant.reacting`): the followed tip is off-centre and a re-centring will start
            once the delay has run out (frames ``trigger .. start - 1`` of a "recenter" event, unless the tip
            comes back first). The renderer draws the anticipation cue on these frames (``policy.cue > 0``).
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
    cue_on: np.ndarray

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


@dataclass(frozen=True, eq=False)
class Scene:
    """What the camera assistant and the instruments share: the world geometry and the crop they aim at.

    Attributes:
        geo: world size, camera construction, feasible camera centres and tip region.
        crop_center: ``(2,)`` centre of the crop ``prepare`` takes, frame pixels.
        half_diagonal: the crop's half-diagonal in pixels: the unit of the policy's distances.
        fps: frame rate (durations in seconds -> frames).
        frame_width: ``W`` in pixels: the unit of the tools' jitter and stroke.
    """

    geo: _Geometry
    crop_center: np.ndarray
    half_diagonal: float
    fps: float
    frame_width: int

    @classmethod
    def for_crop(cls, config: SynthConfig, box: CropBox) -> Scene:
        crop_c = np.array([box.x0 + box.w / 2.0 - 0.5, box.y0 + box.h / 2.0 - 0.5])
        return cls(_Geometry(config, crop_c), crop_c, 0.5 * math.hypot(box.w, box.h), float(config.fps),
                   config.size[1])

    def frames(self, seconds: float) -> int:
        """``round(seconds * fps)``."""
        return int(round(seconds * self.fps))

    def polar(self, rho: float, ang: float) -> np.ndarray:
        """The frame point ``(2,)`` at ``rho`` pixels from the crop centre in direction ``ang`` (radians)."""
        return self.crop_center + rho * np.array([math.cos(ang), math.sin(ang)])


class Instrument:
    """One instrument: a trocar and a tip in world pixels (so it moves with the scene when the camera moves).

    It alternates *working* phases (jitter, a stroke along the shaft, jaws opening and closing, around a fixed
    anchor) and *relocations* (a minimum-jerk move of the anchor to a new target: far, off-centre, or a local
    step). :meth:`step` advances it by one frame. All draws come from ``rng`` (the tool stream), in this order:
    start position, first working phase, jitter, stroke and jaw rhythms, then one relocation at a time.

    Args:
        scene: geometry and crop shared with the camera.
        motion: the tool parameters.
        rng: the tool stream (shared by the tools of a video, in tool order).
        direction: direction of the trocar from the world centre, radians.
        assist: the second (assisting) tool: works longer, rarely goes far.
        camera: ``(3, 3)`` the camera at frame 0 (places the start tip near the crop centre).
        recenter_threshold: the policy's, bounds the active tool's local steps.
    """

    def __init__(self, scene: Scene, motion: ToolMotion, rng: np.random.Generator, direction: float, assist: bool,
                 camera: np.ndarray, recenter_threshold: float):
        self.scene, self.motion, self.rng, self.assist = scene, motion, rng, assist
        geo, hd = scene.geo, scene.half_diagonal
        R_entry = 0.5 * math.hypot(*geo.world_size) * TROCAR_RADIUS
        self.entry = geo.wc + R_entry * np.array([math.cos(direction), math.sin(direction)])  # (2,) world px
        rho = rng.uniform(*START_DISTANCE[int(assist)])
        ang = direction + rng.uniform(-START_SPREAD, START_SPREAD)
        start = geo.clamp_tip(_apply(camera, scene.polar(rho * hd, ang)))
        self.a0, self.a1 = start.copy(), start.copy()  # anchor: from, to (world px)
        self.move_start = 0  # frame the current relocation started
        self.move_len = 0  # its length in frames (0: none yet)
        self.work_start = 0  # frame the current working phase started
        self.near_limit = ASSIST_NEAR_LIMIT if assist else NEAR_LIMIT * recenter_threshold
        w, wd = scene.frame_width, self._work_duration()
        self.next_change = int(round(rng.uniform(*FIRST_WORK_FRACTION) * rng.uniform(*wd) * scene.fps))
        self.jit_f = rng.uniform(*JITTER_FREQUENCY, JITTER_COMPONENTS)  # (3,) Hz
        self.jit_ph = rng.uniform(0, 2 * math.pi, (JITTER_COMPONENTS, 2))  # (3, 2) phases in x, y
        self.jit_a = rng.dirichlet(np.ones(JITTER_COMPONENTS)) * motion.jitter * w  # (3,) px
        self.stroke_f = rng.uniform(*STROKE_FREQUENCY)
        self.stroke_ph = rng.uniform(0, 2 * math.pi)
        self.jaw_f = rng.uniform(*motion.jaw_rate)
        self.jaw_ph = rng.uniform(0, 2 * math.pi)

    def _work_duration(self) -> tuple[float, float]:
        return self.motion.assist_work_duration if self.assist else self.motion.work_duration

    def relocating(self, i: int) -> bool:
        """Whether a relocation is under way at frame ``i`` (it ends at ``move_start + move_len``)."""
        return i < self.move_start + self.move_len

    def working_since(self, i: int) -> int | None:
        """The frame the current working phase started, ``None`` while relocating."""
        return None if self.relocating(i) else self.work_start

    def anchor(self, i: int) -> np.ndarray:
        """``(2,)`` world px: the working position, moving along a minimum-jerk path while relocating."""
        if self.move_len > 0 and i < self.move_start + self.move_len:
            s = float(min_jerk((i - self.move_start) / self.move_len))
            return self.a0 + (self.a1 - self.a0) * s
        return self.a1

    def moving_weight(self, i: int) -> float:
        """0 while working, rising to 1 halfway through a relocation (the jaws close while moving)."""
        if self.move_len > 0 and self.move_start <= i < self.move_start + self.move_len:
            return math.sin(math.pi * (i - self.move_start) / self.move_len)
        return 0.0

    def tip(self, i: int) -> np.ndarray:
        """``(2,)`` world px: anchor + jitter + the stroke along the shaft."""
        ts = i / self.scene.fps
        a = self.anchor(i)
        j = np.array([
            np.sum(self.jit_a * np.sin(2 * math.pi * self.jit_f * ts + self.jit_ph[:, 0])),
            np.sum(self.jit_a * np.sin(2 * math.pi * self.jit_f * ts + self.jit_ph[:, 1])),
        ])
        d = a - self.entry
        d = d / (np.linalg.norm(d) + 1e-9)
        amp = self.motion.stroke * self.scene.frame_width
        stroke = amp * math.sin(2 * math.pi * self.stroke_f * ts + self.stroke_ph)
        return a + j + d * stroke

    def jaw(self, i: int) -> float:
        """Jaw opening in ``[0, 1]``."""
        osc = JAW_MEAN + JAW_SWING * math.sin(2 * math.pi * self.jaw_f * i / self.scene.fps + self.jaw_ph)
        return float(np.clip(osc, 0.0, 1.0)) * (1.0 - self.moving_weight(i))

    def step(self, i: int, T: np.ndarray) -> tuple[np.ndarray, float, bool]:
        """Advance to frame ``i`` under the camera ``T`` ``(3, 3)``: relocate when the working phase is over.

        Returns:
            the tip ``(2,)`` in world px, the jaw opening, and whether the tool now wants the camera (a far
            relocation of the active tool, or of the assisting one with probability ``switch_prob``).
        """
        wants_camera = False
        if i >= self.next_change and not self.relocating(i):
            wants_camera = self._relocate(i, T)
        return self.tip(i), self.jaw(i), wants_camera

    def _relocate(self, i: int, T: np.ndarray) -> bool:
        sc, tm, rng = self.scene, self.motion, self.rng
        crop_c, hd = sc.crop_center, sc.half_diagonal
        Tinv = np.linalg.inv(T)
        cur_img = _apply(Tinv, self.tip(i))
        entry_img = _apply(Tinv, self.entry)
        far = rng.random() < (tm.assist_far_prob if self.assist else tm.far_prob)
        side = math.atan2(entry_img[1] - crop_c[1], entry_img[0] - crop_c[0])
        wants_camera = False
        if far:
            target = self._far_target(T, Tinv, side)
            wants_camera = not self.assist or rng.random() < tm.switch_prob
        else:
            step_ = rng.uniform(*tm.near_distance) * hd
            ang = rng.uniform(0, 2 * math.pi)
            target = cur_img + step_ * np.array([math.cos(ang), math.sin(ang)])
            off = target - crop_c
            lim = self.near_limit * hd
            nrm = np.linalg.norm(off)
            if nrm > lim:
                target = crop_c + off * (lim / nrm)
        self.a0 = self.anchor(i)
        self.a1 = sc.geo.clamp_tip(_apply(T, target))
        self.move_start = i
        self.move_len = max(MIN_MOVE_FRAMES, sc.frames(rng.uniform(*tm.relocate_duration)))
        self.work_start = i + self.move_len
        self.next_change = self.work_start + max(1, sc.frames(rng.uniform(*self._work_duration())))
        return wants_camera

    def _far_target(self, T: np.ndarray, Tinv: np.ndarray, side: float) -> np.ndarray:
        """An off-centre target (frame px), preferring one the camera can centre on (inside the tip region)."""
        sc, geo = self.scene, self.scene.geo
        best, best_d = None, -1.0
        for _ in range(FAR_CANDIDATES):
            rho = self.rng.uniform(*self.motion.far_distance)
            ang = side + self.rng.uniform(-FAR_SPREAD, FAR_SPREAD)
            cand = sc.polar(rho * sc.half_diagonal, ang)
            cw = _apply(T, cand)
            dist = float(np.linalg.norm(_apply(Tinv, geo.clamp_tip(cw)) - sc.crop_center))
            if np.array_equal(geo.clamp_tip(cw), cw):
                return cand
            if dist > best_d:
                best, best_d = cand, dist
        return best


class Instruments:
    """The instruments of a video and which of them the camera follows (``active``).

    Build with :meth:`place`. Without visible instruments :func:`simulate` still runs one: the invisible target
    the camera follows, so tool-free videos have the same camera statistics.
    """

    def __init__(self, tools: list[Instrument]):
        self.tools = tools
        self.active = 0  # the tool the camera follows: the first, or the second after one of its far relocations

    @classmethod
    def place(cls, scene: Scene, motion: ToolMotion, policy: CameraPolicy, n_tools: int,
              r_layout: np.random.Generator, r_tool: np.random.Generator, camera: np.ndarray) -> Instruments:
        """Draw the trocar directions (layout stream) and build ``n_tools`` (1 or 2) tools (tool stream)."""
        dirs = [r_layout.uniform(*d) for d in TROCAR_DIRECTIONS]
        if r_layout.random() < TROCAR_SWAP_PROB:
            dirs = [dirs[1], dirs[0]]
        return cls([Instrument(scene, motion, r_tool, dirs[k], k > 0, camera, policy.recenter_threshold)
                    for k in range(n_tools)])

    def step(self, i: int, T: np.ndarray) -> tuple[np.ndarray, np.ndarray, int]:
        """Advance every tool (in order) to frame ``i`` under the camera ``T``.

        Returns:
            tips ``(k, 2)`` in world px, jaw openings ``(k,)`` and the index of the followed tool.
        """
        tips = np.empty((len(self.tools), 2), dtype=np.float64)
        jaw = np.empty(len(self.tools), dtype=np.float64)
        for k, t in enumerate(self.tools):
            tips[k], jaw[k], wants_camera = t.step(i, T)
            if wants_camera:
                self.active = k
        return tips, jaw, self.active


@dataclass
class CameraMove:
    """One camera move: minimum-jerk from centre ``c0`` (world px), zoom ``z0`` (log-interpolated) and roll
    ``r0`` (radians) to ``c1, z1, r1`` over frames ``start .. start + length``."""

    start: int
    length: int
    c0: np.ndarray
    c1: np.ndarray
    z0: float
    z1: float
    r0: float
    r1: float

    def done(self, i: int) -> bool:
        return (i - self.start) / self.length >= 1.0

    def pose(self, i: int) -> tuple[np.ndarray, float, float]:
        """Centre ``(2,)``, zoom and roll at frame ``i`` (the end pose once done)."""
        tau = (i - self.start) / self.length
        if tau >= 1.0:
            return self.c1, self.z1, self.r1
        s = float(min_jerk(tau))
        c = self.c0 + (self.c1 - self.c0) * s
        z = float(math.exp(math.log(self.z0) + (math.log(self.z1) - math.log(self.z0)) * s))
        return c, z, self.r0 + (self.r1 - self.r0) * s


class CameraAssistant:
    """The simulated camera assistant (``docs/synth.md``): mostly still, it re-centres on the followed tip after
    the tip has been off-centre for a reaction delay, zooms in on a tool that works in one place for a while,
    zooms out after big relocations and rarely rolls. All draws come from ``rng`` (the camera stream).

    Per frame: :meth:`advance` gives the camera, :meth:`step` decides. The state: the camera pose
    (``center`` world px, ``zoom``, ``roll`` radians), the current ``move`` (or ``None``), the reaction clock
    (``off_since``, ``delay`` frames), the zoom clock (``zoom_clock``, ``zoom_wait`` frames) and ``events``.

    Args:
        scene: geometry and crop.
        policy: the policy parameters.
        rng: the camera stream.
        roll: start roll, radians (the centre starts at the world centre, zoom at 1).
        still: never move (``camera="still"``).
    """

    def __init__(self, scene: Scene, policy: CameraPolicy, rng: np.random.Generator, roll: float = 0.0,
                 still: bool = False):
        self.scene, self.policy, self.rng, self.still = scene, policy, rng, still
        self.center = scene.geo.wc.copy()
        self.zoom = 1.0
        self.roll = roll
        self.move: CameraMove | None = None
        self.off_since: int | None = None  # frame the followed tip left the comfort zone (None: it is inside)
        self.delay = 0  # reaction delay of the current event, frames
        self.zoom_clock = 0  # frame from which "working still" is counted
        self.zoom_wait = scene.frames(rng.uniform(*policy.zoom_in_after))
        self.events: list[dict] = []
        self.T = self.camera()

    def camera(self) -> np.ndarray:
        """``(3, 3)`` the camera of the current pose."""
        return self.scene.geo.T(self.center, self.zoom, self.roll)

    @property
    def params(self) -> tuple[float, float, float, float]:
        """Centre x, y (world px), zoom, roll (radians)."""
        return (self.center[0], self.center[1], self.zoom, self.roll)

    @property
    def reacting(self) -> bool:
        """Whether the reaction clock runs: the followed tip is off-centre and no move has started yet (after
        :meth:`step`, a re-centring starts once the delay has run out; it is off on the frame a move starts)."""
        return self.off_since is not None

    def advance(self, i: int) -> np.ndarray:
        """The camera ``(3, 3)`` at frame ``i``: the current move's pose (a finished move restarts the clocks)."""
        if self.move is not None:
            self.center, self.zoom, self.roll = self.move.pose(i)
            if self.move.done(i):
                self.move = None
                self.zoom_clock = i
                self.off_since = None
        self.T = self.camera()
        return self.T

    def step(self, i: int, tip: np.ndarray, tool: int, working_since: int | None) -> None:
        """Decide at frame ``i`` (after :meth:`advance`) from the followed tip ``(2,)`` in world px.

        Args:
            tool: the followed tool's index (recorded in the events).
            working_since: the frame its current working phase started, ``None`` while it relocates.
        """
        if self.still or self.move is not None:
            return
        sc = self.scene
        tip_img = _apply(np.linalg.inv(self.T), tip)
        rho = float(np.linalg.norm(tip_img - sc.crop_center) / sc.half_diagonal)
        if rho > self.policy.recenter_threshold:
            self._react(i, tip, tip_img, rho, tool)
        else:
            self.off_since = None
            if working_since is not None and i - max(self.zoom_clock, working_since) >= self.zoom_wait:
                self._zoom_in(i, tip, rho, tool)

    def _react(self, i: int, tip: np.ndarray, tip_img: np.ndarray, rho: float, tool: int) -> None:
        """The tip is off-centre: start the reaction clock, and re-centre once it has run out."""
        pol, rng, hd = self.policy, self.rng, self.scene.half_diagonal
        if self.off_since is None:
            self.off_since = i
            self.delay = self.scene.frames(rng.uniform(*pol.reaction_delay))
        if i - self.off_since < self.delay:
            return
        z1 = self.zoom
        p_out = pol.zoom_out_prob if self.zoom > ZOOMED_IN else pol.wide_zoom_out_prob
        if rho > pol.zoom_out_distance and rng.random() < p_out:
            z1 = max(self.zoom / rng.uniform(*pol.zoom_factor), pol.zoom_range[0])
        r1, c1 = self._aim(tip, z1, pol.recenter_residual)
        T1 = self.scene.geo.T(c1, z1, r1)
        moved = np.linalg.norm(_apply(np.linalg.inv(T1), tip) - tip_img) / hd
        if moved < pol.min_move and abs(z1 - self.zoom) < SAME_ZOOM and r1 == self.roll:
            self.off_since = i  # cannot help (world edge): wait again
            self.delay = self.scene.frames(rng.uniform(*pol.reaction_delay))
            return
        lo_d, hi_d = pol.pan_duration
        frac = min(1.0, rho) * PAN_DISTANCE_SHARE + (1.0 - PAN_DISTANCE_SHARE) * rng.random()
        self._start(i, "recenter", c1, z1, r1, lo_d + (hi_d - lo_d) * frac, self.off_since, rho, tool)
        self.off_since = None

    def _zoom_in(self, i: int, tip: np.ndarray, rho: float, tool: int) -> None:
        """The tool has worked in place for ``zoom_wait``: maybe zoom in on it (and draw the next wait)."""
        pol, rng = self.policy, self.rng
        zhi = pol.zoom_range[1]
        self.zoom_clock = i
        self.zoom_wait = self.scene.frames(rng.uniform(*pol.zoom_in_after))
        if self.zoom * ZOOM_HEADROOM < zhi and rng.random() < pol.zoom_in_prob:
            z1 = min(self.zoom * rng.uniform(*pol.zoom_factor), zhi)
            r1, c1 = self._aim(tip, z1, ZOOM_IN_RESIDUAL * pol.recenter_residual)
            self._start(i, "zoom_in", c1, z1, r1, rng.uniform(*pol.zoom_duration), i, rho, tool)

    def _aim(self, tip: np.ndarray, z1: float, residual: float) -> tuple[float, np.ndarray]:
        """Roll and centre of a move that puts ``tip`` within ``residual`` half-diagonals of the crop centre."""
        r1 = self._draw_roll()
        resid = residual * self.scene.half_diagonal * math.sqrt(self.rng.random())
        target_img = self.scene.polar(resid, self.rng.uniform(0, 2 * math.pi))
        return r1, self.scene.geo.center_for(tip, target_img, z1, r1, self.center)

    def _draw_roll(self) -> float:
        """The roll after a move: unchanged, or changed by ``roll_deg`` (towards level when tilted)."""
        pol, rng, roll = self.policy, self.rng, self.roll
        if rng.random() >= pol.roll_prob:
            return roll
        dr = math.radians(rng.uniform(*pol.roll_deg))
        level = abs(roll) > math.radians(LEVEL_ROLL_DEG) and rng.random() < LEVEL_PROB
        sign = -np.sign(roll) if level else rng.choice([-1, 1])
        rmax = math.radians(pol.roll_max_deg)
        return float(np.clip(roll + sign * dr, -rmax, rmax))

    def _start(self, i: int, kind: str, c1: np.ndarray, z1: float, r1: float, dur_s: float, trigger: int,
               offset: float, tool: int) -> None:
        d = max(MIN_MOVE_FRAMES, self.scene.frames(dur_s))
        self.events.append({
            "kind": kind, "tool": int(tool), "trigger": int(trigger), "start": int(i), "end": int(i + d),
            "offset": float(offset), "zoom": [float(self.zoom), float(z1)],
            "roll_deg": [math.degrees(self.roll), math.degrees(r1)],
        })
        self.move = CameraMove(i, d, self.center.copy(), c1, self.zoom, z1, self.roll, r1)
