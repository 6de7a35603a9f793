"""Tiny ROS 1 and ROS 2 image bags written with rosbags, for the live source tests."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

EPOCH_NS = 1_700_000_000_123_000_000  # header stamps start here (ROS stamps are since the epoch)


def _store(ros1: bool):
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.ROS2_HUMBLE)


def image_msg(store, ns: int, rgb: np.ndarray, encoding: str = "rgb8", *, pad: int = 0, ros1: bool = False):
    """A ``sensor_msgs/msg/Image`` of uint8 RGB ``rgb`` in ``encoding`` (rgb8, bgr8, mono8, or any raw encoding
    name with ``rgb`` taken as its bytes), rows padded by ``pad`` bytes."""
    t = store.types
    h, w = rgb.shape[:2]
    px = {"rgb8": rgb, "bgr8": rgb[..., ::-1], "mono8": rgb[..., :1]}.get(encoding, rgb)
    rows = np.ascontiguousarray(px).reshape(h, -1)
    rows = np.concatenate([rows, np.zeros((h, pad), np.uint8)], axis=1)
    stamp = t["builtin_interfaces/msg/Time"](sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)
    header = t["std_msgs/msg/Header"](**({"seq": 0} if ros1 else {}), stamp=stamp, frame_id="cam")
    return t["sensor_msgs/msg/Image"](header=header, height=h, width=w, encoding=encoding, is_bigendian=0,
                                      step=rows.shape[1], data=rows.reshape(-1))


def compressed_msg(store, ns: int, rgb: np.ndarray, fmt: str = "jpeg", ros1: bool = False):
    t = store.types
    ok, buf = cv2.imencode(".jpg" if fmt == "jpeg" else ".png", cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
    assert ok
    stamp = t["builtin_interfaces/msg/Time"](sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)
    header = t["std_msgs/msg/Header"](**({"seq": 0} if ros1 else {}), stamp=stamp, frame_id="cam")
    return t["sensor_msgs/msg/CompressedImage"](header=header, format=fmt, data=buf.reshape(-1))


def write_bag2(path: str | Path, topics: dict[str, list], *, storage: str = "sqlite3") -> Path:
    """A ROS 2 bag with ``{topic: [message, ...]}``, each message recorded at its header stamp."""
    from rosbags.rosbag2 import StoragePlugin, Writer

    store = _store(False)
    plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3
    with Writer(Path(path), version=8, storage_plugin=plugin) as w:
        for topic, msgs in topics.items():
            conn = w.add_connection(topic, msgs[0].__msgtype__, typestore=store)
            for m in msgs:
                ns = m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec if hasattr(m, "header") else 0
                w.write(conn, ns, store.serialize_cdr(m, m.__msgtype__))
    return Path(path)


def write_bag1(path: str | Path, topics: dict[str, list]) -> Path:
    """A ROS 1 ``.bag`` with ``{topic: [message, ...]}``."""
    from rosbags.rosbag1 import Writer

    store = _store(True)
    with Writer(Path(path)) as w:
        for topic, msgs in topics.items():
            conn = w.add_connection(topic, msgs[0].__msgtype__, typestore=store)
            for m in msgs:
                ns = m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec
                w.write(conn, ns, store.serialize_ros1(m, m.__msgtype__))
    return Path(path)


def store(ros1: bool = False):
    return _store(ros1)
