"""The scope-holding robot: its geometry (trocar, working distance, optics) and its velocity and acceleration limits.

The simulated world's camera is a pose ``(centre, zoom, roll)`` over a plane (``docs/synth.md``). To move it as a
robot moves a laparoscope, the world gets a metric: at zoom 1 the camera looks along the shaft at the plane from
``working_distance_m`` (the servo's ``d*``) with the scope inserted ``insertion_m`` past its trocar, and a field of
view of ``hfov_deg`` across the field-of-view circle (the live assistant's intrinsics). Then

* a world pixel is ``working_distance_m / f_src`` metres on the plane (``f_src = r / tan(hfov/2)``, source px);
* pan/tilt about the trocar by ``w`` rad moves the view centre ``(insertion_m + working_distance_m) w`` metres, i.e.
  ``P w`` world px with ``P = f_src (insertion_m + working_distance_m) / working_distance_m`` (at any zoom: the
  trocar-to-plane distance along the shaft is fixed, insertion trades against distance);
* magnification ``z = working_distance_m / D`` with ``D`` the current distance to the plane, so an insertion rate
  ``s`` (m/s) is a log-zoom rate ``s z / working_distance_m``;
* roll about the shaft is the world camera's roll.

:class:`ScopeLimits` holds the limits (stated per joint, as scope holders are specified) and :class:`PoseLimiter`
applies them to a desired pose rate, frame by frame: first the acceleration (the change of velocity per frame),
then the speed. Values: commercial scope holders move the scope at up to about 20-30 deg/s about the trocar (AESOP
and ViKY in the literature; SoloAssist's joystick speeds are of the same order) with a gentle ramp; we take 30 deg/s
and 90 deg/s^2 for pan/tilt (a full-speed stop within 0.33 s and 5 deg), 30 deg/s and 90 deg/s^2 for roll, and
50 mm/s and 150 mm/s^2 for insertion (the zoom).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from ..errors import UsageError

__all__ = ["ScopeLimits", "ScopeGeometry", "PoseRate", "PoseLimiter"]


@dataclass(frozen=True)
class ScopeLimits:
    """Velocity and acceleration limits of the scope-holding robot (module docstring for the values).

    Attributes:
        pan_tilt_deg_s, pan_tilt_deg_s2: speed and acceleration of the view direction about the trocar (the norm
            of pan and tilt together), deg/s and deg/s^2.
        roll_deg_s, roll_deg_s2: about the shaft.
        insertion_mm_s, insertion_mm_s2: along the shaft (what zooms the view), mm/s and mm/s^2.
    """

    pan_tilt_deg_s: float = 30.0
    pan_tilt_deg_s2: float = 90.0
    roll_deg_s: float = 30.0
    roll_deg_s2: float = 90.0
    insertion_mm_s: float = 50.0
    insertion_mm_s2: float = 150.0

    def __post_init__(self) -> None:
        for k, v in asdict(self).items():
            if not (math.isfinite(v) and v > 0):
                raise UsageError(f"scope limit {k} must be finite and > 0, got {v}")

    def to_dict(self) -> dict:
        return asdict(self)


@dataclass(frozen=True)
class ScopeGeometry:
    """The metric of the world (module docstring): ``f_src`` (source px), distances in m."""

    f_src: float
    working_distance_m: float = 0.1
    insertion_m: float = 0.1

    @property
    def px_per_rad(self) -> float:
        """``P``: world px the view centre moves per radian of pan/tilt about the trocar."""
        return self.f_src * (self.insertion_m + self.working_distance_m) / self.working_distance_m

    def to_dict(self) -> dict:
        return {"f_src_px": round(self.f_src, 3), "working_distance_m": self.working_distance_m,
                "insertion_m": self.insertion_m, "px_per_rad": round(self.px_per_rad, 3)}


@dataclass
class PoseRate:
    """A rate of the world camera's pose: centre ``(2,)`` world px/s, log-zoom 1/s, roll rad/s."""

    center: np.ndarray
    log_zoom: float = 0.0
    roll: float = 0.0

    @classmethod
    def zero(cls) -> PoseRate:
        return cls(np.zeros(2), 0.0, 0.0)

    def copy(self) -> PoseRate:
        return PoseRate(np.array(self.center, dtype=np.float64), float(self.log_zoom), float(self.roll))


def _limit_vec(v: np.ndarray, vmax: float) -> np.ndarray:
    n = float(np.linalg.norm(v))
    return v if n <= vmax else v * (vmax / n)


def _limit(x: float, xmax: float) -> float:
    return float(min(max(x, -xmax), xmax))


class PoseLimiter:
    """Applies :class:`ScopeLimits` to desired pose rates, one frame of ``dt`` s at a time, and keeps the velocity.

    :meth:`limit` turns a desired :class:`PoseRate` into the one the robot achieves this frame (the change from the
    last frame's velocity limited by the acceleration, then the speed limited); :meth:`pursue` gives the desired
    rate that brings the pose onto a target pose as fast as the limits allow without overshooting it (a
    braking-distance law, ``|v| <= sqrt(2 a |error|)``), for a controller that outputs poses (the scripted one).
    """

    def __init__(self, limits: ScopeLimits, geometry: ScopeGeometry, dt: float):
        self.limits, self.geometry, self.dt = limits, geometry, float(dt)
        P = geometry.px_per_rad
        self.v_center = math.radians(limits.pan_tilt_deg_s) * P  # world px/s
        self.a_center = math.radians(limits.pan_tilt_deg_s2) * P  # world px/s^2
        self.v_roll, self.a_roll = math.radians(limits.roll_deg_s), math.radians(limits.roll_deg_s2)
        self.velocity = PoseRate.zero()

    def _zoom_limits(self, zoom: float) -> tuple[float, float]:
        """Log-zoom speed and acceleration limits at magnification ``zoom`` (insertion rate ``s`` = ``D ell'``)."""
        k = zoom / self.geometry.working_distance_m
        return self.limits.insertion_mm_s * 1e-3 * k, self.limits.insertion_mm_s2 * 1e-3 * k

    def limit(self, want: PoseRate, zoom: float) -> PoseRate:
        """The achievable rate this frame for the desired ``want`` (updates :attr:`velocity`)."""
        dt, v = self.dt, self.velocity
        vz, az = self._zoom_limits(zoom)
        c = v.center + _limit_vec(np.asarray(want.center, dtype=np.float64) - v.center, self.a_center * dt)
        lz = v.log_zoom + _limit(float(want.log_zoom) - v.log_zoom, az * dt)
        r = v.roll + _limit(float(want.roll) - v.roll, self.a_roll * dt)
        self.velocity = PoseRate(_limit_vec(c, self.v_center), _limit(lz, vz), _limit(r, self.v_roll))
        return self.velocity.copy()

    def pursue(self, center: np.ndarray, log_zoom: float, roll: float, target: tuple[np.ndarray, float, float],
               zoom: float) -> PoseRate:
        """The desired rate towards the ``target`` ``(centre, log zoom, roll)`` from the current pose: the rate that
        reaches it in one frame, capped by the speed from which the acceleration limit stops on it."""
        dt = self.dt
        _, az = self._zoom_limits(zoom)

        def towards(err, a):
            n = float(np.linalg.norm(err))
            if n == 0.0:
                return err * 0.0
            return err * (min(n / dt, math.sqrt(2.0 * a * n)) / n)

        e_c = np.asarray(target[0], dtype=np.float64) - center
        e_z = np.array([float(target[1]) - log_zoom])
        e_r = np.array([float(target[2]) - roll])
        return PoseRate(towards(e_c, self.a_center), float(towards(e_z, az)[0]), float(towards(e_r, self.a_roll)[0]))
