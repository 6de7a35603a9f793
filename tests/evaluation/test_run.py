"""`run_evaluation`: the evaluate -> figures -> report flow of the CLI and the demo, and the typed result."""

import dataclasses
import json

import numpy as np
import pytest
import torch

from endomotion.errors import UsageError
from endomotion.evaluation.baselines import BASELINES
from endomotion.evaluation.evaluate import EvaluateConfig, EvaluationResult, evaluate, format_results
from endomotion.evaluation.run import EvaluationRun, format_run, run_evaluation
from endomotion.prediction.checkpoint import save_predictor
from endomotion.prediction.model import MotionPredictor


@pytest.fixture(scope="module")
def ckpt(tmp_path_factory):
    p = tmp_path_factory.mktemp("ck") / "p.pt"
    save_predictor(p, MotionPredictor("resnet18", recall=4, preview=1), {"dn": 2, "input_size": [48, 64], "sigma": 1.0})
    return p


def _config(**kw):
    return EvaluateConfig(split="train", num_workers=0, checkpoint_names=["r18"], bootstrap=200, **kw)


class TestEvaluationResult:
    def test_typed_fields_and_json(self, pred_db, ckpt, tmp_path):
        ev = evaluate(pred_db, [ckpt], motion=pred_db / "truth.parquet", config=_config(target="truth"))
        assert isinstance(ev, EvaluationResult)
        n = len(ev.index)
        assert ev.target.shape == (n, 1, 4, 2) and ev.methods == [*BASELINES, "r18"]
        assert all(p.shape == ev.target.shape for p in ev.predictions.values())
        assert {k: len(v) for k, v in ev.per_sequence.items()} == {k: n for k in ev.per_sequence}
        d = ev.to_dict()
        assert d == ev.results and d is not ev.results
        assert json.loads(json.dumps(d)) == d  # results.json is plain JSON


class TestRunEvaluation:
    @pytest.mark.slow
    def test_writes_what_evaluate_wrote(self, pred_db, ckpt, tmp_path):
        out = tmp_path / "eval"
        run = run_evaluation(pred_db, [ckpt], motion=pred_db / "truth.parquet", out=out, config=_config(target="truth"))
        assert isinstance(run, EvaluationRun) and run.autolaparo is None and not run.further
        files = ("results.json", "results.md", "per_sequence.parquet", "config.yaml", "report.html", "report.md",
                 "figures/results_bars.png", "figures/blend.png")
        for f in files:
            assert (out / f).is_file(), f
        listed = json.loads((out / "outputs.json").read_text())
        assert listed["complete"] and set(files) <= set(listed["files"])
        assert all((out / f).is_file() for f in listed["files"])
        assert run.report == out / "report.html" and run.paths["json"] == out / "results.json"
        assert json.loads((out / "results.json").read_text()) == run.evaluation.to_dict()
        assert (out / "results.md").read_text() == format_results(run.evaluation.results) + "\n"
        assert format_run(run) == format_results(run.evaluation.results)

    @pytest.mark.slow
    def test_same_numbers_as_evaluate(self, pred_db, ckpt, tmp_path):
        cfg = _config(target="truth")
        run = run_evaluation(pred_db, [ckpt], motion=pred_db / "truth.parquet", out=tmp_path / "a", config=cfg,
                             report=False)
        ev = evaluate(pred_db, [ckpt], motion=pred_db / "truth.parquet", config=cfg)
        assert run.report is None and not (tmp_path / "a" / "report.html").exists()
        for k in ev.per_sequence:
            np.testing.assert_array_equal(run.evaluation.per_sequence[k], ev.per_sequence[k])
        torch.testing.assert_close(run.evaluation.predictions["r18"], ev.predictions["r18"])

    @pytest.mark.slow
    def test_demo_options(self, pred_db, ckpt, tmp_path):
        """vs_estimator beside the truth target, training curves and extra figures before the report."""
        from endomotion.viz.plots import plot_results_bars

        from ..viz.samples import _results, _write_metrics

        extra = plot_results_bars(_results(), tmp_path / "motion_stats.png")
        out = tmp_path / "eval"
        run = run_evaluation(pred_db, [ckpt], motion=pred_db / "truth.parquet", out=out,
                             config=_config(target="truth", inputs="estimator"), also_vs_estimator=True,
                             training_logs=_write_metrics(tmp_path), extra_figures=[extra, tmp_path / "absent.png"],
                             report_title="endomotion demo")
        paper = json.loads((out / "vs_estimator" / "results.json").read_text())
        assert paper["target"] == "estimator" and set(run.further) == {"vs_estimator"}
        assert (out / "figures" / "training_curves.png").is_file() and (out / "figures" / "motion_stats.png").is_file()
        page = run.report.read_text()
        assert "endomotion demo" in page and 'id="results-table-vs_estimator"' in page and "motion_stats.png" in page
        text = format_run(run)
        assert text.index("against the estimator") < text.index("against the truth")


class TestFreshOutputs:
    @pytest.fixture
    def used(self, pred_db, ckpt, tmp_path):
        """A folder with an earlier evaluation, a stale figure and sub-evaluation it never wrote, and a user file."""
        out = tmp_path / "eval"
        run_evaluation(pred_db, [ckpt], motion=pred_db / "truth.parquet", out=out, config=_config(target="truth"),
                       report=False)
        from endomotion.viz.plots import plot_results_bars

        from ..viz.samples import _results

        plot_results_bars(_results(), out / "figures" / "stale_figure.png")
        (out / "stale_eval").mkdir()
        (out / "stale_eval" / "results.json").write_text(json.dumps({**_results(), "target": "stale-target"}))
        (out / "notes.txt").write_text("mine")
        return out

    def test_a_used_folder_is_refused(self, pred_db, ckpt, used):
        before = sorted(p.relative_to(used).as_posix() for p in used.rglob("*"))
        with pytest.raises(UsageError, match="--overwrite"):
            run_evaluation(pred_db, [ckpt], motion=pred_db / "truth.parquet", out=used, config=_config(target="truth"))
        assert sorted(p.relative_to(used).as_posix() for p in used.rglob("*")) == before  # nothing touched

    @pytest.mark.slow
    def test_overwrite_removes_only_what_was_listed_and_never_shows_stale_files(self, pred_db, ckpt, used):
        run = run_evaluation(pred_db, [ckpt], motion=pred_db / "truth.parquet", out=used,
                             config=_config(target="truth"), overwrite=True)
        page = run.report.read_text()
        assert "stale_figure" not in page and "stale-target" not in page and "stale_eval" not in page
        assert (used / "notes.txt").read_text() == "mine" and (used / "figures" / "stale_figure.png").is_file()

    def test_cli_refuses_in_one_line(self, pred_db, ckpt, used, capsys):
        from endomotion.cli import main

        rc = main(["evaluate", str(pred_db), "--checkpoint", str(ckpt), "--split", "train", "--target", "truth",
                   "--motion", str(pred_db / "truth.parquet"), "--out", str(used)])
        err = capsys.readouterr().err.strip()
        assert rc != 0 and len(err.splitlines()) == 1 and "--overwrite" in err and "Traceback" not in err


class TestPredictorRunsOnce:
    """run_evaluation with the vs-estimator pass runs the predictor once per sequence, not once per pass."""

    @pytest.fixture
    def gappy(self, pred_db, tmp_path):
        """pred_db whose truth lacks some pairs (so the vs-estimator pass scores sequences the truth pass does
        not) and an estimator table at half the truth."""
        import shutil

        from endomotion.io.motion_table import MotionTable, read_motion_table, write_motion_table

        db = tmp_path / "db"
        shutil.copytree(pred_db, db)
        t = read_motion_table(db / "truth.parquet")
        write_motion_table(tmp_path / "est.parquet", MotionTable(t.video, t.frame, t.step, t.duv * 0.5, t.valid))
        valid = t.valid.copy()
        valid[(t.video == "synth_000") & (t.frame % 14 == 0)] = False  # _config scores the train split
        duv = t.duv.copy()
        duv[~valid] = np.nan
        write_motion_table(db / "truth.parquet", MotionTable(t.video, t.frame, t.step, duv, valid))
        return db, tmp_path / "est.parquet"

    @staticmethod
    def _counted(monkeypatch):
        import endomotion.evaluation.evaluate as ev_mod

        calls = []
        real = ev_mod.predict

        def counting(model, recall, *a, **kw):
            calls.append(len(recall))
            return real(model, recall, *a, **kw)

        monkeypatch.setattr(ev_mod, "predict", counting)
        return calls

    @pytest.mark.slow
    @pytest.mark.parametrize("inputs", ["estimator", "target"])  # target: a model without history is reused too
    def test_once_per_sequence(self, gappy, ckpt, tmp_path, monkeypatch, inputs):
        db, est = gappy
        calls = self._counted(monkeypatch)
        cfg = _config(target="truth", inputs=inputs)
        run = run_evaluation(db, [ckpt], motion=est, out=tmp_path / "e", config=cfg, also_vs_estimator=True,
                             report=False)
        a, b = run.evaluation, run.further["vs_estimator"]
        keys = lambda e: set(zip(e.per_sequence["video"].tolist(), e.per_sequence["frame"].tolist()))
        assert keys(b) - keys(a), "the fixture should give the second pass sequences the first lacks"
        assert sum(calls) == len(keys(a) | keys(b))  # each distinct sequence through the network once
        calls.clear()
        fresh = evaluate(db, [ckpt], motion=est, config=dataclasses.replace(cfg, target="estimator"))
        assert sum(calls) == len(keys(b))
        torch.testing.assert_close(b.predictions["r18"], fresh.predictions["r18"], atol=1e-5, rtol=1e-5)
        for k in fresh.per_sequence:
            if k != "r18":
                np.testing.assert_array_equal(b.per_sequence[k], fresh.per_sequence[k])
