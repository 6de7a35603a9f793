"""Live frame sources: files, folders, ROS bags, streams; realtime pacing and drops; stalls, ends and errors."""

from __future__ import annotations

import importlib.util
import socket
import sys
import threading
import time
from pathlib import Path
from types import SimpleNamespace

import cv2
import numpy as np
import pytest

from endomotion.errors import EndomotionError, UsageError, VideoError
from endomotion.io.video import iter_frames
from endomotion.live.sources import Frame, FrameSource, open_source, ros_image_to_rgb
from endomotion.live.sources.base import _Opened

from ..videos import cut, encode, texture
from . import bags

needs_rosbags = pytest.mark.skipif(importlib.util.find_spec("rosbags") is None,
                                   reason="rosbags is not installed (pip install endomotion[ros])")

N, FPS, H, W = 50, 25, 48, 64


@pytest.fixture(scope="module")
def clip(tmp_path_factory) -> Path:
    """50 frames 64x48 at 25 fps (2 s), H.264 in mp4."""
    return encode(tmp_path_factory.mktemp("clip") / "clip.mp4", texture(N, H, W))


def _one_line(e: pytest.ExceptionInfo) -> str:
    msg = str(e.value)
    assert msg and "\n" not in msg, msg
    return msg


# ---------------------------------------------------------------------------------------------------------------------
# video files


def test_file_all_frames_in_order_with_their_times(clip):
    with open_source(str(clip)) as s:
        assert (s.kind, s.fps, s.size, s.realtime) == ("file", 25.0, (H, W), False)
        frames = list(s)
    ref = list(iter_frames(clip))
    assert len(frames) == len(ref) == N
    assert [f.index for f in frames] == list(range(N))
    np.testing.assert_allclose([f.time for f in frames], np.arange(N) / FPS, atol=1e-6)
    for f, r in zip(frames, ref):
        assert isinstance(f, Frame) and f.image.dtype == np.uint8 and f.image.shape == (H, W, 3)
        assert np.array_equal(f.image, r)
    assert all(b.decoded_at >= a.decoded_at for a, b in zip(frames, frames[1:]))
    assert all(f.arrived_at < f.decoded_at for f in frames)
    assert (s.dropped, s.stalled, s.error) == (0, False, None)


def test_file_frames_arrive_when_asked_for_before_their_decoding(clip):
    """Read on demand, a frame's packet is demuxed (``arrived_at``) once the consumer asks for it, and decoded
    after: also the last frames, which the decoder's flush releases together (B-frames)."""
    asked, frames = [], []
    with open_source(str(clip)) as s:
        while True:
            time.sleep(0.002)  # the consumer's work
            asked.append(time.perf_counter())
            f = next(s, None)
            if f is None:
                break
            frames.append(f)
    assert len(frames) == N
    for f, t in list(zip(frames, asked))[1:]:  # (the first frame is decoded at opening)
        assert t <= f.arrived_at < f.decoded_at, f.index


def _decoding_in(seconds: float, n: int = 5, gap_s: float = 0.0):
    """A producer whose frames are received (stamped) ``gap_s`` apart and then decoded in ``seconds`` each."""
    def produce():
        yield _Opened(25.0)
        for i in range(n):
            time.sleep(gap_s)
            arrived = time.perf_counter()
            time.sleep(seconds)  # the decoding
            yield i / 25.0, np.full((8, 8, 3), i, np.uint8), arrived
    return produce


@pytest.mark.parametrize("live", [False, True])
def test_decoded_at_minus_arrived_at_is_the_decoding(live):
    with FrameSource(_decoding_in(0.02, gap_s=0.03 if live else 0.0), kind="device" if live else "file",
                     name="slow", live=live) as s:
        frames = list(s)
    assert [f.index for f in frames] == list(range(5))
    assert all(f.decoded_at - f.arrived_at >= 0.02 for f in frames)


def test_real_clip_first_frames_and_close_mid_stream(endo_mp4):
    s = open_source(str(endo_mp4))
    assert (s.size, s.fps, s.kind) == ((720, 1280), 25.0, "file")
    frames = [next(s) for _ in range(5)]
    assert [f.index for f in frames] == list(range(5)) and frames[0].image.shape == (720, 1280, 3)
    s.close()
    assert not s._r.thread.is_alive()  # the reader stopped and closed the container
    with pytest.raises(StopIteration):
        next(s)


def test_truncated_file_yields_frames_then_stops_cleanly(clip, tmp_path):
    src = encode(tmp_path / "fs.mp4", texture(75, 96, 128), container_options={"movflags": "faststart"})
    with open_source(str(cut(src, 0.6, tmp_path / "cut.mp4"))) as s:
        frames = list(s)
    assert 0 < len(frames) < 75 and not s.stalled
    assert s.error and "truncated" in s.error
    times = np.array([f.time for f in frames])  # the stream's own times: frames lost before the cut leave gaps
    assert times[0] == 0 and np.all(np.diff(times) > 0) and np.allclose(times * FPS, np.round(times * FPS))


def test_unreadable_file_fails_at_open(tmp_path):
    bad = tmp_path / "bad.mp4"
    bad.write_bytes(b"\x00" * 5000)
    with pytest.raises(VideoError) as e:
        open_source(str(bad))
    assert str(bad) in _one_line(e)


# ---------------------------------------------------------------------------------------------------------------------
# folders of images


def test_folder_natural_order_and_fps(tmp_path):
    colours = {1: 10, 2: 20, 10: 100, 11: 110, 3: 30}
    for k, v in colours.items():
        cv2.imwrite(str(tmp_path / f"img{k}.png"), np.full((H, W, 3), v, np.uint8))
    cv2.imwrite(str(tmp_path / "img4.JPG"), np.full((H, W, 3), 40, np.uint8))
    (tmp_path / "notes.txt").write_text("not an image")
    with open_source(str(tmp_path), fps=10) as s:
        assert (s.kind, s.fps, s.size) == ("folder", 10.0, (H, W))
        frames = list(s)
    assert [int(np.median(f.image)) for f in frames] == [10, 20, 30, 40, 100, 110]  # img2 before img10
    np.testing.assert_allclose([f.time for f in frames], np.arange(6) / 10)
    with open_source(str(tmp_path)) as s:
        assert s.fps == 25.0 and next(s).time == 0.0


def test_folder_colours_are_rgb(tmp_path):
    rgb = np.zeros((H, W, 3), np.uint8)
    rgb[..., 0] = 200  # red
    cv2.imwrite(str(tmp_path / "a.png"), cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
    with open_source(str(tmp_path)) as s:
        assert np.array_equal(next(s).image, rgb)


# ---------------------------------------------------------------------------------------------------------------------
# ROS bags


def _rgb(i: int) -> np.ndarray:
    img = np.zeros((H, W, 3), np.uint8)
    img[: H // 2, : W // 2] = (200, 60, 40)
    img[H // 2 :, W // 2 :] = (40, 90, 200)
    img[:, i % W] = 255
    return img


@pytest.fixture(scope="module")
def bag2(tmp_path_factory) -> Path:
    """A ROS 2 bag with /rgb (rgb8, padded rows), /bgr (bgr8) and /jpeg (CompressedImage) at 10 Hz, 6 frames each,
    and a /twist topic that is no image."""
    st = bags.store()
    ns = [bags.EPOCH_NS + i * 100_000_000 for i in range(6)]
    Twist, Vector3 = st.types["geometry_msgs/msg/Twist"], st.types["geometry_msgs/msg/Vector3"]
    topics = {"/rgb": [bags.image_msg(st, t, _rgb(i), "rgb8", pad=4) for i, t in enumerate(ns)],
              "/bgr": [bags.image_msg(st, t, _rgb(i), "bgr8") for i, t in enumerate(ns)],
              "/jpeg": [bags.compressed_msg(st, t, _rgb(i)) for i, t in enumerate(ns)],
              "/twist": [Twist(linear=Vector3(0, 0, 0), angular=Vector3(0, 0, 0))]}
    return bags.write_bag2(tmp_path_factory.mktemp("bag2") / "cam", topics)


@needs_rosbags
@pytest.mark.parametrize("topic", ["/rgb", "/bgr"])
def test_ros2_raw_images_and_stamps(bag2, topic):
    with open_source(str(bag2), topic=topic) as s:
        assert (s.kind, s.size) == ("rosbag", (H, W)) and s.fps == pytest.approx(10.0)
        frames = list(s)
    assert [f.index for f in frames] == list(range(6))
    np.testing.assert_allclose([f.time for f in frames], np.arange(6) * 0.1, atol=1e-9)
    for i, f in enumerate(frames):
        assert np.array_equal(f.image, _rgb(i))


@needs_rosbags
def test_ros2_compressed_jpeg_and_the_storage_file_path(bag2):
    db3 = next(bag2.glob("*.db3"))
    with open_source(str(db3), topic="/jpeg") as s:
        frames = list(s)
    assert len(frames) == 6 and frames[0].image.shape == (H, W, 3)
    for i, f in enumerate(frames):
        assert np.abs(f.image.astype(int) - _rgb(i)).mean() < 6  # jpeg


@needs_rosbags
def test_topic_must_be_chosen_named_and_an_image(bag2):
    with pytest.raises(UsageError) as e:
        open_source(str(bag2))
    assert all(t in _one_line(e) for t in ("/bgr", "/jpeg", "/rgb")) and "--topic" in str(e.value)
    with pytest.raises(VideoError) as e:
        open_source(str(bag2), topic="/depth")
    assert "/depth" in _one_line(e) and "/rgb" in str(e.value)
    with pytest.raises(VideoError) as e:
        open_source(str(bag2), topic="/twist")
    assert "not an image" in _one_line(e)


@needs_rosbags
def test_single_image_topic_is_picked_and_unsupported_encoding_fails_at_open(tmp_path):
    st = bags.store()
    ok = bags.write_bag2(tmp_path / "one", {"/cam/image": [bags.image_msg(st, bags.EPOCH_NS + i * 40_000_000,
                                                                          _rgb(i), "mono8") for i in range(3)]})
    with open_source(str(ok)) as s:
        frames = list(s)
    assert len(frames) == 3 and s.fps == pytest.approx(25.0)
    assert np.array_equal(frames[1].image, np.repeat(_rgb(1)[..., :1], 3, axis=2))
    msg = bags.image_msg(st, bags.EPOCH_NS, _rgb(0), "rgb8")
    msg.encoding = "32FC1"
    bad = bags.write_bag2(tmp_path / "float", {"/depth": [msg]}, storage="mcap")
    with pytest.raises(VideoError) as e:
        open_source(str(bad))
    assert "unsupported image encoding '32FC1'" in _one_line(e)


@needs_rosbags
def test_bag_without_image_topics(tmp_path):
    st = bags.store()
    Twist, Vector3 = st.types["geometry_msgs/msg/Twist"], st.types["geometry_msgs/msg/Vector3"]
    b = bags.write_bag2(tmp_path / "twist", {"/twist": [Twist(linear=Vector3(1, 0, 0), angular=Vector3(0, 0, 0))]})
    with pytest.raises(VideoError) as e:
        open_source(str(b))
    assert "no image topics" in _one_line(e) and "/twist" in str(e.value)


@needs_rosbags
def test_ros1_bag(tmp_path):
    st = bags.store(ros1=True)
    ns = [bags.EPOCH_NS + i * 50_000_000 for i in range(4)]
    b = bags.write_bag1(tmp_path / "cam.bag", {"/usb_cam/image_raw": [bags.image_msg(st, t, _rgb(i), "bgr8", ros1=True)
                                                                     for i, t in enumerate(ns)]})
    with open_source(str(b)) as s:
        assert s.kind == "rosbag" and s.fps == pytest.approx(20.0)
        frames = list(s)
    np.testing.assert_allclose([f.time for f in frames], np.arange(4) * 0.05, atol=1e-9)
    assert all(np.array_equal(f.image, _rgb(i)) for i, f in enumerate(frames))


@needs_rosbags
def test_bag_without_rosbags_says_how_to_install(bag2, monkeypatch):
    monkeypatch.setitem(sys.modules, "rosbags.highlevel", None)
    with pytest.raises(EndomotionError) as e:
        open_source(str(bag2), topic="/rgb")
    assert "pip install endomotion[ros]" in _one_line(e)


def test_raw_encodings():
    rgb = np.random.default_rng(0).integers(0, 256, (4, 6, 3), dtype=np.uint8)

    def msg(encoding, data, channels, bigendian=0):
        return SimpleNamespace(encoding=encoding, height=4, width=6, step=6 * channels, is_bigendian=bigendian,
                               data=np.ascontiguousarray(data).view(np.uint8).reshape(-1))

    img = "sensor_msgs/msg/Image"
    alpha = np.full((4, 6, 1), 255, np.uint8)
    assert np.array_equal(ros_image_to_rgb(msg("rgba8", np.concatenate([rgb, alpha], 2), 4), img), rgb)
    assert np.array_equal(ros_image_to_rgb(msg("bgra8", np.concatenate([rgb[..., ::-1], alpha], 2), 4), img), rgb)
    mono16 = (rgb[..., 0].astype(np.uint16) << 8) | 7
    assert np.array_equal(ros_image_to_rgb(msg("mono16", mono16.astype(">u2"), 2, 1), img)[..., 1], rgb[..., 0])
    assert np.array_equal(ros_image_to_rgb(msg("mono16", mono16.astype("<u2"), 2, 0), img)[..., 2], rgb[..., 0])
    flat = np.zeros((8, 8, 3), np.uint8)
    flat[:] = (200, 100, 50)
    bayer = np.empty((8, 8), np.uint8)  # RGGB: R at (even, even), B at (odd, odd)
    bayer[0::2, 0::2], bayer[0::2, 1::2], bayer[1::2, 0::2], bayer[1::2, 1::2] = 200, 100, 100, 50
    m = SimpleNamespace(encoding="bayer_rggb8", height=8, width=8, step=8, is_bigendian=0, data=bayer.reshape(-1))
    assert np.abs(ros_image_to_rgb(m, img)[2:6, 2:6].astype(int) - flat[2:6, 2:6]).max() <= 2
    yuyv = cv2.cvtColor(cv2.cvtColor(rgb, cv2.COLOR_RGB2YUV), cv2.COLOR_RGB2BGR)  # just bytes of the right size
    out = ros_image_to_rgb(msg("yuv422_yuy2", yuyv[..., :2], 2), img)
    assert out.shape == (4, 6, 3) and out.dtype == np.uint8
    with pytest.raises(VideoError, match="do not hold"):
        ros_image_to_rgb(msg("rgb8", rgb[:2], 3), img)


# ---------------------------------------------------------------------------------------------------------------------
# realtime pacing and drops


def test_realtime_slow_consumer_drops_late_frames_and_keeps_time(clip):
    with open_source(str(clip), realtime=True) as s:
        t0 = time.perf_counter()
        frames = []
        for f in s:
            frames.append(f)
            time.sleep(0.1)
        wall = time.perf_counter() - t0
    duration = N / FPS
    assert s.dropped > 0 and len(frames) + s.dropped == N and frames[-1].index == N - 1
    assert all(b.time > a.time and b.index > a.index for a, b in zip(frames, frames[1:]))
    assert 0.5 * duration <= wall <= 1.5 * duration, wall
    for f in frames:  # each frame arrives no earlier than it is due and is at most one period old when taken
        assert f.decoded_at - t0 >= f.time - 0.02
        assert f.arrived_at - t0 >= f.time - 0.02 and f.decoded_at >= f.arrived_at  # paced: it arrives when due


def test_realtime_fast_consumer_drops_nothing_and_takes_the_duration(clip):
    s = open_source(str(clip), realtime=True)
    time.sleep(0.3)  # the clock starts at the first next(), not at open: nothing is lost meanwhile
    t0 = time.perf_counter()
    frames = list(s)
    wall = time.perf_counter() - t0
    assert s.dropped == 0 and [f.index for f in frames] == list(range(N))
    assert wall >= 0.9 * N / FPS and wall < 1.5 * N / FPS, wall


def test_live_source_keeps_the_newest_frame():
    def camera():  # a 100 fps camera
        for i in range(30):
            time.sleep(0.01)
            yield np.full((8, 8, 3), i, np.uint8)

    with FrameSource.from_iterable(camera(), fps=100, live=True, kind="device") as s:
        frames = []
        for f in s:
            frames.append(f)
            time.sleep(0.05)
    assert s.dropped > 0 and len(frames) + s.dropped == 30 and frames[-1].index == 29
    assert all(int(f.image[0, 0, 0]) == f.index for f in frames)


@pytest.mark.parametrize("ahead", [0, 3])
def test_frames_are_decoded_on_demand_or_read_ahead(ahead):
    """``read_ahead=0`` (the default): a frame is produced when the consumer asks for it, so decoding never
    competes with the consumer's work; ``read_ahead=K`` produces up to K frames ahead of it."""
    made = []

    def frames():
        for i in range(8):
            made.append(i)
            yield np.full((8, 8, 3), i, np.uint8)

    with FrameSource.from_iterable(frames(), read_ahead=ahead) as s:
        ahead_seen = []
        for f in s:
            time.sleep(0.03)  # the consumer's work: a reader that may, decodes meanwhile
            ahead_seen.append(len(made) - 1 - f.index)
            assert int(f.image[0, 0, 0]) == f.index
    assert len(ahead_seen) == 8
    if ahead == 0:
        assert max(ahead_seen) == 0, ahead_seen
    else:
        assert 1 <= max(ahead_seen[:-3]) <= ahead + 1, ahead_seen
    with pytest.raises(UsageError, match="read_ahead"):
        FrameSource.from_iterable([], read_ahead=-1)


def test_prefetch_decodes_one_frame_ahead_on_request():
    made = []

    def frames():
        for i in range(6):
            made.append(i)
            yield np.full((8, 8, 3), i, np.uint8)

    with FrameSource.from_iterable(frames()) as s:
        first = next(s)
        time.sleep(0.05)
        assert first.index == 0 and len(made) == 1      # on demand: nothing ahead
        s.prefetch()
        s.prefetch()                                     # one frame, however often it is asked
        time.sleep(0.05)
        assert len(made) == 2
        assert [f.index for f in s] == [1, 2, 3, 4, 5]


# ---------------------------------------------------------------------------------------------------------------------
# stalls


def test_a_blocked_iterator_stalls_after_the_timeout():
    release = threading.Event()

    def frames():
        for i in range(3):
            yield np.full((8, 8, 3), i, np.uint8)
        release.wait(30)  # the stream hangs

    try:
        s = FrameSource.from_iterable(frames(), stall_timeout_s=0.5)
        t0 = time.perf_counter()
        got = list(s)
        assert time.perf_counter() - t0 < 0.5 + 0.6
        assert [f.index for f in got] == [0, 1, 2] and s.stalled and s.error is None
    finally:
        release.set()


def test_no_first_frame_within_the_timeout_fails_at_open():
    release = threading.Event()

    def frames():
        release.wait(30)
        yield np.zeros((8, 8, 3), np.uint8)

    try:
        t0 = time.perf_counter()
        with pytest.raises(VideoError, match="no frame within 0.3 s"):
            FrameSource.from_iterable(frames(), stall_timeout_s=0.3)
        assert time.perf_counter() - t0 < 1.5
    finally:
        release.set()


def _serve_once(data: bytes, *, hang: bool) -> tuple[str, threading.Event]:
    """An HTTP server on 127.0.0.1 for one request: sends ``data`` (then, with ``hang``, keeps the connection open
    and silent until the returned event is set). Returns its URL and that event."""
    srv = socket.socket()
    srv.bind(("127.0.0.1", 0))
    srv.listen(1)
    done = threading.Event()

    def run():
        conn, _ = srv.accept()
        conn.recv(65536)
        size = len(data) * 2 if hang else len(data)  # a hanging server promises more than it sends
        conn.sendall(b"HTTP/1.1 200 OK\r\nContent-Type: video/x-matroska\r\nContent-Length: %d\r\n\r\n" % size + data)
        if hang:
            done.wait(30)
        conn.close()
        srv.close()

    threading.Thread(target=run, daemon=True).start()
    return f"http://127.0.0.1:{srv.getsockname()[1]}/clip.mkv", done


def test_url_stream_reads_and_a_silent_server_is_a_stall(tmp_path):
    mkv = encode(tmp_path / "clip.mkv", texture(N, H, W)).read_bytes()
    url, _ = _serve_once(mkv, hang=False)
    with open_source(url, stall_timeout_s=3) as s:
        assert (s.kind, s.size) == ("url", (H, W))
        frames = list(s)
    assert len(frames) + s.dropped == N and not s.stalled
    assert all(b.time > a.time for a, b in zip(frames, frames[1:]))
    url, done = _serve_once(mkv[: len(mkv) // 2], hang=True)
    try:
        with open_source(url, stall_timeout_s=1.0) as s:
            t0 = time.perf_counter()
            frames = list(s)
            assert time.perf_counter() - t0 < 1.0 + 1.5
        assert 0 < len(frames) + s.dropped < N and s.stalled
    finally:
        done.set()


# ---------------------------------------------------------------------------------------------------------------------
# opening errors


def test_opening_errors_are_typed_and_one_line(tmp_path, clip):
    cases = [(str(tmp_path / "missing.mp4"), VideoError, "no such file"),
             ("/dev/video99", VideoError, "/dev/video99: no such device"),
             ("foo://x", UsageError, "unknown scheme"),
             (str(tmp_path), VideoError, "without images")]
    for source, error, text in cases:
        with pytest.raises(error) as e:
            open_source(source)
        assert text in _one_line(e), source
    if Path("/dev/null").is_char_device():  # a character device that is no camera: the V4L2 path, one line
        with pytest.raises(VideoError) as e:
            open_source("/dev/null", fps=30)
        assert _one_line(e).startswith("/dev/null: cannot open the device")
    with pytest.raises(UsageError, match="topic"):
        open_source(str(clip), topic="/x")
    with pytest.raises(UsageError, match="fps"):
        open_source(str(clip), fps=30)
    with pytest.raises(UsageError, match="timeout"):
        open_source(str(clip), stall_timeout_s=0)


@pytest.mark.parametrize("url", ["rtsp://127.0.0.1:9/nothing", "http://127.0.0.1:9/x.mp4", "tcp://127.0.0.1:9"])
def test_unreachable_stream_fails_fast(url):
    t0 = time.perf_counter()
    with pytest.raises(VideoError) as e:
        open_source(url, stall_timeout_s=2)
    assert time.perf_counter() - t0 < 3 and url in _one_line(e) and "refused" in str(e.value)


def test_silent_udp_stream_times_out_at_open():
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    t0 = time.perf_counter()
    with pytest.raises(VideoError) as e:
        open_source(f"udp://127.0.0.1:{port}", stall_timeout_s=0.5)
    assert time.perf_counter() - t0 < 3 and "no answer within 0.5 s" in _one_line(e)
