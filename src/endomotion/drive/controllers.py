"""The camera controllers of a closed-loop drive: who moves the camera, from what they are shown.

Per frame ``i`` the drive loop calls :meth:`Controller.place` (the pose of frame ``i``, from what the controller
decided up to frame ``i - 1``), renders the frame when the controller looks at images, and then
:meth:`Controller.observe`. A decision at frame ``i`` thus moves the camera from frame ``i + 1`` on: one frame
(40 ms at 25 fps) of latency, the live assistant's budget. Every controller's motion goes through the same
:class:`~.limits.PoseLimiter` (the scope holder's velocity and acceleration limits).

* :class:`StaticController` never moves.
* :class:`ScriptedController`: the world's own camera assistant (the teacher: the hand-held ``human`` camera of the
  default world, or the ``smooth`` policy) decides from the active tip as in ``endomotion synth``; the robot
  tracks the teacher's pose within the limits (the teacher is a set-point generator).
* :class:`ReactiveController`: centres the active tip, given exactly (its position in the frame), with a
  hysteresis deadband, as tool-tracking controllers do: it starts when the tip is farther than ``enter`` crop
  half-diagonals from the centre and stops within ``exit``; the view moves at ``gain`` x the tip's offset.
* :class:`LearnedController`: the live assistant (:class:`~endomotion.live.assistant.Assistant`: the predictor,
  the guided estimator, the Benhimane-Malis servo with its deadband and saturation, the trocar model) on the
  rendered frames, pushed as live frames. Its twist, projected onto the scope's four degrees of freedom (the
  achievable twist of :class:`~endomotion.servo.TrocarScope` at the assistant's joint state), is mapped onto the
  pose by :func:`rate_of_twist` and held until the next prediction (a watchdog in simulated time zeroes it after
  ``timeout_s``).

Only the reactive controller reads the world's state (the tip); the scripted teacher is part of the world.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from ..errors import UsageError
from .limits import PoseLimiter, PoseRate, ScopeGeometry
from .world import World

__all__ = ["Controller", "StaticController", "ScriptedController", "ReactiveController", "LearnedController",
           "ReactiveConfig", "rate_of_twist", "CONTROLLERS"]

CONTROLLERS = ("learned", "scripted", "reactive", "static")


def _rot(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s], [s, c]])


def rate_of_twist(v: np.ndarray, w: np.ndarray, zoom: float, roll: float, geometry: ScopeGeometry) -> PoseRate:
    """The world camera's pose rate for a camera twist ``(v, w)`` (camera frame, m/s and rad/s).

    The camera looks at the plane from ``D = working_distance / zoom``; the view centre then moves on the plane at
    ``(v_x + D w_y, v_y - D w_x)`` m/s (translation plus the optical axis turning: ``w_y > 0`` right, ``w_x > 0`` up),
    which is ``f_src / working_distance`` world px per m, turned by the roll into world axes; moving along the axis
    changes the magnification ``z = working_distance / D`` at ``d log z / dt = v_z / D``; and the roll follows ``w_z``
    (``w_z > 0`` turns the image's ``x`` towards ``y``, the world's positive roll).
    """
    g = geometry
    D = g.working_distance_m / zoom
    plane = np.array([v[0] + D * w[1], v[1] - D * w[0]])
    return PoseRate(_rot(roll) @ plane * (g.f_src / g.working_distance_m), float(v[2] / D), float(w[2]))


class Controller:
    """Base: a controller moves the world's camera (module docstring)."""

    name = "base"
    needs_frames = False  # whether observe() needs the rendered frame

    def __init__(self, world: World, limiter: PoseLimiter):
        self.world, self.limiter = world, limiter
        self.want = PoseRate.zero()  # the desired pose rate, decided at the last observed frame

    def place(self, i: int) -> None:
        """Set the camera of frame ``i``: the last pose moved by the limited desired rate for one frame."""
        w, lim = self.world, self.limiter
        c, z, r = w.pose
        if i == 0:
            w.set_pose(0, c, z, r)
            return
        rate = lim.limit(self.want, z)
        dt = lim.dt
        c1, z1, r1 = w.set_pose(i, c + rate.center * dt, z * math.exp(rate.log_zoom * dt), r + rate.roll * dt)
        # what the world's bounds let through is the velocity the robot now has
        lim.velocity = PoseRate((c1 - c) / dt, math.log(z1 / z) / dt, (r1 - r) / dt)

    def observe(self, i: int, frame: np.ndarray | None) -> None:
        """See frame ``i`` (rendered when :attr:`needs_frames`) and decide :attr:`want`."""

    def summary(self) -> dict:
        """Controller-specific figures for drive.json."""
        return {}

    def close(self) -> None:
        pass


class StaticController(Controller):
    name = "static"

    def place(self, i: int) -> None:
        c, z, r = self.world.pose
        self.world.set_pose(i, c, z, r)


class ScriptedController(Controller):
    """The world's camera assistant through the limits (module docstring)."""

    name = "scripted"

    def __init__(self, world: World, limiter: PoseLimiter, teacher: str = "human"):
        super().__init__(world, limiter)
        self.teacher_kind = teacher
        self.teacher = world.teacher(teacher)

    def place(self, i: int) -> None:
        w, lim = self.world, self.limiter
        self.teacher.advance(i)
        tx, ty, tz, tr = self.teacher.params
        c, z, r = w.pose
        if i > 0:
            self.want = lim.pursue(c, math.log(z), r, (np.array([tx, ty]), math.log(tz), tr), z)
        super().place(i)

    def observe(self, i: int, frame: np.ndarray | None) -> None:
        w = self.world
        k = int(w.tools.active)
        self.teacher.step(i, w.tips_all[i, k], k, w.tools.tools[k].working_since(i))

    def summary(self) -> dict:
        return {"teacher": self.teacher_kind, "teacher_moves": sum(e["kind"] != "fidget" for e in self.teacher.events)}


@dataclass(frozen=True)
class ReactiveConfig:
    """The reactive tip-centring servo: starts beyond ``enter``, stops within ``exit`` (crop half-diagonals from
    the crop centre), view speed ``gain`` x the tip's offset (1/s)."""

    enter: float = 0.3
    exit: float = 0.1
    gain: float = 2.0

    def __post_init__(self) -> None:
        if not (0 <= self.exit < self.enter and self.gain > 0):
            raise UsageError(f"reactive servo needs 0 <= exit < enter and gain > 0, got {self}")


class ReactiveController(Controller):
    """Centres the active tip, whose position it is given (module docstring)."""

    name = "reactive"

    def __init__(self, world: World, limiter: PoseLimiter, config: ReactiveConfig | None = None):
        super().__init__(world, limiter)
        self.config = config or ReactiveConfig()
        self.tracking = False

    def observe(self, i: int, frame: np.ndarray | None) -> None:
        w, cfg = self.world, self.config
        sc = w.scene
        e = w.tip_image(i) - sc.crop_center  # frame px
        rho = float(np.linalg.norm(e) / sc.half_diagonal)
        if not self.tracking and rho > cfg.enter:
            self.tracking = True
        elif self.tracking and rho < cfg.exit:
            self.tracking = False
        if not self.tracking:
            self.want = PoseRate.zero()
            return
        _, z, r = w.pose
        self.want = PoseRate(_rot(r) @ (cfg.gain * e) / z)

    def summary(self) -> dict:
        return {"reactive": asdict(self.config)}


class LearnedController(Controller):
    """The live assistant on the rendered frames (module docstring).

    Args:
        assistant: a :class:`~endomotion.live.assistant.Assistant` (crop ``auto``: the frames are cropped as live
            frames are).
    """

    name = "learned"
    needs_frames = True

    def __init__(self, world: World, limiter: PoseLimiter, assistant):
        from ..servo import TrocarScope

        super().__init__(world, limiter)
        self.assistant = assistant
        s = assistant.config.servo
        self.scope = TrocarScope(view_angle_deg=s.view_angle_deg,
                                 T_scope_cam=None if s.T_scope_cam is None else np.asarray(s.T_scope_cam, float))
        self.q = (0.0, 0.0, 0.0, s.insertion_m)  # the joint state the assistant projects at
        self.timeout_frames = s.timeout_s * world.fps
        self.last_at: int | None = None
        self.hold = PoseRate.zero()
        self.latency_ms: list[float] = []
        self.reasons: dict[str, int] = {}
        self.labels: dict[str, int] = {}
        self.predictions: list[tuple[int, np.ndarray, str]] = []  # (frame, duv, servo reason)

    def observe(self, i: int, frame: np.ndarray | None) -> None:
        p = self.assistant.push(frame, i / self.world.fps, index=i)
        if p is not None:
            self.latency_ms.append(float(p.latency_ms))
            self.reasons[p.servo] = self.reasons.get(p.servo, 0) + 1
            self.labels[p.label] = self.labels.get(p.label, 0) + 1
            self.predictions.append((i, np.asarray(p.duv, dtype=np.float32), p.servo))
            tw = self.scope.twist_of(p.joints, self.q)  # what the scope can do of the servo's twist
            _, z, r = self.world.pose
            self.hold = rate_of_twist(tw.v, tw.w, z, r, self.world.geometry)
            self.last_at = i
        stale = self.last_at is None or i - self.last_at > self.timeout_frames
        self.want = PoseRate.zero() if stale else self.hold

    def summary(self) -> dict:
        a = self.assistant
        lat = np.asarray(self.latency_ms)
        s = a.config.servo
        return {
            "latency_ms": ({"p50": round(float(np.percentile(lat, 50)), 3),
                            "p99": round(float(np.percentile(lat, 99)), 3),
                            "max": round(float(lat.max()), 3), "n": int(lat.size)} if lat.size else None),
            "predictions": int(lat.size), "servo": dict(sorted(self.reasons.items())),
            "first_prediction_frame": self.predictions[0][0] if self.predictions else None,
            "labels": dict(sorted(self.labels.items())), "skipped": int(a.skipped), "resets": int(a.resets),
            "crop_box": None if a.box is None else [a.box.x0, a.box.y0, a.box.w, a.box.h],  # the one it detected
            "servo_config": {"gain": round(s.gain, 4), "depth": s.depth, "max_v": s.max_v, "max_w": s.max_w,
                             "max_err_px": s.max_err_px, "view_angle_deg": s.view_angle_deg,
                             "insertion_m": s.insertion_m, "sigma": round(a.sigma, 4)},
        }

    def close(self) -> None:
        pool = getattr(self.assistant, "_pool", None)
        if pool is not None:
            pool.shutdown(wait=True)
