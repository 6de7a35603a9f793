"""The estimator interface shared by the deep model and the feature baselines.

An estimator takes two batches of frames ``img_t`` and ``img_tn`` (float RGB in [0, 1], ``(B, 3, H, W)``,
normally 240x320) and returns the camera motion from frame ``t`` to frame ``t+dn`` in the convention of
``docs/conventions.md`` (:mod:`endomotion.geometry`): ``duv`` ``(B, 4, 2)`` in pixels of the input size, and
``valid`` ``(B,)`` bool (``False`` where the estimator could not tell; ``duv`` is then NaN, never a made-up
identity).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import torch
from torch import Tensor

__all__ = ["Estimator", "EstimatorOutput", "check_pair", "network_of"]


@dataclass
class EstimatorOutput:
    duv: Tensor    # (B, 4, 2) float32, pixels at the input resolution
    valid: Tensor  # (B,) bool
    # (B,) float32: expected mean corner error in px (lower is better; NaN where not valid), or None where the
    # estimator gives no confidence. ``valid`` stays the only gate.
    err_px: Tensor | None = None


@runtime_checkable
class Estimator(Protocol):
    name: str

    def estimate(self, img_t: Tensor, img_tn: Tensor) -> EstimatorOutput:
        """Motion from ``img_t`` to ``img_tn`` (both ``(B, 3, H, W)`` float in [0, 1])."""
        ...


def check_pair(img_t: Tensor, img_tn: Tensor) -> None:
    """Raise ``ValueError`` unless both are ``(B, 3, H, W)`` float tensors of equal shape."""
    for name, x in (("img_t", img_t), ("img_tn", img_tn)):
        if not isinstance(x, Tensor) or x.ndim != 4 or x.shape[1] != 3:
            raise ValueError(f"{name} must be a (B, 3, H, W) tensor, got {getattr(x, 'shape', type(x))}")
        if not torch.is_floating_point(x):
            raise ValueError(f"{name} must be float in [0, 1], got {x.dtype}")
    if img_t.shape != img_tn.shape:
        raise ValueError(f"img_t {tuple(img_t.shape)} and img_tn {tuple(img_tn.shape)} differ in shape")


def network_of(estimator) -> torch.nn.Module | None:
    """The estimator's batched network (``.model`` of the deep estimator, ``.module`` of the authors'
    TorchScript adapter), or None for feature estimators, which run per pair on the CPU."""
    for attr in ("model", "module"):
        net = getattr(estimator, attr, None)
        if isinstance(net, torch.nn.Module):
            return net
    return None
