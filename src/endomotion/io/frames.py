"""Frames as arrays and tensors: uint8 ``(H, W, 3)`` video frames -> float ``(3, H, W)`` tensors, frame picks.

Video decoding and the frame store give uint8 RGB frames in HWC order (numpy); the models take float CHW
tensors in [0, 1]. :func:`frames_to_tensor` is the one conversion between the two (also behind
:meth:`~endomotion.io.store.FrameStore.read_tensor`); :func:`gray_uint8` the one from float RGB tensors to the
uint8 gray images of the OpenCV estimators; :func:`evenly_spaced` picks frames spread over a video.

Example:
    >>> frames = np.zeros((2, 240, 320, 3), dtype=np.uint8)
    >>> frames_to_tensor(frames).shape
    torch.Size([2, 3, 240, 320])
    >>> evenly_spaced(10, 4).tolist()
    [0, 3, 6, 9]
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:  # torch is imported on use: decoding and the frame store work without it (`prepare`)
    import torch

__all__ = ["frames_to_tensor", "gray_uint8", "GRAY_WEIGHTS", "evenly_spaced"]

GRAY_WEIGHTS = (0.299, 0.587, 0.114)
"""The R, G, B weights of gray (ITU-R BT.601, OpenCV's ``COLOR_RGB2GRAY``)."""


def frames_to_tensor(frames: np.ndarray, *, dtype: torch.dtype | None = None,
                     device: torch.device | str | None = None) -> torch.Tensor:
    """RGB frames in HWC order as a CHW tensor.

    Args:
        frames: ``(T, H, W, 3)`` or ``(H, W, 3)`` array, uint8 (0..255) or float (already in [0, 1]).
        dtype: a floating dtype (default float32): uint8 values are divided by 255, bit for bit as
            ``torch.from_numpy(x).permute(0, 3, 1, 2).float() / 255``; ``torch.uint8``: the values unchanged
            (what data-loader workers send, a quarter of the bytes).
        device: where the tensor goes (converted on the CPU first, so values do not depend on the device).

    Returns:
        ``(T, 3, H, W)`` or ``(3, H, W)`` of ``dtype``; float: with the HWC memory layout (channels-last
        strides, as ``permute(...).float()`` gives); uint8: contiguous.

    Raises:
        ValueError: not ``(T, H, W, 3)`` or ``(H, W, 3)``, neither uint8 nor float, or float asked for as uint8.
    """
    if frames.ndim not in (3, 4) or frames.shape[-1] != 3:
        raise ValueError(f"frames must be (T, H, W, 3) or (H, W, 3), got {frames.shape}")
    if frames.dtype != np.uint8 and not np.issubdtype(frames.dtype, np.floating):
        raise ValueError(f"frames must be uint8 or float, got {frames.dtype}")
    import torch

    dtype = torch.float32 if dtype is None else dtype
    t = torch.from_numpy(np.ascontiguousarray(frames))
    t = t.permute(0, 3, 1, 2) if t.ndim == 4 else t.permute(2, 0, 1)
    if dtype == torch.uint8:
        if frames.dtype != np.uint8:
            raise ValueError(f"uint8 output needs uint8 frames, got {frames.dtype}")
        t = t.contiguous()
    elif frames.dtype == np.uint8:
        t = t.to(dtype).div_(255.0)
    else:
        t = t.to(dtype)
    return t if device is None else t.to(device)


def gray_uint8(img: torch.Tensor, *, opencv: bool = False) -> np.ndarray:
    """``(B, 3, H, W)`` or ``(3, H, W)`` float RGB in [0, 1] (torch) -> ``(B, H, W)`` or ``(H, W)`` uint8 gray
    (numpy) with the weights :data:`GRAY_WEIGHTS`, in one of two roundings that differ by 1 on about 0.13 % of
    the 2^24 colours (``tests/io/test_frames.py``), so each caller keeps the bytes its figures were measured on:

    * ``opencv=False`` (the guided estimator and the live loop): the weighted sum of the float planes, plane by
      plane in the order of a sum over the channels, rounded once; batched, on the image's device, at about 1/3
      of the cost of a per-image ``cv2.cvtColor``;
    * ``opencv=True`` (the SIFT / ORB / LoFTR-mask baselines): each channel rounded to uint8 first, then
      ``cv2.cvtColor(..., COLOR_RGB2GRAY)`` (OpenCV's fixed-point weights), image by image on the CPU.

    Raises:
        ValueError: not ``(B, 3, H, W)`` or ``(3, H, W)``.
    """
    if img.ndim not in (3, 4) or img.shape[-3] != 3:
        raise ValueError(f"expected a (B, 3, H, W) or (3, H, W) image, got {tuple(img.shape)}")
    if opencv:
        import cv2
        import torch

        rgb = (img.detach().to("cpu", torch.float32).clamp(0, 1) * 255.0).round().to(torch.uint8)
        if rgb.ndim == 3:
            return cv2.cvtColor(np.ascontiguousarray(rgb.permute(1, 2, 0).numpy()), cv2.COLOR_RGB2GRAY)
        out = [cv2.cvtColor(np.ascontiguousarray(x.permute(1, 2, 0).numpy()), cv2.COLOR_RGB2GRAY) for x in rgb]
        return np.stack(out) if out else np.zeros((0, *rgb.shape[-2:]), np.uint8)
    import torch

    x = img.detach().float()
    x = x[None] if x.ndim == 3 else x
    g = x[:, 0] * GRAY_WEIGHTS[0] + x[:, 1] * GRAY_WEIGHTS[1] + x[:, 2] * GRAY_WEIGHTS[2]
    g = g.mul_(255.0).round_().clamp_(0, 255)
    out = np.ascontiguousarray(g.to("cpu", torch.uint8).numpy())
    return out[0] if img.ndim == 3 else out


def evenly_spaced(count: int, n: int) -> np.ndarray:
    """Up to ``n`` frame indices spread evenly over ``0 .. count - 1``, first and last included.

    ``round(linspace(0, count - 1, min(n, count)))`` (halves to even), duplicates removed: int64 ``(k,)``,
    increasing, ``k <= min(n, count)``; all frames when ``n >= count``, none when ``n`` or ``count`` is 0.

    Raises:
        ValueError: ``count < 0`` or ``n < 0``.
    """
    count, n = int(count), int(n)
    if count < 0 or n < 0:
        raise ValueError(f"count and n must be >= 0, got {count} and {n}")
    return np.unique(np.linspace(0, max(count - 1, 0), min(n, count)).round().astype(np.int64))
