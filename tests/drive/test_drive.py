"""Closed-loop drives (`endomotion drive`, docs/closed-loop.md): every controller runs and writes drive.json; a static
camera never moves; the reactive servo keeps a wandering tip more central than a static camera; the instruments are
the same for every controller; the scope holder's limits hold; the twist -> pose mapping has the law's signs and the
feed-forward gain realises a predicted pan in its horizon; the learned controller runs on a hand-wired checkpoint;
bad input is a one-line error."""

from __future__ import annotations

import json
import math
import subprocess
import sys

import numpy as np
import pytest

from endomotion.cli import main
from endomotion.drive.controllers import rate_of_twist
from endomotion.drive.limits import PoseLimiter, PoseRate, ScopeGeometry, ScopeLimits
from endomotion.drive.run import DriveConfig, drive, feedforward_gain
from endomotion.drive.world import World

KEYS = {"controller", "seed", "seconds", "frames", "tip_in_view", "tip_central", "centring_error", "shaking",
        "path_px", "moves_per_min", "latency_ms"}
SIZE = (240, 426)  # small frames: the tests render little


@pytest.fixture(scope="module")
def runs():
    """static / scripted / reactive on one seed, 12 s (no rendering: none of them looks at images)."""
    return {c: drive(DriveConfig(controller=c, seed=1, seconds=12.0, size=SIZE)) for c in
            ("static", "scripted", "reactive")}


def test_every_controller_writes_drive_json(tmp_path):
    for c in ("static", "scripted", "reactive"):
        res = drive(DriveConfig(controller=c, seed=3, seconds=2.0, size=SIZE), out=tmp_path / c)
        m = json.loads((tmp_path / c / "drive.json").read_text())
        assert KEYS <= set(m) and m["controller"] == c and m["frames"] == 50 and m["seed"] == 3
        assert 0 <= m["tip_in_view"] <= 1 and m["latency_ms"] is None
        assert (tmp_path / c / "timeline.png").stat().st_size > 1000 and (tmp_path / c / "timeline.npz").is_file()
        assert set(res.outputs) == {"drive.json", "timeline.png", "timeline.npz"}


def test_static_never_moves(runs):
    r = runs["static"]
    assert r.summary["path_px"] == 0.0 and r.summary["shaking"] == 0.0 and r.summary["moves_per_min"] == 0.0
    assert np.all(r.camera == r.camera[0])


def test_reactive_keeps_the_tip_more_central_than_static(runs):
    s, r = runs["static"].summary, runs["reactive"].summary
    assert s["tip_in_view"] < 0.5  # the surgeon's tip wanders out of a fixed view on this seed
    assert r["centring_error"] < 0.6 * s["centring_error"] and r["tip_in_view"] > s["tip_in_view"]
    assert r["tip_central"] > s["tip_central"] and r["path_px"] > 0


def test_instruments_do_not_depend_on_the_camera(runs, tmp_path):
    ref = runs["static"]
    for c in ("scripted", "reactive"):
        assert np.array_equal(runs[c].tips_world, ref.tips_world) and np.array_equal(runs[c].active, ref.active)
    assert not np.array_equal(runs["scripted"].camera, ref.camera)


@pytest.mark.parametrize("controller", ["scripted", "reactive"])
def test_pose_limits_hold(runs, controller):
    r = runs[controller]
    lim = ScopeLimits()
    world = World.create(1, 1.0, config=_synth())
    P, fps = world.geometry.px_per_rad, world.fps
    c, z, roll = r.params[:, :2], r.params[:, 2], r.params[:, 3]
    v = np.diff(c, axis=0) * fps
    a = np.diff(v, axis=0) * fps
    tol = 1 + 1e-6
    assert np.linalg.norm(v, axis=1).max() <= math.radians(lim.pan_tilt_deg_s) * P * tol
    assert np.linalg.norm(a, axis=1).max() <= math.radians(lim.pan_tilt_deg_s2) * P * tol
    assert np.abs(np.diff(roll)).max() * fps <= math.radians(lim.roll_deg_s) * tol
    ins = np.abs(np.diff(world.geometry.working_distance_m / z)) * fps  # insertion speed, m/s
    assert ins.max() <= lim.insertion_mm_s * 1e-3 * 1.05  # (the limit is applied to the log-zoom rate)
    if controller == "scripted":  # the teacher's moves reach the speed limit
        assert np.linalg.norm(v, axis=1).max() > 0.5 * math.radians(lim.pan_tilt_deg_s) * P


def _synth():
    from endomotion.data.synth import SynthConfig

    return SynthConfig(size=SIZE, camera="human")


def test_limiter_ramps_and_caps():
    geo = ScopeGeometry(f_src=300.0)
    lim = PoseLimiter(ScopeLimits(), geo, 0.04)
    want = PoseRate(np.array([1e6, 0.0]), 0.0, 0.0)
    speeds = [float(np.linalg.norm(lim.limit(want, 1.0).center)) for _ in range(50)]
    assert np.allclose(np.diff(speeds[:5]), lim.a_center * 0.04)  # accelerating at the limit
    assert max(speeds) == pytest.approx(lim.v_center)


def test_twist_mapping_has_the_laws_signs_and_the_feedforward_gain():
    from endomotion.live.assistant import LiveConfig, intrinsics_for
    from endomotion.servo import HomographyServo, TrocarScope

    w = World.create(3, 1.0, config=_synth())
    geo, box = w.scene.geo, w.box
    law = HomographyServo(intrinsics_for(box, w.config.size, w.traj.circle, LiveConfig()), gain=1.0, depth=0.1)
    A = box.source_to_crop()
    c0, z0, r0 = geo.wc, 1.2, 0.05
    for axis, d in enumerate([(np.array([2.0, 0]), 0, 0), (np.array([0, 2.0]), 0, 0), (np.zeros(2), 0.02, 0),
                              (np.zeros(2), 0, 0.02)]):
        G = A @ np.linalg.inv(geo.T(c0, z0, r0)) @ geo.T(c0 + d[0], z0 * math.exp(d[1]), r0 + d[2]) @ np.linalg.inv(A)
        tw = TrocarScope().project(law.twist(G / G[2, 2]), (0, 0, 0, 0.1)).twist
        rate = rate_of_twist(tw.v, tw.w, z0, r0, w.geometry)
        got = np.array([*rate.center, rate.log_zoom, rate.roll]) / np.array([2.0, 2.0, 0.02, 0.02])  # per unit move
        assert got[axis] > 0.5 and np.abs(np.delete(got, axis)).max() < 0.2 * got[axis]  # the move's sign dominates
    # the feed-forward gain: a predicted pan of 10 px, held for the horizon, moves the view 10 px
    h = 0.2
    gain = feedforward_gain(w, 0.0, h)
    duv = np.zeros((4, 2))
    duv[:, 0] = 10.0
    law = HomographyServo(law.intrinsics, gain=gain, depth=0.1)
    tw = TrocarScope().project(law.twist_from_duv(duv), (0, 0, 0, 0.1)).twist
    moved_px = rate_of_twist(tw.v, tw.w, 1.0, 0.0, w.geometry).center[0] * h * 320 / box.w
    assert moved_px == pytest.approx(10.0, rel=0.02) and 1.5 < gain < 3.5


@pytest.fixture(scope="module")
def hand_wired(tmp_path_factory):
    import torch

    from endomotion.prediction.checkpoint import save_predictor

    from ..conftest import last_motion_predictor

    torch.manual_seed(0)
    p = tmp_path_factory.mktemp("drive_ck") / "p.pt"
    save_predictor(p, last_motion_predictor(recall=4), {"dn": 2, "dc": 2, "input_size": [48, 64], "sigma": 1.0,
                                                        "fps": 25.0})
    return p


def test_learned_runs_with_a_hand_wired_checkpoint(hand_wired, tmp_path, runs):
    cfg = DriveConfig(controller="learned", seed=1, seconds=2.0, size=SIZE, backend="torch")
    res = drive(cfg, checkpoint=hand_wired, out=tmp_path / "l", video=True)
    m = json.loads((tmp_path / "l" / "drive.json").read_text())
    assert KEYS <= set(m) and m["predictions"] > 10 and m["latency_ms"]["p99"] > 0
    assert sum(m["servo"].values()) == m["predictions"] and (tmp_path / "l" / "drive.mp4").stat().st_size > 1000
    assert m["frames"] == 50 and m["preroll_frames"] == 75 and m["first_prediction_frame"] < 75
    assert np.array_equal(res.tips_world, runs["static"].tips_world[:125])  # the same surgeon


def _one_line_error(capsys) -> str:
    err = capsys.readouterr().err.strip()
    assert err.startswith("error: ") and "\n" not in err and "Traceback" not in err, err
    return err


def test_cli_errors(tmp_path, capsys):
    assert main(["drive", "--controller", "learned", "--seconds", "1", "--out", str(tmp_path / "x")]) == 2
    assert "--checkpoint" in _one_line_error(capsys)
    assert main(["drive", "--controller", "learned", "--checkpoint", str(tmp_path / "nope.pt"), "--out",
                 str(tmp_path / "x")]) == 2
    assert "does not exist" in _one_line_error(capsys)
    assert main(["drive", "--controller", "static", "--seconds", "1", "--size", "426x240", "--out",
                 str(tmp_path / "s")]) == 0
    capsys.readouterr()
    assert main(["drive", "--controller", "static", "--seconds", "1", "--out", str(tmp_path / "s")]) == 2
    assert "--overwrite" in _one_line_error(capsys)
    assert not (tmp_path / "x").exists()


def test_drive_help_does_not_import_torch():
    r = subprocess.run([sys.executable, "-c", "import sys; from endomotion.cli import main\n"
                        "try:\n    main(['drive', '--help'])\nexcept SystemExit:\n    pass\n"
                        "print('torch' in sys.modules, file=sys.stderr)"], capture_output=True, text=True, timeout=300)
    assert r.stderr.strip().endswith("False"), r.stderr
