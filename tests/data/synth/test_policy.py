"""The camera policy piece by piece (the camera assistant's reaction, its min-jerk moves and zoom-in; the
instruments' steps) and its statistics over whole simulated videos."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from endomotion import WORK_SIZE
from endomotion.data.synth import CameraPolicy, SynthConfig, min_jerk, simulate, still_fraction, video_seeds
from endomotion.data.synth.camera import _apply, _frame_corners
from endomotion.data.synth.policy import CameraAssistant, CameraMove, Instrument, Instruments, Scene
from endomotion.fov.crop import Circle, crop_box_for_circle

from .conftest import SMALL

# no zoom-out, no roll: a re-centring is a pure pan
PAN_ONLY = CameraPolicy(zoom_out_prob=0.0, wide_zoom_out_prob=0.0, roll_prob=0.0, zoom_in_prob=0.0)


def _scene(policy: CameraPolicy = PAN_ONLY) -> tuple[SynthConfig, Scene]:
    cfg = SynthConfig(size=SMALL, policy=policy)
    h, w = SMALL
    box = crop_box_for_circle(Circle((w - 1) / 2, (h - 1) / 2, 0.6 * h), SMALL, out_size=WORK_SIZE)
    return cfg, Scene.for_crop(cfg, box)


def _world_at(assistant: CameraAssistant, rho: float) -> np.ndarray:
    """The world point seen ``rho`` half-diagonals right of the crop centre by the current camera."""
    sc = assistant.scene
    return _apply(assistant.T, sc.crop_center + np.array([rho * sc.half_diagonal, 0.0]))


def _run(assistant: CameraAssistant, tip: np.ndarray, frames, working_since: int | None = None) -> None:
    for i in frames:
        assistant.advance(i)
        assistant.step(i, tip, 0, working_since)


class TestCameraAssistant:
    def test_still_while_the_tip_is_centred(self):
        cfg, sc = _scene()
        a = CameraAssistant(sc, cfg.policy, np.random.default_rng(0))
        T0 = a.T.copy()
        _run(a, _world_at(a, 0.1), range(50))
        assert a.move is None and a.off_since is None and not a.events
        assert np.array_equal(a.T, T0)  # bit for bit: exactly zero ground truth

    def test_reacts_after_the_delay(self):
        cfg, sc = _scene()
        a = CameraAssistant(sc, cfg.policy, np.random.default_rng(1))
        tip = _world_at(a, 0.1)
        _run(a, tip, range(10))
        tip = _world_at(a, 0.6)  # the tool leaves the comfort zone at frame 10
        i = 10
        while a.move is None:
            _run(a, tip, [i])
            if i == 10:
                assert a.off_since == 10
                lo, hi = (round(d * cfg.fps) for d in cfg.policy.reaction_delay)
                assert lo <= a.delay <= hi
                delay = a.delay
            i += 1
            assert i < 100
        ev = a.events[-1]
        assert ev["kind"] == "recenter" and ev["trigger"] == 10 and ev["start"] == 10 + delay
        assert ev["offset"] == pytest.approx(0.6, abs=1e-6) and a.off_since is None
        _run(a, tip, range(i, ev["end"] + 1))  # the move ends: the tip is near the centre again
        assert a.move is None
        off = np.linalg.norm(_apply(np.linalg.inv(a.T), tip) - sc.crop_center) / sc.half_diagonal
        assert off <= cfg.policy.recenter_residual + 1e-3

    def test_clock_resets_when_the_tip_comes_back(self):
        cfg, sc = _scene()
        a = CameraAssistant(sc, cfg.policy, np.random.default_rng(2))
        centred, out = _world_at(a, 0.1), _world_at(a, 0.6)
        _run(a, out, range(3))
        assert a.off_since == 0
        _run(a, centred, [3])
        assert a.off_since is None
        _run(a, out, range(4, 4 + round(cfg.policy.reaction_delay[0] * cfg.fps) - 1))
        assert a.move is None and not a.events

    def test_move_follows_min_jerk(self):
        cfg, sc = _scene()
        a = CameraAssistant(sc, cfg.policy, np.random.default_rng(3))
        tip = _world_at(a, 0.7)
        i = 0
        while a.move is None:
            _run(a, tip, [i])
            i += 1
        m = a.move
        s = []
        for j in range(m.start + 1, m.start + m.length + 1):
            a.advance(j)
            s.append(np.linalg.norm(a.center - m.c0) / np.linalg.norm(m.c1 - m.c0))
        tau = np.arange(1, m.length + 1) / m.length
        np.testing.assert_allclose(s, min_jerk(tau), atol=1e-9)
        assert a.move is None and a.zoom_clock == m.start + m.length

    def test_still_mode_never_moves(self):
        cfg, sc = _scene()
        a = CameraAssistant(sc, cfg.policy, np.random.default_rng(4), still=True)
        _run(a, _world_at(a, 0.9), range(100))
        assert a.move is None and not a.events

    def test_zooms_in_on_a_working_tool(self):
        pol = dataclasses.replace(PAN_ONLY, zoom_in_prob=1.0, zoom_in_after=(0.4, 0.4))
        cfg, sc = _scene(pol)
        a = CameraAssistant(sc, pol, np.random.default_rng(5))
        assert a.zoom_wait == 10
        tip = _world_at(a, 0.05)
        _run(a, tip, range(10), working_since=None)  # relocating: no zoom
        assert not a.events
        _run(a, tip, range(10, 21), working_since=10)
        ev = a.events[-1]
        assert ev["kind"] == "zoom_in" and ev["start"] == 20
        lo, hi = pol.zoom_factor
        assert lo - 1e-9 <= ev["zoom"][1] / ev["zoom"][0] <= hi + 1e-9


def test_camera_move_pose():
    m = CameraMove(10, 4, np.array([0.0, 0.0]), np.array([8.0, -4.0]), 1.0, 1.5, 0.0, 0.1)
    c, z, r = m.pose(12)
    s = float(min_jerk(0.5))
    np.testing.assert_allclose(c, [8.0 * s, -4.0 * s])
    assert z == pytest.approx(1.5 ** s) and r == pytest.approx(0.1 * s)
    assert not m.done(13) and m.done(14)
    c, z, r = m.pose(20)
    assert np.array_equal(c, m.c1) and (z, r) == (1.5, 0.1)


class TestInstrument:
    def _tool(self, seed: int, assist: bool = False) -> tuple[Instrument, Scene, np.ndarray]:
        cfg, sc = _scene()
        T = CameraAssistant(sc, cfg.policy, np.random.default_rng(0)).T
        rng = np.random.default_rng(seed)
        return Instrument(sc, cfg.tool_motion, rng, 0.3, assist, T, cfg.policy.recenter_threshold), sc, T

    @pytest.mark.parametrize("seed,assist", [(0, False), (1, False), (2, True)])
    def test_step_stays_in_bounds(self, seed, assist):
        t, sc, T = self._tool(seed, assist)
        tm = t.motion
        tips, jaws, anchors = [], [], []
        for i in range(750):
            tip, jaw, _ = t.step(i, T)
            tips.append(tip)
            jaws.append(jaw)
            anchors.append(t.anchor(i))
        tips, jaws, anchors = np.array(tips), np.array(jaws), np.array(anchors)
        geo = sc.geo
        assert np.all(anchors >= geo.tip_lo - 1e-9) and np.all(anchors <= geo.tip_hi + 1e-9)
        wobble = (tm.jitter + tm.stroke) * sc.frame_width
        assert np.all(np.abs(tips - anchors) <= wobble + 1e-9)
        assert jaws.min() >= 0.0 and jaws.max() <= 1.0
        assert len(np.unique(anchors.round(6), axis=0)) > 20  # it relocates

    def test_relocation_is_min_jerk_and_closes_the_jaws(self):
        t, sc, T = self._tool(3)
        i = 0
        while not t.relocating(i):
            t.step(i, T)
            i += 1
        start, length = t.move_start, t.move_len
        assert start == i - 1 and length >= 2
        a0, a1 = t.a0.copy(), t.a1.copy()
        for j in range(start, start + length):
            s = float(min_jerk((j - start) / length))
            np.testing.assert_allclose(t.anchor(j), a0 + (a1 - a0) * s)
        mid = start + length // 2
        assert t.moving_weight(mid) > 0.5 and t.jaw(mid) <= 1.0 - t.moving_weight(mid) + 1e-12
        assert t.working_since(start) is None and t.working_since(start + length) == start + length


def test_instruments_follow_the_active_tool():
    cfg, sc = _scene()
    T = CameraAssistant(sc, cfg.policy, np.random.default_rng(0)).T
    tools = Instruments.place(sc, cfg.tool_motion, cfg.policy, 2, np.random.default_rng(1), np.random.default_rng(2), T)
    assert [t.assist for t in tools.tools] == [False, True]
    seen = set()
    for i in range(3000):
        tips, jaw, active = tools.step(i, T)
        assert tips.shape == (2, 2) and jaw.shape == (2,)
        seen.add(active)
    assert seen == {0, 1}  # the assisting tool takes over now and then





@pytest.mark.parametrize("seed", [0, 1])
def test_policy_statistics(seed):
    cfg = SynthConfig(size=SMALL, seconds=30.0)
    tr = simulate(cfg, video_seeds(seed, 1)[0])
    frac = still_fraction(tr.camera, cfg.step)
    assert 0.6 <= frac <= 0.85, frac
    rec = [e for e in tr.events if e["kind"] == "recenter"]
    assert rec, tr.events
    off = tr.tip_offsets()
    before = np.mean([off[e["start"], e["tool"]] for e in rec])
    after = np.mean([off[e["end"], e["tool"]] for e in rec])
    assert after < 0.5 * before, (before, after)
    assert before > cfg.policy.recenter_threshold
    for e in rec:  # the camera reacts after the delay, not before
        assert e["start"] - e["trigger"] >= round(cfg.policy.reaction_delay[0] * cfg.fps) - 1


@pytest.mark.slow
def test_camera_stays_inside_the_world():
    cfg = SynthConfig(size=SMALL, seconds=60.0)
    for s in video_seeds(3, 3):
        tr = simulate(cfg, s)
        pts = np.stack([_apply(T, _frame_corners(SMALL)) for T in tr.camera])
        hw, ww = tr.world_size
        assert pts[..., 0].min() >= 0 and pts[..., 1].min() >= 0
        assert pts[..., 0].max() <= ww - 1 and pts[..., 1].max() <= hw - 1
        e = tr.entries_world  # trocars lie outside the world plane: never in view
        assert np.all((e[:, 0] < 0) | (e[:, 0] > ww - 1) | (e[:, 1] < 0) | (e[:, 1] > hw - 1))


def test_policy_without_tools_follows_an_invisible_target():
    tr = simulate(SynthConfig(size=SMALL, seconds=30.0, n_tools=0), video_seeds(0, 1)[0])
    assert tr.n_tools == 0 and tr.tips.shape == (tr.n_frames, 0, 2)
    assert tr.events and 0.5 < still_fraction(tr.camera, 5) < 0.9
    assert all(e["tool"] == -1 for e in tr.events)


def test_still_camera_policy_mode_never_moves():
    tr = simulate(SynthConfig(size=SMALL, seconds=20.0, camera="still", n_tools=2), 8)
    assert still_fraction(tr.camera, 1) == 1.0 and not tr.events
    assert np.ptp(tr.tips[:, 0, 0]) > 10
