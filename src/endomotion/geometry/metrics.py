"""Metrics on four-point motions: mean pairwise (corner) distance and image-centre displacement."""

from __future__ import annotations

import torch
from kornia.geometry.linalg import transform_points
from torch import Tensor

from .homography import Size, _check_duv, duv_to_homography

__all__ = ["mean_pairwise_distance", "corner_norm", "center_displacement"]


def mean_pairwise_distance(duv_a: Tensor, duv_b: Tensor) -> Tensor:
    """Mean pairwise distance ``MPD = mean over corners of ||duv_a - duv_b||_2``.

    Args:
        duv_a, duv_b: ``(..., 4, 2)`` (broadcastable).

    Returns:
        ``(...)`` in pixels.

    Example:
        >>> a = torch.zeros(1, 4, 2)
        >>> b = torch.tensor([[[3.0, 4.0], [3.0, 4.0], [0.0, 0.0], [0.0, 0.0]]])
        >>> mean_pairwise_distance(a, b)
        tensor([2.5000])
    """
    _check_duv(duv_a)
    _check_duv(duv_b)
    return torch.linalg.vector_norm(duv_a - duv_b, dim=-1).mean(dim=-1)


def corner_norm(duv: Tensor) -> Tensor:
    """Mean corner norm ``mean over corners of ||duv||_2``, the size of a motion (``(..., 4, 2)`` -> ``(...)``).

    Example:
        >>> corner_norm(torch.tensor([[3.0, 4.0]]).expand(4, 2))   # a pan by (3, 4) px
        tensor(5.)
    """
    _check_duv(duv)
    return torch.linalg.vector_norm(duv, dim=-1).mean(dim=-1)


def center_displacement(duv: Tensor, size: Size, *, normalize: bool = False) -> Tensor:
    """Displacement of the image centre under a motion: ``H(c) - c`` with ``c = ((W-1)/2, (H-1)/2)``.

    Where the centre of frame ``t+dn`` lies in frame ``t``, minus the centre; pan right gives ``x > 0``.

    Args:
        duv: ``(..., 4, 2)``.
        size: ``(H, W)``.
        normalize: divide ``x`` by the half width ``(W-1)/2`` and ``y`` by the half height ``(H-1)/2``.

    Returns:
        ``(..., 2)`` in pixels (or half-extents if ``normalize``).

    Example:
        >>> center_displacement(torch.tensor([[10.0, -2.0]]).expand(4, 2), (240, 320))   # a pure pan
        tensor([10., -2.])
    """
    _check_duv(duv)
    lead = duv.shape[:-2]
    H = duv_to_homography(duv.reshape(-1, 4, 2).to(torch.float64), size)
    half = torch.tensor([(size[1] - 1) / 2.0, (size[0] - 1) / 2.0], dtype=torch.float64, device=duv.device)
    c = half.expand(H.shape[0], 1, 2)
    d = (transform_points(H, c) - c)[:, 0]
    if normalize:
        d = d / half
    return d.to(duv.dtype).reshape(*lead, 2)
