"""The simulated operation of a closed-loop drive: the synthetic world, a surgeon who works in it, and a camera that
only a controller moves.

It is the world of ``endomotion synth`` (``docs/synth.md``: layout, instruments, texture and rendering from the same
seed streams), run frame by frame with the camera pose set from outside. What differs from :func:`simulate`:

* **The surgeon's work area** (:class:`WorkArea`). In ``simulate`` the instruments choose their targets in the
  current camera's crop (far relocations off the crop centre, local steps near it), which assumes the scripted
  camera follows them. Here they aim in a *world-fixed* frame instead: the view a centred camera at zoom 1 would have
  of the surgeon's work area. The work area moves only when the active tool relocates far from it (the surgeon moves
  on to work elsewhere): it is then re-centred on that tool's new working position. So the instruments depend only on
  the world and the seed, never on the camera: every controller sees the same instrument motion for the same seed,
  and a camera that does not follow loses the tip.
* **The camera** is a pose ``(centre, zoom, roll)`` (world px, magnification, radians) that the drive loop sets each
  frame (:meth:`World.set_pose`), clamped so that the view stays inside the world as the world's own camera is.

Draw order is that of :func:`simulate` (layout stream: circle, number of tools, start roll, trocars; tool stream: the
instruments), so a drive shows the world, field of view and tools of the same seed's synthetic video.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np

from .. import WORK_SIZE
from ..data.synth.camera import _apply, _draw_circle
from ..data.synth.config import SynthConfig, _hand_stream, _streams
from ..data.synth.policy import Instruments, Scene, Trajectory
from ..fov.crop import crop_box_for_circle
from .limits import ScopeGeometry

__all__ = ["World", "WorkArea", "DEFAULT_SIZE"]

DEFAULT_SIZE = (360, 640)
"""Source frames (H, W) of a drive: the size ``endomotion demo`` trains its predictor on (``DemoConfig.size``)."""


class WorkArea:
    """The surgeon's work area: a world-fixed frame the instruments aim in (module docstring).

    Attributes:
        center: world point at its centre. T: the camera ``(3, 3)`` a zoom-1 view centred on it would have (the frame
            :meth:`Instruments.step` chooses targets in). moves: frames at which it moved.
    """

    def __init__(self, scene: Scene, roll: float, threshold: float):
        self.scene, self.roll, self.threshold = scene, float(roll), float(threshold)
        self.center = scene.geo.wc.copy()
        self.T = scene.geo.T(self.center, 1.0, self.roll)
        self.moves: list[int] = []

    def update(self, i: int, tools: Instruments) -> None:
        """After the tools' step at frame ``i``: follow the active tool when it starts a relocation that takes it
        farther than ``threshold`` half-diagonals from the area's centre."""
        t = tools.tools[tools.active]
        if t.move_len <= 0 or t.move_start != i:
            return
        sc = self.scene
        rho = float(np.linalg.norm(_apply(np.linalg.inv(self.T), t.a1) - sc.crop_center) / sc.half_diagonal)
        if rho > self.threshold:
            self.center = sc.geo.center_for(t.a1, sc.crop_center, 1.0, self.roll, self.center)
            self.T = sc.geo.T(self.center, 1.0, self.roll)
            self.moves.append(int(i))


@dataclass
class World:
    """One simulated operation (module docstring). Build with :meth:`create`.

    Per frame ``i``: :meth:`surgeon` moves the instruments (world only), :meth:`set_pose` places the camera,
    :meth:`render` draws what it sees; :meth:`tip_image` is the active tip in frame px.
    """

    config: SynthConfig
    seed: int
    scene: Scene
    traj: Trajectory  # buffers the renderer reads, filled frame by frame
    tools: Instruments
    area: WorkArea
    geometry: ScopeGeometry
    roll0: float
    n_visible: int
    r_cam: np.random.Generator
    tips_all: np.ndarray  # (n, k, 2) world px, the invisible target included when there are no tools
    pose: tuple[np.ndarray, float, float] = field(default=None)  # centre, zoom, roll
    _renderer: object = field(default=None, repr=False)

    @classmethod
    def create(cls, seed: int, seconds: float, *, config: SynthConfig | None = None, hfov_deg: float = 70.0,
               working_distance_m: float = 0.1, insertion_m: float = 0.1) -> World:
        cfg = replace(config or SynthConfig(size=DEFAULT_SIZE, camera="human"), seconds=float(seconds))
        r_layout, r_cam, r_tool, _, _ = _streams(int(seed))
        n, pol = cfg.n_frames, cfg.policy
        circle = _draw_circle(r_layout, cfg)
        box = crop_box_for_circle(circle, cfg.size, out_size=WORK_SIZE)
        scene = Scene.for_crop(cfg, box)
        n_visible = int(cfg.n_tools) if cfg.n_tools is not None else int(r_layout.integers(1, 3))
        n_tools = max(1, n_visible)
        roll0 = math.radians(r_layout.uniform(-pol.initial_roll_deg, pol.initial_roll_deg))
        area = WorkArea(scene, roll0, pol.recenter_threshold)
        tools = Instruments.place(scene, cfg.tool_motion, pol, n_tools, r_layout, r_tool, area.T)
        entries = np.stack([t.entry for t in tools.tools])[:n_visible].reshape(-1, 2)
        traj = Trajectory(
            size=cfg.size, world_size=scene.geo.world_size, circle=circle, crop_box=box,
            camera=np.zeros((n, 3, 3)), params=np.zeros((n, 4)), tips_world=np.zeros((n, n_visible, 2)),
            tips=np.zeros((n, n_visible, 2)), entries_world=entries, jaw=np.zeros((n, n_visible)),
            active=np.zeros(n, dtype=np.int64), events=[], tool_width=cfg.tool_motion.width * cfg.size[1],
            focus_world=np.zeros((n, 2)), focus=np.zeros((n, 2)), cue_on=np.zeros(n, dtype=bool))
        f_src = circle.radius / math.tan(math.radians(hfov_deg) / 2.0)  # as the live assistant's intrinsics
        geometry = ScopeGeometry(f_src, working_distance_m, insertion_m)
        w = cls(cfg, int(seed), scene, traj, tools, area, geometry, roll0, n_visible, r_cam,
                np.zeros((n, n_tools, 2)))
        w.pose = (scene.geo.wc.copy(), 1.0, roll0)  # where simulate's assistant starts
        return w

    # ---------------------------------------------------------------------------------------------------------
    @property
    def n_frames(self) -> int:
        return self.traj.n_frames

    @property
    def fps(self) -> float:
        return float(self.config.fps)

    @property
    def box(self):
        return self.traj.crop_box

    def teacher(self, kind: str = "human"):
        """The world's own camera assistant (the teacher the predictor imitates): ``human`` (the default world's
        hand-held camera, :class:`~endomotion.data.synth.hand.HumanAssistant`) or ``smooth`` (the scripted policy,
        :class:`~endomotion.data.synth.policy.CameraAssistant`), on the camera stream of this seed."""
        from ..data.synth.hand import HumanAssistant
        from ..data.synth.policy import CameraAssistant

        pol = self.config.policy
        if kind == "human":
            return HumanAssistant(self.scene, pol, self.r_cam, self.roll0, self.config.hand, _hand_stream(self.seed),
                                  self.n_frames)
        if kind == "smooth":
            return CameraAssistant(self.scene, pol, self.r_cam, self.roll0)
        raise ValueError(f"teacher must be human or smooth, got {kind!r}")

    def surgeon(self, i: int) -> None:
        """Move the instruments to frame ``i`` (aiming in the work area's frame: no camera in it)."""
        tips, jaw, active = self.tools.step(i, self.area.T)
        self.area.update(i, self.tools)
        self.tips_all[i] = tips
        k = self.n_visible
        self.traj.tips_world[i], self.traj.jaw[i, :k] = tips[:k], jaw[:k]
        self.traj.active[i] = active
        self.traj.focus_world[i] = tips[active]

    def set_pose(self, i: int, center: np.ndarray, zoom: float, roll: float) -> tuple[np.ndarray, float, float]:
        """Place the camera of frame ``i`` (clamped: zoom and roll to the policy's ranges, the view inside the
        world). Returns the pose it got."""
        pol, geo = self.config.policy, self.scene.geo
        zoom = float(np.clip(zoom, *pol.zoom_range))
        rmax = math.radians(pol.roll_max_deg)
        roll = float(np.clip(roll, -rmax, rmax))
        center = geo.clamp_center(np.asarray(center, dtype=np.float64), zoom, roll)
        T = geo.T(center, zoom, roll)
        self.traj.camera[i] = T
        self.traj.params[i] = (center[0], center[1], zoom, roll)
        self.pose = (center, zoom, roll)
        return self.pose

    def set_camera(self, i: int, T: np.ndarray, params) -> None:
        """Record a camera matrix as it is (a teacher's own pose, already inside the world)."""
        self.traj.camera[i] = T
        self.traj.params[i] = params
        self.pose = (np.array(params[:2], dtype=np.float64), float(params[2]), float(params[3]))

    def tip_image(self, i: int) -> np.ndarray:
        """``(2,)`` the active tip (the invisible target without tools) at frame ``i`` in frame px."""
        return _apply(np.linalg.inv(self.traj.camera[i]), self.traj.focus_world[i])

    def render(self, i: int) -> np.ndarray:
        """Frame ``i`` (uint8 RGB, ``config.size``) at the camera and instruments set for it. Frames must be rendered
        in order (each draws its noise image); the renderer is made on first use (:meth:`renderer`)."""
        return self.renderer().render(i)

    def renderer(self):
        """The frame renderer (made once: the world texture takes ~1 s at 640x360; needs the camera of frame 0)."""
        if self._renderer is None:
            from ..data.synth.render import _Renderer

            self._renderer = _Renderer(self.config, self.traj, self.seed)
        return self._renderer
