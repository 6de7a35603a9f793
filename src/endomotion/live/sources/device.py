"""A V4L2 device (``/dev/videoN``), through PyAV's ``v4l2`` input: live (a newest-frame slot, never paced), frame
times from the first frame's timestamp."""

from __future__ import annotations

from ...errors import VideoError
from ._pyav import _av_frames, _av_reason, _with_video
from .base import FrameSource

__all__ = ["open_device"]


def open_device(path: str, fps: float | None = None, *, stall_timeout_s: float = 5.0, **kw) -> FrameSource:
    """A :class:`FrameSource` of a V4L2 device, asked for ``fps`` (None: its default rate); ``stall_timeout_s`` is
    also the open and read timeout (``kw``: the source's options, :func:`~.open.open_source`'s).

    Raises:
        VideoError: no such device, permission denied, no answer within the timeout, no video stream.
    """
    container = _open_device(path, fps, stall_timeout_s)
    return FrameSource(lambda: _av_frames(container, live=True, frame_threads=False), stall_timeout_s=stall_timeout_s,
                       **kw)


def _open_device(path: str, fps: float | None, timeout_s: float):
    import av

    options = {"framerate": f"{fps:g}"} if fps else {}
    try:
        container = av.open(path, format="v4l2", options=options, timeout=(timeout_s, timeout_s))
    except PermissionError:
        raise VideoError(f"{path}: permission denied (is the user in the 'video' group?)") from None
    except av.ExitError:
        raise VideoError(f"{path}: the device did not answer within {timeout_s:g} s") from None
    except (av.FFmpegError, OSError, ValueError) as e:
        raise VideoError(f"{path}: cannot open the device ({_av_reason(e)})") from None
    return _with_video(container, path)
