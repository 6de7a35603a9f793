"""What every live source shares: the :class:`Frame` it yields, the reader thread that produces frames and hands
them to the consumer (on demand, read ahead, or paced into a one-frame slot: the package's docstring), the public
iterator :class:`FrameSource` and :func:`open_source`, which picks the kind of source from its input.

A kind of source (``file``, ``device``, ``stream``, ``folder``, ``bag``) is a *producer*: a generator that yields
:class:`_Opened` once it is open, then ``(time_s, uint8 RGB, arrived_at)`` per frame (``arrived_at``:
``time.perf_counter()`` when the encoded frame was received, before decoding it), and raises :class:`_Ended` or
:class:`_Stalled` for a stream that ends early or times out. :class:`FrameSource` runs it in its reader thread,
which stamps the frame ``decoded_at`` once the producer hands it over.
"""

from __future__ import annotations

import threading
import time
from collections import deque
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass

import numpy as np

from ...errors import EndomotionError, UsageError, VideoError, first_line

__all__ = ["Frame", "FrameSource", "IMAGE_SUFFIXES", "URL_SCHEMES", "READ_AHEAD",
           "DEFAULT_FOLDER_FPS"]

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff")
URL_SCHEMES = ("rtsp", "rtsps", "rtmp", "rtmps", "http", "https", "udp", "tcp", "srt", "rtp", "mms", "mmsh", "mmst")
READ_AHEAD = 0            # frames a non-paced local source decodes ahead of the consumer (0: on demand)
DEFAULT_FOLDER_FPS = 25.0
_POLL_S = 0.1             # how often waits look at the stop flag and the stall clock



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
        decoded_at: ``time.perf_counter()`` right after the frame was decoded (and converted to RGB); for a paced
            (``realtime``) source, the moment it was released (its due time, or later), as a camera frame would
            arrive.
        arrived_at: ``time.perf_counter()`` when the encoded frame was received, before its decoding: the demuxing
            of the packet whose decoding released it (a video file, a device, a stream), the reading of a bag
            message's bytes, the start of reading a folder's image, the moment an in-memory frame was taken from
            its iterable. In a source read as fast as the consumer goes (not paced, not live), a frame that one
            decoding released with an earlier one (a decoder's flush at the end of a file) arrives when the reader
            goes on to it. A paced source's frame arrives at its due time (it was decoded ahead of it), or when it
            was received if that is later. ``decoded_at - arrived_at``: the decoding's share of its time since.
    """

    index: int
    time: float
    image: np.ndarray
    decoded_at: float
    arrived_at: float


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
        paced = self.realtime or self.live
        try:
            while not self.stop_event.is_set():
                if self.on_demand and self.size is not None and not self._await_demand():
                    return  # (the first frame is decoded at once: opening)
                self.pulling_since = pulled = time.perf_counter()
                try:
                    item = next(it)
                except StopIteration:
                    break
                finally:
                    self.pulling_since = None
                if isinstance(item, _Opened):
                    self.fps, self.opened = float(item.fps), True
                    continue
                t, image, arrived = item
                decoded_at = time.perf_counter()
                if not paced:  # read when the reader goes on to it (a decoder's flush releases several at once)
                    arrived = max(arrived, pulled)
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
                    arrived = max(arrived, due)  # a simulated camera's frame: received at its due time
                    decoded_at = max(decoded_at, time.perf_counter())
                if self.on_demand:  # before the hand-over: a consumer that asks once it is queued must be heard
                    self._delivered()
                self.dropped += self.channel.put(Frame(index, float(t), image, decoded_at, arrived), self.mode)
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
    """An iterator of :class:`Frame` from one source; see :func:`open_source` and the package's docstring.

    Attributes:
        kind: ``"file"``, ``"device"``, ``"url"``, ``"folder"`` or ``"rosbag"``.
        name: the source as given (a path or URL), for messages.
        realtime: frames are paced on the wall clock (files, folders, bags).
        live: a live source (a device, a URL; :meth:`from_iterable` with ``live``): a newest-frame slot, never paced.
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
        self.live = bool(live)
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
                arrived = time.perf_counter()
                t, image = item if isinstance(item, tuple) else (i / fps, item)
                image = np.asarray(image)
                if image.dtype != np.uint8 or image.ndim != 3 or image.shape[2] != 3:
                    raise UsageError(f"{name}: frame {i} must be uint8 (H, W, 3), got {image.dtype} {image.shape}")
                yield float(t), np.ascontiguousarray(image), arrived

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
