"""A ROS bag: ROS 1 ``.bag``, or a ROS 2 bag folder (``metadata.yaml`` beside its ``.mcap`` / ``.db3``), read with
``rosbags`` (the ``ros`` extra, no ROS installation): one ``sensor_msgs/msg/Image`` (:data:`ROS_IMAGE_ENCODINGS`)
or ``CompressedImage`` (jpeg, png) topic, frame times from the header stamps relative to the first message's (the
record times where the headers carry none)."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path
from time import perf_counter

import numpy as np

from ...errors import EndomotionError, UsageError, VideoError, first_line
from .base import FrameSource, _Ended, _Opened

__all__ = ["open_bag", "ros_image_to_rgb", "ROS_IMAGE_ENCODINGS", "ROS_IMAGE_TYPES"]

ROS_IMAGE_TYPES = ("sensor_msgs/msg/Image", "sensor_msgs/msg/CompressedImage")
_BAG_RATE_SAMPLE = 50     # messages whose stamps give a bag's nominal rate (median difference)
_RAW_ENCODINGS = ("rgb8", "bgr8", "rgba8", "bgra8", "mono8", "8uc1", "8uc3", "mono16", "16uc1", "bayer_rggb8",
                  "bayer_bggr8", "bayer_gbrg8", "bayer_grbg8", "yuv422", "uyvy", "yuv422_yuy2", "yuyv")
ROS_IMAGE_ENCODINGS = _RAW_ENCODINGS + ("CompressedImage: jpeg", "CompressedImage: png")


def open_bag(path: Path, topic: str | None = None, *, name: str | None = None, **kw) -> FrameSource:
    """A :class:`FrameSource` of a bag's image ``topic`` (None: its only one); ``name`` (the source as given) for
    messages (``kw``: the source's options, :func:`~.open.open_source`'s).

    Raises:
        EndomotionError: rosbags is not installed.
        VideoError: not a readable bag, no such topic, no image topics, no messages, an unsupported encoding.
        UsageError: several image topics and no ``topic``.
    """
    _require_rosbags()
    name = str(path) if name is None else name
    return FrameSource(lambda: _bag_frames(path, topic, name), name=name, **kw)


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
    """Producer: a bag's image topic as ``(time_s, uint8 RGB, arrived_at)``; ``arrived_at`` once a message's bytes
    are read, before they are deserialized and converted; time from the header stamps (the record times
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
                arrived = perf_counter()  # the message's bytes are read: deserializing them is its decoding
                msg = reader.deserialize(raw, conn.msgtype)
            except Exception as e:  # noqa: BLE001 -- a foreign file's reader: a failure mid-way ends the stream
                raise _Ended(f"{topic}: reading failed at message {i}: {first_line(e, 200)}") from None
            ns = _stamp_ns(msg) if use_header else int(ts)
            if first is None:
                first = ns
            yield (ns - first) / 1e9, ros_image_to_rgb(msg, conn.msgtype, where), arrived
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
