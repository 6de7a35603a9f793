"""The independently moving tissue flap (``SynthConfig.flap``): off by default without changing any video, a region
of about the requested area when on, moving over the background while the ground truth stays the camera's."""

from __future__ import annotations

import json

import numpy as np
import pytest

from endomotion.data.synth import SynthConfig, simulate, synthesize_video
from endomotion.data.synth.render import _Renderer
from endomotion.errors import ConfigError
from endomotion.io.motion_table import read_motion_table

SIZE = (180, 320)


def _frames(cfg: SynthConfig, tr, seed, n: int) -> list[np.ndarray]:
    r = _Renderer(cfg, tr, seed)
    return [r.render(i) for i in range(n)]


def _crop(img: np.ndarray, box) -> np.ndarray:
    return img[box.y0 : box.y0 + box.h, box.x0 : box.x0 + box.w]


def test_flap_off_leaves_videos_and_sidecar_config_unchanged():
    base = SynthConfig(size=SIZE, seconds=1.0, n_tools=1)
    off = SynthConfig(size=SIZE, seconds=1.0, n_tools=1, flap=0.0, flap_px=99.0)
    assert off.to_dict() == base.to_dict()  # flap fields are left out: old sidecars still match (is_complete)
    assert "flap" not in base.to_dict()
    on = SynthConfig(size=SIZE, seconds=1.0, n_tools=1, flap=0.3)
    assert SynthConfig.from_dict(on.to_dict()) == on and on.to_dict()["flap"] == 0.3
    tr = simulate(base, 5)
    for a, b in zip(_frames(base, tr, 5, 6), _frames(off, simulate(off, 5), 5, 6)):
        assert np.array_equal(a, b)


def test_flap_config_checks():
    with pytest.raises(ConfigError):
        SynthConfig(flap=0.95)
    with pytest.raises(ConfigError):
        SynthConfig(flap=0.3, flap_px=-1.0)


def test_flap_covers_about_its_area_and_moves_over_the_background():
    seed = 9
    base = SynthConfig(size=SIZE, seconds=4.0, n_tools=0, camera="still", noise=0.0)
    cfg = SynthConfig(size=SIZE, seconds=4.0, n_tools=0, camera="still", noise=0.0, flap=0.3, flap_px=60.0)
    tr = simulate(cfg, seed)
    tr0 = simulate(base, seed)
    assert np.array_equal(tr.camera, tr0.camera)  # the flap is object motion: the camera is the same
    idx = [0, 25, 50, 75, 99]
    r, r0 = _Renderer(cfg, tr, seed), _Renderer(base, tr0, seed)
    got, ref = {}, {}
    for i in range(max(idx) + 1):
        a, b = r.render(i), r0.render(i)
        if i in idx:
            got[i], ref[i] = a, b
    box = tr.crop_box
    centroids = []
    for i in idx:
        diff = np.abs(_crop(got[i], box).astype(int) - _crop(ref[i], box)).max(axis=-1) > 3
        frac = diff.mean()
        assert 0.15 < frac < 0.45, (i, frac)  # about the requested 30 % (edge, shadow, parts like the background)
        ys, xs = np.nonzero(diff)
        centroids.append((xs.mean(), ys.mean()))
        # outside the flap and its shadow the frame is the flap-free one (same streams, same camera)
        far = np.abs(got[i].astype(int) - ref[i]).max(axis=-1) == 0
        assert far.mean() > 0.5
    c = np.array(centroids)
    assert np.abs(c - c[0]).max() > 2.0  # the flap moves over the still background
    motion = np.stack([r.flap.motion(i) for i in idx])
    assert np.abs(motion[:, :, 2] - motion[0, :, 2]).max() > 2.0


def test_flap_keeps_the_ground_truth_table(tmp_path):
    base = SynthConfig(size=SIZE, seconds=1.0, n_tools=1)
    cfg = SynthConfig(size=SIZE, seconds=1.0, n_tools=1, flap=0.3)
    a = synthesize_video(tmp_path / "a", "v", base, seed=3)
    b = synthesize_video(tmp_path / "b", "v", cfg, seed=3)
    ta, tb = read_motion_table(a.motion_path), read_motion_table(b.motion_path)
    assert np.array_equal(ta.duv, tb.duv) and np.array_equal(ta.frame, tb.frame)
    assert np.array_equal(np.load(a.camera_path), np.load(b.camera_path))
    side = json.loads(b.sidecar_path.read_text())["endomotion_synth"]
    assert side["config"]["flap"] == 0.3
