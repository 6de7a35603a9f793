"""Files of synthetic videos: outputs and their shapes, the sidecar, still mode end to end, determinism,
per-video seeds, resumability and progress reporting."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from endomotion.data.synth import (
    SynthConfig,
    ground_truth_duv,
    is_complete,
    simulate,
    still_fraction,
    synthesize,
    synthesize_video,
    video_seeds,
)
from endomotion.fov.crop import CropBox, apply_crop
from endomotion.io.motion_table import read_motion_table
from endomotion.io.video import iter_frames, probe

from .conftest import SMALL, sidecar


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

    meta = sidecar(v)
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


@pytest.mark.slow
def test_still_mode(tmp_path):
    cfg = SynthConfig(size=SMALL, seconds=2.0, camera="still", n_tools=2, noise=0.0, flicker=0.0)
    v = synthesize_video(tmp_path, "still", cfg, seed=3)
    table = read_motion_table(v.motion_path)
    assert np.all(table.duv == 0.0)
    assert still_fraction(v.camera, 1) == 1.0
    assert np.linalg.norm(v.tips[-1] - v.tips[0], axis=-1).max() > 5.0  # the tools move
    box = CropBox.from_dict(sidecar(v)["crop_box"])
    frames = [apply_crop(f, box).astype(np.int16) for f in iter_frames(v.video_path)]
    diffs = [np.abs(frames[t + 10] - frames[t]).mean() for t in range(0, len(frames) - 10, 10)]
    assert min(diffs) > 0.5  # the scene moves although the camera does not


@pytest.mark.slow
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


@pytest.mark.slow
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
