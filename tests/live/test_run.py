"""`endomotion live` end to end: the real clip (crop auto) and a synthetic video (crop none) into JSONL, overlay and
ROS 2 bag; a stream that stalls mid-way is flushed; missing sources, bad URLs and existing outputs are one line."""

from __future__ import annotations

import importlib.util
import json
import time

import numpy as np
import pytest
import torch

from endomotion.cli import main
from endomotion.io.video import probe
from endomotion.live.assistant import LABELS, LiveConfig
from endomotion.live.run import run_live
from endomotion.live.sources import FrameSource
from endomotion.prediction.checkpoint import save_predictor
from endomotion.prediction.model import MotionPredictor

KEYS = {"frame", "time", "duv", "homography", "label", "twist", "servo", "joints", "err_px", "horizon_s",
        "latency_ms", "decode_ms"}
needs_rosbags = pytest.mark.skipif(importlib.util.find_spec("rosbags") is None,
                                   reason="rosbags is not installed (pip install endomotion[ros])")


@pytest.fixture(scope="module")
def ckpt(tmp_path_factory):
    """A small history predictor: N = 4 recall frames dn = 2 apart at 48x64, trained at 25 fps."""
    torch.manual_seed(0)
    p = tmp_path_factory.mktemp("live_ck") / "p.pt"
    m = MotionPredictor("resnet18", recall=4, preview=1, history=True, residual=1, fc_init_std=0.05)
    save_predictor(p, m, {"dn": 2, "dc": 2, "input_size": [48, 64], "sigma": 1.0, "fps": 25.0})
    return p


def _lines(path) -> list[dict]:
    return [json.loads(line) for line in path.read_text().splitlines()]


def _one_line_error(capsys) -> str:
    err = capsys.readouterr().err.strip()
    assert err.startswith("error: ") and "\n" not in err and "Traceback" not in err, err
    return err


@pytest.mark.slow
@needs_rosbags
def test_real_clip_crop_auto(endo_mp4, ckpt, tmp_path, capsys):
    out, overlay, bag = tmp_path / "p.jsonl", tmp_path / "o.mp4", tmp_path / "bag"
    rc = main(["live", str(endo_mp4), "--checkpoint", str(ckpt), "--out", str(out), "--overlay", str(overlay),
               "--ros2-bag", str(bag), "--max-frames", "40", "--crop", "auto"])
    assert rc == 0, capsys.readouterr().err
    recs = _lines(out)
    # 40 frames: the first prediction at frame (N - 1) * dn = 6, then every dc = 2 frames
    assert [r["frame"] for r in recs] == list(range(6, 40, 2))
    for r in recs:
        assert set(r) == KEYS and r["label"] in LABELS
        assert np.isfinite(r["duv"]).all() and len(r["twist"]["v"]) == len(r["twist"]["w"]) == 3
        assert r["time"] == pytest.approx(r["frame"] / 25.0)
    info = probe(overlay)
    assert (info.height, info.width) == (480, 640) and info.frame_count >= 35
    from endomotion.live.rosbag import read_duvs, read_twists

    twists = read_twists(bag)
    assert len(twists) == len(recs) + 1 and np.allclose(twists[-1][1:], 0)  # + the watchdog's zero twist
    np.testing.assert_allclose(read_duvs(bag)[0][1], recs[0]["duv"], atol=1e-3)
    assert "live: 17 predictions from 40 frames" in capsys.readouterr().out
    assert not list(tmp_path.glob("*.part"))


def test_synthetic_video_crop_none(pred_db, ckpt, tmp_path, capsys):
    video = next((pred_db.parent / "v").glob("*.mp4"))
    out = tmp_path / "p.jsonl"
    assert main(["live", str(video), "--checkpoint", str(ckpt), "--out", str(out), "--crop", "none",
                 "--estimator", "orb", "--every", "4"]) == 0, capsys.readouterr().err
    recs = _lines(out)
    n = probe(video).frame_count
    assert [r["frame"] for r in recs] == list(range(6, n, 4))
    assert all(set(r) == KEYS for r in recs)


def test_stalled_stream_is_flushed(pred_db, ckpt, tmp_path):
    video = next((pred_db.parent / "v").glob("*.mp4"))
    from endomotion.io.video import iter_frames

    frames = list(iter_frames(video))[:20]

    def stalls():
        yield from frames
        time.sleep(30)  # the camera stops sending

    src = FrameSource.from_iterable(stalls(), fps=25.0, stall_timeout_s=1.0)  # a queue: no frame dropped
    out = tmp_path / "p.jsonl"
    t = time.perf_counter()
    s = run_live(src, ckpt, estimator="orb", config=LiveConfig(crop="none"), out=out)
    assert time.perf_counter() - t < 15
    assert s.stalled and s.predictions == len(_lines(out)) >= 5
    assert s.frames == 20 and s.dropped == 0
    recs = _lines(out)
    assert all(0 <= r["decode_ms"] <= r["latency_ms"] for r in recs)
    assert 0 <= s.decode_p50_ms <= s.decode_p99_ms <= s.latency_max_ms and s.latency_p50_ms <= s.latency_p99_ms
    assert "from the frame's arrival (its decoding p50" in s.line()


def test_missing_source_is_one_line(ckpt, tmp_path, capsys):
    assert main(["live", str(tmp_path / "nope.mp4"), "--checkpoint", str(ckpt)]) == 1
    assert "nope.mp4" in _one_line_error(capsys)
    assert main(["live", "/dev/video99", "--checkpoint", str(ckpt)]) == 1
    assert "/dev/video99" in _one_line_error(capsys)
    t = time.perf_counter()
    assert main(["live", "rtsp://127.0.0.1:9/nothing", "--checkpoint", str(ckpt), "--stall-timeout", "2"]) == 1
    _one_line_error(capsys)
    assert time.perf_counter() - t < 10


def test_bad_checkpoint_and_existing_output(pred_db, ckpt, tmp_path, capsys):
    video = next((pred_db.parent / "v").glob("*.mp4"))
    assert main(["live", str(video), "--checkpoint", str(tmp_path / "missing.pt")]) == 1
    _one_line_error(capsys)
    out = tmp_path / "p.jsonl"
    out.write_text("keep\n")
    assert main(["live", str(video), "--checkpoint", str(ckpt), "--out", str(out)]) == 2
    assert "exists" in _one_line_error(capsys) and out.read_text() == "keep\n"
    with pytest.raises(SystemExit) as e:  # argparse: usage line and exit code 2
        main(["live", str(video), "--checkpoint", str(ckpt), "--intrinsics", "1,2,3"])
    assert e.value.code == 2 and "expected fx,fy,cx,cy" in capsys.readouterr().err


def test_onnxruntime_backend_matches_torch(pred_db, ckpt, tmp_path, capsys):
    """`export` then `live --backend onnxruntime` (and a .pt exported on the fly): within 0.05 px of torch."""
    video = next((pred_db.parent / "v").glob("*.mp4"))
    onnx = tmp_path / "p.onnx"
    assert main(["export", str(ckpt), "--format", "onnx", "--out", str(onnx)]) == 0
    runs = {}
    for name, (ck, backend) in {"torch": (ckpt, "torch"), "onnx": (onnx, "onnxruntime"),
                                "fly": (ckpt, "onnxruntime")}.items():
        out = tmp_path / f"{name}.jsonl"
        assert main(["live", str(video), "--checkpoint", str(ck), "--backend", backend, "--out", str(out),
                     "--crop", "none", "--estimator", "orb", "--max-frames", "24"]) == 0, capsys.readouterr().err
        runs[name] = {r["frame"]: np.asarray(r["duv"]) for r in _lines(out)}
    assert len(runs["torch"]) == 9
    for name in ("onnx", "fly"):
        assert sorted(runs[name]) == sorted(runs["torch"])
        mpd = max(float(np.linalg.norm(runs[name][f] - runs["torch"][f], axis=1).mean()) for f in runs["torch"])
        assert mpd <= 0.05, (name, mpd)
    assert main(["live", str(video), "--checkpoint", str(onnx), "--backend", "torch"]) == 2
    _one_line_error(capsys)
