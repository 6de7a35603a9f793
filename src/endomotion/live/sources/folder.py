"""A folder of images (:data:`~.base.IMAGE_SUFFIXES`) in natural order of their names (``img2`` before
``img10``), read with OpenCV at ``fps``: frame ``i`` at ``i / fps``."""

from __future__ import annotations

import re
from collections.abc import Iterator
from pathlib import Path
from time import perf_counter

from ...errors import VideoError
from .base import DEFAULT_FOLDER_FPS, IMAGE_SUFFIXES, FrameSource, _Ended, _Opened

__all__ = ["open_folder"]


def open_folder(folder: Path, fps: float = DEFAULT_FOLDER_FPS, **kw) -> FrameSource:
    """A :class:`FrameSource` of a folder's images at ``fps`` (``kw``: the source's options,
    :func:`~.open.open_source`'s).

    Raises:
        VideoError: a folder without images, a first image that cannot be read.
    """
    images = _folder_images(folder)
    return FrameSource(lambda: _folder_frames(images, fps), **kw)


def _natural_key(name: str) -> list:
    """``img2`` before ``img10``: digit runs compare as numbers (case-insensitive otherwise)."""
    return [int(s) if s.isdigit() else s.lower() for s in re.split(r"(\d+)", name)]


def _folder_images(folder: Path) -> list[Path]:
    images = [p for p in folder.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES and p.is_file()]
    if not images:
        raise VideoError(f"{folder}: a folder without images ({', '.join(s[1:] for s in IMAGE_SUFFIXES)}) and not "
                         "a ROS 2 bag (no metadata.yaml)")
    return sorted(images, key=lambda p: _natural_key(p.name))


def _folder_frames(images: list[Path], fps: float) -> Iterator:
    import cv2

    yield _Opened(fps)
    for i, p in enumerate(images):
        arrived = perf_counter()  # an image in a folder is there: reading and decoding it are its decoding
        bgr = cv2.imread(str(p), cv2.IMREAD_COLOR)
        if bgr is None:
            raise _Ended(f"{p.name}: not a readable image (frame {i})")
        yield i / fps, cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB), arrived
