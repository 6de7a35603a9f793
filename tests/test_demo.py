"""`endomotion demo`: every stage runs end to end and leaves results.json and the report; a rerun resumes only
stages of the same fingerprint; a folder of other settings (or other files) is refused unless --overwrite."""

import json
import os
from pathlib import Path

import pytest

from endomotion.cli import main
from endomotion.demo import STAGES, STATE_FILE, fingerprint, stage_fingerprints

EST = {"name": "deep", "weights_sha256": "0" * 64}  # given, so the unit tests need not hash the shipped weights
BASE = {"quick": True, "seed": 0, "estimator": EST, "version": "1.0"}


def _state(out: Path) -> dict:
    return json.loads((out / STATE_FILE).read_text())


def _one_error_line(capsys) -> str:
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), lines
    return lines[0]


# -- fingerprints (cheap) -------------------------------------------------------------------------------

def test_fingerprint_is_canonical():
    a = {"b": [1, 2], "a": {"y": (2, 3), "x": 1.5}, "c": None}
    assert fingerprint(a) == fingerprint({"c": None, "a": {"x": 1.5, "y": [2, 3]}, "b": [1, 2]})
    assert fingerprint(a) != fingerprint({**a, "c": 0}) and len(fingerprint(a)) == 64


def test_stage_fingerprints_follow_the_settings():
    base = stage_fingerprints(**BASE)
    assert list(base) == list(STAGES) and base == stage_fingerprints(**BASE)
    for other in ({"seed": 1}, {"version": "1.1"}, {"quick": False}):
        fps = stage_fingerprints(**{**BASE, **other})
        assert all(fps[s] != base[s] for s in STAGES), other
    # other estimator weights: estimate and the stages after it change, synthesis and prepare do not
    fps = stage_fingerprints(**{**BASE, "estimator": {**EST, "weights_sha256": "1" * 64}})
    assert [s for s in STAGES if fps[s] != base[s]] == ["estimate", "real", "train", "evaluate"]


def test_stage_fingerprints_of_user_videos_follow_the_files(tmp_path):
    video = tmp_path / "mine.mp4"
    video.write_bytes(b"not decoded here")
    fps = stage_fingerprints(**BASE, videos=[video])
    assert "synth" not in fps and fps == stage_fingerprints(**BASE, videos=[tmp_path])  # a folder: its videos
    st = video.stat()
    os.utime(video, ns=(st.st_atime_ns, st.st_mtime_ns + 10**9))
    assert all(a != b for a, b in zip(fps.values(), stage_fingerprints(**BASE, videos=[video]).values()))


# -- one quick demo, reused -----------------------------------------------------------------------------

@pytest.fixture(scope="module")
def real_clip(tmp_path_factory):
    """The first 30 frames of the real clip (enough for the quick demo's 4-frame sequences), or None."""
    from endomotion.io.video import read_frames, write_video

    from .conftest import SHARED_DATA

    src = SHARED_DATA / "endo.mp4"
    if not src.is_file():
        return None
    out = tmp_path_factory.mktemp("real") / "endo_cut.mp4"
    write_video(out, list(read_frames(src, range(30))), fps=25.0)
    return out


@pytest.fixture(scope="module")
def quick_demo(tmp_path_factory, real_clip):
    """A quick demo's folder and its first summary (before any test reran it); with the real-footage check on a
    cut of the real clip when ../shared/data has it."""
    out = tmp_path_factory.mktemp("demo") / "demo-run"
    real = ["--real", str(real_clip)] if real_clip is not None else []
    assert main(["demo", "--quick", "--out", str(out), *real]) == 0
    return out, json.loads((out / "summary.json").read_text()), real


@pytest.mark.slow
def test_the_named_evaluation_agrees_with_an_independent_recomputation(quick_demo):
    """The evaluation-protocol check: subsets, baselines, sigma and intervals, recomputed from the raw tables."""
    import numpy as np
    import pyarrow.parquet as pq

    from .evaluation.recompute import recompute

    out, summary, _ = quick_demo
    ev = Path(summary["evaluation"])
    res = json.loads((ev / "results.json").read_text(), parse_constant=lambda c: pytest.fail(f"{c} in results.json"))
    assert {"anchor", "all", "onset", "still"} <= set(res["subsets"])
    for s in res["subsets"].values():
        assert {"zero", "taylor_o0", "taylor_o1", "taylor_o2", "kalman", "predictor"} <= set(s["methods"])
        for e in s["methods"].values():
            assert "ci95" in e and (e["ci95"] is None) == (s["n"] < 10)
        vb = s["methods"]["predictor"]["vs_best_baseline"]
        assert set(vb) == {"baseline", "rel", "ci95"} and (s["n"] == 0 or vb["baseline"] == s["best_baseline"])
    again = recompute(Path(summary["db"]), Path(summary["motion"]), ev / "per_sequence.parquet")
    assert res["sigma"] == pytest.approx(again["sigma"], rel=1e-5) and res["sigma_source"] == "train split of truth.parquet"
    per = pq.read_table(ev / "per_sequence.parquet").to_pydict()
    assert list(per)[:5] == ["video", "frame", "anchor", "onset", "still"]
    np.testing.assert_array_equal(per["anchor"], again["anchor"])
    np.testing.assert_array_equal(per["onset"], again["onset"])
    for m in ("zero", "taylor_o0", "taylor_o1"):
        np.testing.assert_allclose(per[m], again[m], atol=1e-3)
    page = Path(summary["report"]).read_text()
    listed = json.loads((ev / "outputs.json").read_text())["files"]
    assert all(name in listed for name in ("results.json", "per_sequence.parquet", "report.html"))
    assert page.count("<img") == sum(f.endswith(".png") for f in listed)


@pytest.mark.slow  # training end to end: left out of `make test-fast`
def test_quick_demo(quick_demo):
    out, summary, _ = quick_demo
    assert summary["videos"] == 4 and set(summary["timings_s"]) >= {"synth", "prepare", "estimate", "train", "evaluate"}
    res = json.loads((out / "evaluation" / "results.json").read_text())
    assert {"taylor_o1", "taylor_o2", "predictor"} <= set(res["subsets"]["all"]["methods"])
    assert res["target"] == "truth" and res["inputs"] == "estimator"  # scored vs truth, inputs as deployed
    paper = json.loads((out / "evaluation" / "vs_estimator" / "results.json").read_text())
    assert paper["target"] == "estimator"  # and the paper's protocol beside it
    # every output named, as an absolute path
    paths = {k: Path(summary[k]) for k in ("db", "motion", "checkpoint", "evaluation", "report", "run")}
    assert all(p.is_absolute() and p.exists() for p in paths.values()), paths
    assert paths["db"] == (out / "db").resolve() and (paths["db"] / "manifest.json").is_file()
    assert paths["motion"].suffix == ".parquet" and paths["checkpoint"] == (out / "run" / "predictor.pt").resolve()
    assert (paths["evaluation"] / "results.json").is_file() and (paths["evaluation"] / "per_sequence.parquet").is_file()
    assert paths["report"] == paths["evaluation"] / "report.html"
    state = _state(out)
    assert summary["seed"] == 0 and summary["resumed"] == [] and list(summary["fingerprints"]) == list(STAGES)
    assert summary["fingerprints"] == {k: v["fingerprint"] for k, v in state["stages"].items()}
    assert all(e["finished"] and not e["resumed"] for e in state["stages"].values())


@pytest.mark.slow
def test_quick_demo_ends_with_the_real_footage_check(quick_demo):
    """The demo's predictor on real footage, scored as the paper scores it (the estimator's motions as target and
    inputs, sigma over the clip's motions), against every baseline: in summary.json, results.json and the report."""
    import numpy as np

    from endomotion.evaluation.stats import sigma_of
    from endomotion.io.motion_table import read_motion_table

    out, summary, real = quick_demo
    if not real:
        pytest.skip("no real clip in ../shared/data: the demo skipped its real-footage check")
    r = summary["real_footage"]
    assert r["target"] == "estimator" and r["inputs"] == "estimator" and r["clip"] == "endo_cut.mp4"
    assert r["title"].startswith("Real footage (endo_cut.mp4)") and r["sigma_source"] == "given (--sigma)"
    t = read_motion_table(next((out / "real" / "db").glob("motion_*_step5.parquet")))
    assert r["sigma"] == pytest.approx(float(sigma_of(t.duv[(t.step == 5) & t.valid])), rel=1e-6)
    assert {"zero", "taylor_o0", "taylor_o1", "taylor_o2", "kalman", "ar", "predictor"} <= set(r["subsets"]["all"]["methods"])
    assert r["subsets"]["all"]["n"] > 0 and np.isfinite(r["subsets"]["all"]["methods"]["predictor"]["mean"])
    assert json.loads((out / "evaluation" / "real_footage" / "results.json").read_text())["title"] == r["title"]
    assert r["title"] in Path(summary["report"]).read_text().replace("&#x27;", "'")
    # its baselines fitted on the predictor's training videos, and the whole check rebuilt independently
    assert r["ar"]["fitted_on"].startswith("the predictor's training videos") and not r["ar"]["default"]
    from endomotion.evaluation.recompute import check_evaluation

    real_db = out / "real" / "db"
    check_evaluation(out / "evaluation" / "real_footage", db=real_db, motion=next(real_db.glob("motion_*_step5.parquet")),
                     fit_db=Path(summary["db"]), fit_motion=Path(summary["motion"]))


@pytest.mark.slow
def test_rerun_with_the_same_settings_skips_every_stage(quick_demo):
    out, first, real = quick_demo
    files = [out / "run" / "predictor.pt", Path(first["motion"]), out / "db" / "manifest.json",
             out / "evaluation" / "results.json", out / "videos" / "splits.json"]
    before = [p.stat().st_mtime_ns for p in files]
    assert main(["demo", "--quick", "--out", str(out), *real]) == 0
    assert [p.stat().st_mtime_ns for p in files] == before
    summary = json.loads((out / "summary.json").read_text())
    assert summary["resumed"] == list(STAGES) and summary["timings_s"] == {}
    assert all(e["finished"] and e["resumed"] for e in _state(out)["stages"].values())
    for k in ("db", "motion", "checkpoint", "evaluation", "report", "run", "fingerprints", "results", "splits"):
        assert summary[k] == first[k], k  # a resumed stage still reports its outputs


@pytest.mark.slow
def test_other_settings_are_refused_in_one_line(quick_demo, capsys):
    out, _, real = quick_demo
    state = (out / STATE_FILE).read_bytes()
    capsys.readouterr()
    assert main(["demo", "--quick", "--seed", "3", "--out", str(out), *real]) == 2
    assert "other settings (seed 0, not 3); use --overwrite" in _one_error_line(capsys)
    assert main(["demo", "--out", str(out), *real]) == 2
    assert "(with --quick, not without)" in _one_error_line(capsys)  # the folder's setting first
    assert (out / STATE_FILE).read_bytes() == state  # nothing touched


@pytest.mark.slow
def test_an_interrupted_stage_reruns_with_the_stages_after_it(quick_demo):
    out, first, real = quick_demo
    state = _state(out)
    state["stages"]["train"]["finished"] = False  # as a run killed while training leaves it
    (out / STATE_FILE).write_text(json.dumps(state))
    (out / "evaluation" / "stale.txt").write_text("left by an earlier run")
    kept = [Path(first["motion"]), out / "db" / "manifest.json"]
    before = [p.stat().st_mtime_ns for p in kept]
    checkpoint = (out / "run" / "predictor.pt").stat().st_mtime_ns
    assert main(["demo", "--quick", "--out", str(out), *real]) == 0
    assert [p.stat().st_mtime_ns for p in kept] == before and (out / "run" / "predictor.pt").stat().st_mtime_ns != checkpoint
    summary = json.loads((out / "summary.json").read_text())
    assert summary["resumed"] == ["synth", "prepare", "estimate", "real"]
    assert set(summary["timings_s"]) == {"train", "evaluate"}
    stages = _state(out)["stages"]
    assert all(stages[s]["finished"] for s in STAGES) and not stages["train"]["resumed"]
    assert not (out / "evaluation" / "stale.txt").exists() and (out / "evaluation" / "report.html").is_file()


# -- user videos: cheap, the demo stops after the statistics ------------------------------------------------

@pytest.mark.slow
def test_demo_on_too_few_user_videos_refuses_a_foreign_folder_and_overwrites_only_its_outputs(tmp_path, capsys):
    from endomotion.data.synth import SynthConfig, synthesize

    synthesize(tmp_path / "mine", videos=1, seconds=1.5, seed=3, config=SynthConfig(size=(180, 320), seconds=1.5))
    out = tmp_path / "run"
    out.mkdir()
    (out / "notes.txt").write_text("mine")
    demo = ["demo", "--video", str(tmp_path / "mine" / "synth_000.mp4"), "--out", str(out)]
    capsys.readouterr()
    assert main(demo) == 2  # non-empty, no state
    assert f"no {STATE_FILE}" in _one_error_line(capsys)
    assert main([*demo, "--overwrite"]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["report"] is None and summary["videos"] == 1 and (out / "motion_stats.png").is_file()
    assert summary["checkpoint"] is None and summary["evaluation"] is None and summary["run"] is None
    assert Path(summary["db"]).is_dir() and Path(summary["motion"]).is_file()
    assert list(_state(out)["stages"]) == ["prepare", "estimate"] and (out / "notes.txt").read_text() == "mine"
    capsys.readouterr()
    assert main([*demo, "--seed", "3"]) == 2
    assert "(seed 0, not 3)" in _one_error_line(capsys)
    assert main([*demo, "--seed", "3", "--overwrite"]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["seed"] == 3 and summary["resumed"] == [] and _state(out)["settings"]["seed"] == 3
    assert (out / "notes.txt").read_text() == "mine"
