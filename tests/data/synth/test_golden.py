"""Golden hashes of the synthetic generator: fixed seeds and small sizes give byte-identical trajectories,
ground truth, sidecars and rendered frames.

Documented figures (``docs/synth.md``, the README's benchmarks) depend on the exact order of the random draws,
so a change here is a change of every synthetic video. These hashes were recorded on the single-module
generator (``data/synth.py``) before it became the ``data/synth/`` package, and must not change with a
refactoring. Update them only for a deliberate change of the generator (and then re-measure the figures).
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import numpy as np
import pytest

from endomotion.data.synth import SynthConfig, camera_matrix, ground_truth_duv, simulate, synthesize_video, video_seeds
from endomotion.data.synth.fov import random_circle, render_fov_frame
from endomotion.data.synth.render import _Renderer
from endomotion.io.motion_table import read_motion_table

SHARED = Path(__file__).resolve().parents[3] / ".." / "shared" / "data"
CROPS = SHARED / "endo_crops_240x320.npy"
SIZE = (144, 256)


def _h(*arrays: np.ndarray) -> str:
    """SHA-256 over dtype, shape and bytes of each array (first 16 hex digits)."""
    m = hashlib.sha256()
    for a in arrays:
        a = np.ascontiguousarray(a)
        m.update(f"{a.dtype.str}{a.shape}".encode())
        m.update(a.tobytes())
    return m.hexdigest()[:16]


def _hj(obj) -> str:
    return hashlib.sha256(json.dumps(obj, sort_keys=True).encode()).hexdigest()[:16]


def _trajectory_hashes(tr, step: int) -> dict[str, str]:
    duv = np.round(ground_truth_duv(tr.camera, step, tr.crop_box), 6) + 0.0  # + 0.0: no negative zeros
    return {
        "layout": _hj([tr.size, tr.world_size, tr.circle.to_dict(), tr.crop_box.to_dict(), tr.tool_width]),
        "camera": _h(tr.camera, tr.params),
        "tools": _h(tr.tips_world, tr.tips, tr.entries_world, tr.jaw, tr.active),
        "focus": _h(tr.focus_world, tr.focus),
        "events": _hj(tr.events),
        "duv": _h(duv),
    }


def _frame_hashes(cfg: SynthConfig, tr, seed, frames) -> dict[str, str]:
    """Render frames ``0 .. max(frames)`` in order (the noise draws follow the render calls)."""
    r = _Renderer(cfg, tr, seed)
    out = {"world": _h(r.world)}
    want = set(frames)
    for i in range(max(frames) + 1):
        img = r.render(i)
        if i in want:
            out[f"frame_{i}"] = _h(img)
    return out


GOLDEN = {
    "policy": {
        "camera": "cc4011703523bbeb",
        "duv": "c2373fe476a8b499",
        "events": "eff096ec55d7b320",
        "focus": "4ed6eebdb0f1deda",
        "frame_0": "5abc991f3df36bf4",
        "frame_60": "d8a55a780ed428a5",
        "frame_74": "c42e522c9063994e",
        "layout": "17c91d48c0e6746e",
        "tools": "4052526e99b13eca",
        "world": "ad29e3217b42a613",
    },
    "policy_no_tools": {
        "camera": "d4c30f2516dcfb4c",
        "duv": "0dc9775ae3f6e0d7",
        "events": "22bd56b979fb8ee5",
        "focus": "13d32b2d29101a80",
        "layout": "c8f3682b5918e586",
        "tools": "5fd11bcc64aa20df",
    },
    "policy_seedsequence": {
        "0_camera": "893faca33523c28e",
        "0_duv": "14e688f2a03c4cc5",
        "0_events": "93f6ea27f4fbb1ce",
        "0_focus": "6d674c9697c23438",
        "0_layout": "ef9cafc1b51500c4",
        "0_tools": "50e424b1fb574518",
        "1_camera": "01658baf5d135e4a",
        "1_duv": "c77dd1afbd7980eb",
        "1_events": "63cc86b2ffe2511e",
        "1_focus": "7540996cc96a50d5",
        "1_layout": "216ebc506213b742",
        "1_tools": "3d5dc140485052e6",
        "2_camera": "7ca0f8400467d1f5",
        "2_duv": "f578539c44efd3d9",
        "2_events": "c4a461cb9fbd0419",
        "2_focus": "521331b9353ca530",
        "2_layout": "9919f5f00e192d99",
        "2_tools": "abe6f79edda121f0",
        "3_camera": "a71467c056ebbe07",
        "3_duv": "864fa1a2bd24d4a4",
        "3_events": "c038a30634ffaa17",
        "3_focus": "a62ed551f9a13295",
        "3_layout": "72700a3039fed9b2",
        "3_tools": "89af570e2f59192f",
    },
    "scripted": {
        "camera": "2bd056122d0ea2be",
        "duv": "402d3a625dfe5ba6",
        "events": "4f53cda18c2baa0c",
        "focus": "487caca0d2a7155b",
        "layout": "253ad09a8d01816d",
        "tools": "c16339aff86667c4",
    },
    "still": {
        "camera": "d8dd8b3d48b457e8",
        "duv": "01c6480091285ef8",
        "events": "4f53cda18c2baa0c",
        "focus": "ef0bf19fe3918559",
        "frame_0": "32dcc0c0f8085963",
        "frame_37": "e47f423e9351110c",
        "frame_74": "aab778d24a74e8c2",
        "layout": "c8f3682b5918e586",
        "tools": "e3c4e6bb036f13a8",
        "world": "b2d786e6798cef89",
    },
    "texture": {
        "camera": "12ad19afa41f6424",
        "duv": "e6552b07c19f195d",
        "events": "4f53cda18c2baa0c",
        "focus": "4a0b7f98eeef6ff8",
        "frame_0": "06318ca905e4acf2",
        "frame_49": "2b3f691fb4799fa1",
        "layout": "6ad50eb911793e20",
        "tools": "3818ab04906f18a5",
        "world": "c9cc920fd824b18d",
    },
    "files": {
        "camera_npy": "e89f755db209e1f0",
        "sidecar": "389ddadf4a80f96d",
        "table": "1f3f4557d34b1bc6",
        "table_meta": "2d0624eaafb8b627",
    },
    "fov": {
        "all": "2d8655369f5e2896",
        "clipped": "0b3212d40caf16de",
        "full": "32bce3bdd51cd5fb",
        "full_frame": "08fd0c7c80f246b5",
    },
}


def _check(name: str, got: dict[str, str]) -> None:
    print(name, json.dumps(got, indent=1, sort_keys=True))
    assert got == GOLDEN[name]


def test_policy_trajectory_and_frames():
    cfg = SynthConfig(size=SIZE, seconds=20.0, n_tools=2)
    tr = simulate(cfg, 7)
    assert len(tr.events) >= 3  # the policy moves, zooms: the hashes cover the camera assistant
    e = tr.events[0]
    got = _trajectory_hashes(tr, cfg.step)
    got.update(_frame_hashes(cfg, tr, 7, [0, (e["start"] + e["end"]) // 2, e["end"]]))
    _check("policy", got)


def test_policy_without_tools():
    cfg = SynthConfig(size=SIZE, seconds=30.0, n_tools=0)
    _check("policy_no_tools", _trajectory_hashes(simulate(cfg, 3), cfg.step))


def test_policy_drawn_tool_count_and_seed_sequence():
    cfg = SynthConfig(size=(180, 320), seconds=30.0)
    got = {}
    for k, s in enumerate([*video_seeds(2024, 3), np.random.SeedSequence(5).spawn(2)[1]]):
        got.update({f"{k}_{key}": v for key, v in _trajectory_hashes(simulate(cfg, s), cfg.step).items()})
    _check("policy_seedsequence", got)


def test_scripted_camera():
    cfg = SynthConfig(size=SIZE, seconds=2.0, n_tools=1)
    wc = ((SIZE[1] * 3 - 1) / 2.0, (SIZE[0] * 3 - 1) / 2.0)
    path = np.stack([camera_matrix((wc[0] + 2.0 * i, wc[1] - i), 1 + 0.004 * i, 0.002 * i, SIZE, (0.01, 0.0))
                     for i in range(cfg.n_frames)])
    tr = simulate(cfg, 4, camera_path=path)
    _check("scripted", _trajectory_hashes(tr, cfg.step))


def test_still_camera_trajectory_and_frames():
    cfg = SynthConfig(size=SIZE, seconds=3.0, camera="still", n_tools=2)
    tr = simulate(cfg, 3)
    got = _trajectory_hashes(tr, cfg.step)
    got.update(_frame_hashes(cfg, tr, 3, [0, 37, 74]))
    _check("still", got)


@pytest.mark.skipif(not CROPS.is_file(), reason=f"texture crops not found at {CROPS} (../shared/data beside the checkout)")
def test_texture_world_and_frames():
    cfg = SynthConfig(size=(180, 320), seconds=2.0, n_tools=1, texture=[str(CROPS)])
    tr = simulate(cfg, 2)
    got = _trajectory_hashes(tr, cfg.step)
    got.update(_frame_hashes(cfg, tr, 2, [0, 49]))
    _check("texture", got)


def test_files(tmp_path):
    cfg = SynthConfig(size=SIZE, seconds=1.0, n_tools=1)
    v = synthesize_video(tmp_path, "g", cfg, seed=11)
    side = json.loads(Path(v.sidecar_path).read_text())
    t = read_motion_table(v.motion_path)
    meta = {k: val for k, val in t.metadata.items() if k != "library_version"}
    _check("files", {
        "sidecar": _hj(side),
        "camera_npy": _h(np.load(v.camera_path)),
        "table": _h(t.frame, t.step, np.round(t.duv, 6) + 0.0, t.valid),
        "table_meta": _hj(meta),
    })


def test_fov_frames():
    got = {}
    for k, kind in enumerate(("full", "clipped", "all")):
        rng = np.random.default_rng(100 + k)
        c = random_circle(rng, (120, 160), kind)
        got[kind] = _h(np.array([c.center_x, c.center_y, c.radius]),
                       render_fov_frame(rng, (120, 160), c, overlay=True, text=True, dark=k == 1))
    got["full_frame"] = _h(render_fov_frame(np.random.default_rng(9), (120, 160), full=True, text=True))
    _check("fov", got)
