"""PredictionModule: the pairs a sequence needs, overfitting one batch, online targets under a flip."""

import numpy as np
import pytest
import torch

from endomotion.prediction.config import PredictorTrainConfig
from endomotion.prediction.data import SequenceDataModule
from endomotion.prediction.module import PredictionModule, needed_pairs

from ..conftest import TINY


def test_needed_pairs():
    assert needed_pairs(14, 1) == (10, 14)  # pairs 10..12 for Taylor, pair 13 = last recall -> preview
    assert needed_pairs(4, 2) == (0, 5)
    assert needed_pairs(14, 1, history=True) == (0, 14)  # a history predictor sees all recall pairs


class TestTrainingStep:
    @pytest.mark.slow  # 119-167 s each on 2 busy CPU cores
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
