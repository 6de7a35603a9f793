"""Which kind of source an input names, and opening it: :func:`open_source` (the factory over the kinds' modules,
which import only :mod:`.base`, so the dependency runs one way)."""

from __future__ import annotations

import re
from pathlib import Path

from ...errors import UsageError, VideoError
from .bag import open_bag
from .base import DEFAULT_FOLDER_FPS, READ_AHEAD, URL_SCHEMES, FrameSource
from .device import open_device
from .file import open_file
from .folder import open_folder
from .stream import open_stream

__all__ = ["open_source"]


def open_source(source: str, *, topic: str | None = None, realtime: bool = False, fps: float | None = None,
                stall_timeout_s: float = 5.0, read_ahead: int = READ_AHEAD) -> FrameSource:
    """Open a frame source and decode its first frame.

    Args:
        source: one of

            - a video file (any container/codec FFmpeg reads);
            - a V4L2 device, ``/dev/videoN``;
            - a network stream URL (:data:`URL_SCHEMES`: ``rtsp://``, ``rtmp://``, ``http(s)://``, ``udp://``,
              ``tcp://``, ``srt://``...), opened and read with a timeout of ``stall_timeout_s``;
            - a folder of images (:data:`IMAGE_SUFFIXES`), in natural order of their names (``img2`` before
              ``img10``);
            - a ROS 1 ``.bag``, or a ROS 2 bag folder (with its ``metadata.yaml``) or one of its ``.mcap`` /
              ``.db3`` files, with a ``sensor_msgs/msg/Image`` (:data:`ROS_IMAGE_ENCODINGS`) or
              ``sensor_msgs/msg/CompressedImage`` (jpeg, png) topic. Needs the ``ros`` extra (rosbags).
        topic: the bag's image topic; may be left out when the bag has exactly one.
        realtime: deliver the frames of a file, folder or bag at their stream times on the wall clock, dropping
            those the consumer is too late for (see the package's docstring). Devices and URLs are live already.
        fps: the frame rate of a folder of images (default :data:`DEFAULT_FOLDER_FPS`), or the rate to ask a
            device for. Other sources take theirs from their timestamps.
        stall_timeout_s: seconds without a frame after which the stream counts as stalled and ends (and the
            connect / read timeout of network streams and devices).
        read_ahead: frames a file, folder or bag read as fast as the consumer goes decodes ahead of it (0: one
            when asked for; see the package's docstring).

    Returns:
        A :class:`FrameSource` (an iterator of :class:`Frame`; close it, or use it as a context manager).

    Raises:
        VideoError: a missing file, folder or device, an unreadable video, a folder without images, a stream that
            cannot be reached or sends no frame within the timeout, a bag without the topic or without image
            topics, an unsupported image encoding, no decodable first frame.
        UsageError: an unknown URL scheme; ``topic`` for a source that is not a bag, or left out for a bag with
            several image topics; ``fps`` for a source that has its own; a bad ``fps`` or timeout.
        EndomotionError: a ROS bag without the ``ros`` extra installed.
    """
    source = str(source)
    if not stall_timeout_s > 0:
        raise UsageError(f"stall timeout must be > 0 s, got {stall_timeout_s}")
    if fps is not None and not fps > 0:
        raise UsageError(f"fps must be > 0, got {fps}")
    kind, target = _classify(source)
    if topic is not None and kind != "rosbag":
        raise UsageError(f"{source}: a topic applies to ROS bags only")
    if fps is not None and kind not in ("folder", "device"):
        raise UsageError(f"{source}: fps applies to a folder of images or a device; this {kind}'s rate comes from "
                         "its timestamps")
    live = kind in ("device", "url")
    kw = dict(kind=kind, name=source, realtime=realtime and not live, live=live, stall_timeout_s=stall_timeout_s,
              read_ahead=read_ahead)
    if kind == "folder":
        return open_folder(target, fps or DEFAULT_FOLDER_FPS, **kw)
    if kind == "rosbag":
        return open_bag(target, topic, **kw)
    if kind == "file":
        return open_file(target, **kw)
    if kind == "device":
        return open_device(source, fps, **kw)
    return open_stream(source, **kw)


def _classify(source: str) -> tuple[str, Path | str]:
    """``(kind, path or URL)``; raises for a missing path, an unknown scheme, a bag file outside its folder."""
    m = re.match(r"^([A-Za-z][A-Za-z0-9+.-]*)://", source)
    if m:
        scheme = m.group(1).lower()
        if scheme == "file":
            return _classify(source[len("file://"):])
        if scheme not in URL_SCHEMES:
            raise UsageError(f"{source}: unknown scheme '{scheme}://' (streams: {', '.join(URL_SCHEMES)})")
        return "url", source
    p = Path(source)
    if source.startswith("/dev/video") or (p.exists() and p.is_char_device()):
        if not p.exists():
            raise VideoError(f"{source}: no such device")
        return "device", source
    if not p.exists():
        raise VideoError(f"{source}: no such file or folder")
    if p.is_dir():
        return ("rosbag", p) if (p / "metadata.yaml").is_file() else ("folder", p)
    suffix = p.suffix.lower()
    if suffix == ".bag":
        return "rosbag", p
    if suffix in (".mcap", ".db3"):
        if not (p.parent / "metadata.yaml").is_file():
            raise VideoError(f"{source}: a ROS 2 bag file without the bag folder's metadata.yaml beside it "
                             "(pass the bag's folder)")
        return "rosbag", p.parent
    return "file", p


