"""Per-sequence augmentation: one draw of parameters per sequence, applied identically to all its frames.

* Geometric (both branches: the estimator's targets and the predictor's input): horizontal/vertical flips,
  rotation about the centre (paper: uniform +-90 deg with p = 0.2, mirror padding), optional scale. Drawn
  per sequence as a 3x3 matrix ``A`` (pixels, frame -> augmented frame) and applied to every frame with one
  :func:`kornia.geometry.transform.warp_perspective` (``padding_mode="reflection"``). Because ``A`` is
  known exactly, a motion known before augmentation maps to ``A @ H @ A^-1`` after it
  (:func:`conjugate_duv`), which the offline-table and ground-truth target modes use.
* Photometric (predictor input only): brightness, contrast, saturation, hue, gamma, colour temperature
  (Planckian jitter), noise, blur and fog, with kornia's ``VideoSequential(same_on_frame=True)`` so that
  one draw from continuous ranges holds for every frame of a sequence.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import kornia.augmentation as K
import torch
from kornia.geometry.transform import warp_perspective
from torch import Tensor

from ..geometry import duv_to_homography, homography_to_duv

__all__ = ["GeometricConfig", "PhotometricConfig", "SequenceGeometric", "build_photometric", "conjugate_duv"]


@dataclass
class GeometricConfig:
    """Geometric augmentation of a whole sequence (probabilities per sequence)."""

    hflip: float = 0.5                     # probability of a horizontal flip
    vflip: float = 0.5                     # probability of a vertical flip
    rotate_p: float = 0.2                  # probability of a rotation (paper: 0.2)
    rotate_deg: float = 90.0               # rotation angle uniform in [-deg, deg] (paper: 90)
    scale: tuple[float, float] = (1.0, 1.0)  # zoom factor range (1, 1: off); > 1 crops in
    padding: str = "reflection"            # padding of rotated/scaled frames: reflection (mirror), zeros, border


@dataclass
class PhotometricConfig:
    """Photometric augmentation of the predictor input (one draw per sequence, continuous ranges)."""

    p: float = 0.8                         # probability of the colour jitter
    brightness: float = 0.2                # jitter range, as kornia's ColorJitter
    contrast: float = 0.2
    saturation: float = 0.2
    hue: float = 0.05
    gamma: tuple[float, float] = (0.8, 1.25)  # gamma range (p = gamma_p)
    gamma_p: float = 0.3
    temperature_p: float = 0.3             # colour temperature (Planckian jitter, blackbody)
    noise_std: float = 0.02                # Gaussian noise sigma (p = noise_p)
    noise_p: float = 0.3
    blur_sigma: tuple[float, float] = (0.1, 1.5)  # Gaussian blur sigma range (p = blur_p)
    blur_p: float = 0.2
    fog_p: float = 0.1                     # fog / haze (plasma brightness)


def _rotation_about_center(angle_rad: Tensor, scale: Tensor, size: tuple[int, int]) -> Tensor:
    h, w = size
    cx, cy = (w - 1) / 2.0, (h - 1) / 2.0
    c, s = torch.cos(angle_rad) * scale, torch.sin(angle_rad) * scale
    A = torch.zeros(angle_rad.shape[0], 3, 3, dtype=angle_rad.dtype, device=angle_rad.device)
    A[:, 0, 0], A[:, 0, 1], A[:, 1, 0], A[:, 1, 1] = c, -s, s, c
    A[:, 0, 2] = cx - c * cx + s * cy
    A[:, 1, 2] = cy - s * cx - c * cy
    A[:, 2, 2] = 1.0
    return A


class SequenceGeometric:
    """Draw and apply one geometric transform per sequence.

    Example:
        >>> aug = SequenceGeometric(GeometricConfig())
        >>> A = aug.sample(4, (240, 320), generator=torch.Generator().manual_seed(0))   # (4, 3, 3)
        >>> clip = torch.rand(4, 15, 3, 240, 320)                 # (B, T, 3, H, W) float in [0, 1]
        >>> aug.apply(clip, A).shape
        torch.Size([4, 15, 3, 240, 320])
    """

    def __init__(self, config: GeometricConfig | None = None):
        self.cfg = config or GeometricConfig()

    def sample(self, batch: int, size: tuple[int, int], *, generator: torch.Generator | None = None,
               device: torch.device | str = "cpu") -> Tensor:
        """``A`` of shape ``(batch, 3, 3)`` (float64): augmented pixel ~ ``A`` @ original pixel."""
        cfg = self.cfg
        g = generator
        u = lambda: torch.rand(batch, generator=g, dtype=torch.float64)
        h, w = size
        hf = u() < cfg.hflip
        vf = u() < cfg.vflip
        rot = u() < cfg.rotate_p
        ang = torch.where(rot, (u() * 2 - 1) * math.radians(cfg.rotate_deg), torch.zeros(batch, dtype=torch.float64))
        lo, hi = cfg.scale
        sc = lo + u() * (hi - lo)
        F = torch.eye(3, dtype=torch.float64).repeat(batch, 1, 1)
        F[hf, 0, 0], F[hf, 0, 2] = -1.0, w - 1.0
        F[vf, 1, 1], F[vf, 1, 2] = -1.0, h - 1.0
        A = _rotation_about_center(ang, sc, size) @ F
        return A.to(device)

    def apply(self, clip: Tensor, A: Tensor) -> Tensor:
        """Warp every frame of each sequence by its ``A``: ``(B, T, C, H, W)`` -> same shape."""
        if clip.ndim != 5:
            raise ValueError(f"clip must be (B, T, C, H, W), got {tuple(clip.shape)}")
        b, t, c, h, w = clip.shape
        if torch.allclose(A, torch.eye(3, dtype=A.dtype, device=A.device).expand_as(A)):
            return clip
        M = A.to(clip.dtype)[:, None].expand(b, t, 3, 3).reshape(b * t, 3, 3)
        out = warp_perspective(clip.reshape(b * t, c, h, w), M, (h, w), mode="bilinear",
                               padding_mode=self.cfg.padding, align_corners=True)
        return out.reshape(b, t, c, h, w)


def conjugate_duv(duv: Tensor, A: Tensor, size: tuple[int, int]) -> Tensor:
    """A motion in augmented coordinates: ``H' = A @ H @ A^-1``.

    Args:
        duv: ``(B, ..., 4, 2)`` motions of frames of sequence ``b``.
        A: ``(B, 3, 3)`` the sequence's geometric augmentation.

    Returns:
        ``(B, ..., 4, 2)``.
    """
    shape = duv.shape
    H = duv_to_homography(duv.to(torch.float64), size)  # (B, ..., 3, 3)
    A64 = A.to(torch.float64).reshape(A.shape[0], *([1] * (H.ndim - 3)), 3, 3)
    H2 = A64 @ H @ torch.linalg.inv(A64)
    return homography_to_duv(H2, size).to(duv.dtype).reshape(shape)


def build_photometric(config: PhotometricConfig | None = None) -> K.VideoSequential:
    """kornia ``VideoSequential`` over ``(B, T, C, H, W)`` clips with ``same_on_frame=True``.

    Steps with probability 0 are left out (kornia still draws their parameters, which costs time: the fog's
    plasma alone takes longer than the colour jitter).
    """
    c = config or PhotometricConfig()
    augs = [
        (c.p, lambda: K.ColorJitter(c.brightness, c.contrast, c.saturation, c.hue, p=c.p)),
        (c.gamma_p, lambda: K.RandomGamma(gamma=c.gamma, p=c.gamma_p)),
        (c.temperature_p, lambda: K.RandomPlanckianJitter(mode="blackbody", p=c.temperature_p)),
        (c.blur_p, lambda: K.RandomGaussianBlur((5, 5), c.blur_sigma, p=c.blur_p)),
        (c.fog_p, lambda: K.RandomPlasmaBrightness(roughness=(0.1, 0.3), intensity=(0.1, 0.3), p=c.fog_p)),
        (c.noise_p, lambda: K.RandomGaussianNoise(mean=0.0, std=c.noise_std, p=c.noise_p)),
    ]
    return K.VideoSequential(*(make() for p, make in augs if p > 0), data_format="BTCHW", same_on_frame=True)
