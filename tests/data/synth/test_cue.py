"""The anticipation cue (``CameraPolicy.cue``) and ``synth --policy-set`` / ``--tools-set``: off by default without
changing any video or sidecar; when on, a ring around the followed tip on exactly the frames of the reaction clock,
which precede each re-centring by the reaction delay, and nothing else of the video changes."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from endomotion.cli import build_parser, main
from endomotion.cli.data import _synth_config
from endomotion.data.synth import SynthConfig, simulate
from endomotion.data.synth.files import _runs
from endomotion.data.synth.render import CUE_RADIUS, CUE_WIDTH, _Renderer
from endomotion.errors import ConfigError
from endomotion.io.motion_table import read_motion_table

SIZE = (180, 320)
DELAY = {"reaction_delay": [0.2, 0.2]}  # 5 frames at 25 fps


def _cfg(**policy) -> SynthConfig:
    return SynthConfig(size=SIZE, seconds=3.0, n_tools=2, policy={**DELAY, **policy})


def test_cue_off_leaves_the_config_and_sidecar_unchanged():
    base = SynthConfig(size=SIZE)
    assert SynthConfig(size=SIZE, policy={"cue": 0.0}).to_dict() == base.to_dict()
    assert "cue" not in base.to_dict()["policy"]  # older sidecars still match (is_complete)
    on = SynthConfig(size=SIZE, policy={"cue": 0.5})
    assert on.to_dict()["policy"]["cue"] == 0.5 and SynthConfig.from_dict(on.to_dict()) == on
    for bad in (-0.1, 1.5):
        with pytest.raises(ConfigError, match="cue"):
            SynthConfig(policy={"cue": bad})
    with pytest.raises(ConfigError, match="reaction_delay"):
        SynthConfig(policy={"reaction_delay": [0.5, 0.1]})


@pytest.mark.parametrize("seed", [1, 4, 6])
def test_cue_frames_are_the_reaction_clock_before_each_recentring(seed):
    off, on = simulate(_cfg(), seed), simulate(_cfg(cue=1.0), seed)
    # the cue is drawn, not simulated: camera, tools, events and the clock itself are those without it
    for name in ("camera", "params", "tips_world", "tips", "jaw", "active", "focus", "cue_on"):
        assert np.array_equal(getattr(off, name), getattr(on, name)), name
    assert off.events == on.events
    rec = [e for e in on.events if e["kind"] == "recenter"]
    assert rec, "the seed must give a re-centring within 3 s"
    for e in rec:  # the cue runs from the trigger up to (not including) the frame the move starts
        assert e["start"] - e["trigger"] == 5  # the reaction delay, 0.2 s
        assert on.cue_on[e["trigger"]:e["start"]].all() and not on.cue_on[e["start"]]
        assert e["trigger"] == 0 or not on.cue_on[e["trigger"] - 1]
    runs = _runs(on.cue_on)
    assert [r[1] for r in runs if r[1] < on.n_frames] == [e["start"] for e in rec]  # every run ends in a move
    assert not on.cue_on[[i for e in on.events for i in range(e["start"], e["end"])]].any()  # never while moving


def test_cue_is_a_ring_at_the_active_tip_only_while_the_clock_runs():
    seed = 6
    cfg0, cfg1 = _cfg(), _cfg(cue=1.0)
    tr = simulate(cfg1, seed)
    r0, r1 = _Renderer(cfg0, simulate(cfg0, seed), seed), _Renderer(cfg1, tr, seed)
    last = [e for e in tr.events if e["kind"] == "recenter"][0]["start"] + 3
    w = SIZE[1]
    reach = CUE_RADIUS * w + max(2, round(CUE_WIDTH * w)) + 2  # ring radius + its line + anti-aliasing
    yy, xx = np.mgrid[0:SIZE[0], 0:SIZE[1]]
    n_on = 0
    for i in range(last + 1):
        a, b = r0.render(i), r1.render(i)
        diff = np.abs(a.astype(int) - b).max(axis=-1) > 0
        if not tr.cue_on[i]:
            assert not diff.any(), i  # outside the reaction clock the frames are the cue-free ones
            continue
        n_on += 1
        cx, cy = tr.focus[i]
        dist = np.hypot(xx - cx, yy - cy)
        assert diff.any() and dist[diff].max() <= reach, i  # only near the active tip
        ring = (np.abs(dist - CUE_RADIUS * w) < 0.5) & (np.abs(a.astype(int) - b).max(axis=-1) > 30)
        assert ring.sum() > 0.5 * 2 * math.pi * CUE_RADIUS * w  # most of the ring is visible ...
        g = (b[..., 1].astype(int) - b[..., [0, 2]].max(axis=-1))[ring]
        assert np.median(g) > 80  # ... and green
    assert n_on == 5


def _synth(tmp_path, name: str, *extra: str) -> tuple[dict, object]:
    out = tmp_path / name
    rc = main(["synth", str(out), "--videos", "1", "--seconds", "2", "--size", "320x180", "--seed", "4", *extra])
    assert rc == 0
    side = json.loads((out / "synth_000.json").read_text())["endomotion_synth"]
    return side, read_motion_table(out / "synth_000.motion.parquet")


def test_cli_policy_set_sets_the_delay_and_the_cue(tmp_path):
    base, t_base = _synth(tmp_path, "base")
    fast, t_fast = _synth(tmp_path, "fast", "--policy-set", "reaction_delay=[0.1,0.1]")
    cue, t_cue = _synth(tmp_path, "cue", "--policy-set", "reaction_delay=[0.1,0.1]", "cue=1")
    assert fast["config"]["policy"]["reaction_delay"] == [0.1, 0.1]  # recorded in the sidecar
    assert "cue" not in fast["config"]["policy"] and "cue_frames" not in fast
    assert [e["start"] - e["trigger"] for e in fast["events"] if e["kind"] == "recenter"] == [2]
    assert [e["start"] for e in fast["events"]] != [e["start"] for e in base["events"]]  # the onsets moved
    # the cue changes the pixels only: same events, same ground truth
    assert cue["config"]["policy"]["cue"] == 1.0 and cue["events"] == fast["events"]
    assert cue["cue_frames"] == [[e["trigger"], e["start"]] for e in cue["events"] if e["kind"] == "recenter"]
    assert np.array_equal(t_cue.duv, t_fast.duv) and np.array_equal(t_cue.frame, t_fast.frame)
    assert not np.array_equal(t_base.duv, t_fast.duv)


def test_cli_defaults_are_the_library_defaults():
    """Except the camera: `synth` makes the hand-held camera by default, SynthConfig keeps the policy camera that
    the library's pinned worlds (golden tests, fixtures, earlier figures) were made with."""
    args = build_parser().parse_args(["synth", "out", "--size", "320x180", "--tools-set", "far_prob=0.9"])
    want = SynthConfig(size=SIZE, seconds=20.0, camera="human", tool_motion={"far_prob": 0.9})
    assert _synth_config(args) == want
    args = build_parser().parse_args(["synth", "out"])
    assert _synth_config(args).to_dict() == SynthConfig(seconds=20.0, camera="human").to_dict()


@pytest.mark.parametrize("flag,item,words", [
    ("--policy-set", "nope=1", ["policy.nope", "reaction_delay", "cue"]),
    ("--policy-set", "reaction_delay=[1,2,3]", ["reaction_delay", "2 values"]),
    ("--policy-set", "cue=2", ["cue", "[0, 1]"]),
    ("--policy-set", "cue", ["--policy-set", "name=value"]),
    ("--tools-set", "far_prob=lots", ["tool_motion.far_prob", "float"]),
    ("--tools-set", "recenter_threshold=0.2", ["tool_motion.recenter_threshold", "far_prob"]),
])
def test_cli_bad_option_is_a_one_line_usage_error(tmp_path, capsys, flag, item, words):
    rc = main(["synth", str(tmp_path / "x"), "--videos", "1", "--seconds", "1", flag, item])
    err = capsys.readouterr().err
    assert rc == 2 and err.startswith("error: ") and len(err.strip().splitlines()) == 1, err
    for w in words:
        assert w in err, (w, err)
    assert not (tmp_path / "x").exists()  # nothing rendered
