"""A video file (any container and codec FFmpeg reads), through PyAV: frames at ``pts * time_base`` from the
stream's start; decoded on demand unless read ahead (the package's docstring)."""

from __future__ import annotations

from pathlib import Path

from ._pyav import _av_frames
from .base import READ_AHEAD, FrameSource

__all__ = ["open_file"]


def open_file(path: Path, *, read_ahead: int = READ_AHEAD, **kw) -> FrameSource:
    """A :class:`FrameSource` of a video file (``kw``: the source's options, :func:`~.open.open_source`'s).

    Raises:
        VideoError: a missing, empty or unreadable file, one without a video stream (the library's own one-line
            errors, :func:`endomotion.io.video._open`), no decodable first frame.
    """
    from ...io.video import _open

    container = _open(path)  # the library's own one-line errors: missing, empty, not a video, no video stream
    return FrameSource(lambda: _av_frames(container, live=False, frame_threads=read_ahead > 0),
                       read_ahead=read_ahead, **kw)
