"""`evaluate` through its real path: baselines and subsets on hand-made tables with known answers, oracle and zero
predictors, σ from the target's training split, the per-sequence file, bad input."""

import dataclasses
import json

import numpy as np
import pyarrow.parquet as pq
import pytest
import torch

from endomotion.errors import EndomotionError, StoreError, UsageError
from endomotion.evaluation.baselines import BASELINES
from endomotion.evaluation.evaluate import EvaluateConfig, evaluate, format_results, write_outputs
from endomotion.io.motion_table import MotionTable, read_motion_table, write_motion_table
from endomotion.io.store import FrameStore
from endomotion.prediction.checkpoint import save_predictor
from endomotion.prediction.model import MotionPredictor

DN = 2  # pred_db's truth step; sequences of N = 4 recall frames DN apart


@pytest.fixture(scope="module")
def ckpt(tmp_path_factory):
    p = tmp_path_factory.mktemp("ck") / "p.pt"
    save_predictor(p, MotionPredictor("resnet18", recall=4, preview=1), {"dn": DN, "input_size": [48, 64], "sigma": 1.0})
    return p


def _table(db, pan_x, videos=None) -> MotionTable:
    """A motion table of pure horizontal pans at step DN: pair (f, f + DN) of video v moves ``pan_x(v, f)`` px."""
    store = FrameStore(db)
    rows = [(e.id, f) for e in store.videos() if videos is None or e.id in videos for f in range(e.frames - DN)]
    v = np.array([r[0] for r in rows], dtype=object)
    f = np.array([r[1] for r in rows])
    duv = np.zeros((len(rows), 4, 2), np.float32)
    duv[:, :, 0] = np.array([pan_x(a, b) for a, b in rows], np.float32)[:, None]
    return MotionTable(v, f, DN, duv, np.ones(len(rows), bool))


def _cfg(**kw):
    return EvaluateConfig(**{"split": "val", "recall": 4, "dn": DN, "num_workers": 0, "bootstrap": 200, **kw})



def _all_in_test(db_root, tmp_path):
    """A copy of ``db_root`` whose videos are all in the test split (no training split)."""
    import shutil

    db = tmp_path / "db"
    shutil.copytree(db_root, db)
    m = json.loads((db / "manifest.json").read_text())
    for e in m["videos"]:
        e["split"] = "test"
    (db / "manifest.json").write_text(json.dumps(m))
    return db

class TestKnownAnswers:
    def test_constant_velocity(self, pred_db):
        """Motion growing linearly with time: O(1), O(2) and Kalman exact, O(0) off by the growth per step."""
        t = _table(pred_db, lambda v, f: 1.0 + 0.5 * f / DN)
        ev = evaluate(pred_db, [], motion=t, config=_cfg())
        per = ev.per_sequence
        np.testing.assert_allclose(per["taylor_o1"], 0, atol=1e-4)
        np.testing.assert_allclose(per["taylor_o2"], 0, atol=1e-4)
        np.testing.assert_allclose(per["taylor_o0"], 0.5, atol=1e-4)
        np.testing.assert_allclose(per["zero"], 1.0 + 0.5 * per["frame"] / DN, atol=1e-4)
        np.testing.assert_allclose(per["kalman"], 0, atol=1e-2)
        assert ev.results["kalman"]["fitted_on"] == "train split of the given motion table"

    def test_constant_acceleration(self, pred_db):
        """d_k = c k^2 (k = frame / DN): O(1) misses by 2c, O(2) (backward differences) by c."""
        c = 0.05
        ev = evaluate(pred_db, [], motion=_table(pred_db, lambda v, f: c * (f / DN) ** 2), config=_cfg())
        per = ev.per_sequence
        np.testing.assert_allclose(per["taylor_o1"], 2 * c, atol=1e-4)
        np.testing.assert_allclose(per["taylor_o2"], c, atol=1e-4)
        k = per["frame"] / DN
        np.testing.assert_allclose(per["taylor_o0"], c * (2 * k - 1), atol=1e-3)

    def test_anchors_onsets_and_sigma_from_the_train_split(self, pred_db, tmp_path):
        """Train videos alternate 0/2 px (σ = 1); the val video is still, then pans 10 px from frame 40 on."""
        def pan(v, f):
            return (2.0 * (f % 2)) if v != "synth_002" else (10.0 if f >= 40 else 0.0)

        path = tmp_path / "hand.parquet"
        write_motion_table(path, _table(pred_db, pan))
        ev = evaluate(pred_db, [], motion=path, config=_cfg())
        res, per = ev.results, ev.per_sequence
        assert res["sigma"] == pytest.approx(1.0) and res["sigma_source"] == "train split of hand.parquet"
        frame = per["frame"]
        np.testing.assert_array_equal(per["anchor"], frame >= 40)
        np.testing.assert_array_equal(per["still"], frame < 40)
        np.testing.assert_array_equal(per["onset"], frame == 40)  # the last step before it was still
        assert res["subsets"]["onset"]["n"] == 1 and res["subsets"]["onset"]["methods"]["zero"]["ci95"] is None
        assert res["subsets"]["all"]["n"] == len(frame) == res["subsets"]["anchor"]["n"] + res["subsets"]["still"]["n"]

    def test_sigma_without_a_train_split_is_an_error(self, pred_db, tmp_path):
        db = _all_in_test(pred_db, tmp_path)
        t = _table(db, lambda v, f: 1.0)
        with pytest.raises(UsageError, match="--sigma"):
            evaluate(db, [], motion=t, config=_cfg(split="test"))
        ev = evaluate(db, [], motion=t, config=_cfg(split="test", sigma=0.5))
        assert ev.results["sigma"] == 0.5 and ev.results["sigma_source"] == "given (--sigma)"
        assert ev.results["kalman"]["default"] and ev.results["kalman"]["sequences"] == 0
        assert "not fitted (no train-split video" in ev.results["kalman"]["fitted_on"]
        assert ev.results["ar"]["default"] and ev.results["ar"]["coef"] == [0.0]  # no motion, never the scored split
        np.testing.assert_allclose(ev.per_sequence["ar"], ev.per_sequence["zero"])

    def test_without_training_sequences_the_kalman_filter_is_the_default_never_fitted_on_scored_targets(
            self, pred_db, tmp_path):
        """No train split: the fixed default ratio, whatever the scored targets are (they never reach the fit),
        said in results.json and in the caption; with a train split, fitted there."""
        from endomotion.evaluation.baselines import KalmanCV

        db = _all_in_test(pred_db, tmp_path)
        runs = [evaluate(db, [], motion=_table(db, lambda v, f, a=a: a * np.sin(f / (3 + a))),
                         config=_cfg(split="test", sigma=0.5)) for a in (1.0, 2.0)]
        for ev in runs:
            k = ev.results["kalman"]
            assert k["default"] and (k["q"], k["r"]) == (KalmanCV().q, KalmanCV().r) and k["ratio"] == pytest.approx(0.1)
            assert "Kalman baseline not fitted" in format_results(ev.results)
        fitted = evaluate(pred_db, [], motion=_table(pred_db, lambda v, f: np.sin(f / 4.0)), config=_cfg())
        assert not fitted.results["kalman"]["default"] and fitted.results["kalman"]["sequences"] > 0
        assert not fitted.results["ar"]["default"] and fitted.results["ar"]["fitted_on"] == "train split of the given motion table"
        assert "Kalman" not in format_results(fitted.results).splitlines()[0]


class TestPredictors:
    def test_oracle_scores_zero(self, pred_db):
        """The truth itself as a prediction table: 0 px everywhere, −100 % against every baseline."""
        truth = pred_db / "truth.parquet"
        ev = evaluate(pred_db, [], motion=truth, tables={"oracle": truth}, config=_cfg(split="train", target="truth"))
        np.testing.assert_allclose(ev.per_sequence["oracle"], 0, atol=1e-5)
        a = ev.results["subsets"]["all"]["methods"]["oracle"]
        assert a["mean"] == pytest.approx(0, abs=1e-5) and a["vs_best_baseline"]["rel"] == pytest.approx(-1)
        assert ev.results["models"] == ["oracle"] and ev.results["baselines"] == list(BASELINES)

    def test_a_table_missing_sequences_is_an_error(self, pred_db):
        truth = read_motion_table(pred_db / "truth.parquet")
        part = truth.select(truth.frame < 50)
        with pytest.raises(EndomotionError, match="no valid motion for"):
            evaluate(pred_db, [], motion=truth, tables={"part": part}, config=_cfg(target="truth"))

    def test_zero_predictor_equals_zero(self, pred_db, tmp_path):
        m = MotionPredictor("resnet18", recall=4, preview=1)
        with torch.no_grad():
            m.net.fc.weight.zero_()
            m.net.fc.bias.zero_()
        ck = tmp_path / "zero.pt"
        save_predictor(ck, m, {"dn": DN, "input_size": [48, 64], "sigma": 1.0})
        ev = evaluate(pred_db, [ck], motion=pred_db / "truth.parquet", config=_cfg(split="train", target="truth",
                                                                                    checkpoint_names=["z"]))
        np.testing.assert_allclose(ev.per_sequence["z"], ev.per_sequence["zero"], atol=1e-6)
        for s in ev.results["subsets"].values():
            if s["n"]:
                assert s["methods"]["z"]["mean"] == pytest.approx(s["methods"]["zero"]["mean"], abs=1e-6)

    @pytest.mark.slow
    def test_history_predictor_sees_each_sequences_recall_motions(self, pred_db, tmp_path):
        """A predictor wired to repeat its last input motion reproduces taylor_o0 (the same inputs)."""
        from ..conftest import last_motion_predictor

        ck = tmp_path / "o0.pt"
        save_predictor(ck, last_motion_predictor(recall=4), {"dn": DN, "input_size": [48, 64], "sigma": 1.0})
        ev = evaluate(pred_db, [ck], motion=pred_db / "truth.parquet",
                      config=_cfg(split="train", target="truth", batch_size=5, checkpoint_names=["o0"]))
        torch.testing.assert_close(ev.predictions["o0"], ev.predictions["taylor_o0"], atol=1e-3, rtol=1e-4)

    def test_reuse_takes_the_predictions_of_an_earlier_evaluation(self, pred_db, ckpt):
        """Another target, the same recall inputs: the model is not run again (its predictions are looked up)."""
        half = read_motion_table(pred_db / "truth.parquet")
        first = evaluate(pred_db, [ckpt], motion=half, config=_cfg(split="train", target="truth", checkpoint_names=["m"]))
        marked = dataclasses.replace(first, predictions={**first.predictions, "m": first.predictions["m"] + 1000.0})
        again = evaluate(pred_db, [ckpt], motion=half, config=_cfg(split="train", checkpoint_names=["m"]), reuse=marked)
        row = {(v, f): i for i, (v, f) in enumerate(zip(first.per_sequence["video"], first.per_sequence["frame"]))}
        idx = [row[(v, f)] for v, f in zip(again.per_sequence["video"], again.per_sequence["frame"])]
        torch.testing.assert_close(again.predictions["m"], marked.predictions["m"][idx])
        fresh = evaluate(pred_db, [ckpt], motion=half, config=_cfg(split="train", checkpoint_names=["m"]))
        torch.testing.assert_close(fresh.predictions["m"], first.predictions["m"][idx])  # what it stands for
        other = evaluate(pred_db, [ckpt], motion=half, config=_cfg(split="train", checkpoint_names=["other"]),
                         reuse=marked)  # another name: run
        torch.testing.assert_close(other.predictions["other"], fresh.predictions["m"])

    def test_inputs_from_the_estimator(self, pred_db):
        """target=truth: the baselines extrapolate the --motion table (as deployed), scored against the truth."""
        t = read_motion_table(pred_db / "truth.parquet")
        half = MotionTable(t.video, t.frame, t.step, t.duv * 0.5, t.valid)
        run = lambda inputs: evaluate(pred_db, [], motion=half, config=_cfg(split="train", target="truth",
                                                                           inputs=inputs))
        a, b = run("target"), run("estimator")
        torch.testing.assert_close(b.target, a.target)
        torch.testing.assert_close(b.predictions["taylor_o1"], 0.5 * a.predictions["taylor_o1"])
        assert a.results["perfect_inputs"] and not b.results["perfect_inputs"]
        assert "PERFECT PERCEPTION" in format_results(a.results) and "as deployed" in format_results(b.results)
        # the subsets come from the target, whatever the inputs
        np.testing.assert_array_equal(a.per_sequence["anchor"], b.per_sequence["anchor"])
        assert a.results["sigma_source"] == "train split of truth.parquet"


class TestOutputs:
    def test_files(self, pred_db, ckpt, tmp_path):
        ev = evaluate(pred_db, [ckpt], motion=pred_db / "truth.parquet",
                      config=_cfg(split="train", target="truth", checkpoint_names=["r18"]))
        res = ev.results
        assert set(res["subsets"]) == {"anchor", "onset", "still", "all"} and res["models"] == ["r18"]
        for s in res["subsets"].values():
            assert set(s["methods"]) == {*BASELINES, "r18"}
            assert set(s["methods"]["r18"]["vs_best_baseline"]) == {"baseline", "rel", "ci95"}
        allm = res["subsets"]["all"]["methods"]
        lo, hi = allm["r18"]["ci95"]
        assert lo <= allm["r18"]["mean"] <= hi and allm["taylor_o1"]["vs_taylor_o1"]["rel"] == pytest.approx(0)
        best = res["subsets"]["all"]["best_baseline"]
        assert allm[best]["mean"] == min(allm[b]["mean"] for b in BASELINES)
        paths = write_outputs(tmp_path / "out", ev)
        json.loads(paths["json"].read_text(), parse_constant=lambda c: pytest.fail(f"{c} in results.json"))
        t = pq.read_table(paths["parquet"])
        assert t.column_names == ["video", "frame", "anchor", "onset", "still", *BASELINES, "r18"]
        assert t.num_rows == res["subsets"]["all"]["n"]
        assert "| r18 (learned) |" in paths["md"].read_text()

    def test_bad_input(self, pred_db, ckpt, tmp_path):
        with pytest.raises(StoreError, match="no videos in split"):
            evaluate(pred_db, [ckpt], motion=pred_db / "truth.parquet", config=EvaluateConfig(split="test"))
        (tmp_path / "bad.pt").write_text("x")
        with pytest.raises(EndomotionError):
            evaluate(pred_db, [tmp_path / "bad.pt"], motion=pred_db / "truth.parquet", config=EvaluateConfig(split="val"))
        with pytest.raises(UsageError, match="at least 4 recall"):
            evaluate(pred_db, [], motion=pred_db / "truth.parquet", config=_cfg(recall=3))
