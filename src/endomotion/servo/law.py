"""Homography-based 2-D visual servo (Benhimane & Malis, IJRR 2007): pixel homography -> camera twist.

Frames. The **current** camera ``F`` is the one of frame ``t`` (the image just seen); the **desired** camera
``F*`` is the predicted next view ``t+dn``. A prediction ``duv`` (or its ``G = H_t_from_tn``,
``docs/conventions.md``) maps desired-view pixels into current pixels, ``p ~ G p*``, which is the homography
of the paper (``m ~ H m*``, current from reference). The servo moves the current camera until the current
view is the predicted one (``H = I``).

Camera frame: ``x`` right, ``y`` down, ``z`` forward along the optical axis (the pixel frame's ``x``, ``y``).
The twist ``(v, w)`` is the velocity of the current camera expressed in its own frame: ``v`` in m/s (the
velocity of the camera centre), ``w`` in rad/s (right-handed: ``w_y > 0`` turns the optical axis towards
``+x``, to the right; ``w_x > 0`` turns it towards ``-y``, up; ``w_z > 0`` rolls ``x`` towards ``y``, clockwise
as seen on screen).

Equations (planar scene, plane ``n*^T X* = d*`` in ``F*``, ``X = R X* + t`` the desired frame in the current):

* Euclidean homography ``H = K^-1 G K ∝ R + t n*^T / d*`` (:func:`euclidean_homography`; the scale of ``G``
  is arbitrary and is fixed by ``normalization``),
* ``e_v = (H - I) m*`` with ``m* = K^-1 c`` the control point (default the image centre ``c``) in normalised
  coordinates of the desired view,
* ``e_w`` from ``[e_w]_x = H - H^T``,
* ``v = gain * d* * e_v`` (m/s, ``d*`` the ``depth`` in m), ``w = rotation_gain * e_w`` (rad/s).

Why these signs: the camera twist makes a fixed point move in ``F`` by ``dX/dt = -v - w x X``, hence
``dR/dt = -[w]_x R`` and ``dt/dt = -v - w x t``. Near the goal (``R = I + [θ]_x``, small ``t``) with a
fronto-parallel plane and the control point on the axis, ``e_v ≈ t/d* + θ x m*`` and
``e_w ≈ 2θ + n* x t / d*``, so the positive gains give ``dθ/dt ≈ -2 λ θ`` and ``dt/dt ≈ -λ t``: the error
decays to ``H = I`` (the paper proves local stability in general; ``tests/servo`` checks a closed loop).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from ..geometry import duv_to_homography
from .intrinsics import Intrinsics

__all__ = ["Twist", "HomographyServo", "euclidean_homography", "skew", "unskew"]


@dataclass(frozen=True)
class Twist:
    """A camera velocity in the camera frame (x right, y down, z forward): ``v`` m/s, ``w`` rad/s."""

    v: np.ndarray
    w: np.ndarray

    def __post_init__(self) -> None:
        object.__setattr__(self, "v", np.asarray(self.v, dtype=np.float64).reshape(3))
        object.__setattr__(self, "w", np.asarray(self.w, dtype=np.float64).reshape(3))

    @classmethod
    def zero(cls) -> Twist:
        return cls(np.zeros(3), np.zeros(3))

    @classmethod
    def from_vector(cls, xi) -> Twist:
        """From ``(vx, vy, vz, wx, wy, wz)``."""
        xi = np.asarray(xi, dtype=np.float64).reshape(6)
        return cls(xi[:3], xi[3:])

    @property
    def vector(self) -> np.ndarray:
        """``(vx, vy, vz, wx, wy, wz)``."""
        return np.concatenate([self.v, self.w])

    def is_zero(self) -> bool:
        return not np.any(self.vector)


def skew(a) -> np.ndarray:
    """``[a]_x`` with ``[a]_x b = a x b``."""
    a = np.asarray(a, dtype=np.float64)
    return np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])


def unskew(S: np.ndarray) -> np.ndarray:
    """The vector of the skew-symmetric part ``(S - S^T)/2`` (exact for a skew-symmetric ``S``)."""
    S = 0.5 * (S - S.T)
    return np.array([S[2, 1], S[0, 2], S[1, 0]])


def euclidean_homography(G, intrinsics: Intrinsics, *, normalization: str = "euclidean",
                         control_point: np.ndarray | None = None) -> np.ndarray:
    """``H = K^-1 G K`` for a pixel homography ``G`` of the intrinsics' frame, with its scale fixed.

    Args:
        G: 3x3 pixel homography, desired (predicted) view -> current view (our ``H_t_from_tn``).
        intrinsics: of the frame ``G`` is in (the 240x320 crop frame for our predictions).
        normalization: ``"euclidean"`` (default): divided by its middle singular value, which makes it exactly
            ``R + t n*^T / d*`` for a planar scene (the middle singular value of that matrix is 1), with the sign
            that gives the control point a positive depth ratio. ``"sl3"``: divided by ``cbrt(det)``, so
            ``det H = 1`` (the ``SL(3)`` normalisation of the paper's tracker). Both give ``H = I`` exactly at
            the goal; they differ in the gain on depth errors (``sl3`` weighs forward motion by about 2/3).
        control_point: ``m*`` in normalised coordinates (3,), used for the sign; default the image centre.
    """
    G = np.asarray(G.detach().cpu().numpy() if isinstance(G, torch.Tensor) else G, dtype=np.float64)
    if G.shape != (3, 3) or not np.all(np.isfinite(G)):
        raise ValueError(f"G must be a finite 3x3 homography, got shape {G.shape}")
    H = intrinsics.euclidean(G)
    if normalization == "euclidean":
        s = np.linalg.svd(H, compute_uv=False)[1]
        if not s > 0:
            raise ValueError("G is singular")
        H = H / s
        m = _centre(intrinsics) if control_point is None else np.asarray(control_point, dtype=np.float64)
        if (H @ m)[2] < 0:
            H = -H
    elif normalization == "sl3":
        det = np.linalg.det(H)
        if det == 0:
            raise ValueError("G is singular")
        H = H / np.cbrt(det)
    else:
        raise ValueError(f"normalization must be 'euclidean' or 'sl3', got {normalization!r}")
    return H


def _centre(intrinsics: Intrinsics) -> np.ndarray:
    cx, cy = intrinsics.center_px
    return intrinsics.K_inv @ np.array([cx, cy, 1.0])


@dataclass(frozen=True)
class HomographyServo:
    """The Benhimane–Malis law (module docstring): a pixel homography or ``duv`` -> camera :class:`Twist`.

    Attributes:
        intrinsics: of the frame the motions are in (the 240x320 crop frame for our predictions).
        gain: ``λ`` in 1/s for the translation.
        depth: ``d*`` in m, the distance from the desired camera to the scene plane (scales ``v`` only).
        rotation_gain: ``λ`` in 1/s for the rotation; ``None`` (default) the same as ``gain``.
        control_point: the control point in pixels of the desired view; ``None`` the image centre.
        normalization: scale of the Euclidean homography (:func:`euclidean_homography`).

    Example:
        >>> law = HomographyServo(Intrinsics.from_hfov(70.0), gain=0.5, depth=0.08)
        >>> duv = torch.zeros(4, 2); duv[:, 0] = 10.0          # the camera should pan right by 10 px
        >>> tw = law.twist_from_duv(duv)
        >>> bool(tw.w[1] > 0), bool(tw.v[0] > 0)               # turn right (about +y), move right (+x)
        (True, True)
    """

    intrinsics: Intrinsics
    gain: float = 0.5
    depth: float = 0.1
    rotation_gain: float | None = None
    control_point: tuple[float, float] | None = None
    normalization: str = "euclidean"

    def __post_init__(self) -> None:
        if not (np.isfinite(self.gain) and self.gain >= 0):
            raise ValueError(f"gain must be finite and >= 0, got {self.gain}")
        if self.rotation_gain is not None and not (np.isfinite(self.rotation_gain) and self.rotation_gain >= 0):
            raise ValueError(f"rotation_gain must be finite and >= 0, got {self.rotation_gain}")
        if not (np.isfinite(self.depth) and self.depth > 0):
            raise ValueError(f"depth must be finite and > 0 (m), got {self.depth}")

    @property
    def m_star(self) -> np.ndarray:
        """The control point ``m*`` in normalised coordinates ``(x, y, 1)``."""
        if self.control_point is None:
            return _centre(self.intrinsics)
        return self.intrinsics.K_inv @ np.array([*map(float, self.control_point), 1.0])

    def errors(self, G) -> tuple[np.ndarray, np.ndarray]:
        """``(e_v, e_w)`` of a pixel homography ``G`` (desired view -> current view)."""
        m = self.m_star
        H = euclidean_homography(G, self.intrinsics, normalization=self.normalization, control_point=m)
        e_v = (H - np.eye(3)) @ m
        e_w = unskew(H - H.T)  # H - H^T is skew-symmetric: exactly [e_w]_x
        return e_v, e_w

    def twist(self, G) -> Twist:
        """Camera twist for a pixel homography ``G`` (3x3, desired view -> current view)."""
        e_v, e_w = self.errors(G)
        lam_w = self.gain if self.rotation_gain is None else self.rotation_gain
        return Twist(self.gain * self.depth * e_v, lam_w * e_w)

    def twist_from_duv(self, duv) -> Twist:
        """Camera twist for a four-point motion ``duv`` ``(4, 2)`` (or ``(1, 4, 2)``) in px of the intrinsics'
        frame, from the current frame ``t`` to the predicted view (``docs/conventions.md``)."""
        d = torch.as_tensor(np.asarray(duv) if not isinstance(duv, torch.Tensor) else duv, dtype=torch.float64)
        if d.shape not in ((4, 2), (1, 4, 2)):
            raise ValueError(f"duv must have shape (4, 2) or (1, 4, 2), got {tuple(d.shape)}")
        if not torch.isfinite(d).all():
            raise ValueError("duv must be finite")
        return self.twist(duv_to_homography(d.reshape(1, 4, 2), self.intrinsics.size)[0].numpy())
