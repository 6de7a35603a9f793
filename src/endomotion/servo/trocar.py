"""A laparoscope held at its trocar (remote centre of motion): camera twist <-> the scope's 4 joint rates.

Conventions.

* **Trocar frame** ``O``: origin at the trocar point (the remote centre of motion, RCM), fixed in the
  patient; in the home pose its ``z`` axis is the shaft, pointing into the body, and ``x``, ``y`` are
  perpendicular to it (with a 0° scope and ``T_scope_cam = I``, parallel to the camera's ``x`` right and ``y``
  down at home).
* **Joints** ``q = (pan, tilt, roll, insertion)``: rad, rad, rad, m. The scope tip's pose is
  ``T_O_tip(q) = Rot_y(pan) Rot_x(tilt) Rot_z(roll) Trans_z(insertion)``: pan about the trocar's ``y`` axis,
  tilt about the (panned) ``x`` axis, both through the RCM and perpendicular to the shaft, roll about the
  shaft, insertion along it (the distance from the RCM to the tip). All rotations are right-handed.
* **Tip frame**: origin on the shaft axis at the distal end, ``z`` along the shaft (forward).
* **Camera frame** (x right, y down, z the optical axis forward, as in :mod:`.law`):
  ``T_tip_cam = Rot_x(view_angle) T_scope_cam``: the optics tilt the optical axis by ``view_angle`` (0° or
  30°, say) from the shaft about the camera ``x`` axis (a positive angle turns it towards the tip's ``-y``),
  and ``T_scope_cam`` (4x4, default identity) is the camera-to-scope transform, ``X_optics = T X_cam``: an
  offset or a rotation of the camera head about the optical axis, from calibration.
* **Twists** are camera body twists ``(vx, vy, vz, wx, wy, wz)`` in the camera frame (m/s, rad/s), the
  :class:`~endomotion.servo.law.Twist` of the servo law.

The body Jacobian ``J(q)`` (6x4, analytical from the product of the four joint motions; the tests check it
against finite differences) maps joint rates to the camera twist. :meth:`TrocarScope.project` solves the
weighted least squares ``min |W (J qdot - xi)|`` with ``W = diag(1/L, 1/L, 1/L, 1, 1, 1)``, ``L`` the
``length_scale`` in m (a translation error of ``L`` m/s weighs as much as 1 rad/s), and returns the rates
and the achievable twist ``J qdot``, which equals the input when the input is achievable.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .law import Twist

__all__ = ["TrocarScope", "TrocarProjection", "rot_x", "rot_y", "rot_z"]


def rot_x(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def rot_y(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def rot_z(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _T(R: np.ndarray | None = None, p=None) -> np.ndarray:
    T = np.eye(4)
    if R is not None:
        T[:3, :3] = R
    if p is not None:
        T[:3, 3] = p
    return T


def _ad_inv(T: np.ndarray, xi: np.ndarray) -> np.ndarray:
    """A twist ``(v, w)`` given in frame ``a`` expressed as the body velocity of frame ``b``, ``T = T_a_b``."""
    R, p = T[:3, :3], T[:3, 3]
    v, w = xi[:3], xi[3:]
    return np.concatenate([R.T @ (v + np.cross(w, p)), R.T @ w])


@dataclass(frozen=True)
class TrocarProjection:
    """The result of :meth:`TrocarScope.project`.

    Attributes:
        rates: ``(pan, tilt, roll, insertion)`` rates, rad/s and m/s.
        twist: the achievable camera twist ``J rates``.
        residual: weighted norm of ``twist - requested`` (0 when the request is achievable).
    """

    rates: np.ndarray
    twist: Twist
    residual: float


@dataclass(frozen=True)
class TrocarScope:
    """A rigid laparoscope about its trocar (module docstring for the frames and joints).

    Attributes:
        view_angle_deg: tilt of the optical axis from the shaft about the camera x axis (0 or 30, say).
        T_scope_cam: 4x4 camera-to-scope transform (``X_optics = T X_cam``); ``None``: identity.
        length_scale: ``L`` in m of the least-squares weighting (1 m: metres and radians as they are).

    Example:
        >>> scope = TrocarScope(view_angle_deg=0.0)
        >>> q = (0.0, 0.0, 0.0, 0.1)                                  # 10 cm inserted
        >>> p = scope.project(Twist([0, 0, 0.01], [0, 0, 0]), q)     # 1 cm/s forward
        >>> np.round(p.rates, 6).tolist()                             # pure insertion
        [0.0, 0.0, 0.0, 0.01]
    """

    view_angle_deg: float = 0.0
    T_scope_cam: np.ndarray | None = None
    length_scale: float = 1.0
    _T_tip_cam: np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        T = np.eye(4) if self.T_scope_cam is None else np.asarray(self.T_scope_cam, dtype=np.float64)
        if T.shape != (4, 4) or not np.allclose(T[3], [0, 0, 0, 1]):
            raise ValueError("T_scope_cam must be a 4x4 rigid transform")
        R = T[:3, :3]
        if not (np.allclose(R.T @ R, np.eye(3), atol=1e-6) and np.linalg.det(R) > 0):
            raise ValueError("T_scope_cam's rotation must be a rotation matrix")
        if not (math.isfinite(self.length_scale) and self.length_scale > 0):
            raise ValueError(f"length_scale must be finite and > 0, got {self.length_scale}")
        object.__setattr__(self, "_T_tip_cam", _T(rot_x(math.radians(self.view_angle_deg))) @ T)

    @staticmethod
    def _q(q) -> np.ndarray:
        q = np.asarray(q, dtype=np.float64).reshape(4)
        if not np.all(np.isfinite(q)):
            raise ValueError(f"joint state must be finite, got {q}")
        return q

    def pose(self, q) -> np.ndarray:
        """``T_O_cam(q)``: the camera pose in the trocar frame (4x4) at ``q = (pan, tilt, roll, insertion)``."""
        pan, tilt, roll, ins = self._q(q)
        return (_T(rot_y(pan)) @ _T(rot_x(tilt)) @ _T(rot_z(roll)) @ _T(p=(0.0, 0.0, ins))) @ self._T_tip_cam

    def jacobian(self, q) -> np.ndarray:
        """Body Jacobian ``J(q)`` (6x4): camera twist ``(v, w)`` in the camera frame per unit joint rate."""
        pan, tilt, roll, ins = self._q(q)
        # The motion after each joint (in that joint's frame): later joints, then the tip-to-camera transform.
        after_ins = self._T_tip_cam
        after_roll = _T(p=(0.0, 0.0, ins)) @ after_ins
        after_tilt = _T(rot_z(roll)) @ after_roll
        after_pan = _T(rot_x(tilt)) @ after_tilt
        unit = {  # each joint's unit twist (v, w) in its own frame; the rotation axes pass through the RCM
            "pan": (after_pan, np.array([0.0, 0, 0, 0, 1, 0])),
            "tilt": (after_tilt, np.array([0.0, 0, 0, 1, 0, 0])),
            "roll": (after_roll, np.array([0.0, 0, 0, 0, 0, 1])),
            "insertion": (after_ins, np.array([0.0, 0, 1, 0, 0, 0])),
        }
        return np.stack([_ad_inv(T, xi) for T, xi in unit.values()], axis=1)

    def twist_of(self, rates, q) -> Twist:
        """The camera twist of joint ``rates`` ``(pan, tilt, roll, insertion)`` at ``q``."""
        return Twist.from_vector(self.jacobian(q) @ np.asarray(rates, dtype=np.float64).reshape(4))

    def project(self, twist: Twist, q) -> TrocarProjection:
        """Least-squares joint rates for a desired camera ``twist`` at ``q``, and the twist they achieve."""
        J = self.jacobian(q)
        xi = twist.vector
        w = np.array([1.0 / self.length_scale] * 3 + [1.0] * 3)
        rates, *_ = np.linalg.lstsq(J * w[:, None], xi * w, rcond=None)
        got = J @ rates
        return TrocarProjection(rates=rates, twist=Twist.from_vector(got),
                                residual=float(np.linalg.norm((got - xi) * w)))
