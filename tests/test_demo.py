"""`endomotion demo --quick`: every stage runs end to end and leaves results.json and the report."""

import json

import pytest

from endomotion.cli import main


@pytest.mark.slow
def test_quick_demo(tmp_path):
    assert main(["demo", "--quick", "--out", str(tmp_path)]) == 0
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["videos"] == 4 and set(summary["timings_s"]) >= {"synth", "prepare", "estimate", "train", "evaluate"}
    res = json.loads((tmp_path / "evaluation" / "results.json").read_text())
    assert {"taylor_o1", "taylor_o2", "predictor"} <= set(res["subsets"]["all"]["methods"])
    assert (tmp_path / "evaluation" / "report.html").is_file()
    # resumable: a rerun reuses every finished stage
    assert main(["demo", "--quick", "--out", str(tmp_path)]) == 0
