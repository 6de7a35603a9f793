"""`bench-estimators`: rows per estimator, the motion-gain known answers, timing-only rows."""

import numpy as np
import pytest
import torch

from ..conftest import MeanShift


class TestBench:
    def test_bench_rows(self, tiny_db):
        from endomotion.estimation.features import make_feature_estimator
        from endomotion.evaluation.bench import bench_estimators, format_bench
        rows = bench_estimators(tiny_db, {"sift_ransac": make_feature_estimator("sift"), "meanshift": MeanShift()},
                                pairs=8)
        assert {r.estimator for r in rows} == {"sift_ransac", "meanshift"}
        r = rows[0]
        assert r.n == 8 and 0 <= r.failure_rate <= 1 and r.ms_per_pair > 0 and r.peak_rss_mb > 0
        md = format_bench(rows)
        assert "| sift_ransac |" in md and "machine:" in md and "gain (pairs >= 10 px)" in md
        assert all(md_line.count("|") == 16 for md_line in md.splitlines() if md_line.startswith("|"))

    def test_motion_gain_known_answers(self):
        from endomotion.evaluation.bench import motion_gain
        g = torch.Generator().manual_seed(0)
        truth = torch.randn(50, 4, 2, generator=g) + torch.tensor([12.0, -9.0])   # ~15 px pans
        truth[:10] = 0.5                                      # small motions: left out of the gain
        gain, n = motion_gain(0.8 * truth, truth, min_norm=5.0)
        assert n == 40 and abs(gain - 0.8) < 1e-6
        # noise orthogonal to the truth does not bias it; an exact estimate has gain 1
        assert motion_gain(truth, truth, min_norm=5.0)[0] == pytest.approx(1.0)
        perp = torch.stack([-truth[..., 1], truth[..., 0]], dim=-1)
        assert motion_gain(truth + 0.3 * perp, truth, min_norm=5.0)[0] == pytest.approx(1.0)
        gain, n = motion_gain(truth[:10], truth[:10], min_norm=5.0)
        assert n == 0 and np.isnan(gain)

    def test_timing_only_rows_are_timed_not_scored(self, tiny_db):
        from endomotion.estimation.features import make_feature_estimator
        from endomotion.evaluation.bench import bench_estimators, format_bench
        rows = bench_estimators(tiny_db, {"sift_ransac": make_feature_estimator("sift"), "meanshift": MeanShift()},
                                pairs=8, timing_only=frozenset({"meanshift"}), timing_pairs=3)
        timed = [r for r in rows if r.estimator == "meanshift"]
        assert timed and all(r.n <= 3 and r.ms_per_pair > 0 and r.extra["timing_only"] for r in timed)
        assert all(np.isnan(r.mean) and np.isnan(r.failure_rate) for r in timed)
        assert all(np.isfinite(r.mean) for r in rows if r.estimator == "sift_ransac")
        md = format_bench(rows)
        assert md.count("not scored (timing only)") == len(timed)
