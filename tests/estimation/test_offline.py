"""`estimate`: motion table over a DB, resumability, DDP with 2 CPU processes, still segments, bench."""

import numpy as np
import pytest
import torch

from endomotion.errors import StoreError, UsageError
from endomotion.estimation.base import EstimatorOutput
from endomotion.estimation.offline import EstimateConfig, estimate_db
from endomotion.estimation.segments import find_still_segments, segment_frame_mask
from endomotion.io.motion_table import MotionTable, read_motion_table
from endomotion.io.store import FrameStore


class MeanShift:
    """A cheap, exact-answer estimator: duv_x = 100 * (mean(img_tn) - mean(img_t)); picklable."""

    name = "meanshift"

    def estimate(self, img_t, img_tn):
        d = (img_tn.mean(dim=(1, 2, 3)) - img_t.mean(dim=(1, 2, 3))) * 100
        duv = torch.zeros(len(d), 4, 2)
        duv[..., 0] = d[:, None]
        return EstimatorOutput(duv, torch.ones(len(d), dtype=torch.bool))


def expected(db_root, step=5):
    db = FrameStore(db_root)
    rows = {}
    for e in db.videos():
        f = db.read(e.id, range(e.frames)).astype(np.float64).mean(axis=(1, 2, 3)) / 255
        rows[e.id] = (f[step:] - f[:-step]) * 100
    return rows


CFG = dict(num_workers=0, progress=False, accelerator="cpu", devices=1)


class TestEstimateDB:
    def test_every_pair_in_order(self, tiny_db, tmp_path):
        out = tmp_path / "m.parquet"
        table = estimate_db(tiny_db, MeanShift(), out, EstimateConfig(**CFG))
        back = read_motion_table(out)
        assert len(back) == len(table) == sum(e.frames - 5 for e in FrameStore(tiny_db).videos())
        assert back.metadata["estimator"] == "meanshift" and (back.step == 5).all()
        for v, ref in expected(tiny_db).items():
            t = back.for_video(v)
            assert t.frame.tolist() == list(range(len(ref)))
            np.testing.assert_allclose(t.duv[:, 0, 0], ref, atol=1e-3)
        assert not out.with_name(out.name + ".parts").exists()

    def test_feature_estimator_in_workers(self, tiny_db, tmp_path):
        from endomotion.estimation.features import make_feature_estimator
        cfg = EstimateConfig(num_workers=2, progress=False, batch_size=4)
        table = estimate_db(tiny_db, make_feature_estimator("orb"), tmp_path / "m.parquet", cfg)
        assert len(table) > 0 and table.metadata["estimator"] == "orb_ransac"
        assert np.isnan(table.duv[~table.valid]).all()

    def test_resume_skips_finished_videos(self, tiny_db, tmp_path, monkeypatch):
        out = tmp_path / "m.parquet"
        parts = out.with_name(out.name + ".parts")
        estimate_db(tiny_db, MeanShift(), out, EstimateConfig(**CFG))
        ref = read_motion_table(out)
        # simulate a run killed after the first video: its part exists, nothing else
        first = ref.videos()[0]
        parts.mkdir()
        from endomotion.io.motion_table import write_motion_table
        write_motion_table(parts / f"{first}.r0of1.parquet", ref.for_video(first))
        out.unlink()
        seen = []

        class Spy(MeanShift):
            def estimate(self, a, b):
                seen.append(len(a))
                return super().estimate(a, b)

        table = estimate_db(tiny_db, Spy(), out, EstimateConfig(**CFG))
        assert sum(seen) == len(ref.for_video(ref.videos()[1]))  # only the second video was computed
        np.testing.assert_array_equal(table.duv, ref.duv)

    def test_ddp_two_cpu_processes(self, tiny_db, tmp_path):
        out = tmp_path / "m.parquet"
        cfg = EstimateConfig(num_workers=0, progress=False, accelerator="cpu", devices=2, strategy="ddp_spawn")
        estimate_db(tiny_db, MeanShift(), out, cfg)
        back = read_motion_table(out)
        for v, ref in expected(tiny_db).items():
            t = back.for_video(v)
            assert t.frame.tolist() == list(range(len(ref)))  # both ranks' halves merged, no duplicates
            np.testing.assert_allclose(t.duv[:, 0, 0], ref, atol=1e-3)

    def test_bad_input(self, tiny_db, tmp_path):
        with pytest.raises(UsageError, match="step"):
            estimate_db(tiny_db, MeanShift(), tmp_path / "m.parquet", EstimateConfig(step=10_000, **CFG))
        with pytest.raises(StoreError):
            estimate_db(tmp_path / "nodb", MeanShift(), tmp_path / "m.parquet", EstimateConfig(**CFG))
        with pytest.raises(StoreError, match="no videos"):
            estimate_db(tiny_db, MeanShift(), tmp_path / "m.parquet", EstimateConfig(split="test", **CFG))


class TestStillSegments:
    def table(self, norms, valid=None):
        n = len(norms)
        duv = np.zeros((n, 4, 2), np.float32)
        duv[:, :, 0] = np.asarray(norms)[:, None]
        return MotionTable(["v"] * n, np.arange(n), 5, duv, valid)

    def test_runs(self):
        norms = [0] * 30 + [5] * 3 + [0] * 5 + [9] + [0.2] * 30
        segs = find_still_segments(self.table(norms), threshold=1.0, min_length=25)
        # end inclusive: the last still pair (29, 34) reaches frame 34; the 5-pair run at 33 is too short
        assert segs == [("v", 0, 34), ("v", 39, 73)]
        m = segment_frame_mask(segs, "v", 80)
        assert m[0] and m[34] and not m[35] and m[39] and m[73] and not m[74]

    def test_invalid_breaks_runs(self):
        valid = np.ones(60, bool); valid[30] = False
        segs = find_still_segments(self.table([0] * 60, valid), min_length=10)
        assert [(a, b) for _, a, b in segs] == [(0, 34), (31, 64)]

    def test_on_synthetic_truth(self, tiny_db):
        truth = read_motion_table(tiny_db / "truth.parquet")
        segs = find_still_segments(truth, threshold=0.01, min_length=10)
        for v, a, b in segs:
            rows = (truth.video == v) & (truth.frame >= a) & (truth.frame + 5 <= b)
            assert np.abs(truth.duv[rows]).max() == 0


class TestBench:
    def test_bench_rows(self, tiny_db):
        from endomotion.evaluation.bench import bench_estimators, format_bench
        from endomotion.estimation.features import make_feature_estimator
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
        from endomotion.evaluation.bench import bench_estimators, format_bench
        from endomotion.estimation.features import make_feature_estimator
        rows = bench_estimators(tiny_db, {"sift_ransac": make_feature_estimator("sift"), "meanshift": MeanShift()},
                                pairs=8, timing_only=frozenset({"meanshift"}), timing_pairs=3)
        timed = [r for r in rows if r.estimator == "meanshift"]
        assert timed and all(r.n <= 3 and r.ms_per_pair > 0 and r.extra["timing_only"] for r in timed)
        assert all(np.isnan(r.mean) and np.isnan(r.failure_rate) for r in timed)
        assert all(np.isfinite(r.mean) for r in rows if r.estimator == "sift_ransac")
        md = format_bench(rows)
        assert md.count("not scored (timing only)") == len(timed)
