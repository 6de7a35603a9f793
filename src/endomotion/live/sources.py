"""Live frame sources: video files, V4L2 devices, network streams, folders of images and ROS bags, as one iterator of
:class:`Frame` (uint8 RGB ``(H, W, 3)`` with its stream time).

Every source is read by a reader thread (opening, demuxing, decoding, colour conversion) that hands frames to the
consumer through a small channel:

- **files, folders, bags** (``realtime=False``): nothing is dropped. By default (``read_ahead=0``) the reader
  decodes a frame when the consumer asks for it, so decoding never competes with the consumer for the cores
  (the live loop's latency on a 2-core CPU); ``read_ahead=K`` decodes up to ``K`` frames ahead into a queue
  (throughput when the consumer is slower than the decoder and cores are free).
- **files, folders, bags** (``realtime=True``): the reader paces the frames on the wall clock (it sleeps until a
  frame is due: first frame at the consumer's first ``next()``, then at its stream time after it) and releases
  each into a one-frame slot. A frame still in the slot when the next one is due (the consumer is behind by more
  than one frame period) is replaced by it and counted in :attr:`FrameSource.dropped`: a slow consumer always gets
  the newest due frame and never falls further behind, as with a camera.
- **devices, URLs** (live already, never paced): the same one-frame slot: a slow consumer gets the newest frame,
  the older ones are counted as dropped.

A source that stops producing frames for ``stall_timeout_s`` (the reader waits that long for one frame from the
underlying stream; pacing waits and waits for the consumer do not count) ends the iteration with
:attr:`FrameSource.stalled` set. A stream that ends, or fails to decode part-way, ends it cleanly after the frames
so far (:attr:`FrameSource.error` says why a damaged one ended early). Opening errors (missing file, folder or
device, unreachable host, unknown scheme, a bag without the topic, an unsupported encoding, no decodable first
frame) are raised by :func:`open_source` itself, as one-line typed errors.
"""

from __future__ import annotations

import re
import threading
import time
from collections import deque
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import EndomotionError, UsageError, VideoError, first_line

__all__ = ["Frame", "FrameSource", "open_source", "IMAGE_SUFFIXES", "URL_SCHEMES", "ROS_IMAGE_ENCODINGS",
           "READ_AHEAD", "DEFAULT_FOLDER_FPS"]

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff")
URL_SCHEMES = ("rtsp", "rtsps", "rtmp", "rtmps", "http", "https", "udp", "tcp", "srt", "rtp", "mms", "mmsh", "mmst")
ROS_IMAGE_TYPES = ("sensor_msgs/msg/Image", "sensor_msgs/msg/CompressedImage")
READ_AHEAD = 0            # frames a non-paced local source decodes ahead of the consumer (0: on demand)
DEFAULT_FOLDER_FPS = 25.0
_BAG_RATE_SAMPLE = 50     # messages whose stamps give a bag's nominal rate (median difference)
_LIVE_BAD_PACKETS = 50    # consecutive undecodable packets a live stream skips before it counts as broken
_POLL_S = 0.1             # how often waits look at the stop flag and the stall clock

_RAW_ENCODINGS = ("rgb8", "bgr8", "rgba8", "bgra8", "mono8", "8uc1", "8uc3", "mono16", "16uc1", "bayer_rggb8",
                  "bayer_bggr8", "bayer_gbrg8", "bayer_grbg8", "yuv422", "uyvy", "yuv422_yuy2", "yuyv")
ROS_IMAGE_ENCODINGS = _RAW_ENCODINGS + ("CompressedImage: jpeg", "CompressedImage: png")


@dataclass(frozen=True, slots=True)
class Frame:
    """One decoded frame.

    Attributes:
        index: position of the frame in the source (0-based). Frames dropped by pacing or by a slow consumer of a
            live source keep their numbers, so a gap in ``index`` is a drop.
        time: stream time in seconds: ``pts * time_base`` from the stream's start for a video file; from the first
            frame's timestamp for a device or URL; the header stamp relative to the first frame's for a bag (its
            record time where the header stamps are unset); ``index / fps`` for a folder (and frames without a
            timestamp).
        image: uint8 RGB ``(H, W, 3)``, C-contiguous.
        decoded_at: ``time.perf_counter()`` right after the frame was decoded; for a paced (``realtime``) source, the
            moment it was released (its due time, or later), as a camera frame would arrive.
    """

    index: int
    time: float
    image: np.ndarray
    decoded_at: float


# ---------------------------------------------------------------------------------------------------------------------
# the reader thread and its channel


@dataclass
class _Opened:
    """What a producer yields first, once its source is open: the nominal frame rate."""

    fps: float


class _Ended(Exception):
    """Raised by a producer: the stream ended early for the reason given (damaged, truncated, unreadable)."""


class _Stalled(Exception):
    """Raised by a producer: the underlying stream timed out waiting for data."""


_END = object()
_EMPTY = object()


class _Channel:
    """A small FIFO between the reader thread and the consumer.

    ``put(mode="block")`` waits while ``capacity`` items are queued; ``put(mode="latest")`` replaces the oldest
    queued frames instead (returns how many it replaced); ``put(mode="force")`` always appends (end markers and
    errors, never dropped).
    """

    def __init__(self, capacity: int):
        self.capacity = capacity
        self._items: deque = deque()
        self._cond = threading.Condition()
        self._closed = False

    def put(self, item, mode: str) -> int:
        with self._cond:
            if mode == "block":
                while len(self._items) >= self.capacity and not self._closed:
                    self._cond.wait(_POLL_S)
            if self._closed:
                return 0
            dropped = 0
            if mode == "latest":
                while len(self._items) >= self.capacity and isinstance(self._items[0], Frame):
                    self._items.popleft()
                    dropped += 1
            self._items.append(item)
            self._cond.notify_all()
            return dropped

    def get(self, timeout: float):
        with self._cond:
            if not self._items and not self._closed:
                self._cond.wait(timeout)
            if not self._items:
                return _EMPTY
            item = self._items.popleft()
            self._cond.notify_all()
            return item

    def empty(self) -> bool:
        with self._cond:
            return not self._items

    def close(self) -> None:
        with self._cond:
            self._closed = True
            self._items.clear()
            self._cond.notify_all()


class _Reader:
    """The reader thread's state. The thread holds this object, not the :class:`FrameSource`, so an abandoned
    source is collected and its ``__del__`` stops the thread."""

    def __init__(self, produce: Callable[[], Iterator], *, name: str, realtime: bool, live: bool,
                 stall_timeout_s: float, read_ahead: int = READ_AHEAD):
        self.produce, self.name, self.realtime, self.live = produce, name, realtime, live
        self.stall_timeout_s = float(stall_timeout_s)
        paced = realtime or live
        self.channel = _Channel(1 if paced else max(1, int(read_ahead)))
        self.mode = "latest" if paced else "block"
        # on demand: after the first frame the reader decodes one when the consumer asks for it (an empty channel)
        self.on_demand = not paced and int(read_ahead) <= 0
        self._demand = threading.Condition()
        self._wanted = 0      # frames asked for and not yet taken up by the reader
        self._busy = False    # the reader is producing an asked-for frame
        self.stop_event = threading.Event()
        self.go = threading.Event()          # the consumer's first next(): a paced source's clock starts
        self.ready = threading.Event()       # the first frame is decoded, or opening failed
        self.opened = False
        self.fps: float | None = None
        self.size: tuple[int, int] | None = None
        self.open_error: BaseException | None = None
        self.error: str | None = None
        self.stalled = False
        self.dropped = 0
        self.pulling_since: float | None = None  # perf_counter() when the reader began waiting on the stream
        self.thread = threading.Thread(target=self._run, name=f"endomotion-source {name}", daemon=True)

    # -- consumer side

    def stalled_now(self) -> bool:
        """The underlying stream has produced nothing for longer than ``stall_timeout_s`` (once it is open)."""
        since = self.pulling_since
        return self.opened and since is not None and time.perf_counter() - since > self.stall_timeout_s

    def start(self) -> None:
        """Start the thread; return once the first frame is decoded. Raises what opening raised."""
        self.thread.start()
        while not self.ready.wait(_POLL_S):
            if self.stalled_now():
                self.stop()
                raise VideoError(f"{self.name}: no frame within {self.stall_timeout_s:g} s")
        if self.open_error is not None:
            self.stop()
            raise self.open_error

    def ask(self) -> None:
        """The consumer wants a frame (or will soon: :meth:`FrameSource.prefetch`): with ``on_demand``, let the
        reader produce one unless one is queued or on its way."""
        if not self.on_demand:
            return
        with self._demand:
            if self._wanted == 0 and not self._busy and self.channel.empty():
                self._wanted = 1
                self._demand.notify_all()

    def _await_demand(self) -> bool:
        """Reader side: wait until a frame is asked for (False: stopped)."""
        with self._demand:
            while self._wanted == 0:
                if self.stop_event.is_set():
                    return False
                self._demand.wait(_POLL_S)
            self._wanted -= 1
            self._busy = True
            return True

    def _delivered(self) -> None:
        with self._demand:
            self._busy = False

    def stop(self, wait: bool = True) -> None:
        self.stop_event.set()
        self.go.set()
        self.channel.close()
        if wait and self.thread.is_alive() and self.thread is not threading.current_thread() and \
                not self.stalled_now():
            self.thread.join(timeout=2.0)

    # -- reader side

    def _run(self) -> None:
        it = self.produce()
        index = 0
        anchor: float | None = None   # wall clock of the first paced frame
        t_first = 0.0
        try:
            while not self.stop_event.is_set():
                if self.on_demand and self.size is not None and not self._await_demand():
                    return  # (the first frame is decoded at once: opening)
                self.pulling_since = time.perf_counter()
                try:
                    item = next(it)
                except StopIteration:
                    break
                finally:
                    self.pulling_since = None
                if isinstance(item, _Opened):
                    self.fps, self.opened = float(item.fps), True
                    continue
                t, image = item
                decoded_at = time.perf_counter()
                if self.size is None:
                    self.size = (int(image.shape[0]), int(image.shape[1]))
                    self.ready.set()
                if self.realtime:
                    if anchor is None:
                        while not self.go.wait(_POLL_S):
                            if self.stop_event.is_set():
                                return
                        anchor, t_first = time.perf_counter(), t
                    due = anchor + (t - t_first)
                    if self.stop_event.wait(max(0.0, due - time.perf_counter())):
                        return
                    decoded_at = max(decoded_at, time.perf_counter())
                if self.on_demand:  # before the hand-over: a consumer that asks once it is queued must be heard
                    self._delivered()
                self.dropped += self.channel.put(Frame(index, float(t), image, decoded_at), self.mode)
                index += 1
        except _Stalled:
            self.stalled = True
            if self.size is None:
                self.open_error = VideoError(f"{self.name}: no frame within {self.stall_timeout_s:g} s")
        except _Ended as e:
            if self.size is None:
                self.open_error = VideoError(f"{self.name}: {e}")
            self.error = str(e)
        except EndomotionError as e:
            if self.size is None:
                self.open_error = e
            self.error = first_line(e, 300)
        except Exception as e:  # noqa: BLE001 -- a bug or an unexpected failure: raised to the consumer
            if self.size is None:
                self.open_error = e
            else:
                self.channel.put(e, "force")
        finally:
            self.pulling_since = None
            try:
                it.close()
            finally:
                if self.size is None and self.open_error is None:
                    self.open_error = VideoError(f"{self.name}: no decodable frame")
                self.ready.set()
                self.channel.put(_END, "force")


# ---------------------------------------------------------------------------------------------------------------------
# the public iterator


class FrameSource:
    """An iterator of :class:`Frame` from one source; see :func:`open_source` and the module's docstring.

    Attributes:
        kind: ``"file"``, ``"device"``, ``"url"``, ``"folder"`` or ``"rosbag"``.
        name: the source as given (a path or URL), for messages.
        realtime: frames are paced on the wall clock (files, folders, bags).
        fps: nominal frame rate (Hz): the stream's average rate, a bag's median stamp difference, a folder's ``fps``.
        size: ``(H, W)`` of the first frame (known once :func:`open_source` returns).
        dropped: frames skipped so far because the consumer was late (pacing, or a live source's newest-frame slot).
        stalled: the iteration ended because no frame arrived within ``stall_timeout_s``.
        error: why the stream ended early (a decoding failure, a truncated file), one line; ``None`` otherwise.
    """

    def __init__(self, produce: Callable[[], Iterator], *, kind: str, name: str, realtime: bool = False,
                 live: bool = False, stall_timeout_s: float = 5.0, read_ahead: int = READ_AHEAD):
        if not stall_timeout_s > 0:
            raise UsageError(f"stall timeout must be > 0 s, got {stall_timeout_s}")
        if int(read_ahead) < 0:
            raise UsageError(f"read_ahead must be >= 0 frames, got {read_ahead}")
        self.kind, self.name = kind, name
        self.realtime = bool(realtime) and not live
        self.stall_timeout_s = float(stall_timeout_s)
        self._stalled = False
        self._closed = False
        self._r = _Reader(produce, name=name, realtime=self.realtime, live=live, stall_timeout_s=stall_timeout_s,
                          read_ahead=read_ahead)
        self._r.start()

    @classmethod
    def from_iterable(cls, frames: Iterable, *, fps: float = DEFAULT_FOLDER_FPS, kind: str = "file",
                      name: str = "<frames>", realtime: bool = False, live: bool = False,
                      stall_timeout_s: float = 5.0, read_ahead: int = READ_AHEAD) -> FrameSource:
        """A source over ready-made frames (tests, in-memory clips, other decoders).

        Args:
            frames: uint8 RGB ``(H, W, 3)`` arrays (time ``index / fps``) or ``(time_s, image)`` pairs. The
                iterable is consumed by the reader thread; one that blocks is a stalled stream.
            live: behave like a device or URL (newest-frame slot, no pacing).
        """
        if not fps > 0:
            raise UsageError(f"fps must be > 0, got {fps}")

        def produce():
            yield _Opened(float(fps))
            for i, item in enumerate(frames):
                t, image = item if isinstance(item, tuple) else (i / fps, item)
                image = np.asarray(image)
                if image.dtype != np.uint8 or image.ndim != 3 or image.shape[2] != 3:
                    raise UsageError(f"{name}: frame {i} must be uint8 (H, W, 3), got {image.dtype} {image.shape}")
                yield float(t), np.ascontiguousarray(image)

        return cls(produce, kind=kind, name=name, realtime=realtime, live=live, stall_timeout_s=stall_timeout_s,
                   read_ahead=read_ahead)

    @property
    def fps(self) -> float:
        return float(self._r.fps or DEFAULT_FOLDER_FPS)

    @property
    def size(self) -> tuple[int, int] | None:
        return self._r.size

    @property
    def dropped(self) -> int:
        return self._r.dropped

    @property
    def stalled(self) -> bool:
        return self._stalled or self._r.stalled

    @property
    def error(self) -> str | None:
        return self._r.error

    def __iter__(self) -> FrameSource:
        return self

    def prefetch(self) -> None:
        """Let a source read on demand (``read_ahead=0``) decode its next frame now, while the consumer works on
        one whose time does not matter (the live loop, before a frame no prediction is due at); nothing for other
        sources."""
        if not self._closed:
            self._r.ask()

    def __next__(self) -> Frame:
        if self._closed:
            raise StopIteration
        r = self._r
        r.go.set()
        r.ask()
        while True:
            item = r.channel.get(_POLL_S)
            if item is _EMPTY:
                r.ask()  # (on demand: asked again, should the first request have crossed the reader's last hand-over)
                if r.stalled_now():
                    self._stalled = True
                    self._finish(wait=False)
                    raise StopIteration
                if r.thread.is_alive():
                    continue
                item = r.channel.get(0)  # the reader is gone: what it left, else nothing follows
                if item is _EMPTY:
                    self._finish()
                    raise StopIteration
            if item is _END:
                self._finish()
                raise StopIteration
            if isinstance(item, BaseException):
                self._finish()
                raise item
            return item

    def _finish(self, wait: bool = True) -> None:
        self._closed = True
        self._r.stop(wait=wait)

    def close(self) -> None:
        """Stop the reader thread and release the source (waits up to 2 s for the thread, unless it is stuck
        in a stalled read, which ends by itself)."""
        if not self._closed:
            self._finish()

    def __enter__(self) -> FrameSource:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __del__(self):
        r = getattr(self, "_r", None)
        if r is not None:
            r.stop(wait=False)

    def __repr__(self) -> str:
        return f"FrameSource({self.kind} {self.name!r}, {self.fps:g} fps, size={self.size})"


# ---------------------------------------------------------------------------------------------------------------------
# opening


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
            those the consumer is too late for (see the module's docstring). Devices and URLs are live already.
        fps: the frame rate of a folder of images (default :data:`DEFAULT_FOLDER_FPS`), or the rate to ask a
            device for. Other sources take theirs from their timestamps.
        stall_timeout_s: seconds without a frame after which the stream counts as stalled and ends (and the
            connect / read timeout of network streams and devices).
        read_ahead: frames a file, folder or bag read as fast as the consumer goes decodes ahead of it (0: one
            when asked for; see the module's docstring).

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
        images = _folder_images(target)
        return FrameSource(lambda: _folder_frames(images, fps or DEFAULT_FOLDER_FPS), **kw)
    if kind == "rosbag":
        _require_rosbags()
        return FrameSource(lambda: _bag_frames(target, topic, source), **kw)
    if kind == "file":
        from ..io.video import _open

        container = _open(target)  # the library's own one-line errors: missing, empty, not a video, no video stream
    elif kind == "device":
        container = _open_device(source, fps, stall_timeout_s)
    else:
        container = _open_url(source, stall_timeout_s)
    return FrameSource(lambda: _av_frames(container, live=live, frame_threads=read_ahead > 0), **kw)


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


# -- PyAV: files, devices, URLs


def _av_reason(e: BaseException) -> str:
    msg = getattr(e, "strerror", None) or str(e) or type(e).__name__
    return msg.splitlines()[0][:200]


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


def _with_video(container, name: str):
    if not container.streams.video:
        container.close()
        raise VideoError(f"{name}: has no video stream")
    return container


def _av_frames(container, *, live: bool, frame_threads: bool = True) -> Iterator:
    """Producer: decode a PyAV container's first video stream to ``(time_s, uint8 RGB)``.

    A file ends at its first demuxing or decoding failure (like :func:`endomotion.io.video.iter_frames`), and is
    reported truncated where it ends short of what its container promises; a live stream skips undecodable packets
    (up to :data:`_LIVE_BAD_PACKETS` in a row). A read timeout is a stall. ``frame_threads``: FFmpeg may decode
    a file's next frames in its threads while the consumer works (False: slice threads only, a frame is decoded
    when it is asked for).
    """
    import av

    from ..io.video import DecodeStatus

    try:
        stream = container.streams.video[0]
        # frame threads would delay a live frame by several, and decode ahead of a consumer that asks for one
        stream.thread_type = "AUTO" if frame_threads and not live else "SLICE"
        rate = stream.average_rate or stream.guessed_rate
        fps = float(rate) if rate else 25.0
        st = DecodeStatus()
        if not live:
            st._expect(container, stream)
        tb = float(stream.time_base) if stream.time_base else None
        start = stream.start_time * tb if (not live and tb and stream.start_time is not None) else None
        yield _Opened(fps)
        i, bad, ended = 0, 0, False
        packets = container.demux(stream)
        while not ended:
            try:
                packet = next(packets)
            except StopIteration:
                break
            except av.ExitError:
                raise _Stalled() from None
            except (av.FFmpegError, OSError) as e:
                if live:
                    raise _Ended(f"reading failed after {i} frames: {_av_reason(e)}") from None
                st.error, ended = f"reading failed at frame {i}: {_av_reason(e)}", True
                packet = None
            try:
                frames = packet.decode() if packet is not None else _drain(stream)
            except av.ExitError:
                raise _Stalled() from None
            except (av.FFmpegError, OSError) as e:
                if not live:  # a file ends at its first damaged packet, with the frames the decoder still holds
                    st.error, ended = f"decoding failed at frame {i}: {_av_reason(e)}", True
                    frames = _drain(stream)
                else:
                    bad += 1
                    if bad > _LIVE_BAD_PACKETS:
                        raise _Ended(f"{bad} undecodable packets in a row after {i} frames: {_av_reason(e)}") \
                            from None
                    continue
            bad = 0
            for frame in frames:
                st._count(frame)
                image = frame.to_ndarray(format="rgb24")
                if frame.pts is None or tb is None:
                    t = i / fps
                else:
                    if start is None:
                        start = frame.pts * tb
                    t = frame.pts * tb - start
                yield t, image
                i += 1
        if not live and st.truncated:
            raise _Ended(f"truncated or damaged ({st.describe()})")
    finally:
        container.close()


def _drain(stream) -> list:
    """The frames a decoder still holds (it is flushed); none if flushing fails too."""
    import av

    try:
        return stream.codec_context.decode(None)
    except (av.FFmpegError, OSError):
        return []


# -- folders of images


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
        bgr = cv2.imread(str(p), cv2.IMREAD_COLOR)
        if bgr is None:
            raise _Ended(f"{p.name}: not a readable image (frame {i})")
        yield i / fps, cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)


# -- ROS bags


def _require_rosbags() -> None:
    try:
        import rosbags.highlevel  # noqa: F401
    except ImportError:
        raise EndomotionError("reading ROS bags needs the rosbags package: pip install endomotion[ros]") from None


def _stamp_ns(msg) -> int:
    s = msg.header.stamp
    return int(s.sec) * 1_000_000_000 + int(s.nanosec)


def _pick_topic(reader, topic: str | None, name: str) -> str:
    types = {t: info.msgtype for t, info in reader.topics.items()}
    images = sorted(t for t, ty in types.items() if ty in ROS_IMAGE_TYPES)
    listed = ", ".join(images)
    if topic is not None:
        if topic not in types:
            raise VideoError(f"{name}: no topic {topic}" + (f" (image topics: {listed})" if images else
                                                            " and no image topics"))
        if types[topic] not in ROS_IMAGE_TYPES:
            raise VideoError(f"{name}: topic {topic} is {types[topic]}, not an image" +
                             (f" (image topics: {listed})" if images else ""))
        return topic
    if not images:
        others = ", ".join(f"{t} ({ty})" for t, ty in sorted(types.items()))
        raise VideoError(f"{name}: no image topics (sensor_msgs/msg/Image or CompressedImage); topics: "
                         f"{others or 'none'}"[:400])
    if len(images) > 1:
        raise UsageError(f"{name}: {len(images)} image topics ({listed}); choose one with --topic")
    return images[0]


def _bag_frames(path: Path, topic: str | None, name: str) -> Iterator:
    """Producer: a bag's image topic as ``(time_s, uint8 RGB)``; time from the header stamps (the record times
    where the headers carry none), relative to the first message."""
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS1_NOETIC if path.suffix.lower() == ".bag" else Stores.ROS2_HUMBLE)
    try:
        reader = AnyReader([path], default_typestore=store)
        reader.open()
    except Exception as e:  # noqa: BLE001 -- a foreign file's reader: any failure is "not a readable bag"
        raise VideoError(f"{name}: not a readable ROS bag ({first_line(e, 200)})") from None
    try:
        topic = _pick_topic(reader, topic, name)
        conns = [c for c in reader.connections if c.topic == topic]
        where = f"{name} {topic}"
        head: list[tuple[int, int]] = []  # (header stamp, record time) of the first messages: the rate
        try:
            for conn, ts, raw in reader.messages(connections=conns):
                head.append((_stamp_ns(reader.deserialize(raw, conn.msgtype)), ts))
                if len(head) >= _BAG_RATE_SAMPLE:
                    break
        except Exception as e:  # noqa: BLE001 -- a foreign file's reader
            raise VideoError(f"{where}: unreadable messages ({first_line(e, 200)})") from None
        if not head:
            raise VideoError(f"{where}: no messages")
        use_header = any(h != 0 for h, _ in head)
        stamps = np.array([h if use_header else r for h, r in head], dtype=np.int64)
        steps = np.diff(stamps)
        steps = steps[steps > 0]
        yield _Opened(1e9 / float(np.median(steps)) if len(steps) else 25.0)
        first = None
        i = 0
        messages = reader.messages(connections=conns)
        while True:
            try:
                item = next(messages, None)
                if item is None:
                    break
                conn, ts, raw = item
                msg = reader.deserialize(raw, conn.msgtype)
            except Exception as e:  # noqa: BLE001 -- a foreign file's reader: a failure mid-way ends the stream
                raise _Ended(f"{topic}: reading failed at message {i}: {first_line(e, 200)}") from None
            ns = _stamp_ns(msg) if use_header else int(ts)
            if first is None:
                first = ns
            yield (ns - first) / 1e9, ros_image_to_rgb(msg, conn.msgtype, where)
            i += 1
    finally:
        reader.close()


_BAYER = {"bayer_rggb8": "COLOR_BayerBG2RGB", "bayer_bggr8": "COLOR_BayerRG2RGB",
          "bayer_gbrg8": "COLOR_BayerGR2RGB", "bayer_grbg8": "COLOR_BayerGB2RGB"}  # cv_bridge's mapping


def ros_image_to_rgb(msg, msgtype: str, where: str = "image") -> np.ndarray:
    """A deserialized ``sensor_msgs/msg/Image`` or ``CompressedImage`` as uint8 RGB ``(H, W, 3)``.

    Raw encodings: rgb8, bgr8, rgba8, bgra8, mono8 (and 8UC1), 8UC3 (as bgr8, OpenCV's order), mono16 / 16UC1
    (upper 8 bits), bayer_{rggb,bggr,gbrg,grbg}8, yuv422 (UYVY) and yuv422_yuy2 (YUYV); rows may be padded
    (``step``). Compressed: whatever ``cv2.imdecode`` reads (jpeg, png); not compressedDepth.

    Raises:
        VideoError: an unsupported encoding, or data that does not fit the image's size.
    """
    import cv2

    if msgtype.endswith("CompressedImage"):
        fmt = str(msg.format)
        if "compresseddepth" in fmt.lower():
            raise VideoError(f"{where}: unsupported image encoding (CompressedImage '{fmt}'; jpeg and png are read)")
        bgr = cv2.imdecode(np.asarray(msg.data, dtype=np.uint8), cv2.IMREAD_COLOR)
        if bgr is None:
            raise VideoError(f"{where}: cannot decode a CompressedImage of format '{fmt}' (jpeg and png are read)")
        return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)
    enc = str(msg.encoding).lower()
    if enc not in _RAW_ENCODINGS:
        raise VideoError(f"{where}: unsupported image encoding '{msg.encoding}' (supported: "
                         f"{', '.join(ROS_IMAGE_ENCODINGS)})")
    h, w, step = int(msg.height), int(msg.width), int(msg.step)
    channels = {"rgb8": 3, "bgr8": 3, "8uc3": 3, "rgba8": 4, "bgra8": 4, "yuv422": 2, "uyvy": 2,
                "yuv422_yuy2": 2, "yuyv": 2}.get(enc, 1)
    depth = 2 if enc in ("mono16", "16uc1") else 1
    row = w * channels * depth
    data = np.asarray(msg.data, dtype=np.uint8).reshape(-1)
    step = step or row
    if h <= 0 or w <= 0 or step < row or data.size < step * (h - 1) + row:
        raise VideoError(f"{where}: {data.size} bytes do not hold a {w}x{h} {enc} image (step {step})")
    if data.size < step * h:
        data = np.concatenate([data, np.zeros(step * h - data.size, np.uint8)])
    rows = data[: step * h].reshape(h, step)[:, :row]
    if depth == 2:
        px = rows.copy().view(">u2" if msg.is_bigendian else "<u2").reshape(h, w)
        return np.repeat((px >> 8).astype(np.uint8)[..., None], 3, axis=2)
    img = np.ascontiguousarray(rows.reshape(h, w, channels))
    if enc == "rgb8":
        return img
    if enc in ("bgr8", "8uc3"):
        return np.ascontiguousarray(img[..., ::-1])
    if enc == "rgba8":
        return np.ascontiguousarray(img[..., :3])
    if enc == "bgra8":
        return np.ascontiguousarray(img[..., 2::-1])
    if enc in ("mono8", "8uc1"):
        return np.repeat(img, 3, axis=2)
    if enc in _BAYER:
        return cv2.cvtColor(img[..., 0], getattr(cv2, _BAYER[enc]))
    code = cv2.COLOR_YUV2RGB_UYVY if enc in ("yuv422", "uyvy") else cv2.COLOR_YUV2RGB_YUY2
    return cv2.cvtColor(img, code)
