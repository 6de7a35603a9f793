"""ROS 2 bag output of live predictions (no ROS installation needed: `rosbags`, the ``ros`` extra).

Each :meth:`RosBagWriter.write` adds two messages at the same time stamp:

- ``geometry_msgs/msg/TwistStamped`` on ``twist_topic``: the camera twist (linear ``v``, angular ``w``), header
  stamp = the frame's time, ``frame_id`` = the camera frame;
- ``std_msgs/msg/Float32MultiArray`` on ``duv_topic``: the four corner displacements ``duv`` (4, 2) in pixels,
  row-major, with layout dimensions ``[corner: 4, xy: 2]``.

The bag is written into a hidden temporary folder beside the target and renamed into place by
:meth:`RosBagWriter.close`: a crash never leaves a half-written bag under the final name.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import tempfile
from pathlib import Path

import numpy as np

from ..errors import EndomotionError, UsageError, first_line

__all__ = ["RosBagWriter", "read_twists", "read_duvs", "TWIST_TOPIC", "DUV_TOPIC"]

TWIST_TOPIC = "/endomotion/twist"
DUV_TOPIC = "/endomotion/duv"
_STORAGES = ("sqlite3", "mcap")


def _rosbags():
    try:
        from rosbags.rosbag2 import StoragePlugin, Writer
        from rosbags.typesys import Stores, get_typestore
    except ImportError:
        raise EndomotionError("writing ROS bags needs the rosbags package: pip install endomotion[ros]") from None
    return Writer, StoragePlugin, get_typestore(Stores.ROS2_HUMBLE)


def _ns(time_s: float) -> int:
    return int(round(float(time_s) * 1e9))


class RosBagWriter:
    """Write camera twists and corner displacements to a ROS 2 bag (a folder with ``metadata.yaml``).

    Args:
        path: the bag folder to create. An existing path is refused unless ``overwrite`` (then an earlier bag or a
            file there is replaced at :meth:`close`; a folder that is not a ROS 2 bag is always refused).
        twist_topic, duv_topic: topic names.
        frame_id: the header's frame id of the twists.
        storage: ``"sqlite3"`` (``.db3``, every ROS 2 distribution reads it) or ``"mcap"``.

    Raises:
        UsageError: the path exists (without ``overwrite``), is a folder that is not a bag, or the storage is
            unknown.
        EndomotionError: rosbags is not installed.

    Example:
        >>> with RosBagWriter("out_bag") as bag:   # doctest: +SKIP
        ...     bag.write(0.04, v, w, duv)
    """

    def __init__(self, path: str | os.PathLike, *, twist_topic: str = TWIST_TOPIC, duv_topic: str = DUV_TOPIC,
                 frame_id: str = "camera", overwrite: bool = False, storage: str = "sqlite3"):
        self.path = Path(path)
        if storage not in _STORAGES:
            raise UsageError(f"unknown bag storage '{storage}' (one of {', '.join(_STORAGES)})")
        if twist_topic == duv_topic:
            raise UsageError(f"the twist and duv topics must differ (both {twist_topic})")
        if self.path.exists() or self.path.is_symlink():
            if not overwrite:
                raise UsageError(f"{self.path}: already exists; use --overwrite or another path")
            if self.path.is_dir() and not (self.path / "metadata.yaml").is_file():
                raise UsageError(f"{self.path}: a folder that is not a ROS 2 bag (no metadata.yaml); not replacing it")
        Writer, StoragePlugin, self._store = _rosbags()
        self.twist_topic, self.duv_topic, self.frame_id = twist_topic, duv_topic, frame_id
        self.written = 0
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._tmpdir = Path(tempfile.mkdtemp(prefix=f".{self.path.name}.", suffix=".tmp", dir=self.path.parent))
        self._closed = False
        try:
            plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3
            # version 8: readable by rosbags and the ROS 2 tools of Iron and later; Humble reads its messages too
            self._writer = Writer(self._tmpdir / self.path.name, version=8, storage_plugin=plugin)
            self._writer.open()
            self._twist = self._writer.add_connection(twist_topic, "geometry_msgs/msg/TwistStamped",
                                                      typestore=self._store)
            self._duv = self._writer.add_connection(duv_topic, "std_msgs/msg/Float32MultiArray",
                                                    typestore=self._store)
        except BaseException:
            shutil.rmtree(self._tmpdir, ignore_errors=True)
            raise
        t = self._store.types
        self._Header, self._Time = t["std_msgs/msg/Header"], t["builtin_interfaces/msg/Time"]
        self._TwistStamped, self._Twist, self._Vector3 = (t["geometry_msgs/msg/TwistStamped"],
                                                          t["geometry_msgs/msg/Twist"], t["geometry_msgs/msg/Vector3"])
        self._Array, self._Layout, self._Dim = (t["std_msgs/msg/Float32MultiArray"], t["std_msgs/msg/MultiArrayLayout"],
                                                t["std_msgs/msg/MultiArrayDimension"])

    def write(self, time_s: float, twist_v, twist_w, duv) -> None:
        """Add one prediction.

        Args:
            time_s: its time (s): the header stamp of the twist and the record time of both messages. ROS stamps
                are usually since the epoch; stream times (from 0) are kept as they are.
            twist_v: ``(3,)`` linear velocity of the camera, in its own frame (the caller's units).
            twist_w: ``(3,)`` angular velocity (rad/s), in the camera frame.
            duv: ``(4, 2)`` corner displacements in pixels, corners in the library's order.
        """
        if self._closed:
            raise UsageError(f"{self.path}: the bag is closed")
        v = np.asarray(twist_v, dtype=np.float64).reshape(-1)
        w = np.asarray(twist_w, dtype=np.float64).reshape(-1)
        d = np.asarray(duv, dtype=np.float32)
        if v.shape != (3,) or w.shape != (3,) or d.shape != (4, 2):
            raise ValueError(f"twist_v, twist_w, duv must be (3,), (3,), (4, 2); got {v.shape}, {w.shape}, {d.shape}")
        ns = _ns(time_s)
        if ns < 0:
            raise ValueError(f"time must be >= 0 s, got {time_s}")
        sec, nanosec = divmod(ns, 1_000_000_000)
        header = self._Header(stamp=self._Time(sec=sec, nanosec=nanosec), frame_id=self.frame_id)
        twist = self._TwistStamped(header=header, twist=self._Twist(linear=self._Vector3(*map(float, v)),
                                                                    angular=self._Vector3(*map(float, w))))
        dims = [self._Dim(label="corner", size=4, stride=8), self._Dim(label="xy", size=2, stride=2)]
        layout = self._Layout(dim=dims, data_offset=0)
        array = self._Array(layout=layout, data=np.ascontiguousarray(d.reshape(-1)))
        self._writer.write(self._twist, ns, self._store.serialize_cdr(twist, "geometry_msgs/msg/TwistStamped"))
        self._writer.write(self._duv, ns, self._store.serialize_cdr(array, "std_msgs/msg/Float32MultiArray"))
        self.written += 1

    def close(self) -> None:
        """Finish the bag and move it to its path (replacing an earlier one when ``overwrite``)."""
        if self._closed:
            return
        self._closed = True
        try:
            self._writer.close()
            tmp_bag = self._tmpdir / self.path.name
            if self.path.exists() or self.path.is_symlink():
                old = self._tmpdir / (self.path.name + ".old")
                os.replace(self.path, old)  # the old bag leaves with the temporary folder
            os.replace(tmp_bag, self.path)
        finally:
            shutil.rmtree(self._tmpdir, ignore_errors=True)

    def abort(self) -> None:
        """Drop the bag: nothing is written to its path."""
        if self._closed:
            return
        self._closed = True
        with contextlib.suppress(Exception):
            self._writer.abort()
        shutil.rmtree(self._tmpdir, ignore_errors=True)

    def __enter__(self) -> RosBagWriter:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is None:
            self.close()
        else:
            self.abort()


def _messages(path: str | os.PathLike, topic: str) -> list:
    """``[(record time ns, message), ...]`` of one topic."""
    from rosbags.highlevel import AnyReader, AnyReaderError

    try:
        with AnyReader([Path(path)]) as reader:
            conns = [c for c in reader.connections if c.topic == topic]
            return [(ts, reader.deserialize(raw, conn.msgtype)) for conn, ts, raw in reader.messages(connections=conns)]
    except (OSError, AnyReaderError) as e:
        raise EndomotionError(f"{path}: cannot read the bag ({first_line(e)})") from None


def read_twists(path: str | os.PathLike, topic: str = TWIST_TOPIC) -> list[tuple[float, np.ndarray, np.ndarray]]:
    """The twists of a bag: ``[(t, v (3,), w (3,)), ...]``, ``t`` from the header stamps (s)."""
    _rosbags()
    out = []
    for _, m in _messages(path, topic):
        s, l, a = m.header.stamp, m.twist.linear, m.twist.angular
        out.append((s.sec + s.nanosec * 1e-9, np.array([l.x, l.y, l.z]), np.array([a.x, a.y, a.z])))
    return out


def read_duvs(path: str | os.PathLike, topic: str = DUV_TOPIC) -> list[tuple[float, np.ndarray]]:
    """The corner displacements of a bag: ``[(t, duv (4, 2) float32), ...]``, ``t`` the record times (s)."""
    _rosbags()
    return [(ts * 1e-9, np.asarray(m.data, dtype=np.float32).reshape(4, 2)) for ts, m in _messages(path, topic)]
