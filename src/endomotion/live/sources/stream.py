"""A network stream (:data:`~.base.URL_SCHEMES`: RTSP, RTMP, HTTP(S), UDP, TCP, SRT...), through PyAV/FFmpeg
with open and read timeouts: live (a newest-frame slot, never paced), frame times from the first frame's
timestamp."""

from __future__ import annotations

from ...errors import VideoError
from ._pyav import _av_frames, _av_reason, _with_video
from .base import FrameSource

__all__ = ["open_stream"]


def open_stream(url: str, *, stall_timeout_s: float = 5.0, **kw) -> FrameSource:
    """A :class:`FrameSource` of a stream URL; ``stall_timeout_s`` is also the connect and read timeout (``kw``:
    the source's options, :func:`~.open.open_source`'s).

    Raises:
        VideoError: no answer within the timeout, connection refused, a protocol this FFmpeg cannot read, no
            video stream.
    """
    container = _open_url(url, stall_timeout_s)
    return FrameSource(lambda: _av_frames(container, live=True, frame_threads=False), stall_timeout_s=stall_timeout_s,
                       **kw)


def _open_url(url: str, timeout_s: float):
    import av

    us = str(int(timeout_s * 1e6))
    options = {"rw_timeout": us}  # FFmpeg's own I/O timeout (microseconds), besides PyAV's interrupt callback
    if url.lower().startswith(("rtsp://", "rtsps://")):
        options["timeout"] = us   # RTSP socket timeout (not for rtmp, where `timeout` means listening)
    try:
        container = av.open(url, options=options, timeout=(timeout_s, timeout_s))
    except av.ExitError:
        raise VideoError(f"{url}: no answer within {timeout_s:g} s") from None
    except ConnectionRefusedError:
        raise VideoError(f"{url}: connection refused") from None
    except av.error.ProtocolNotFoundError:
        raise VideoError(f"{url}: this FFmpeg build cannot read {url.split(':', 1)[0]}:// streams") from None
    except (av.FFmpegError, OSError, ValueError) as e:
        raise VideoError(f"{url}: cannot open the stream ({_av_reason(e)})") from None
    return _with_video(container, url)
