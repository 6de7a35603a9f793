"""Texture files: the one reader of the still images and ``.npy`` stacks that texture the synthetic world
(:mod:`endomotion.data.synth.texture`) and train the deep estimator (:mod:`endomotion.estimation.textures`),
and the kinds of texture sources by suffix (folders such as ``../shared/data/textures`` are listed with
:func:`texture_files`).

Each caller names itself in the one-line errors (``what``, e.g. ``"synth texture"``) and picks their class
(``error``: the synthesis's :class:`~endomotion.errors.ConfigError`, training's
:class:`~endomotion.errors.EndomotionError`); what each does with the pixels (a field-of-view crop, resizing
to the frame size, video frames) stays with it.
"""

from __future__ import annotations

import os
from pathlib import Path

import cv2
import numpy as np

from ..errors import EndomotionError

__all__ = ["IMAGE_SUFFIXES", "VIDEO_SUFFIXES", "texture_kind", "texture_files", "read_image", "read_npy"]

IMAGE_SUFFIXES = (".jpg", ".jpeg", ".png", ".bmp", ".tif", ".tiff")
"""The still images of a texture folder."""
VIDEO_SUFFIXES = (".mp4", ".avi", ".mov", ".mkv", ".webm", ".m4v", ".mpg", ".mpeg")
"""The videos of a texture folder (not ``.ts``: the suffix of exported TorchScript models)."""


def texture_kind(path: str | os.PathLike) -> str | None:
    """``image`` / ``video`` / ``npy`` by the suffix (:data:`IMAGE_SUFFIXES`, :data:`VIDEO_SUFFIXES`), else None."""
    s = Path(path).suffix.lower()
    return "image" if s in IMAGE_SUFFIXES else "video" if s in VIDEO_SUFFIXES else "npy" if s == ".npy" else None


def texture_files(folder: str | os.PathLike) -> list[Path]:
    """The texture files of a folder (a known :func:`texture_kind`), sorted by name; not its subfolders."""
    return sorted(f for f in Path(folder).iterdir() if f.is_file() and texture_kind(f) is not None)


def read_image(path: str | os.PathLike, *, what: str = "texture",
               error: type[Exception] = EndomotionError) -> np.ndarray:
    """``(H, W, 3)`` uint8 RGB of an image file (any format OpenCV decodes, any characters in the path).

    Raises:
        error: an unreadable file or not an image (``"{what} {path}: ..."``, one line).
    """
    try:
        data = np.fromfile(path, dtype=np.uint8)
    except OSError as e:
        raise error(f"{what} {path}: cannot read ({e.strerror or e})") from None
    img = cv2.imdecode(data, cv2.IMREAD_COLOR) if data.size else None
    if img is None:
        raise error(f"{what} {path}: not a readable image")
    return cv2.cvtColor(img, cv2.COLOR_BGR2RGB)


def read_npy(path: str | os.PathLike, *, uint8: bool = True, what: str = "texture",
             error: type[Exception] = EndomotionError) -> np.ndarray:
    """``(N, H, W, 3)`` RGB stack of a ``.npy`` file (one ``(H, W, 3)`` image as ``N = 1``), memory-mapped.

    Args:
        uint8: require uint8 values (else any dtype, for the caller to convert).

    Raises:
        error: unreadable, not ``(N, H, W, 3)`` or ``(H, W, 3)``, empty, or not uint8 (``uint8``); one line.
    """
    try:
        arr = np.load(path, mmap_mode="r", allow_pickle=False)
    except (OSError, ValueError) as e:
        raise error(f"{what} {path}: not a readable .npy file ({str(e).splitlines()[0][:80]})") from None
    if arr.ndim == 3:
        arr = arr[None]
    if arr.ndim != 4 or arr.shape[-1] != 3 or len(arr) == 0 or (uint8 and arr.dtype != np.uint8):
        raise error(f"{what} {path}: expected {'a uint8' if uint8 else 'an'} RGB stack (N, H, W, 3) or one "
                    f"(H, W, 3) image, got {arr.dtype} {tuple(arr.shape)}")
    return arr
