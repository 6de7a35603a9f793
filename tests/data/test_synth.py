"""Synthetic laparoscopy videos: files, exact ground truth (checked by warping decoded frames), sign
conventions, still mode, determinism, camera-policy statistics and resumability."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest
import torch

from endomotion.data.synth import (
    SIDECAR_KEY,
    SynthConfig,
    camera_matrix,
    ground_truth_duv,
    is_complete,
    simulate,
    still_fraction,
    synthesize,
    synthesize_video,
    video_seeds,
)
from endomotion.errors import ConfigError
from endomotion.fov.crop import CropBox, apply_crop
from endomotion.geometry import warp_to_reference
from endomotion.io.motion_table import read_motion_table
from endomotion.io.video import iter_frames, probe

SMALL = (360, 640)
SHARED = Path(__file__).resolve().parents[2] / ".." / "shared" / "data"


def _world_center(cfg: SynthConfig) -> tuple[float, float]:
    h, w = cfg.size
    wh, ww = round(h * cfg.world_scale), round(w * cfg.world_scale)
    return (ww - 1) / 2.0, (wh - 1) / 2.0


def _scripted_path(cfg: SynthConfig):
    """Pan right and down, zoom in, roll and a little perspective: motion in every pair."""
    cx, cy = _world_center(cfg)
    n = cfg.n_frames

    def path(i: int) -> np.ndarray:
        t = i / n
        return camera_matrix((cx + 180 * t, cy + 70 * np.sin(3 * t)), 1 + 0.3 * t, 0.1 * t, cfg.size,
                             (0.02 * t, -0.01 * t))

    return path


def _crops(path: Path, box: CropBox) -> list[torch.Tensor]:
    return [torch.from_numpy(apply_crop(f, box)).permute(2, 0, 1)[None].float() / 255.0 for f in iter_frames(path)]


def _warp_errors(frames: list[torch.Tensor], duv: np.ndarray, pairs, step: int, shift=(0.0, 0.0)):
    """Per pair: (mean abs error over the valid warped region, its median, error without warping)."""
    out = []
    for t in pairs:
        a, b = frames[t], frames[t + step]
        d = torch.from_numpy(np.asarray(duv[t], dtype=np.float32))[None].clone()
        d[..., 0] += shift[0]
        d[..., 1] += shift[1]
        wb = warp_to_reference(b, d)
        valid = warp_to_reference(torch.ones_like(b[:, :1]), d) > 0.999
        err = (wb - a).abs().mean(1, keepdim=True)[valid]
        out.append((err.mean().item(), err.median().item(), (b - a).abs().mean().item()))
    return np.array(out)


def _sidecar(v) -> dict:
    return json.loads(Path(v.sidecar_path).read_text())[SIDECAR_KEY]


# ------------------------------------------------------------------------------------------------------
# shared renders (module scope keeps the suite fast)
# ------------------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def policy_video(tmp_path_factory):
    cfg = SynthConfig(size=SMALL, seconds=3.0, n_tools=2)
    return synthesize_video(tmp_path_factory.mktemp("policy"), "pol", cfg, seed=7)


@pytest.fixture(scope="module")
def clean_scripted(tmp_path_factory):
    cfg = SynthConfig(size=SMALL, seconds=3.0, n_tools=0, deformation=False, noise=0.0, flicker=0.0)
    v = synthesize_video(tmp_path_factory.mktemp("clean"), "clean", cfg, seed=5, camera_path=_scripted_path(cfg))
    return v, _crops(v.video_path, CropBox.from_dict(_sidecar(v)["crop_box"]))


@pytest.fixture(scope="module")
def busy_scripted(tmp_path_factory):
    cfg = SynthConfig(size=SMALL, seconds=3.0, n_tools=2)
    v = synthesize_video(tmp_path_factory.mktemp("busy"), "busy", cfg, seed=9, camera_path=_scripted_path(cfg))
    return v, _crops(v.video_path, CropBox.from_dict(_sidecar(v)["crop_box"]))


# ------------------------------------------------------------------------------------------------------
# files
# ------------------------------------------------------------------------------------------------------


def test_outputs_exist_with_right_shapes(policy_video):
    v = policy_video
    cfg = v.config
    n = cfg.n_frames
    for p in (v.video_path, v.motion_path, v.sidecar_path, v.camera_path):
        assert Path(p).is_file()
    info = probe(v.video_path, count=True)
    assert (info.height, info.width, info.frame_count) == (*SMALL, n)
    assert info.fps == pytest.approx(cfg.fps)

    table = read_motion_table(v.motion_path)
    assert len(table) == n - cfg.step
    assert np.all(table.step == cfg.step)
    assert np.array_equal(table.frame, np.arange(n - cfg.step))
    assert set(table.video.astype(str)) == {"pol"}
    assert table.metadata["producer"] == "endomotion synth"
    assert table.metadata["estimator"] == "truth"
    assert table.metadata["resolution"] == "240x320"
    assert table.valid.all()

    meta = _sidecar(v)
    assert meta["version"] == 1 and meta["video"] == "pol" and meta["seed"] == 7
    assert meta["size"] == list(SMALL) and meta["frames"] == n and meta["fps"] == cfg.fps
    assert set(meta["circle"]) == {"center_x", "center_y", "radius"}
    assert CropBox.from_dict(meta["crop_box"]) == v.crop_box
    assert meta["camera"] == "policy"
    assert SynthConfig.from_dict(meta["config"]) == cfg

    T = np.load(v.camera_path)
    assert T.shape == (n, 3, 3) and T.dtype == np.float64
    assert np.array_equal(T, v.camera)
    assert v.tips.shape == (n, 2, 2) and v.tips_crop().shape == (n, 2, 2)
    np.testing.assert_allclose(ground_truth_duv(T, cfg.step, v.crop_box), table.duv, atol=1e-4)


def test_overlay_only_outside_the_circle():
    cfg = SynthConfig(size=SMALL, seconds=0.2, noise=0.0, n_tools=1, circle_radius=(0.46, 0.5))
    from endomotion.data.synth import _Renderer

    tr = simulate(cfg, 3)
    c = tr.circle
    yy, xx = np.mgrid[: SMALL[0], : SMALL[1]]
    outside = np.hypot(xx - c.center_x, yy - c.center_y) > c.radius + 3
    with_overlay = _Renderer(cfg, tr, 3).render(0)
    plain = _Renderer(dataclasses.replace(cfg, overlay=False), tr, 3).render(0)
    assert plain[outside].max() <= 12  # black border: values ~0-10
    assert with_overlay[outside].max() > 100  # text and grey box are in the border
    inside = ~outside
    assert np.array_equal(with_overlay[inside], plain[inside])  # ... and nowhere else


# ------------------------------------------------------------------------------------------------------
# ground truth
# ------------------------------------------------------------------------------------------------------


def test_ground_truth_aligns_decoded_frames(clean_scripted):
    v, frames = clean_scripted
    table = read_motion_table(v.motion_path)
    step = v.config.step
    pairs = range(0, len(table), 9)
    assert np.all(np.abs(table.duv[list(pairs)]).max(axis=(1, 2)) > 2.0)  # the camera moves in every pair
    e = _warp_errors(frames, table.duv, pairs, step)
    assert e[:, 0].max() < 0.03, e
    assert np.all(e[:, 0] < 0.3 * e[:, 2]), e
    # the exact ground truth beats a ground truth that is off by one pixel
    for shift in ((1.0, 0.0), (0.0, 1.0), (-1.0, 0.0)):
        off = _warp_errors(frames, table.duv, pairs, step, shift)
        assert e[:, 0].mean() < off[:, 0].mean(), shift


def test_ground_truth_with_tools_and_deformation(busy_scripted):
    v, frames = busy_scripted
    table = read_motion_table(v.motion_path)
    e = _warp_errors(frames, table.duv, range(0, len(table), 9), v.config.step)
    assert np.median(e[:, 1]) < 0.03, e
    assert np.median(e[:, 0]) < 0.5 * np.median(e[:, 2]), e


def test_sign_conventions():
    cfg = SynthConfig(size=SMALL, seconds=1.0, n_tools=1)
    cx, cy = _world_center(cfg)
    box = simulate(cfg, 0).crop_box

    def gt(path):
        tr = simulate(cfg, 0, camera_path=path)
        return ground_truth_duv(tr.camera, cfg.step, box)

    pan_right = gt(lambda i: camera_matrix((cx + 3.0 * i, cy), 1.0, 0.0, cfg.size))
    assert np.all(pan_right[..., 0] > 0) and np.allclose(pan_right[..., 1], 0, atol=1e-6)
    down = gt(lambda i: camera_matrix((cx, cy + 2.0 * i), 1.0, 0.0, cfg.size))
    assert np.all(down[..., 1] > 0) and np.allclose(down[..., 0], 0, atol=1e-6)
    zoom_in = gt(lambda i: camera_matrix((cx, cy), 1.0 + 0.01 * i, 0.0, cfg.size))
    corners = np.array([[0, 0], [319, 0], [319, 239], [0, 239]], dtype=np.float64)
    # crop centre ~ image centre: corners move towards the crop's centre
    centre = corners.mean(axis=0)
    inward = np.sum(zoom_in * (centre - corners), axis=-1)
    assert np.all(inward > 0)
    zoom_out = gt(lambda i: camera_matrix((cx, cy), 1.0 - 0.005 * i, 0.0, cfg.size))
    assert np.all(np.sum(zoom_out * (centre - corners), axis=-1) < 0)


def test_ground_truth_duv_edge_cases():
    T = np.repeat(np.eye(3)[None], 6, axis=0)
    T[3:, 0, 2] = 5.0  # a jump between frames 2 and 3
    box = CropBox(0, 0, 640, 480)
    d = ground_truth_duv(T, 2, box)
    assert d.shape == (4, 4, 2)
    assert np.all(d[0] == 0) and np.all(d[3] == 0)  # exactly zero where the camera did not move
    assert np.allclose(d[1][:, 0], 5.0 * 320 / 640) and np.allclose(d[1][:, 1], 0)
    assert ground_truth_duv(T, 6, box).shape == (0, 4, 2)
    with pytest.raises(ValueError):
        ground_truth_duv(T, 0, box)


# ------------------------------------------------------------------------------------------------------
# still camera, determinism
# ------------------------------------------------------------------------------------------------------


def test_still_mode(tmp_path):
    cfg = SynthConfig(size=SMALL, seconds=2.0, camera="still", n_tools=2, noise=0.0, flicker=0.0)
    v = synthesize_video(tmp_path, "still", cfg, seed=3)
    table = read_motion_table(v.motion_path)
    assert np.all(table.duv == 0.0)
    assert still_fraction(v.camera, 1) == 1.0
    assert np.linalg.norm(v.tips[-1] - v.tips[0], axis=-1).max() > 5.0  # the tools move
    box = CropBox.from_dict(_sidecar(v)["crop_box"])
    frames = [apply_crop(f, box).astype(np.int16) for f in iter_frames(v.video_path)]
    diffs = [np.abs(frames[t + 10] - frames[t]).mean() for t in range(0, len(frames) - 10, 10)]
    assert min(diffs) > 0.5  # the scene moves although the camera does not


def test_determinism(tmp_path):
    cfg = SynthConfig(size=SMALL, seconds=1.2, n_tools=1)
    a = synthesize_video(tmp_path / "a", "v", cfg, seed=11)
    b = synthesize_video(tmp_path / "b", "v", cfg, seed=11)
    c = synthesize_video(tmp_path / "c", "v", cfg, seed=12)
    ta, tb = read_motion_table(a.motion_path), read_motion_table(b.motion_path)
    assert np.array_equal(ta.duv, tb.duv) and np.array_equal(a.camera, b.camera)
    fa, fb, fc = (next(iter_frames(x.video_path)) for x in (a, b, c))
    assert np.array_equal(fa, fb)
    assert not np.array_equal(fa, fc)
    assert a.circle != c.circle
    # the trajectory alone is reproducible too, and depends on the seed
    long = SynthConfig(size=SMALL, seconds=20.0)
    assert np.array_equal(simulate(long, 4).camera, simulate(long, 4).camera)
    assert not np.array_equal(simulate(long, 4).camera, simulate(long, 5).camera)


def test_video_seeds_disjoint():
    s1, s2 = video_seeds(1, 4), video_seeds(2, 4)
    assert len(set(s1)) == 4 and not set(s1) & set(s2)
    assert video_seeds(1, 4) == s1 and video_seeds(1, 2) == s1[:2]


# ------------------------------------------------------------------------------------------------------
# camera policy
# ------------------------------------------------------------------------------------------------------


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


def test_camera_stays_inside_the_world():
    from endomotion.data.synth import _apply, _frame_corners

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


# ------------------------------------------------------------------------------------------------------
# resumability, config
# ------------------------------------------------------------------------------------------------------


def test_synthesize_resumes(tmp_path):
    cfg = SynthConfig(size=(180, 320), n_tools=1)
    calls = []
    vids = synthesize(tmp_path, videos=2, seconds=1.0, seed=4, config=cfg, progress=lambda d, t: calls.append((d, t)))
    assert [v.video_id for v in vids] == ["synth_000", "synth_001"]
    assert calls[-1] == (50, 50) and not any(v.skipped for v in vids)
    mtimes = {p.name: p.stat().st_mtime_ns for p in tmp_path.iterdir()}
    assert len(mtimes) == 8  # mp4, motion.parquet, camera.npy, json per video

    again = synthesize(tmp_path, videos=2, seconds=1.0, seed=4, config=cfg)
    assert all(v.skipped for v in again)
    assert {p.name: p.stat().st_mtime_ns for p in tmp_path.iterdir()} == mtimes
    assert np.array_equal(again[1].camera, np.load(vids[1].camera_path))

    (tmp_path / "synth_001.json").unlink()
    third = synthesize(tmp_path, videos=2, seconds=1.0, seed=4, config=cfg)
    assert third[0].skipped and not third[1].skipped
    assert (tmp_path / "synth_001.json").is_file()
    assert (tmp_path / "synth_001.mp4").stat().st_mtime_ns != mtimes["synth_001.mp4"]
    assert (tmp_path / "synth_000.mp4").stat().st_mtime_ns == mtimes["synth_000.mp4"]
    # another duration is another video
    assert not is_complete(tmp_path, "synth_000", SynthConfig(size=(180, 320), n_tools=1, seconds=2.0),
                           third[0].seed)


class _RecordingProgress:
    """The task/advance interface of endomotion.utils.progress.Progress."""

    def __init__(self):
        self.tasks, self.advanced = [], 0

    def task(self, description, total=None):
        self.tasks.append((description, total))
        return len(self.tasks) - 1

    def advance(self, task, n=1):
        self.advanced += n

    def update(self, task, *, total=None, description=None):
        pass


def test_progress_interfaces(tmp_path):
    cfg = SynthConfig(size=(180, 320), n_tools=1)
    rec = _RecordingProgress()
    synthesize(tmp_path, videos=2, seconds=0.4, seed=1, config=cfg, progress=rec)
    assert rec.tasks == [("synthesize synth", 20)] and rec.advanced == 20
    rec2 = _RecordingProgress()
    synthesize(tmp_path, videos=2, seconds=0.4, seed=1, config=cfg, progress=rec2)  # all skipped
    assert rec2.advanced == 20
    with pytest.raises(TypeError):
        synthesize(tmp_path / "x", videos=1, seconds=0.4, seed=1, config=cfg, progress=object())


def test_config_round_trip_and_errors():
    cfg = SynthConfig(size=SMALL, n_tools=1, texture=["a.png"])
    d = cfg.to_dict()
    assert json.loads(json.dumps(d)) == d
    assert SynthConfig.from_dict(json.loads(json.dumps(d))) == cfg
    assert SynthConfig.from_dict({"policy": {"recenter_threshold": 0.4}}).policy.recenter_threshold == 0.4
    with pytest.raises(ConfigError):
        SynthConfig.from_dict({"bogus": 1})
    with pytest.raises(ConfigError):
        SynthConfig.from_dict({"policy": {"bogus": 1}})
    with pytest.raises(ConfigError):
        SynthConfig(camera="moving")
    with pytest.raises(ConfigError):
        SynthConfig.from_dict({"step": "five"})


@pytest.mark.skipif(not (SHARED / "endo_crops_240x320.npy").is_file(), reason="shared test data absent")
def test_texture_from_npy():
    from endomotion.data.synth import _Renderer

    cfg = SynthConfig(size=(180, 320), seconds=0.2, texture=[str(SHARED / "endo_crops_240x320.npy")],
                      overlay=False, n_tools=0)
    tr = simulate(cfg, 2)
    r = _Renderer(cfg, tr, 2)
    src = np.load(SHARED / "endo_crops_240x320.npy")
    assert r.world.shape == (*tr.world_size, 3)
    np.testing.assert_allclose(r.world.reshape(-1, 3).mean(0), src.reshape(-1, 3).mean(0), atol=25)
    assert r.render(0).shape == (180, 320, 3)
    with pytest.raises(ConfigError):
        _Renderer(SynthConfig(size=(180, 320), texture=["/nonexistent.png"]), tr, 2)
