"""`evaluate`: the Table-2 summary, per-sequence file, truth vs estimator targets, bad input."""

import json

import numpy as np
import pyarrow.parquet as pq
import pytest

from endomotion.errors import EndomotionError, StoreError
from endomotion.evaluation.evaluate import EvaluateConfig, evaluate, format_results, summarize, write_outputs
from endomotion.prediction.checkpoint import save_predictor
from endomotion.prediction.model import MotionPredictor


@pytest.fixture(scope="module")
def ckpt(tmp_path_factory):
    p = tmp_path_factory.mktemp("ck") / "p.pt"
    save_predictor(p, MotionPredictor("resnet18", recall=4, preview=1), {"dn": 2, "input_size": [48, 64], "sigma": 1.0})
    return p


class TestEvaluate:
    def test_outputs(self, pred_db, ckpt, tmp_path):
        ev = evaluate(pred_db, [ckpt], motion=pred_db / "truth.parquet",
                      config=EvaluateConfig(split="train", target="truth", num_workers=0, checkpoint_names=["r18"]))
        res = ev.results
        assert res["target"] == "truth" and set(res["subsets"]) == {"anchor", "all"}
        methods = res["subsets"]["all"]["methods"]
        assert set(methods) == {"taylor_o1", "taylor_o2", "r18"}
        assert methods["taylor_o1"]["vs_taylor_o1"] == pytest.approx(0.0)
        paths = write_outputs(tmp_path / "out", ev)
        j = json.loads(paths["json"].read_text())
        assert j["subsets"]["all"]["n"] == res["subsets"]["all"]["n"] > 0
        t = pq.read_table(paths["parquet"])
        assert {"video", "frame", "anchor", "taylor_o1", "taylor_o2", "r18"} <= set(t.column_names)
        assert "| r18 |" in paths["md"].read_text()

    @pytest.mark.slow
    def test_history_predictor_sees_each_sequences_recall_motions(self, pred_db, tmp_path):
        """A predictor wired to repeat its last input motion must reproduce each sequence's last recall motion."""
        import torch

        from endomotion.io.motion_table import read_motion_table
        from endomotion.prediction.data import PairMotions

        from ..conftest import last_motion_predictor

        ck = tmp_path / "o0.pt"
        save_predictor(ck, last_motion_predictor(recall=4), {"dn": 2, "input_size": [48, 64], "sigma": 1.0})
        ev = evaluate(pred_db, [ck], motion=pred_db / "truth.parquet",
                      config=EvaluateConfig(split="train", target="truth", num_workers=0, batch_size=5,
                                            checkpoint_names=["o0"]))
        idx, motions = ev.index, PairMotions(read_motion_table(pred_db / "truth.parquet"), 2)
        last = np.stack([motions(str(idx.video[i]), idx.frame_indices(i))[0][2] for i in range(len(idx))])
        torch.testing.assert_close(ev.predictions["o0"][:, 0], torch.from_numpy(np.nan_to_num(last)),
                                   atol=1e-3, rtol=1e-4)

    @pytest.mark.slow
    def test_inputs_from_the_estimator(self, pred_db, ckpt):
        """target=truth, inputs=estimator: the extrapolated motions come from the --motion table, the target stays."""
        import torch

        from endomotion.io.motion_table import MotionTable, read_motion_table

        t = read_motion_table(pred_db / "truth.parquet")
        half = MotionTable(t.video, t.frame, t.step, t.duv * 0.5, t.valid)
        run = lambda inputs: evaluate(pred_db, [ckpt], motion=half, config=EvaluateConfig(
            split="train", target="truth", inputs=inputs, num_workers=0))
        a, b = run("target"), run("estimator")
        torch.testing.assert_close(b.target, a.target)
        torch.testing.assert_close(b.predictions["taylor_o1"], 0.5 * a.predictions["taylor_o1"])
        assert a.results["inputs"] == "target" and b.results["inputs"] == "estimator"
        assert "recall motions from the estimator" in format_results(b.results)

    def test_taylor_is_exact_on_constant_velocity(self):
        per = {"valid": np.ones(20, bool), "anchor": np.r_[np.ones(10, bool), np.zeros(10, bool)],
               "taylor_o1": np.linspace(1, 2, 20), "taylor_o2": np.linspace(2, 3, 20), "m": np.linspace(0.5, 1, 20)}
        res = summarize(per, ["taylor_o1", "taylor_o2", "m"], target="truth", sigma=1.0, split="test", db="x")
        a = res["subsets"]["anchor"]["methods"]
        assert a["m"]["vs_taylor_o1"] < 0 and res["subsets"]["anchor"]["n"] == 10
        assert "taylor_o1 vs m" in res["subsets"]["all"]["wilcoxon"]
        assert "MPD" in format_results(res)

    def test_bad_input(self, pred_db, ckpt, tmp_path):
        with pytest.raises(StoreError, match="no videos in split"):
            evaluate(pred_db, [ckpt], motion=pred_db / "truth.parquet", config=EvaluateConfig(split="test"))
        (tmp_path / "bad.pt").write_text("x")
        with pytest.raises(EndomotionError):
            evaluate(pred_db, [tmp_path / "bad.pt"], motion=pred_db / "truth.parquet", config=EvaluateConfig(split="val"))


class TestFiguresAndReport:
    @pytest.mark.slow
    def test_evaluate_cli_writes_figures_and_report(self, pred_db, ckpt, tmp_path):
        from endomotion.cli import main
        out = tmp_path / "eval"
        rc = main(["evaluate", str(pred_db), "--checkpoint", str(ckpt), "--names", "r18", "--split", "train",
                   "--motion", str(pred_db / "truth.parquet"), "--target", "truth", "--out", str(out)])
        assert rc == 0
        for f in ("results.json", "results.md", "per_sequence.parquet", "report.html", "report.md",
                  "figures/results_bars.png", "figures/blend.png"):
            assert (out / f).is_file(), f
        html = (out / "report.html").read_text()
        assert "results-table" in html and "r18" in html and "data:image/png;base64," in html
