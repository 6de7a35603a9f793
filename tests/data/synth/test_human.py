"""camera="human": seeded, inside the world, breathing and heartbeat in the truth, the issue-25 targets on a small
setting (no rendering), and "smooth" is "policy" draw for draw."""

from __future__ import annotations

import numpy as np
import pytest

from endomotion.data.synth import CAMERA_MODES, SynthConfig, ground_truth_duv, simulate
from endomotion.data.synth.camera import _apply, _frame_corners
from endomotion.data.synth.config import CameraPolicy, HandMotion
from endomotion.errors import ConfigError
from endomotion.evaluation.shape import shape_of
from endomotion.io.motion_table import MotionTable

DEMO = dict(size=(360, 640), fps=25.0)  # the demo's frames (demo.DemoConfig)


def test_modes_and_config():
    assert {"policy", "smooth", "human", "still"} <= set(CAMERA_MODES)
    assert "hand" not in SynthConfig().to_dict() and "hand" not in SynthConfig(camera="smooth").to_dict()
    cfg = SynthConfig(camera="human", hand=HandMotion(fidget_rate=0.5))
    d = cfg.to_dict()
    assert d["hand"]["fidget_rate"] == 0.5
    assert SynthConfig.from_dict(d) == cfg
    with pytest.raises(ConfigError, match="hand.overshoot"):
        SynthConfig(camera="human", hand=HandMotion(overshoot=(0.3, -0.1)))
    with pytest.raises(ConfigError, match="Nyquist"):
        SynthConfig(camera="human", fps=10.0)


def test_smooth_is_policy():
    a = simulate(SynthConfig(seconds=6.0, **DEMO), 3)
    b = simulate(SynthConfig(seconds=6.0, camera="smooth", **DEMO), 3)
    assert np.array_equal(a.camera, b.camera) and a.events == b.events


def test_seeded():
    cfg = SynthConfig(seconds=8.0, camera="human", **DEMO)
    a, b, c = simulate(cfg, 5), simulate(cfg, 5), simulate(cfg, 6)
    assert np.array_equal(a.camera, b.camera) and np.array_equal(a.tips, b.tips) and a.events == b.events
    assert not np.array_equal(a.camera, c.camera)
    # the tools' and the layout's streams are the policy's: the same field of view and trocars
    p = simulate(SynthConfig(seconds=8.0, **DEMO), 5)
    assert p.circle == a.circle and np.array_equal(p.entries_world, a.entries_world)


def test_inside_world_and_moves_are_human():
    cfg = SynthConfig(seconds=30.0, camera="human", **DEMO)
    kinds = set()
    for seed in (0, 1):
        tr = simulate(cfg, seed)
        h, w = tr.world_size
        pts = _apply(tr.camera[:, None], _frame_corners(cfg.size)[None])  # (n, 4, 2) world px
        assert pts.min() >= 0 and pts[..., 0].max() <= w - 1 and pts[..., 1].max() <= h - 1
        assert not np.isnan(tr.camera).any()
        kinds |= {e["kind"] for e in tr.events}
        moves = [e for e in tr.events if e["kind"] in ("recenter", "zoom_in")]
        assert moves and all(e["pulses"] >= 2 for e in moves)  # at least a sub-move and its correction
    assert {"recenter", "fidget"} <= kinds


def _peak_hz(x: np.ndarray, fps: float, band: tuple[float, float]) -> float:
    x = x - x.mean(axis=0)
    spec = (np.abs(np.fft.rfft(x * np.hanning(len(x))[:, None], axis=0)) ** 2).sum(axis=1)
    f = np.fft.rfftfreq(len(x), 1.0 / fps)
    m = (f >= band[0]) & (f <= band[1])
    return float(f[m][np.argmax(spec[m])])


def test_breathing_and_heartbeat_in_the_truth():
    # a camera assistant that never moves (no re-centring, no zoom, no fidgets, no drift): what is left is the
    # hand's tremor, breathing and heartbeat, all of it camera motion over the tissue, so in the ground truth
    cfg = SynthConfig(seconds=40.0, camera="human", n_tools=1, policy=CameraPolicy(recenter_threshold=5.0,
                      zoom_in_prob=0.0), hand=HandMotion(fidget_rate=0.0, drift=0.0), **DEMO)
    tr = simulate(cfg, 2)
    assert not tr.events
    centre = tr.params[:, :2]
    assert 0.2 <= _peak_hz(centre, cfg.fps, (0.05, 0.8)) <= 0.34
    # the frame-to-frame truth (dn = 1): the heartbeat's pulsation peaks at 1-1.5 Hz above the breathing band
    duv = ground_truth_duv(tr.camera, 1, tr.crop_box).reshape(-1, 8)
    assert 0.95 <= _peak_hz(np.cumsum(duv, axis=0), cfg.fps, (0.7, 2.5)) <= 1.55
    assert 0.2 <= _peak_hz(np.cumsum(duv, axis=0), cfg.fps, (0.05, 0.8)) <= 0.34


def test_issue25_targets_small():
    """The world's truth moves like real footage: low step-to-step correlation, Taylor extrapolation worse than
    no motion on anchors, O(2) worse than O(1) (4 videos x 30 s at the demo's settings, sigma from 3)."""
    cfg = SynthConfig(seconds=30.0, camera="human", **DEMO)
    parts = []
    for seed in range(4):
        tr = simulate(cfg, 100 + seed)
        duv = ground_truth_duv(tr.camera, 5, tr.crop_box)
        parts.append(MotionTable(np.full(len(duv), f"v{seed}", dtype=object), np.arange(len(duv)), 5, duv, None))
    s = shape_of(MotionTable.concat(parts), train_videos=["v0", "v1", "v2"])
    assert s.correlation_median <= 0.6
    assert s.o1_over_zero >= 1.15
    assert s.o2_over_o1 >= 1.2
    assert 0.05 <= s.anchor_share <= 0.45
