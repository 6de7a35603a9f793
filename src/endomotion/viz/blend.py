"""Alignment blends in the style of the paper's Fig. 5.

The past view, warped by a predicted homography, is drawn in yellow (its luminance in R and G) and the current
view in blue (its luminance in B). The two layers add up, so where the warp aligns the views the result is
grey/white, and a misalignment shows as yellow and blue fringes. Outside the warp's valid area only the current
(blue) layer is drawn.
"""

from __future__ import annotations

import os
from pathlib import Path

import cv2
import numpy as np
import torch
from torch import Tensor

from ..errors import VideoError
from ..geometry import Size, rescale_duv, warp_to_target
from ..io.atomic import atomic_write_bytes
from ..io.frames import frames_to_tensor
from ..io.video import write_video

__all__ = ["luminance", "blend", "prediction_blend", "side_by_side", "write_blend_png", "write_blend_video"]

_LUMA = (0.299, 0.587, 0.114)  # Rec. 601
TITLE_BAR = 22  # px, height of the title bar of side_by_side


def luminance(img: Tensor) -> Tensor:
    """``(3, H, W)`` RGB in ``[0, 1]`` -> ``(H, W)`` Rec. 601 luminance."""
    w = img.new_tensor(_LUMA).view(3, 1, 1)
    return (img * w).sum(0)


def _check_chw(name: str, x: Tensor) -> Tensor:
    if not isinstance(x, Tensor):
        raise TypeError(f"{name} must be a torch.Tensor (3, H, W), got {type(x).__name__}")
    if x.ndim == 4 and x.shape[0] == 1:
        x = x[0]
    if x.ndim != 3 or x.shape[0] != 3:
        raise ValueError(f"{name} must have shape (3, H, W), got {tuple(x.shape)}")
    return x.detach().to("cpu", torch.float32)


def blend(current: Tensor, past_warped: Tensor, valid_mask: Tensor | None = None) -> np.ndarray:
    """Yellow (past, warped) over blue (current) alignment image.

    Args:
        current: the current view, ``(3, H, W)`` float RGB in ``[0, 1]``.
        past_warped: the past view warped into the current view's coordinates, ``(3, H, W)``.
        valid_mask: ``(H, W)`` where the warp is defined (bool or weights in ``[0, 1]``); ``None``: everywhere.

    Returns:
        uint8 RGB ``(H, W, 3)``: ``(m*Lp, m*Lp, Lc)`` with ``Lp``, ``Lc`` the luminances of the past and current
        views and ``m`` the mask, so aligned grey content is grey (``R = G = B``), and outside the mask only the
        current view (blue) shows.
    """
    cur = _check_chw("current", current).clamp(0, 1)
    past = _check_chw("past_warped", past_warped).clamp(0, 1)
    if cur.shape != past.shape:
        raise ValueError(f"current {tuple(cur.shape)} and past_warped {tuple(past.shape)} differ in shape")
    if valid_mask is None:
        m = torch.ones(cur.shape[1:])
    else:
        m = valid_mask.detach().to("cpu", torch.float32)
        if m.ndim == 3 and m.shape[0] == 1:
            m = m[0]
        if m.shape != cur.shape[1:]:
            raise ValueError(f"valid_mask must have shape {tuple(cur.shape[1:])}, got {tuple(valid_mask.shape)}")
        m = m.clamp(0, 1)
    lp, lc = luminance(past) * m, luminance(cur)
    out = torch.stack([lp, lp, lc], dim=-1)
    return (out * 255.0).round().clamp(0, 255).to(torch.uint8).numpy()


def _as_chw(name: str, x) -> Tensor:
    if isinstance(x, np.ndarray):
        if x.ndim != 3 or x.shape[2] != 3:
            raise ValueError(f"{name} must be (H, W, 3) uint8 or a (3, H, W) tensor, got array {x.shape}")
        return frames_to_tensor(x)
    return _check_chw(name, x)


def prediction_blend(frame_t, frame_tn, duv, *, duv_size: Size | None = None) -> np.ndarray:
    """Blend of frame ``t`` warped by a (predicted) motion against the actual frame ``t+dn``.

    Frame ``t`` is rendered at where the camera will be (:func:`~endomotion.geometry.warp_to_target`) and drawn
    in yellow over frame ``t+dn`` in blue: a correct prediction gives a grey image, an error colour fringes.

    Args:
        frame_t, frame_tn: ``(3, H, W)`` float tensors in ``[0, 1]`` or ``(H, W, 3)`` uint8 arrays.
        duv: motion from ``t`` to ``t+dn``, ``(4, 2)`` or ``(1, 4, 2)`` (tensor or array), in pixels.
        duv_size: ``(H, W)`` the motion is expressed at (e.g. ``endomotion.WORK_SIZE``) when it differs from the
            frames' size; ``None``: the frames' size.

    Returns:
        uint8 RGB ``(H, W, 3)``; see :func:`blend`.
    """
    a, b = _as_chw("frame_t", frame_t), _as_chw("frame_tn", frame_tn)
    if a.shape != b.shape:
        raise ValueError(f"frame_t {tuple(a.shape)} and frame_tn {tuple(b.shape)} differ in shape")
    d = torch.as_tensor(np.asarray(duv) if not isinstance(duv, Tensor) else duv).detach().to("cpu", torch.float32)
    if d.shape == (4, 2):
        d = d[None]
    if d.shape != (1, 4, 2):
        raise ValueError(f"duv must have shape (4, 2) or (1, 4, 2), got {tuple(d.shape)}")
    size = (int(a.shape[1]), int(a.shape[2]))
    if duv_size is not None and tuple(duv_size) != size:
        d = rescale_duv(d, tuple(duv_size), size)
    warped = warp_to_target(a[None], d)[0]
    mask = warp_to_target(torch.ones(1, 1, *size), d)[0, 0] > 0.99
    return blend(b, warped, mask)


def _as_hwc_uint8(p: np.ndarray) -> np.ndarray:
    p = np.asarray(p)
    if p.ndim == 2:
        p = np.repeat(p[:, :, None], 3, axis=2)
    if p.ndim != 3 or p.shape[2] != 3:
        raise ValueError(f"panel must be (H, W, 3) or (H, W), got {p.shape}")
    if p.dtype != np.uint8:
        p = np.clip(p * 255.0 if np.issubdtype(p.dtype, np.floating) else p, 0, 255).round().astype(np.uint8)
    return p


def side_by_side(panels: list[np.ndarray], titles: list[str]) -> np.ndarray:
    """Concatenate uint8 RGB panels horizontally, each under a small black title bar.

    Panels of different heights are padded (black) at the bottom to the tallest one.
    """
    if not panels:
        raise ValueError("side_by_side needs at least one panel")
    if len(titles) != len(panels):
        raise ValueError(f"{len(panels)} panels but {len(titles)} titles")
    ps = [_as_hwc_uint8(p) for p in panels]
    h = max(p.shape[0] for p in ps)
    cols = []
    for p, title in zip(ps, titles):
        col = np.zeros((h + TITLE_BAR, p.shape[1], 3), np.uint8)
        col[TITLE_BAR : TITLE_BAR + p.shape[0]] = p
        text = str(title)
        font, scale = cv2.FONT_HERSHEY_SIMPLEX, 0.45
        while scale > 0.25 and cv2.getTextSize(text, font, scale, 1)[0][0] > p.shape[1] - 6:
            scale -= 0.05
        cv2.putText(col, text, (3, TITLE_BAR - 7), font, scale, (255, 255, 255), 1, cv2.LINE_AA)
        cols.append(col)
    return np.concatenate(cols, axis=1)


def write_blend_png(path: str | os.PathLike, image: np.ndarray) -> Path:
    """Write a uint8 RGB ``(H, W, 3)`` image as PNG, atomically. Returns the path."""
    img = _as_hwc_uint8(image)
    ok, buf = cv2.imencode(".png", cv2.cvtColor(img, cv2.COLOR_RGB2BGR))
    if not ok:
        raise ValueError(f"could not encode a {img.shape} image as PNG")
    path = Path(path)
    atomic_write_bytes(path, buf.tobytes())
    return path


def write_blend_video(path: str | os.PathLike, frames: list[np.ndarray], fps: float = 5) -> Path:
    """Write uint8 RGB frames of one size as a video (H.264 mp4 for ``.mp4``), atomically. Returns the path.

    Odd heights/widths are padded by one black row/column (yuv420p needs even sizes).
    """
    if not frames:
        raise VideoError(f"{path}: no frames to write")
    fs = [_as_hwc_uint8(f) for f in frames]
    shape = fs[0].shape
    if any(f.shape != shape for f in fs):
        raise ValueError(f"all frames must have one size, got {sorted({f.shape for f in fs})}")
    ph, pw = shape[0] % 2, shape[1] % 2
    path = Path(path)
    write_video(path, (np.pad(f, ((0, ph), (0, pw), (0, 0))) if ph or pw else f for f in fs), fps)
    return path
