"""The independent recomputation (evaluation.recompute): it agrees with a real evaluation's files, and notices a
dropped sequence, a changed baseline mean, a changed Kalman fit and a learned method's missing rows."""

import json
import shutil

import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from endomotion.evaluation.evaluate import EvaluateConfig, evaluate, write_outputs
from endomotion.evaluation.recompute import RecomputeMismatch, check_evaluation
from endomotion.io.motion_table import MotionTable, read_motion_table, write_motion_table

from .recompute import recompute


@pytest.fixture(scope="module")
def evaluated(pred_db, tmp_path_factory):
    """An evaluation of the val split against the truth, estimator inputs (a noisy half of the truth with a gap),
    the truth as a 'learned' method (a motion table), written as evaluate writes it."""
    import numpy as np

    root = tmp_path_factory.mktemp("recomp")
    t = read_motion_table(pred_db / "truth.parquet")
    rng = np.random.default_rng(0)
    valid = t.valid.copy()
    valid[(t.frame % 17) == 3] = False
    duv = (0.5 * t.duv + rng.normal(0, 0.3, t.duv.shape)).astype(np.float32)
    duv[~valid] = np.nan
    est = root / "motion_est_2.parquet"
    write_motion_table(est, MotionTable(t.video, t.frame, t.step, duv, valid))
    cfg = EvaluateConfig(split="val", target="truth", recall=4, dn=2, num_workers=0, bootstrap=100)
    ev = evaluate(pred_db, [], motion=est, tables={"oracle": pred_db / "truth.parquet"}, config=cfg)
    write_outputs(root / "eval", ev)
    return root / "eval", est, ev


def _copy(evaluated, tmp_path):
    src, est, _ = evaluated
    dst = tmp_path / "eval"
    shutil.copytree(src, dst)
    return dst, est


def test_agrees_with_the_evaluation(evaluated, pred_db):
    out, est, ev = evaluated
    rec = check_evaluation(out, motion=est)
    assert rec.keys() == list(zip(ev.per_sequence["video"].tolist(), ev.per_sequence["frame"].tolist()))
    assert rec.sigma == pytest.approx(ev.results["sigma"]) and not rec.kalman["default"]
    got = recompute(pred_db, est, out / "per_sequence.parquet")
    for k in ("zero", "taylor_o0", "taylor_o1", "taylor_o2", "kalman", "ar"):
        assert got[k] == pytest.approx(ev.per_sequence[k], abs=1e-3)
    assert (got["anchor"] == ev.per_sequence["anchor"]).all() and (got["onset"] == ev.per_sequence["onset"]).all()


def test_a_dropped_sequence_is_detected(evaluated, tmp_path):
    out, est = _copy(evaluated, tmp_path)
    t = pq.read_table(out / "per_sequence.parquet")
    pq.write_table(pa.concat_tables([t.slice(0, 5), t.slice(6)]),
                   out / "per_sequence.parquet")
    with pytest.raises(RecomputeMismatch, match="lacks 1 of the .* rebuilt sequences"):
        check_evaluation(out, motion=est)


def test_a_dropped_sequence_in_both_files_is_detected(evaluated, tmp_path):
    """The rows and results.json's counts agree with each other, not with the DB: still caught."""
    out, est = _copy(evaluated, tmp_path)
    t = pq.read_table(out / "per_sequence.parquet")
    pq.write_table(t.slice(1), out / "per_sequence.parquet")
    res = json.loads((out / "results.json").read_text())
    res["subsets"]["all"]["n"] -= 1
    (out / "results.json").write_text(json.dumps(res))
    with pytest.raises(RecomputeMismatch, match="lacks 1 of"):
        check_evaluation(out, motion=est)


@pytest.mark.parametrize("method", ["taylor_o2", "kalman", "zero", "ar"])
def test_a_changed_baseline_mean_is_detected(evaluated, tmp_path, method):
    out, est = _copy(evaluated, tmp_path)
    res = json.loads((out / "results.json").read_text())
    res["subsets"]["all"]["methods"][method]["mean"] += 0.05
    (out / "results.json").write_text(json.dumps(res))
    with pytest.raises(RecomputeMismatch, match=f"all: {method} mean"):
        check_evaluation(out, motion=est)


def test_a_changed_kalman_fit_and_a_learned_methods_missing_values_are_detected(evaluated, tmp_path):
    import numpy as np

    out, est = _copy(evaluated, tmp_path)
    res = json.loads((out / "results.json").read_text())
    res["kalman"]["sequences"] += 1
    res["ar"]["coef"][0] += 0.01
    (out / "results.json").write_text(json.dumps(res))
    t = pq.read_table(out / "per_sequence.parquet").to_pydict()
    t["oracle"][2] = float("nan")
    pq.write_table(pa.table({k: pa.array(np.asarray(v)) for k, v in t.items()}), out / "per_sequence.parquet")
    with pytest.raises(RecomputeMismatch) as e:
        check_evaluation(out, motion=est)
    assert "kalman fit" in str(e.value) and "ar fit" in str(e.value) and "oracle: 1 non-finite" in str(e.value)
