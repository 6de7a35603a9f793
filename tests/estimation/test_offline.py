"""`estimate`: motion table over a DB, resumability, DDP with 2 CPU processes, bad input."""

import numpy as np
import pytest

from endomotion.errors import StoreError, UsageError
from endomotion.estimation.offline import EstimateConfig, estimate_db
from endomotion.io.motion_table import read_motion_table
from endomotion.io.store import FrameStore

from ..conftest import MeanShift


def expected(db_root, step=5):
    db = FrameStore(db_root)
    rows = {}
    for e in db.videos():
        f = db.read(e.id, range(e.frames)).astype(np.float64).mean(axis=(1, 2, 3)) / 255
        rows[e.id] = (f[step:] - f[:-step]) * 100
    return rows


CFG = dict(num_workers=0, progress=False, accelerator="cpu", devices=1)


class Spy(MeanShift):
    """MeanShift that counts the pairs it estimates."""

    def __init__(self, seen: list):
        self._seen = seen

    def estimate(self, a, b):
        self._seen.append(len(a))
        return super().estimate(a, b)


class Dies(MeanShift):
    """MeanShift killed after ``pairs`` pairs (as a run stopped half way)."""

    def __init__(self, pairs: int):
        self._left = pairs

    def estimate(self, a, b):
        self._left -= len(a)
        if self._left < 0:
            raise RuntimeError("killed")
        return super().estimate(a, b)


def parts_of(out):
    return out.with_name(out.name + ".parts")


def killed(db, out, pairs):
    """An estimate of ``db`` into ``out`` that dies after ``pairs`` pairs, leaving its parts."""
    with pytest.raises(RuntimeError, match="killed"):
        estimate_db(db, Dies(pairs), out, EstimateConfig(**CFG))


class TestEstimateDB:
    def test_a_second_writer_of_the_same_table_refuses(self, tiny_db, tmp_path, monkeypatch):
        from endomotion.io.lock import file_lock

        out = tmp_path / "m.parquet"
        with file_lock(tmp_path / "m.parquet.lock"):  # another estimate is writing m.parquet
            with pytest.raises(StoreError, match="another `endomotion estimate` is writing"):
                estimate_db(tiny_db, MeanShift(), out, EstimateConfig(**CFG))
            assert not out.exists()
        assert len(estimate_db(tiny_db, MeanShift(), out, EstimateConfig(**CFG))) > 0  # released: the next one runs
        with file_lock(tmp_path / "m.parquet.lock"):
            monkeypatch.setenv("LOCAL_RANK", "1")  # a launched DDP rank > 0 takes no lock (rank 0 holds it)
            assert len(estimate_db(tiny_db, MeanShift(), out, EstimateConfig(**CFG))) > 0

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

    @pytest.mark.slow
    def test_feature_estimator_in_workers(self, tiny_db, tmp_path):
        from endomotion.estimation.features import make_feature_estimator
        cfg = EstimateConfig(num_workers=2, progress=False, batch_size=4)
        table = estimate_db(tiny_db, make_feature_estimator("orb"), tmp_path / "m.parquet", cfg)
        assert len(table) > 0 and table.metadata["estimator"] == "orb_ransac" and "weights" not in table.metadata
        assert np.isnan(table.duv[~table.valid]).all()

    def test_the_default_estimator_writes_err_px(self, tiny_db, tmp_path):
        from endomotion.estimation.registry import DEFAULT_ESTIMATOR, make_estimator

        table = estimate_db(tiny_db, make_estimator(DEFAULT_ESTIMATOR), tmp_path / "m.parquet",
                            EstimateConfig(**CFG))
        assert table.valid.all() and table.err_px is not None
        assert np.isfinite(table.err_px).all() and (table.err_px > 0).all()
        truth = read_motion_table(tiny_db / "truth.parquet")
        rows = np.array([truth.lookup(v, np.array([f]), 5)[0] for v, f in zip(table.video, table.frame)])
        err = np.linalg.norm(table.duv - truth.duv[rows], axis=-1).mean(-1)
        assert err.mean() < 1.0, err.mean()
        back = read_motion_table(tmp_path / "m.parquet")
        assert back.err_px is not None
        from endomotion.estimation.registry import shipped_weights_hash
        assert back.metadata["weights"] == shipped_weights_hash()  # which network: train warns about this one

    def test_resume_skips_finished_videos(self, tiny_db, tmp_path):
        out = tmp_path / "m.parquet"
        ref = expected(tiny_db)
        first, second = ref
        killed(tiny_db, out, len(ref[first]) + 5)  # dies after the first video's part was written
        assert sorted(p.name for p in parts_of(out).glob("*.parquet")) == [f"{first}.r0of1.parquet"]
        seen = []
        table = estimate_db(tiny_db, Spy(seen), out, EstimateConfig(**CFG))
        assert sum(seen) == len(ref[second])  # only the second video was computed
        for v, r in ref.items():
            np.testing.assert_allclose(table.for_video(v).duv[:, 0, 0], r, atol=1e-3)
        assert not parts_of(out).exists()

    @pytest.mark.slow  # two estimates each, about 3 s
    @pytest.mark.parametrize("other", ["estimator", "settings", "step"])
    def test_parts_of_other_settings_are_discarded(self, tiny_db, tmp_path, capsys, other):
        out = tmp_path / "m.parquet"
        n_first = FrameStore(tiny_db).videos()[0].frames - 5
        killed(tiny_db, out, n_first + 5)
        seen = []
        est = Spy(seen)
        if other == "estimator":
            est.name = "meanshift2"
        elif other == "settings":
            est.gain = 2.0  # a public setting
        step = 4 if other == "step" else 5
        table = estimate_db(tiny_db, est, out, EstimateConfig(step=step, **CFG))
        assert sum(seen) == len(table)  # nothing reused
        err = capsys.readouterr().err
        assert "discarding 1 part file(s) of an earlier estimate (made with other settings: " in err
        assert {"estimator": "estimator meanshift -> meanshift2", "settings": "settings.gain unset -> 2)",
                "step": "step 5 -> 4)"}[other] in err

    @pytest.mark.slow  # two estimates
    def test_parts_of_a_changed_video_are_discarded(self, tiny_db, tmp_path):
        import json

        out = tmp_path / "m.parquet"
        first = FrameStore(tiny_db).videos()[0]
        killed(tiny_db, out, first.frames - 5 + 5)
        fp = parts_of(out) / "fingerprint.json"
        rec = json.loads(fp.read_text())
        rec["videos"][first.id] = "50 frames, index 0123456789abcdef"  # as if prepared again since
        fp.write_text(json.dumps(rec))
        seen = []
        table = estimate_db(tiny_db, Spy(seen), out, EstimateConfig(**CFG))
        assert sum(seen) == len(table)

    @pytest.mark.slow  # two estimates
    def test_parts_of_unknown_origin_are_discarded(self, tiny_db, tmp_path, capsys):
        from endomotion.io.motion_table import write_motion_table

        out = tmp_path / "m.parquet"
        ref = estimate_db(tiny_db, MeanShift(), tmp_path / "ref.parquet", EstimateConfig(**CFG))
        parts_of(out).mkdir()
        first = ref.videos()[0]
        write_motion_table(parts_of(out) / f"{first}.r0of1.parquet", ref.for_video(first))  # no fingerprint.json
        seen = []
        estimate_db(tiny_db, Spy(seen), out, EstimateConfig(**CFG))
        assert sum(seen) == len(ref) and "(no readable fingerprint)" in capsys.readouterr().err

    def test_fingerprint(self, tiny_db):
        import torch

        from endomotion.estimation.offline import fingerprint, weights_hash

        db = FrameStore(tiny_db)
        fp = fingerprint(MeanShift(), db, [e.id for e in db.videos()], 5)
        assert fp["estimator"] == "meanshift" and fp["weights"] is None and fp["step"] == 5 and fp["settings"] == {}
        assert all(v.startswith(f"{db.num_frames(k)} frames, index ") for k, v in fp["videos"].items())
        net = torch.nn.Linear(3, 2)
        a = weights_hash(net)
        with torch.no_grad():
            net.bias[0] += 1
        assert a != weights_hash(net) == weights_hash(net) and len(a) == 32

    @pytest.mark.slow  # 21 s on 2 busy CPU cores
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

    def test_incomplete_db_is_refused(self, tiny_db, tmp_path):
        import shutil
        shutil.copytree(tiny_db, tmp_path / "db")
        m = FrameStore(tmp_path / "db").manifest
        FrameStore.write_manifest(tmp_path / "db", FrameStore(tmp_path / "db").videos()[:1], size=m["size"],
                                  complete=False, pending=["synth_001"])  # as a shard of `prepare --shard` leaves it
        with pytest.raises(StoreError, match="incomplete database .* 1 still pending.* finish `endomotion prepare`"):
            estimate_db(tmp_path / "db", MeanShift(), tmp_path / "m.parquet", EstimateConfig(**CFG))
        assert not (tmp_path / "m.parquet").exists()
