"""`build_estimators`: the rows of bench-estimators (deep x amp x refine, features, LoFTR without weights)."""

import pytest

from endomotion.estimation.deep import homography_net18, save_estimator
from endomotion.estimation.registry import EstimatorSet, build_estimators


@pytest.fixture(scope="module")
def weights(tmp_path_factory):
    d = tmp_path_factory.mktemp("w")
    for name in ("a.pt", "b.pt"):
        save_estimator(d / name, homography_net18(), {"input_size": (60, 80)})
    return [d / "a.pt", d / "b.pt"]


class TestBuildEstimators:
    @pytest.mark.slow
    def test_one_deep_row_per_combination(self, weights):
        s = build_estimators(["deep"], weights=weights, amp=["none", "bf16"], refine=[0, 1])
        assert isinstance(s, EstimatorSet) and len(s.estimators) == 8 and not s.timing_only and not s.notes
        labels = list(s.estimators)
        assert sum("a.pt" in k for k in labels) == 4 and sum("b.pt" in k for k in labels) == 4
        assert any(k.endswith("(1 pass, fp32)") for k in labels) and any(k.endswith("(2 passes, bf16)") for k in labels)

    def test_one_weights_file_no_file_name(self, weights):
        s = build_estimators(["deep", "orb"], weights=weights[:1], amp=["none"], refine=[0])
        (deep, orb) = s.estimators
        assert "a.pt" not in deep and deep.endswith("(1 pass, fp32)") and orb == "orb_ransac"

    def test_guided_rows_name_their_network(self, weights):
        s = build_estimators(["guided"], weights=weights[:1], amp=["none"], refine=[0, 1])
        labels = list(s.estimators)
        assert len(labels) == 2 and all(x.startswith("guided (deep-") for x in labels)
        assert labels[0].endswith(", 1 pass, fp32)") and labels[1].endswith(", 2 passes, fp32)")
        assert s.estimators[labels[1]].prior.refine == 1

    def test_loftr_without_weights(self):
        s = build_estimators(["loftr", "sift"])
        assert list(s.estimators) == ["sift_ransac"] and "loftr skipped" in s.notes[0]

    def test_loftr_random_is_timing_only(self):
        pytest.importorskip("kornia")
        s = build_estimators(["loftr"], loftr_random=True)
        assert list(s.estimators) == ["loftr_ransac (random weights)"] == list(s.timing_only)
