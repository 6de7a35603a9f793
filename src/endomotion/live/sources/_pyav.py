"""What the PyAV sources (a video file, a V4L2 device, a network stream) share: the producer that demuxes and
decodes a container's first video stream, and PyAV's error messages."""

from __future__ import annotations

from collections.abc import Iterator
from time import perf_counter

from ...errors import VideoError
from .base import _Ended, _Opened, _Stalled

_LIVE_BAD_PACKETS = 50    # consecutive undecodable packets a live stream skips before it counts as broken


def _av_reason(e: BaseException) -> str:
    msg = getattr(e, "strerror", None) or str(e) or type(e).__name__
    return msg.splitlines()[0][:200]


def _with_video(container, name: str):
    if not container.streams.video:
        container.close()
        raise VideoError(f"{name}: has no video stream")
    return container


def _av_frames(container, *, live: bool, frame_threads: bool = True) -> Iterator:
    """Producer: decode a PyAV container's first video stream to ``(time_s, uint8 RGB, arrived_at)``.

    ``arrived_at`` is ``perf_counter()`` when the packet whose decoding released the frame was demuxed (received,
    for a device or a stream), before it was decoded; frames that one decoding releases together (the decoder's
    flush at the end of a file) share it.

    A file ends at its first demuxing or decoding failure (like :func:`endomotion.io.video.iter_frames`), and is
    reported truncated where it ends short of what its container promises; a live stream skips undecodable packets
    (up to :data:`_LIVE_BAD_PACKETS` in a row). A read timeout is a stall. ``frame_threads``: FFmpeg may decode
    a file's next frames in its threads while the consumer works (False: slice threads only, a frame is decoded
    when it is asked for).
    """
    import av

    from ...io.video import DecodeStatus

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
                arrived = perf_counter()
            except StopIteration:
                break
            except av.ExitError:
                raise _Stalled() from None
            except (av.FFmpegError, OSError) as e:
                if live:
                    raise _Ended(f"reading failed after {i} frames: {_av_reason(e)}") from None
                st.error, ended = f"reading failed at frame {i}: {_av_reason(e)}", True
                packet, arrived = None, perf_counter()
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
                yield t, image, arrived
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
