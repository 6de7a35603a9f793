"""The live assistant: one code path with offline `evaluate` (same predictions within 1e-3 px), its cadence, rate
resampling, gap holding, the field-of-view re-detection, and the servo fields of a prediction."""

from __future__ import annotations

import math
import time

import numpy as np
import pytest
import torch

from endomotion.estimation.offline import EstimateConfig, estimate_db
from endomotion.evaluation.evaluate import EvaluateConfig, evaluate
from endomotion.io.store import FrameStore
from endomotion.live.assistant import LABELS, Assistant, LiveConfig
from endomotion.live.sources import FrameSource
from endomotion.live.sources.base import _Opened
from endomotion.prediction.checkpoint import load_predictor, save_predictor
from endomotion.prediction.model import MotionPredictor
from tests.conftest import MeanShift

DN = 2  # pred_db's step
META = {"dn": DN, "dc": DN, "input_size": [48, 64], "sigma": 0.5}


@pytest.fixture(scope="module")
def predictor_file(tmp_path_factory):
    torch.manual_seed(3)
    m = MotionPredictor("resnet18", recall=4, preview=1, history=True, residual=1, fc_init_std=0.05)
    p = tmp_path_factory.mktemp("live") / "p.pt"
    save_predictor(p, m, META)
    return p


@pytest.fixture(scope="module")
def table(pred_db, tmp_path_factory):
    out = tmp_path_factory.mktemp("live_motion") / "motion.parquet"
    return estimate_db(pred_db, MeanShift(), out, EstimateConfig(step=DN, num_workers=0, batch_size=16, accelerator="cpu", devices=1, progress=False))


def _assistant(predictor_file, **kw) -> Assistant:
    model, meta = load_predictor(predictor_file)
    return Assistant(model, MeanShift(), meta, LiveConfig(crop="none", **kw))


def _frames(db, video: str) -> np.ndarray:
    store = FrameStore(db)
    n = next(e.frames for e in store.videos() if e.id == video)
    return store.read(video, np.arange(n))


def test_push_gives_evaluate_predictions(pred_db, table, predictor_file):
    """The store's frames pushed one by one give offline `evaluate`'s predictions at the same frames."""
    ev = evaluate(pred_db, [predictor_file], motion=table,
                  config=EvaluateConfig(split="val", dn=DN, recall=4, num_workers=0, bootstrap=50))
    name = ev.results["models"][0]
    per = ev.per_sequence
    offline = {int(f): ev.predictions[name][i, 0].numpy() for i, (v, f) in enumerate(zip(per["video"], per["frame"]))
               if v == "synth_002"}
    a = _assistant(predictor_file)
    live = {}
    for img in _frames(pred_db, "synth_002"):
        p = a.push(img)
        if p is not None:
            live[p.frame] = p.duv
    common = sorted(set(offline) & set(live))
    assert len(common) >= 0.9 * len(offline) and len(common) >= 20
    diff = max(float(np.abs(offline[f] - live[f]).max()) for f in common)
    assert diff <= 1e-3, diff
    # the first prediction needs (N - 1) * dn + 1 frames; then one every dc frames
    assert min(live) == 3 * DN and all(f % DN == 0 for f in live)


class _ImagesOnly:
    """An estimator seen through its image interface only (no gray levels, no corners computed ahead)."""

    def __init__(self, est):
        self.est = est

    def estimate(self, a, b):
        return self.est.estimate(a, b)


def test_guided_gray_levels_ahead_give_the_image_path_motions(pred_db, predictor_file):
    """A guided estimator in the loop works on each frame's gray levels, with a first frame's corners found ahead
    (off a prediction's path): the same predictions as estimating every pair from its images."""
    from endomotion.estimation.guided import GuidedEstimator

    model, meta = load_predictor(predictor_file)
    imgs = _frames(pred_db, "synth_002")
    runs = []
    for wrap in (lambda e: e, _ImagesOnly):
        est = GuidedEstimator(MeanShift(), network="never", max_corners=100, window=15)
        a = Assistant(model, wrap(est), meta, LiveConfig(crop="none"))
        assert a._by_gray == (wrap is not _ImagesOnly)
        runs.append({p.frame: p.duv for img in imgs if (p := a.push(img)) is not None})
        if a._by_gray:
            assert a.may_predict(len(imgs) / a.fps) == a.due(len(imgs))
    assert sorted(runs[0]) == sorted(runs[1]) and len(runs[0]) >= 20
    assert max(float(np.abs(runs[0][f] - runs[1][f]).max()) for f in runs[0]) < 1e-5


def test_prediction_record(pred_db, predictor_file):
    a = _assistant(predictor_file)
    preds = [p for img in _frames(pred_db, "synth_002")[:30] if (p := a.push(img)) is not None]
    rec = preds[-1].to_json()
    assert set(rec) >= {"frame", "time", "duv", "homography", "label", "twist", "latency_ms"}
    assert np.asarray(rec["duv"]).shape == (4, 2) and np.asarray(rec["homography"]).shape == (3, 3)
    assert rec["label"] in LABELS and set(rec["twist"]) == {"v", "w"} and len(rec["twist"]["w"]) == 3
    assert rec["time"] == pytest.approx(rec["frame"] / 25.0)
    assert rec["latency_ms"] > 0 and rec["horizon_s"] == pytest.approx(DN / 25.0)
    assert rec["decode_ms"] == 0.0  # pushed decoded, without the source's stamps: from the push
    assert set(rec["joints"]) == {"pan", "tilt", "roll", "insertion"}
    H = np.asarray(rec["homography"])
    assert H[2, 2] == pytest.approx(1.0, abs=1e-6)
    # a static label is deadbanded to a zero twist
    for p in preds:
        if p.label == "static":
            assert p.twist.is_zero() and p.servo == "static"
    # the watchdog: the last prediction's twist while it is fresh, zero once it is older than timeout_s
    now = a.clock()
    assert np.array_equal(a.command(now).vector, preds[-1].twist.vector)
    assert a.command(now + a.config.servo.timeout_s + 0.1).is_zero() and a.controller.reason == "timeout"


def test_every_changes_the_cadence(pred_db, predictor_file):
    a = _assistant(predictor_file, every=3)
    frames = [p.frame for img in _frames(pred_db, "synth_002")[:40] if (p := a.push(img)) is not None]
    assert frames[0] == 3 * DN and np.all(np.diff(frames) == 3)


def test_a_faster_stream_is_resampled(pred_db, predictor_file):
    """Each frame twice at 50 fps: the same predictions as the 25 fps stream, at the source's frame numbers."""
    imgs = _frames(pred_db, "synth_002")[:40]
    ref = {}
    a = _assistant(predictor_file)
    for img in imgs:
        p = a.push(img)
        if p is not None:
            ref[p.frame] = p.duv
    b = _assistant(predictor_file)
    got = {}
    for i, img in enumerate(imgs):
        for k in range(2):
            p = b.push(img, (2 * i + k) / 50.0, index=2 * i + k)
            if p is not None:
                got[p.frame // 2] = p.duv
    assert sorted(got) == sorted(ref)
    assert max(float(np.abs(got[f] - ref[f]).max()) for f in ref) < 1e-5
    assert b.frames_used == a.frames_used == len(imgs)


def test_lost_frames_are_held(pred_db, predictor_file):
    imgs = _frames(pred_db, "synth_002")[:40]
    a = _assistant(predictor_file)
    preds = [a.push(img, i / 25.0) for i, img in enumerate(imgs) if i not in (13, 14)]
    assert a.frames_held == 2 and a.resets == 0
    assert sum(p is not None for p in preds) >= 10


def test_a_long_gap_restarts_the_buffer(pred_db, predictor_file):
    imgs = _frames(pred_db, "synth_002")
    a = _assistant(predictor_file)
    for i, img in enumerate(imgs[:10]):
        a.push(img, i / 25.0)
    out = [a.push(img, 10.0 + i / 25.0) for i, img in enumerate(imgs[10:30])]
    assert a.resets == 1
    first = next(k for k, p in enumerate(out) if p is not None)
    assert first == 3 * DN  # a full recall again before the first prediction


def _scope_frame(rng, size=(360, 480), r=150, cx=240, cy=180) -> np.ndarray:
    """A textured disc (the scope's view) on black."""
    h, w = size
    img = (rng.random((h, w, 3)) * 120 + 80).astype(np.uint8)
    yy, xx = np.mgrid[:h, :w]
    img[(xx - cx) ** 2 + (yy - cy) ** 2 > r * r] = 0
    return img


def test_view_change_recrops(predictor_file):
    """A circle that changes size (a scope swap) is re-detected within two checks and re-crops the stream."""
    model, meta = load_predictor(predictor_file)
    a = Assistant(model, MeanShift(), meta, LiveConfig(crop="auto", fov_every=10, fov_warmup=2))
    rng = np.random.default_rng(0)
    for i in range(40):
        a.push(_scope_frame(rng), i / 25.0)
    assert a.circle is not None and a.circle.radius == pytest.approx(150, rel=0.05)
    box0 = a.box
    for i in range(40, 80):
        a.push(_scope_frame(rng, r=110, cx=250), i / 25.0)
    assert a.resets == 1 and a.box != box0
    assert a.circle.radius == pytest.approx(110, rel=0.05)
    assert len(a.timings["fov"]) <= 2 + 80 // 10 + 1  # bounded: one detection per check


def test_intrinsics_follow_the_circle(predictor_file):
    model, meta = load_predictor(predictor_file)
    a = Assistant(model, MeanShift(), meta, LiveConfig(crop="auto", fov_warmup=2, hfov_deg=90.0))
    rng = np.random.default_rng(1)
    for i in range(3):
        a.push(_scope_frame(rng), i / 25.0)
    k = a.intrinsics
    # hfov 90 across the circle's diameter: f = r in source px, scaled by the crop's resize
    assert k.fx == pytest.approx(a.circle.radius * 320 / a.box.w, rel=1e-6)
    cx_src = (k.cx + 0.5) * a.box.w / 320 - 0.5 + a.box.x0
    assert cx_src == pytest.approx(a.circle.center_x, abs=1e-6)
    assert k.size == (240, 320)


def test_bad_frames_and_options(predictor_file):
    a = _assistant(predictor_file)
    with pytest.raises(ValueError, match="uint8 RGB"):
        a.push(np.zeros((10, 10), np.uint8))
    from endomotion.errors import UsageError

    for kw in ({"crop": "square"}, {"every": 0}, {"hfov_deg": 190.0}, {"intrinsics": (1.0, -1.0, 0.0, 0.0)}):
        with pytest.raises(UsageError):
            LiveConfig(**kw)
    assert math.isfinite(_assistant(predictor_file).fps)


DECODE_S = 0.02


def _slow_source(images, *, live: bool = False, **kw) -> FrameSource:
    """A source whose frames take DECODE_S to decode after they arrive (a live one: 25 fps, a camera's)."""
    def produce():
        yield _Opened(25.0)
        for i, img in enumerate(images):
            if live:
                time.sleep(0.04 - DECODE_S)  # waiting for the camera's next frame: before it arrives
            arrived = time.perf_counter()
            time.sleep(DECODE_S)  # the decoding
            yield i / 25.0, img, arrived
    return FrameSource(produce, kind="device" if live else "file", name="slow", live=live, **kw)


@pytest.mark.parametrize("kw", [{}, {"read_ahead": 3}, {"live": True}], ids=["on_demand", "read_ahead", "live"])
def test_latency_runs_from_the_frames_arrival_before_its_decoding(pred_db, predictor_file, kw):
    """``latency_ms`` counts the decoding of the prediction's frame (``decode_ms``, from the source's stamps). A file
    read as fast as the loop goes, whose next frames are decoded while the loop is busy (prefetched on demand, or
    read ahead), does not count the time a frame was ready before the loop asked for it."""
    a = _assistant(predictor_file)
    a.warmup()  # (a first prediction's one-off costs are not what this measures)
    live = kw.get("live", False)
    busy_s = 0.0 if live else 0.15  # per frame, after its push: a source read as fast as the loop decodes meanwhile
    spans = []  # (start, end) of each frame's on_frame: the loop asks for the next frame after its end

    def on_frame(assistant, p):
        t = time.perf_counter()
        time.sleep(busy_s)
        spans.append((t, time.perf_counter()))

    preds = list(a.run(_slow_source(_frames(pred_db, "synth_002")[:16], **kw), on_frame=on_frame))
    assert len(preds) >= (1 if live else 5)
    for p in preds:
        assert p.decode_ms >= DECODE_S * 1e3 and p.latency_ms > p.decode_ms, (p.latency_ms, p.decode_ms)
        assert p.to_json()["decode_ms"] == pytest.approx(p.decode_ms, abs=1e-3)
        if not live:  # from the loop's request for the frame to its prediction, plus the decoding: not busy_s more
            asked, predicted = spans[p.frame - 1][1], spans[p.frame][0]
            assert p.latency_ms <= p.decode_ms + (predicted - asked) * 1e3 + 0.5, (p.latency_ms, p.decode_ms)
