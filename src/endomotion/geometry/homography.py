"""Four-point motion ``duv`` <-> 3x3 homography, rescaling, inversion, composition and warping.

This module is the single implementation of the motion convention of ``docs/conventions.md``:

* points are ``(x, y)`` pixels, corners ``TL (0, 0), TR (W-1, 0), BR (W-1, H-1), BL (0, H-1)``;
* ``duv`` of shape ``(..., 4, 2)`` between frame ``t`` and frame ``t+dn`` is where the corners of frame
  ``t+dn`` lie in frame ``t``'s pixel coordinates, minus the corners;
* ``H_t_from_tn`` (3x3) maps pixel coordinates of frame ``t+dn`` into frame ``t``:
  ``x_t ~ H_t_from_tn @ x_tn``, hence ``duv = H_t_from_tn(corners) - corners``.

A camera that pans right gives ``duv_x > 0`` at every corner, moving down gives ``duv_y > 0``,
zooming in moves the corners inwards.
"""

from __future__ import annotations

import torch
from kornia.geometry.linalg import transform_points
from kornia.geometry.transform import get_perspective_transform, resize, warp_perspective
from torch import Tensor

Size = tuple[int, int]
"""Image size ``(H, W)``."""

__all__ = [
    "Size",
    "image_corners",
    "duv_to_homography",
    "homography_to_duv",
    "rescale_duv",
    "rescale_homography",
    "invert_duv",
    "compose_duv",
    "compose_sequence",
    "warp_to_reference",
    "warp_to_target",
    "resize_images",
]


def _check_duv(duv: Tensor) -> None:
    if not isinstance(duv, Tensor):
        raise TypeError(f"duv must be a torch.Tensor, got {type(duv).__name__}")
    if duv.ndim < 2 or duv.shape[-2:] != (4, 2):
        raise ValueError(f"duv must have shape (..., 4, 2), got {tuple(duv.shape)}")


def _check_h(H: Tensor) -> None:
    if not isinstance(H, Tensor):
        raise TypeError(f"H must be a torch.Tensor, got {type(H).__name__}")
    if H.ndim < 2 or H.shape[-2:] != (3, 3):
        raise ValueError(f"H must have shape (..., 3, 3), got {tuple(H.shape)}")


def _check_size(size: Size) -> None:
    if len(size) != 2 or int(size[0]) < 2 or int(size[1]) < 2:
        raise ValueError(f"size must be (H, W) with H, W >= 2, got {size}")


def image_corners(size: Size, *, dtype: torch.dtype = torch.float32,
                  device: torch.device | str | None = None) -> Tensor:
    """The four image corners ``TL, TR, BR, BL`` in ``(x, y)`` pixels.

    Args:
        size: image size ``(H, W)``.

    Returns:
        Tensor of shape ``(4, 2)``: ``[[0, 0], [W-1, 0], [W-1, H-1], [0, H-1]]``.

    Example:
        >>> image_corners((240, 320))
        tensor([[  0.,   0.],
                [319.,   0.],
                [319., 239.],
                [  0., 239.]])
    """
    _check_size(size)
    h, w = int(size[0]), int(size[1])
    return torch.tensor([[0, 0], [w - 1, 0], [w - 1, h - 1], [0, h - 1]], dtype=dtype, device=device)


def duv_to_homography(duv: Tensor, size: Size) -> Tensor:
    """Homography ``H_t_from_tn`` of a four-point motion.

    Args:
        duv: four-point motion of shape ``(..., 4, 2)`` in pixels of an image of ``size``.
        size: image size ``(H, W)``.

    Returns:
        ``H`` of shape ``(..., 3, 3)``, normalised so that ``H[..., 2, 2] == 1``, with
        ``x_t ~ H @ x_tn`` (pixel coordinates of frame ``t+dn`` into frame ``t``).

    The 8x8 system is solved in float64 (by :func:`kornia.geometry.transform.get_perspective_transform`)
    and the result is returned in the dtype of ``duv``.

    Example:
        >>> duv = torch.full((1, 4, 2), 0.0); duv[..., 0] = 10.0   # pan right by 10 px
        >>> duv_to_homography(duv, (240, 320))[0]
        tensor([[ 1.,  0., 10.],
                [ 0.,  1.,  0.],
                [ 0.,  0.,  1.]])
    """
    _check_duv(duv)
    lead = duv.shape[:-2]
    flat = duv.reshape(-1, 4, 2).to(torch.float64)
    src = image_corners(size, dtype=torch.float64, device=duv.device).expand_as(flat)
    H = get_perspective_transform(src, src + flat)
    H = H / H[:, 2:3, 2:3]
    return H.to(duv.dtype).reshape(*lead, 3, 3)


def homography_to_duv(H: Tensor, size: Size) -> Tensor:
    """Four-point motion of a homography ``H_t_from_tn``.

    Args:
        H: homography of shape ``(..., 3, 3)`` mapping frame ``t+dn`` pixels into frame ``t``.
        size: image size ``(H, W)``.

    Returns:
        ``duv`` of shape ``(..., 4, 2)``: ``H(corners) - corners``.
    """
    _check_h(H)
    lead = H.shape[:-2]
    flat = H.reshape(-1, 3, 3)
    corners = image_corners(size, dtype=flat.dtype, device=H.device).expand(flat.shape[0], 4, 2)
    return (transform_points(flat, corners) - corners).reshape(*lead, 4, 2)


def _scale_xy(from_size: Size, to_size: Size) -> tuple[float, float]:
    _check_size(from_size)
    _check_size(to_size)
    return (to_size[1] - 1) / (from_size[1] - 1), (to_size[0] - 1) / (from_size[0] - 1)


def rescale_duv(duv: Tensor, from_size: Size, to_size: Size) -> Tensor:
    """Express a four-point motion at another resolution.

    Resolutions are related by ``x' = x * (W'-1)/(W-1)``, ``y' = y * (H'-1)/(H-1)`` (corner pixels map
    to corner pixels), under which ``duv`` scales per axis. Consistent with :func:`rescale_homography`.

    Args:
        duv: ``(..., 4, 2)`` at ``from_size``.
        from_size: ``(H, W)`` the motion is given at.
        to_size: ``(H', W')`` to express it at.

    Returns:
        ``(..., 4, 2)`` at ``to_size``.

    Example:
        >>> duv = torch.tensor([[31.9, 23.9]]).expand(4, 2)         # at 240x320
        >>> rescale_duv(duv, (240, 320), (120, 160))[0]              # the same motion at 120x160
        tensor([15.9000, 11.9000])
    """
    _check_duv(duv)
    sx, sy = _scale_xy(from_size, to_size)
    return duv * duv.new_tensor([sx, sy])


def rescale_homography(H: Tensor, from_size: Size, to_size: Size) -> Tensor:
    """Express a homography at another resolution: ``S @ H @ S^-1`` with ``S = diag(sx, sy, 1)``.

    Args:
        H: ``(..., 3, 3)`` at ``from_size``.

    Returns:
        ``(..., 3, 3)`` at ``to_size``.
    """
    _check_h(H)
    sx, sy = _scale_xy(from_size, to_size)
    s = H.new_tensor([sx, sy, 1.0])
    return H * s[..., :, None] / s[..., None, :]


def invert_duv(duv: Tensor, size: Size) -> Tensor:
    """Exact inverse four-point motion (frame ``t+dn`` -> frame ``t``), not ``-duv``.

    Args:
        duv: ``(..., 4, 2)``.

    Returns:
        ``(..., 4, 2)``: the motion whose homography is ``inv(H_t_from_tn)``.
    """
    H = duv_to_homography(duv.to(torch.float64), size)
    return homography_to_duv(torch.linalg.inv(H), size).to(duv.dtype)


def compose_duv(duv_a: Tensor, duv_b: Tensor, size: Size) -> Tensor:
    """Compose two consecutive motions.

    Args:
        duv_a: ``(..., 4, 2)`` from frame ``t`` to frame ``t+a``.
        duv_b: ``(..., 4, 2)`` from frame ``t+a`` to frame ``t+a+b``.

    Returns:
        ``(..., 4, 2)`` from frame ``t`` to frame ``t+a+b`` (``H_t_from_tab = H_a @ H_b``).
    """
    Ha = duv_to_homography(duv_a.to(torch.float64), size)
    Hb = duv_to_homography(duv_b.to(torch.float64), size)
    return homography_to_duv(Ha @ Hb, size).to(duv_a.dtype)


def compose_sequence(duvs: Tensor, size: Size) -> Tensor:
    """Cumulative composition of ``K`` consecutive motions.

    Args:
        duvs: ``(..., K, 4, 2)``, motion ``k`` from frame ``t_k`` to ``t_{k+1}``.

    Returns:
        ``(..., K, 4, 2)``: entry ``k`` is the motion from ``t_0`` to ``t_{k+1}``.
    """
    _check_duv(duvs)
    if duvs.ndim < 3:
        raise ValueError(f"duvs must have shape (..., K, 4, 2), got {tuple(duvs.shape)}")
    Hs = duv_to_homography(duvs.to(torch.float64), size)
    acc = [Hs[..., 0, :, :]]
    for k in range(1, Hs.shape[-3]):
        acc.append(acc[-1] @ Hs[..., k, :, :])
    return homography_to_duv(torch.stack(acc, dim=-3), size).to(duvs.dtype)


def _warp(img: Tensor, H: Tensor, mode: str, padding_mode: str) -> Tensor:
    if img.ndim != 4:
        raise ValueError(f"img must have shape (B, C, H, W), got {tuple(img.shape)}")
    if H.shape[0] != img.shape[0]:
        raise ValueError(f"batch sizes differ: img {img.shape[0]}, motion {H.shape[0]}")
    return warp_perspective(img, H.to(img.dtype), dsize=(img.shape[-2], img.shape[-1]), mode=mode,
                            padding_mode=padding_mode, align_corners=True)


def warp_to_reference(img_tn: Tensor, duv: Tensor, *, mode: str = "bilinear", padding_mode: str = "zeros") -> Tensor:
    """Bring frame ``t+dn`` into frame ``t``'s pixel coordinates.

    Where the camera did not move relative to the scene, the result equals frame ``t``.

    Args:
        img_tn: frame ``t+dn``, ``(B, C, H, W)``.
        duv: motion from ``t`` to ``t+dn``, ``(B, 4, 2)``, at the image's resolution.

    Returns:
        ``(B, C, H, W)``: ``out(x_t) = img_tn(H^-1 x_t)``.
    """
    _check_duv(duv)
    H = duv_to_homography(duv, (img_tn.shape[-2], img_tn.shape[-1]))
    return _warp(img_tn, H, mode, padding_mode)


def warp_to_target(img_t: Tensor, duv: Tensor, *, mode: str = "bilinear", padding_mode: str = "zeros") -> Tensor:
    """Render the view of frame ``t+dn`` from frame ``t`` (what the camera will see after the motion).

    Args:
        img_t: frame ``t``, ``(B, C, H, W)``.
        duv: motion from ``t`` to ``t+dn``, ``(B, 4, 2)``.

    Returns:
        ``(B, C, H, W)``: ``out(x_tn) = img_t(H x_tn)``.
    """
    _check_duv(duv)
    H = duv_to_homography(duv.to(torch.float64), (img_t.shape[-2], img_t.shape[-1]))
    return _warp(img_t, torch.linalg.inv(H), mode, padding_mode)


def resize_images(img: Tensor, size: Size) -> Tensor:
    """Resize ``(..., C, H, W)`` to ``size`` consistently with :func:`rescale_duv`.

    Corner pixels map to corner pixels (``align_corners=True``: ``x' = x (W'-1)/(W-1)``), with a Gaussian
    anti-aliasing blur when shrinking (kornia's ``resize(antialias=True)``). A no-op at the same size.
    """
    if tuple(img.shape[-2:]) == tuple(size):
        return img
    lead = img.shape[:-3]
    flat = img.reshape(-1, *img.shape[-3:])
    out = resize(flat, (int(size[0]), int(size[1])), interpolation="bilinear", align_corners=True, antialias=True)
    return out.reshape(*lead, *out.shape[-3:])
