"""One closed-loop drive: a simulated operation, frame by frame, whose camera only a controller moves (``endomotion
drive``, ``docs/closed-loop.md``).

:func:`drive` builds the :class:`~.world.World` of a seed, the robot's :class:`~.limits.PoseLimiter` and the
controller, runs the frames at the world's rate, and writes ``drive.json`` (the figures of :mod:`.metrics`, the
settings, the timing), ``timeline.npz`` (per frame: camera, tips, active tool, tip distance, camera speed), a
timeline plot ``timeline.png`` and with ``video`` ``drive.mp4``: what the camera saw (the 240x320 view) with the active
tip marked.
"""

from __future__ import annotations

import math
import os
import time
from contextlib import ExitStack
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .. import WORK_SIZE
from ..errors import UsageError
from ..utils.progress import Progress, as_progress
from .controllers import CONTROLLERS, Controller, ReactiveConfig
from .limits import PoseLimiter, ScopeLimits
from .metrics import motion_figures, per_frame_motion, tip_figures
from .world import DEFAULT_SIZE, World

__all__ = ["DriveConfig", "DriveResult", "drive", "feedforward_gain", "TEACHERS"]

TEACHERS = ("human", "smooth")


@dataclass
class DriveConfig:
    """Settings of a drive (``docs/closed-loop.md``).

    Attributes:
        controller: ``learned``, ``scripted``, ``reactive`` or ``static``.
        seed, seconds: the operation (the world of this seed) and how long it is scored.
        preroll_s: the operation runs this long before the scored ``seconds`` (every controller alike, with the same
            instruments): the live assistant is switched on before the measurement starts, so that its warm-up
            (the field-of-view detection and a full recall window, ``(N - 1) dn + 5`` frames: 2.8 s for the demo's
            predictor) is not scored as a camera that cannot move.
        teacher: the scripted controller's assistant: ``human`` (the default world's hand-held camera) or ``smooth``.
        size: source frames ``(H, W)`` (default the demo's 360x640, what its predictor was trained on).
        limits: the scope holder's limits. reactive: the reactive servo.
        hfov_deg, working_distance_m, insertion_m: the world's metric (``limits.py``; also the live assistant's
            intrinsics, servo depth ``d*`` and joint state).
        view_angle_deg: the scope's viewing angle (0 or 30) of the trocar model.
        gain: the servo gain ``lambda`` (1/s); None: the feed-forward gain (:func:`feedforward_gain`).
        max_err_px: the servo's confidence deadband (the live default).
        estimator, backend: of the live assistant (its defaults).
    """

    controller: str = "learned"
    seed: int = 0
    seconds: float = 60.0
    preroll_s: float = 3.0
    teacher: str = "human"
    size: tuple[int, int] = DEFAULT_SIZE
    limits: ScopeLimits = field(default_factory=ScopeLimits)
    reactive: ReactiveConfig = field(default_factory=ReactiveConfig)
    hfov_deg: float = 70.0
    working_distance_m: float = 0.1
    insertion_m: float = 0.1
    view_angle_deg: float = 0.0
    gain: float | None = None
    max_err_px: float | None = 2.0
    estimator: str = "guided_fast"
    backend: str = "onnxruntime"

    def __post_init__(self) -> None:
        if self.controller not in CONTROLLERS:
            raise UsageError(f"controller must be one of {', '.join(CONTROLLERS)}, got {self.controller!r}")
        if self.teacher not in TEACHERS:
            raise UsageError(f"teacher must be one of {', '.join(TEACHERS)}, got {self.teacher!r}")
        if not (math.isfinite(self.seconds) and self.seconds > 0):
            raise UsageError(f"seconds must be > 0, got {self.seconds}")
        if not (math.isfinite(self.preroll_s) and self.preroll_s >= 0):
            raise UsageError(f"preroll must be >= 0 s, got {self.preroll_s}")
        if self.gain is not None and not (math.isfinite(self.gain) and self.gain > 0):
            raise UsageError(f"gain must be > 0, got {self.gain}")
        for k in ("hfov_deg", "working_distance_m", "insertion_m"):
            if not (math.isfinite(getattr(self, k)) and getattr(self, k) > 0):
                raise UsageError(f"{k} must be > 0, got {getattr(self, k)}")
        if not 0.0 < self.hfov_deg < 180.0:
            raise UsageError(f"hfov must be in (0, 180) degrees, got {self.hfov_deg}")


@dataclass
class DriveResult:
    """What :func:`drive` returns: ``summary`` (the content of ``drive.json``) and the per-frame arrays."""

    summary: dict
    camera: np.ndarray  # (n, 3, 3)
    params: np.ndarray  # (n, 4) centre x, y (world px), zoom, roll (rad)
    tips_world: np.ndarray  # (n, k, 2)
    active: np.ndarray  # (n,)
    tip_distance: np.ndarray  # (n,) half-diagonals
    speed: np.ndarray  # (n - 1,) px/frame
    outputs: dict[str, str] = field(default_factory=dict)


def feedforward_gain(world: World, view_angle_deg: float, horizon_s: float) -> float:
    """The servo gain at which the twist of a predicted pan, held for the prediction's horizon, moves the view by
    the predicted amount: the law (``v = lambda d* e_v``, ``w = lambda e_w``) projected onto the trocar and mapped
    onto the pose (:func:`~.controllers.rate_of_twist`) moves the view by ``k`` px/s per px of predicted pan at
    ``lambda = 1``; the gain is ``1 / (k horizon)`` (about ``1 / (2 horizon)``: the law turns the camera *and*
    translates it, and each moves the view by ``lambda`` x the error on a plane at ``d*``)."""
    from ..live.assistant import LiveConfig, intrinsics_for
    from ..servo import HomographyServo, TrocarScope
    from .controllers import rate_of_twist

    box = world.box
    intr = intrinsics_for(box, world.config.size, world.traj.circle, LiveConfig(hfov_deg=world_hfov(world)))
    law = HomographyServo(intr, gain=1.0, depth=world.geometry.working_distance_m)
    duv = np.zeros((4, 2))
    duv[:, 0] = 1.0  # 1 px pan right at 240x320
    tw = TrocarScope(view_angle_deg=view_angle_deg).project(law.twist_from_duv(duv),
                                                            (0.0, 0.0, 0.0, world.geometry.insertion_m)).twist
    rate = rate_of_twist(tw.v, tw.w, 1.0, 0.0, world.geometry)
    k = float(rate.center[0]) * WORK_SIZE[1] / box.w  # world px/s at zoom 1 -> view px/s
    return 1.0 / (k * horizon_s)


def world_hfov(world: World) -> float:
    return math.degrees(2.0 * math.atan(world.traj.circle.radius / world.geometry.f_src))


def _assistant(cfg: DriveConfig, world: World, checkpoint):
    from ..live.assistant import Assistant, LiveConfig, ServoConfig, load_live_predictor

    predictor, meta = load_live_predictor(checkpoint, backend=cfg.backend)
    dn, fps = int(meta.get("dn", 5)), float(meta.get("fps") or 25.0)
    gain = cfg.gain if cfg.gain is not None else feedforward_gain(world, cfg.view_angle_deg, dn / fps)
    lim = cfg.limits
    w_max = math.radians(lim.pan_tilt_deg_s)
    servo = ServoConfig(gain=gain, depth=cfg.working_distance_m, max_err_px=cfg.max_err_px, max_w=w_max,
                        max_v=lim.insertion_mm_s * 1e-3, view_angle_deg=cfg.view_angle_deg,
                        insertion_m=cfg.insertion_m)
    from ..estimation.registry import make_estimator

    est = make_estimator(cfg.estimator)
    a = Assistant(predictor, est, meta, LiveConfig(crop="auto", hfov_deg=cfg.hfov_deg, servo=servo))
    a.warmup()
    return a


def _controller(cfg: DriveConfig, world: World, limiter: PoseLimiter, checkpoint) -> Controller:
    from .controllers import LearnedController, ReactiveController, ScriptedController, StaticController

    if cfg.controller == "static":
        return StaticController(world, limiter)
    if cfg.controller == "scripted":
        return ScriptedController(world, limiter, cfg.teacher)
    if cfg.controller == "reactive":
        return ReactiveController(world, limiter, cfg.reactive)
    return LearnedController(world, limiter, _assistant(cfg, world, checkpoint))


def _mark(view: np.ndarray, tip: np.ndarray | None) -> np.ndarray:
    import cv2

    out = view.copy()
    h, w = out.shape[:2]
    cv2.rectangle(out, (w // 4, h // 4), (3 * w // 4, 3 * h // 4), (255, 255, 255), 1, cv2.LINE_AA)
    if tip is not None and np.all(np.isfinite(tip)):
        x, y = (int(round(v)) for v in tip)
        if -20 <= x < w + 20 and -20 <= y < h + 20:
            cv2.circle(out, (x, y), 9, (40, 230, 70), 2, cv2.LINE_AA)
            cv2.drawMarker(out, (x, y), (40, 230, 70), cv2.MARKER_CROSS, 8, 1, cv2.LINE_AA)
    return out


def _plot(path: Path, fps: float, dist: np.ndarray, speed: np.ndarray, title: str, box, p0: int) -> None:
    from matplotlib.figure import Figure

    from ..viz.plots import _save

    t = np.arange(len(dist)) / fps
    fig = Figure(figsize=(9, 4.2))
    ax1, ax2 = fig.add_subplot(2, 1, 1), fig.add_subplot(2, 1, 2, sharex=None)
    ax1.plot(t, dist, lw=1.0, color="tab:red")
    edge = box.h / math.hypot(box.w, box.h)  # leaves the view at least beyond this (top/bottom edge)
    ax1.axhline(edge, color="grey", lw=0.8, ls="--")
    ax1.axhline(2 * box.w / 2.0 / math.hypot(box.w, box.h), color="grey", lw=0.8, ls=":")
    ax1.set_ylabel("tip from centre\n(half-diagonals)")
    ax1.set_title(title, fontsize=10)
    ax2.plot(t[1:], speed, lw=0.8, color="tab:blue")
    ax2.set_ylabel("camera speed\n(px/frame)")
    ax2.set_xlabel("time (s); grey: the pre-roll, not scored")
    for ax in (ax1, ax2):
        if p0 > 0:
            ax.axvspan(0, p0 / fps, color="grey", alpha=0.15, lw=0)
        ax.grid(alpha=0.3)
        ax.set_xlim(0, max(t[-1], 1e-3) if len(t) else 1)
    fig.tight_layout()
    _save(fig, path)


def drive(config: DriveConfig, *, checkpoint: str | os.PathLike | None = None, out: str | os.PathLike | None = None,
          video: bool = False, overwrite: bool = False, progress: Progress | None = None) -> DriveResult:
    """Run one closed-loop drive (module docstring) and write its files into ``out`` (None: nothing written).

    Raises:
        UsageError: a learned controller without a checkpoint, an existing ``out/drive.json`` without ``overwrite``,
            bad settings. CheckpointError: an unreadable checkpoint.
    """
    cfg = config
    if cfg.controller == "learned" and checkpoint is None:
        raise UsageError("--controller learned needs --checkpoint (a predictor.pt of `train` or `demo`)")
    if checkpoint is not None and cfg.controller == "learned" and not Path(checkpoint).is_file():
        raise UsageError(f"checkpoint {checkpoint} does not exist")
    out_dir = None if out is None else Path(out)
    if out_dir is not None and (out_dir / "drive.json").exists() and not overwrite:
        raise UsageError(f"{out_dir / 'drive.json'} exists (use --overwrite to replace it)")
    from ..data.synth import SynthConfig

    t_build = time.perf_counter()
    world = World.create(cfg.seed, cfg.preroll_s + cfg.seconds,
                         config=SynthConfig(size=tuple(cfg.size), camera="human"), hfov_deg=cfg.hfov_deg,
                         working_distance_m=cfg.working_distance_m, insertion_m=cfg.insertion_m)
    limiter = PoseLimiter(cfg.limits, world.geometry, 1.0 / world.fps)
    prog = as_progress(progress)
    n = world.n_frames
    with ExitStack() as stack:
        ctl = _controller(cfg, world, limiter, checkpoint)
        stack.callback(ctl.close)
        if ctl.needs_frames:
            from ..live.run import loop_settings, torch_threads

            stack.enter_context(torch_threads(1))
            stack.enter_context(loop_settings())
        writer = None
        if video and out_dir is not None:
            from ..io.video import VideoWriter

            out_dir.mkdir(parents=True, exist_ok=True)
            writer = stack.enter_context(VideoWriter(out_dir / "drive.mp4", fps=world.fps))
        render = ctl.needs_frames or writer is not None
        if render:  # the world texture, before the clock starts (the flap reads frame 0's camera: the start pose)
            c, z, r = world.pose
            world.set_pose(0, c, z, r)
            world.renderer()
        build_s = time.perf_counter() - t_build
        task = prog.task(f"drive {cfg.controller} seed {cfg.seed}", total=n)
        t0 = time.perf_counter()
        render_s = 0.0
        for i in range(n):
            world.surgeon(i)
            ctl.place(i)
            frame = None
            if render:
                tr = time.perf_counter()
                frame = world.render(i)
                render_s += time.perf_counter() - tr
            ctl.observe(i, frame if ctl.needs_frames else None)
            if writer is not None:
                from ..fov.crop import apply_crop

                tip = world.tip_image(i)
                A = world.box.source_to_crop()
                tip_v = (A @ np.array([tip[0], tip[1], 1.0]))[:2]
                writer.write(_mark(apply_crop(frame, world.box), tip_v))
            if (i + 1) % 25 == 0 or i + 1 == n:
                prog.advance(task, 25 if (i + 1) % 25 == 0 else n % 25)
        loop_s = time.perf_counter() - t0
    p0 = min(n - 1, int(round(cfg.preroll_s * world.fps)))  # the first scored frame
    tips_frame = np.stack([world.tip_image(i) for i in range(n)])
    _, dist = tip_figures(tips_frame, world.box)
    tip_fig, _ = tip_figures(tips_frame[p0:], world.box)
    speed = motion_figures(per_frame_motion(world.traj.camera, world.box), world.fps)[1]
    mot_fig, _ = motion_figures(per_frame_motion(world.traj.camera[p0:], world.box), world.fps)
    summary = {
        "controller": cfg.controller, "seed": int(cfg.seed), "seconds": float(cfg.seconds), "frames": int(n - p0),
        "preroll_frames": int(p0),
        "fps": world.fps, **{k: round(v, 6) for k, v in {**tip_fig, **mot_fig}.items()},
        "latency_ms": None,
    }
    summary.update(ctl.summary())
    summary.update({
        "world": {"size": list(world.config.size), "n_tools": world.n_visible, "crop_box": [
            world.box.x0, world.box.y0, world.box.w, world.box.h], "work_area_moves": len(world.area.moves)},
        "limits": cfg.limits.to_dict(), "geometry": world.geometry.to_dict(), "view_angle_deg": cfg.view_angle_deg,
        "checkpoint": None if checkpoint is None or cfg.controller != "learned" else str(checkpoint),
        "timing": {"build_s": round(build_s, 3), "loop_s": round(loop_s, 3), "render_s": round(render_s, 3),
                   "realtime_factor": round(loop_s / (n / world.fps), 3)},
    })
    res = DriveResult(summary, world.traj.camera.copy(), world.traj.params.copy(), world.tips_all.copy(),
                      world.traj.active.copy(), dist, speed)
    if out_dir is not None:
        from ..io.atomic import atomic_path, atomic_write_json

        out_dir.mkdir(parents=True, exist_ok=True)
        with atomic_path(out_dir / "timeline.npz") as tmp:
            with open(tmp, "wb") as f:
                np.savez_compressed(f, camera=res.camera, tips_world=res.tips_world, active=res.active,
                                    tip_distance=dist, speed=speed, scored_from=p0)
        title = f"{cfg.controller} seed {cfg.seed}: tip in view {tip_fig['tip_in_view']:.3f}, centring " \
                f"{tip_fig['centring_error']:.3f}, shaking {mot_fig['shaking']:.3f} px/frame²"
        _plot(out_dir / "timeline.png", world.fps, dist, speed, title, world.box, p0)
        res.outputs = {"drive.json": str(out_dir / "drive.json"), "timeline.npz": str(out_dir / "timeline.npz"),
                       "timeline.png": str(out_dir / "timeline.png")}
        if writer is not None:
            res.outputs["drive.mp4"] = str(out_dir / "drive.mp4")
        summary["outputs"] = sorted(res.outputs)
        atomic_write_json(out_dir / "drive.json", summary)  # last: its presence means a complete drive
    return res
