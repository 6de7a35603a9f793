"""Golden values of the synthetic generator: fixed seeds and small sizes give the same trajectories, ground truth,
sidecars and rendered frames on every machine.

Documented figures (``docs/synth.md``, the README's benchmarks) depend on the exact order of the random draws,
so a change here is a change of every synthetic video. The values were first pinned as hashes on the
single-module generator (``data/synth.py``), before it became the ``data/synth/`` package; they are now stored
in ``test_golden.json`` and compared with the tolerances of ``tests/golden.py`` (raw float bytes differ between
CPUs: tool and focus positions pass through ``np.linalg.inv``), recorded from the same generator (the old hashes
of everything that does not depend on float kernels still matched when they were recorded). Update them only for
a deliberate change of the generator (and then re-measure the figures). The worlds name ``camera="policy"``:
the default camera may change, these pins may not.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from endomotion.data.synth import (
    CameraPolicy,
    SynthConfig,
    camera_matrix,
    ground_truth_duv,
    simulate,
    synthesize_video,
    video_seeds,
)
from endomotion.data.synth.fov import random_circle, render_fov_frame
from endomotion.data.synth.render import _Renderer
from endomotion.io.motion_table import read_motion_table
from tests.golden import Golden, array_summary, image_summary, jsonable, tree_mismatches

SHARED = Path(__file__).resolve().parents[3] / ".." / "shared" / "data"
CROPS = SHARED / "endo_crops_240x320.npy"
SIZE = (144, 256)
GOLDEN = Golden(__file__)


def _trajectory_values(tr, step: int) -> dict:
    duv = ground_truth_duv(tr.camera, step, tr.crop_box)
    return {
        "layout": [tr.size, tr.world_size, tr.circle.to_dict(), tr.crop_box.to_dict(), tr.tool_width],
        "camera": {"T": array_summary(tr.camera), "params": array_summary(tr.params)},
        "tools": {"tips_world": array_summary(tr.tips_world), "tips": array_summary(tr.tips),
                  "entries_world": array_summary(tr.entries_world), "jaw": array_summary(tr.jaw),
                  "active": array_summary(tr.active)},
        "focus": {"world": array_summary(tr.focus_world), "frame": array_summary(tr.focus)},
        "events": tr.events,
        "duv": array_summary(duv),
    }


def _frame_values(cfg: SynthConfig, tr, seed, frames) -> dict:
    """Render frames ``0 .. max(frames)`` in order (the noise draws follow the render calls)."""
    r = _Renderer(cfg, tr, seed)
    out = {"world": image_summary(r.world)}
    want = set(frames)
    for i in range(max(frames) + 1):
        img = r.render(i)
        if i in want:
            out[f"frame_{i}"] = image_summary(img)
    return out


def _check(name: str, got: dict) -> None:
    GOLDEN.check(name, got)


def test_policy_trajectory_and_frames():
    cfg = SynthConfig(size=SIZE, seconds=20.0, n_tools=2, camera="policy")
    tr = simulate(cfg, 7)
    assert len(tr.events) >= 3  # the policy moves, zooms: the hashes cover the camera assistant
    e = tr.events[0]
    got = _trajectory_values(tr, cfg.step)
    got.update(_frame_values(cfg, tr, 7, [0, (e["start"] + e["end"]) // 2, e["end"]]))
    _check("policy", got)


def test_policy_without_tools():
    cfg = SynthConfig(size=SIZE, seconds=30.0, n_tools=0, camera="policy")
    _check("policy_no_tools", _trajectory_values(simulate(cfg, 3), cfg.step))


def test_policy_drawn_tool_count_and_seed_sequence():
    cfg = SynthConfig(size=(180, 320), seconds=30.0, camera="policy")
    got = {}
    for k, s in enumerate([*video_seeds(2024, 3), np.random.SeedSequence(5).spawn(2)[1]]):
        got.update({f"{k}_{key}": v for key, v in _trajectory_values(simulate(cfg, s), cfg.step).items()})
    _check("policy_seedsequence", got)


def test_scripted_camera():
    cfg = SynthConfig(size=SIZE, seconds=2.0, n_tools=1, camera="policy")
    wc = ((SIZE[1] * 3 - 1) / 2.0, (SIZE[0] * 3 - 1) / 2.0)
    path = np.stack([camera_matrix((wc[0] + 2.0 * i, wc[1] - i), 1 + 0.004 * i, 0.002 * i, SIZE, (0.01, 0.0))
                     for i in range(cfg.n_frames)])
    tr = simulate(cfg, 4, camera_path=path)
    _check("scripted", _trajectory_values(tr, cfg.step))


def test_still_camera_trajectory_and_frames():
    cfg = SynthConfig(size=SIZE, seconds=3.0, camera="still", n_tools=2)
    tr = simulate(cfg, 3)
    got = _trajectory_values(tr, cfg.step)
    got.update(_frame_values(cfg, tr, 3, [0, 37, 74]))
    _check("still", got)


@pytest.mark.skipif(not CROPS.is_file(), reason=f"texture crops not found at {CROPS} (../shared/data beside the checkout)")
def test_texture_world_and_frames():
    cfg = SynthConfig(size=(180, 320), seconds=2.0, n_tools=1, texture=[str(CROPS)], camera="policy")
    tr = simulate(cfg, 2)
    got = _trajectory_values(tr, cfg.step)
    got.update(_frame_values(cfg, tr, 2, [0, 49]))
    _check("texture", got)


def test_files(tmp_path):
    cfg = SynthConfig(size=SIZE, seconds=1.0, n_tools=1, camera="policy")
    v = synthesize_video(tmp_path, "g", cfg, seed=11)
    side = json.loads(Path(v.sidecar_path).read_text())
    t = read_motion_table(v.motion_path)
    meta = {k: val for k, val in t.metadata.items() if k != "library_version"}
    _check("files", {
        "sidecar": side,
        "camera_npy": array_summary(np.load(v.camera_path)),
        "table": {"frame": array_summary(t.frame), "step": array_summary(t.step), "duv": array_summary(t.duv),
                  "valid": array_summary(t.valid)},
        "table_meta": meta,
    })


def test_fov_frames():
    got = {}
    for k, kind in enumerate(("full", "clipped", "all")):
        rng = np.random.default_rng(100 + k)
        c = random_circle(rng, (120, 160), kind)
        got[kind] = {"circle": [c.center_x, c.center_y, c.radius],
                     "frame": image_summary(render_fov_frame(rng, (120, 160), c, overlay=True, text=True, dark=k == 1))}
    got["full_frame"] = image_summary(render_fov_frame(np.random.default_rng(9), (120, 160), full=True, text=True))
    _check("fov", got)


class TestTolerance:
    """The tolerances of ``tests/golden.py`` absorb last-bit differences of float kernels and still catch a real
    change of the generator."""

    CFG = SynthConfig(size=SIZE, seconds=20.0, n_tools=2, camera="policy")

    def _mismatches(self, got: dict, key: str = "policy") -> list[str]:
        want = {k: v for k, v in GOLDEN.values[key].items() if k in got}
        return tree_mismatches(jsonable(got), want, key)

    def test_last_bits_pass(self):
        tr = simulate(self.CFG, 7)
        for name in ("camera", "params", "tips_world", "tips", "focus_world", "focus"):
            a = getattr(tr, name)
            setattr(tr, name, a * (1 + 1e-12) + 1e-12)  # ~1e4 ulps: far more than CPUs differ by
        assert self._mismatches(_trajectory_values(tr, self.CFG.step)) == []

    def test_changed_seed_fails(self):
        bad = self._mismatches(_trajectory_values(simulate(self.CFG, 8), self.CFG.step))
        assert any(m.startswith("policy/tools") for m in bad) and any(m.startswith("policy/camera") for m in bad)

    def test_changed_policy_constant_fails(self):
        policy = CameraPolicy(reaction_delay=(0.3, 0.81))  # one constant of the assistant, 1 % of one bound
        cfg = SynthConfig(size=SIZE, seconds=20.0, n_tools=2, camera="policy", policy=policy)
        bad = self._mismatches(_trajectory_values(simulate(cfg, 7), cfg.step))
        assert any(m.startswith("policy/camera") for m in bad) and any(m.startswith("policy/duv") for m in bad)

    def test_frames_one_level_off_pass_changed_frames_fail(self):
        tr = simulate(self.CFG, 7)
        r = _Renderer(self.CFG, tr, 7)
        img = r.render(0).astype(np.int16)
        rng = np.random.default_rng(0)
        off = img.copy()
        ys, xs = rng.integers(0, SIZE[0], 20), rng.integers(0, SIZE[1], 20)
        off[ys, xs] += np.where(off[ys, xs] < 255, 1, -1).astype(np.int16)  # 20 pixels one gray level off
        want = GOLDEN.values["policy"]["frame_0"]
        assert tree_mismatches(jsonable(image_summary(off)), want) == []
        other = _Renderer(self.CFG, tr, 8).render(0)  # the same trajectory with another world and noise seed
        assert tree_mismatches(jsonable(image_summary(other)), want) != []
