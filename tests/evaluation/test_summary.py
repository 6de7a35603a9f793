"""The summary of an evaluation: best baseline, relative differences and their intervals, nulls, sigma_for."""

import json

import numpy as np
import pytest

from endomotion.evaluation.baselines import BASELINES
from endomotion.evaluation.summary import SUBSETS, subset_masks, summarize


def _per(n=40, onset=3):
    rng = np.random.default_rng(0)
    target = rng.uniform(0.5, 4.0, n)
    per = {"video": np.repeat(["a", "b"], n // 2), "frame": np.tile(np.arange(n // 2) * 5, 2),
           "anchor": target > 1.0, "still": target <= 1.0, "all": np.ones(n, bool)}
    per["onset"] = np.zeros(n, bool)
    per["onset"][np.flatnonzero(per["anchor"])[:onset]] = True
    for k, b in enumerate(BASELINES):
        per[b] = target * (1.0 + 0.2 * k)          # zero is the best baseline
    per["model"] = 0.5 * per["zero"]               # exactly half of the best baseline
    return per


def _summary(per, **kw):
    return summarize(per, baselines=list(BASELINES), models=["model"], sigma=1.0, sigma_source="given (--sigma)",
                     block=4, replicates=300, **kw)


def test_best_baseline_and_relative_differences():
    res = _summary(_per())
    a = res["subsets"]["anchor"]
    assert a["best_baseline"] == "zero"
    vb = a["methods"]["model"]["vs_best_baseline"]
    assert vb["baseline"] == "zero" and vb["rel"] == pytest.approx(-0.5)
    assert vb["ci95"] == pytest.approx([-0.5, -0.5])  # a constant ratio in every replicate
    o1 = a["methods"]["model"]["vs_taylor_o1"]
    assert o1["rel"] == pytest.approx(0.5 / 1.4 - 1) and o1["ci95"][0] <= o1["rel"] <= o1["ci95"][1]
    lo, hi = a["methods"]["zero"]["ci95"]
    assert lo < a["methods"]["zero"]["mean"] < hi
    assert "vs_best_baseline" not in a["methods"]["zero"]


def test_small_and_empty_subsets_give_null_never_nan():
    per = _per(onset=3)
    per["still"][:] = False
    res = _summary(per)
    onset, still = res["subsets"]["onset"], res["subsets"]["still"]
    assert onset["n"] == 3 and all(e["ci95"] is None for e in onset["methods"].values())
    assert onset["methods"]["model"]["vs_best_baseline"]["ci95"] is None
    assert still["n"] == 0 and still["best_baseline"] is None and still["methods"]["zero"]["mean"] is None
    json.dumps(res, allow_nan=False)  # strict JSON
    assert list(res["subsets"]) == list(SUBSETS) and res["intervals"]["block_sequences"] == 4


def test_subset_masks_from_the_target():
    pan = lambda x: np.tile(np.array([x, 0.0]), (4, 1))
    target = np.stack([pan(0.5), pan(2.0), pan(2.0), pan(3.0)])
    last = np.stack([pan(0.0), pan(0.4), pan(2.0), pan(0.1)])
    m = subset_masks(target, last, np.array([True, True, True, False]), sigma=1.0)
    np.testing.assert_array_equal(m["anchor"], [False, True, True, True])
    np.testing.assert_array_equal(m["onset"], [False, True, False, False])  # an invalid last step is no onset
    np.testing.assert_array_equal(m["still"], [True, False, False, False])


@pytest.mark.parametrize("bad", [float("nan"), float("inf")])
def test_a_non_finite_baseline_is_an_error_naming_it(bad):
    """A NaN or infinite baseline mean never silently leaves the best-baseline ranking."""
    from endomotion.errors import EndomotionError, EvaluationError

    per = _per()
    per["taylor_o2"] = per["taylor_o2"].copy()
    per["taylor_o2"][0] = bad
    with pytest.raises(EvaluationError, match="baseline 'taylor_o2' has a non-finite mean") as e:
        _summary(per)
    assert isinstance(e.value, EndomotionError) and len(str(e.value).splitlines()) == 1


def test_a_non_finite_model_is_null_and_an_empty_subset_ranks_nothing():
    per = _per()
    per["model"] = per["model"].copy()
    per["model"][:] = np.nan
    per["still"][:] = False
    res = _summary(per)
    json.dumps(res, allow_nan=False)
    assert res["subsets"]["all"]["methods"]["model"]["mean"] is None
    assert res["subsets"]["all"]["best_baseline"] == "zero" and res["subsets"]["still"]["best_baseline"] is None
