"""`endomotion demo --quick`: every stage runs end to end and leaves results.json and the report."""

import json

import pytest

from endomotion.cli import main

pytestmark = pytest.mark.slow  # training end to end: left out of `make test-fast`


def test_quick_demo(tmp_path):
    assert main(["demo", "--quick", "--out", str(tmp_path)]) == 0
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["videos"] == 4 and set(summary["timings_s"]) >= {"synth", "prepare", "estimate", "train", "evaluate"}
    res = json.loads((tmp_path / "evaluation" / "results.json").read_text())
    assert {"taylor_o1", "taylor_o2", "predictor"} <= set(res["subsets"]["all"]["methods"])
    assert res["target"] == "truth" and res["inputs"] == "estimator"  # scored vs truth, inputs as deployed
    paper = json.loads((tmp_path / "evaluation" / "vs_estimator" / "results.json").read_text())
    assert paper["target"] == "estimator"  # and the paper's protocol beside it
    assert (tmp_path / "evaluation" / "report.html").is_file()
    # resumable: a rerun reuses every finished stage
    assert main(["demo", "--quick", "--out", str(tmp_path)]) == 0


def test_demo_on_too_few_user_videos_stops_after_statistics(tmp_path):
    from endomotion.data.synth import SynthConfig, synthesize

    synthesize(tmp_path / "mine", videos=1, seconds=1.5, seed=3, config=SynthConfig(size=(180, 320), seconds=1.5))
    out = tmp_path / "run"
    assert main(["demo", "--video", str(tmp_path / "mine" / "synth_000.mp4"), "--out", str(out)]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["report"] is None and summary["videos"] == 1 and (out / "motion_stats.png").is_file()
