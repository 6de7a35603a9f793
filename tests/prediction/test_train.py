"""Training: smoke run, overfitting one batch, exact resume, DDP with 2 CPU processes, bad input."""

import numpy as np
import pytest
import torch

from endomotion.errors import ConfigError, MotionTableError, UsageError
from endomotion.io.motion_table import MotionTable
from endomotion.prediction.checkpoint import load_predictor
from endomotion.prediction.config import PredictorTrainConfig
from endomotion.prediction.data import SequenceDataModule
from endomotion.prediction.module import PredictionModule
from endomotion.prediction.train import train_predictor

from ..conftest import TINY


def cfg(tmp_path, **kw):
    return {**TINY, "out_dir": str(tmp_path / "run"), **kw}


class TestTrain:
    def test_smoke_writes_everything(self, pred_db, tmp_path):
        run = train_predictor(pred_db, pred_db / "truth.parquet", cfg(tmp_path, limit_train_batches=2))
        assert (run / "checkpoints" / "last.ckpt").is_file() and (run / "config.yaml").is_file()
        model, meta = load_predictor(run / "predictor.pt")
        assert meta["recall"] == 4 and meta["dn"] == 2 and meta["sigma"] > 0
        import csv
        rows = list(csv.DictReader(open(run / "logs" / "version_0" / "metrics.csv")))
        keys = set().union(*rows)
        assert {"val/mpd", "val/taylor_o1", "val/taylor_o2"} <= keys

    @pytest.mark.parametrize("history", [False, True])
    def test_overfit_one_batch(self, pred_db, history):
        c = PredictorTrainConfig(**{**TINY, "augment": False, "lam": 0.0, "history": history})
        dm = SequenceDataModule(pred_db, pred_db / "truth.parquet", c)
        ds = dm.train_dataloader().dataset
        moving = np.flatnonzero(ds.anchors)[:8]  # sequences whose target really moves
        assert len(moving) >= 4
        batch = torch.utils.data.default_collate([ds[int(i)] for i in moving])
        mod = PredictionModule(c, None, sigma=dm.sigma)
        mod.log_dict = lambda *a, **k: None
        mod.log = lambda *a, **k: None
        opt = torch.optim.Adam(mod.parameters(), lr=3e-3)
        mod.train()
        first = None
        for _ in range(60):
            loss = mod._step(batch, "train")
            first = first if first is not None else loss.item()
            opt.zero_grad(); loss.backward(); opt.step()
        assert loss.item() < 0.2 * first, (first, loss.item())

    def test_resume_gives_same_result(self, pred_db, tmp_path):
        base = dict(augment=False, limit_train_batches=3, limit_val_batches=1, random_offset=False)
        straight = train_predictor(pred_db, pred_db / "truth.parquet", cfg(tmp_path / "a", epochs=2, **base))
        train_predictor(pred_db, pred_db / "truth.parquet", cfg(tmp_path / "b", epochs=1, **base))
        resumed = train_predictor(pred_db, pred_db / "truth.parquet", cfg(tmp_path / "b", epochs=2, **base))
        a = torch.load(straight / "checkpoints" / "last.ckpt", weights_only=True)   # plain data
        b = torch.load(resumed / "checkpoints" / "last.ckpt", weights_only=True)
        assert a["epoch"] == b["epoch"] == 1
        for k, v in a["state_dict"].items():
            torch.testing.assert_close(v, b["state_dict"][k], atol=1e-5, rtol=1e-4)

    def test_ddp_two_cpu_processes(self, pred_db, tmp_path):
        run = train_predictor(pred_db, pred_db / "truth.parquet",
                              cfg(tmp_path, devices=2, strategy="ddp_spawn", limit_train_batches=2, limit_val_batches=1))
        assert (run / "predictor.pt").is_file()

    def test_table_targets_and_multistep(self, pred_db, tmp_path):
        run = train_predictor(pred_db, pred_db / "truth.parquet",
                              cfg(tmp_path, targets="table", preview=2, limit_train_batches=2))
        model, meta = load_predictor(run / "predictor.pt")
        assert meta["preview"] == 2 and model.net.fc.out_features == 16

    def test_history_with_online_targets(self, pred_db, tmp_path):
        from endomotion.estimation.features import FeatureEstimator
        run = train_predictor(pred_db, pred_db / "truth.parquet",
                              cfg(tmp_path, targets="online", history=True, limit_train_batches=2, limit_val_batches=1),
                              estimator=FeatureEstimator("orb"))
        model, meta = load_predictor(run / "predictor.pt")
        assert model.history and meta["history"] is True


class TestOnlineTargets:
    def test_online_estimator_and_flip_consistency(self, pred_db):
        """The online branch runs the estimator on augmented frames; a horizontal flip negates duv_x."""
        from endomotion.estimation.base import EstimatorOutput

        class PanMeter:
            """Reports the true pan of the pair under test by comparing brightness centroids (exact here)."""
            name = "centroid"

            def estimate(self, a, b):
                w = torch.arange(a.shape[-1], dtype=a.dtype)
                ca = (a.mean(dim=(1, 2)) * w).sum(-1) / a.mean(dim=(1, 2)).sum(-1)
                cb = (b.mean(dim=(1, 2)) * w).sum(-1) / b.mean(dim=(1, 2)).sum(-1)
                duv = torch.zeros(len(a), 4, 2)
                duv[..., 0] = (ca - cb)[:, None]
                return EstimatorOutput(duv, torch.ones(len(a), dtype=torch.bool))

        c = PredictorTrainConfig(**{**TINY, "targets": "online"})
        mod = PredictionModule(c, PanMeter(), sigma=1.0)
        clip = torch.zeros(1, 5, 3, 240, 320)
        for k in range(5):
            clip[0, k, :, 100:140, 100 - 6 * k : 130 - 6 * k] = 1.0  # content moves left: camera pans right
        batch = {"pairs": (clip * 255).to(torch.uint8)}  # frames 0..4: the pairs of N=4, M=1
        eye = torch.eye(3, dtype=torch.float64)[None]
        hist, steps, valid = mod.targets(eye, batch)
        assert valid.all() and hist.shape == (1, 3, 4, 2) and (steps[..., 0] > 5).all()
        F = torch.tensor([[[-1.0, 0, 319], [0, 1, 0], [0, 0, 1]]], dtype=torch.float64)
        _, steps_f, _ = mod.targets(F, batch)  # the estimator sees the flipped frames
        torch.testing.assert_close(steps_f[..., 0], -steps[..., 0], atol=0.05, rtol=0)


class TestBadInput:
    def test_table_for_another_db(self, pred_db, tmp_path):
        other = MotionTable(["elsewhere"] * 3, [0, 1, 2], 2, np.zeros((3, 4, 2)), None)
        with pytest.raises(MotionTableError, match="does not match"):
            train_predictor(pred_db, other, cfg(tmp_path))

    def test_truth_with_another_step(self, pred_db, tmp_path):
        with pytest.raises(MotionTableError, match="step 3"):
            train_predictor(pred_db, pred_db / "truth.parquet", cfg(tmp_path, dn=3, dc=3))

    def test_sequences_longer_than_videos(self, pred_db, tmp_path):
        with pytest.raises(UsageError, match="no sequences"):
            train_predictor(pred_db, pred_db / "truth.parquet", cfg(tmp_path, recall=60, dn=5))

    def test_bad_config(self, pred_db, tmp_path):
        with pytest.raises(ConfigError):
            train_predictor(pred_db, pred_db / "truth.parquet", cfg(tmp_path, targets="oracle"))
        with pytest.raises(ConfigError, match="unknown option"):
            train_predictor(pred_db, pred_db / "truth.parquet", cfg(tmp_path, epochz=3))
