"""ROS 2 bag output: round trip, the layout of the duv array, refusing and replacing paths, no half bags."""

from __future__ import annotations

import numpy as np
import pytest

from endomotion.errors import UsageError, VideoError
from endomotion.live.rosbag import RosBagWriter, read_duvs, read_twists
from endomotion.live.sources import open_source

pytest.importorskip("rosbags")


def _predictions(n=3, seed=0):
    rng = np.random.default_rng(seed)
    return [(1.0 + 0.04 * i, rng.normal(size=3), rng.normal(size=3), rng.normal(scale=20, size=(4, 2)))
            for i in range(n)]


@pytest.mark.parametrize("storage", ["sqlite3", "mcap"])
def test_round_trip(tmp_path, storage):
    preds = _predictions()
    with RosBagWriter(tmp_path / "out", frame_id="laparoscope", storage=storage) as bag:
        for p in preds:
            bag.write(*p)
    assert bag.written == 3 and (tmp_path / "out" / "metadata.yaml").is_file()
    assert [p.name for p in tmp_path.iterdir()] == ["out"]  # the temporary folder is gone
    twists, duvs = read_twists(tmp_path / "out"), read_duvs(tmp_path / "out")
    assert len(twists) == len(duvs) == 3
    for (t, v, w, d), (tt, vv, ww), (td, dd) in zip(preds, twists, duvs):
        assert tt == pytest.approx(t, abs=1e-9) and td == pytest.approx(t, abs=1e-9)
        np.testing.assert_allclose(vv, v, rtol=0, atol=1e-12)  # Vector3 is float64
        np.testing.assert_allclose(ww, w, rtol=0, atol=1e-12)
        np.testing.assert_array_equal(dd, d.astype(np.float32))


def test_message_fields(tmp_path):
    from rosbags.highlevel import AnyReader

    with RosBagWriter(tmp_path / "b", twist_topic="/t", duv_topic="/d", frame_id="cam") as bag:
        bag.write(2.5, [1, 2, 3], [4, 5, 6], np.arange(8).reshape(4, 2))
    with AnyReader([tmp_path / "b"]) as r:
        msgs = {c.topic: (c.msgtype, r.deserialize(raw, c.msgtype)) for c, _, raw in r.messages()}
    ty, twist = msgs["/t"]
    assert ty == "geometry_msgs/msg/TwistStamped" and twist.header.frame_id == "cam"
    assert (twist.header.stamp.sec, twist.header.stamp.nanosec) == (2, 500_000_000)
    ty, arr = msgs["/d"]
    assert ty == "std_msgs/msg/Float32MultiArray"
    assert [(d.label, d.size, d.stride) for d in arr.layout.dim] == [("corner", 4, 8), ("xy", 2, 2)]
    assert list(arr.data) == list(range(8))  # row-major: corner 0 x, corner 0 y, corner 1 x, ...


def test_existing_path_refused_unless_overwrite(tmp_path):
    out = tmp_path / "out"
    with RosBagWriter(out) as bag:
        bag.write(*_predictions(1)[0])
    with pytest.raises(UsageError) as e:
        RosBagWriter(out)
    assert str(out) in str(e.value) and "\n" not in str(e.value)
    with RosBagWriter(out, overwrite=True) as bag:
        for p in _predictions(2, seed=1):
            bag.write(*p)
    assert len(read_twists(out)) == 2
    (tmp_path / "mine").mkdir()
    (tmp_path / "mine" / "thesis.txt").write_text("precious")
    with pytest.raises(UsageError, match="not a ROS 2 bag"):
        RosBagWriter(tmp_path / "mine", overwrite=True)
    assert (tmp_path / "mine" / "thesis.txt").read_text() == "precious"


def test_a_failure_leaves_no_bag(tmp_path):
    with pytest.raises(RuntimeError), RosBagWriter(tmp_path / "out") as bag:
        bag.write(*_predictions(1)[0])
        raise RuntimeError("crash")
    assert list(tmp_path.iterdir()) == []
    with RosBagWriter(tmp_path / "out") as bag, pytest.raises(ValueError, match=r"\(4, 2\)"):
        bag.write(0.0, [0, 0, 0], [0, 0, 0], np.zeros((2, 4, 2)))


def test_output_bag_is_not_an_image_source(tmp_path):
    with RosBagWriter(tmp_path / "out") as bag:
        bag.write(*_predictions(1)[0])
    with pytest.raises(VideoError, match="no image topics"):
        open_source(str(tmp_path / "out"))
