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


class TestMaxTargetErr:
    """``max_target_err_px``: a sequence with a needed pair above it is not valid for the loss; unknown is kept."""

    @staticmethod
    def _table_batch(err_px):
        """One video of 12 pairs (step 2, all valid, a 1 px pan) with ``err_px`` per frame; sequences start at
        frames 0, 2, 4 (TINY: 5 frames 2 apart, all 4 pairs needed), collated as the datamodule does."""
        from endomotion.io.motion_table import MotionTable
        from endomotion.prediction.data import PairMotions

        n = 12
        duv = np.zeros((n, 4, 2), np.float32)
        duv[..., 0] = 1.0
        t = MotionTable(["v"] * n, np.arange(n), 2, duv, np.ones(n, bool), err_px=err_px)
        pm = PairMotions(t, 2)
        items = []
        for s in (0, 2, 4):
            frames = s + 2 * np.arange(5)
            d, v = pm("v", frames)
            items.append({"pair_duv": torch.from_numpy(d), "pair_valid": torch.from_numpy(v),
                          "pair_err": torch.from_numpy(pm.err("v", frames))})
        return torch.utils.data.default_collate(items)

    def test_table_targets_mask_sequences_with_a_large_err_px(self):
        err = np.full(12, 0.4, np.float32)
        err[8] = 2.5       # the pair 8 -> 10: in the sequences starting at 2 (its last pair) and 4 (its 3rd)
        err[0] = np.nan    # unknown: kept
        batch = self._table_batch(err)
        eye = torch.eye(3, dtype=torch.float64)[None].expand(3, 3, 3)
        off = PredictionModule(PredictorTrainConfig(**{**TINY, "targets": "table"}), None, sigma=1.0)
        on = PredictionModule(PredictorTrainConfig(**{**TINY, "targets": "table", "max_target_err_px": 1.0}),
                              None, sigma=1.0)
        hist0, steps0, valid0 = off.targets(eye, batch)
        hist1, steps1, valid1 = on.targets(eye, batch)
        assert valid0.tolist() == [True, True, True]           # default None: unchanged
        assert valid1.tolist() == [True, False, False]
        torch.testing.assert_close(steps1, steps0)              # only the mask changes
        torch.testing.assert_close(hist1, hist0)
        loose = PredictionModule(PredictorTrainConfig(**{**TINY, "targets": "table", "max_target_err_px": 3.0}),
                                 None, sigma=1.0)
        assert loose.targets(eye, batch)[2].all()

    def test_table_without_err_px_is_unchanged(self):
        batch = self._table_batch(None)
        eye = torch.eye(3, dtype=torch.float64)[None].expand(3, 3, 3)
        on = PredictionModule(PredictorTrainConfig(**{**TINY, "targets": "table", "max_target_err_px": 0.1}),
                              None, sigma=1.0)
        assert on.targets(eye, batch)[2].all()
        del batch["pair_err"]  # a batch without the key (older datasets) too
        assert on.targets(eye, batch)[2].all()

    def test_masked_sequences_leave_the_loss(self):
        """Masked sequences do not change the loss: the same as a batch without them."""
        err = np.full(12, 0.4, np.float32)
        err[8] = 2.5
        batch = self._table_batch(err)
        c = PredictorTrainConfig(**{**TINY, "targets": "table", "max_target_err_px": 1.0, "augment": False})
        torch.manual_seed(0)
        mod = PredictionModule(c, None, sigma=1.0)
        mod.log_dict = lambda *a, **k: None
        mod.eval()
        g = torch.Generator().manual_seed(0)
        batch["recall"] = torch.randint(0, 255, (3, 4, 3, 48, 64), generator=g, dtype=torch.uint8)
        with torch.no_grad():
            loss = mod._step(dict(batch), "train")
            first = {k: v[:1] for k, v in batch.items()}
            torch.testing.assert_close(loss, mod._step(first, "train"))

    def test_online_targets_use_the_estimators_err_px(self):
        from endomotion.estimation.base import EstimatorOutput

        class Reports:
            """Zero motion, valid, with err_px 0.3 px except 5 px for the pair at flat index ``bad``."""
            name = "reports"

            def __init__(self, bad=None, with_err=True):
                self.bad, self.with_err = bad, with_err

            def estimate(self, a, b):
                err = torch.full((len(a),), 0.3)
                if self.bad is not None:
                    err[self.bad] = 5.0
                return EstimatorOutput(torch.zeros(len(a), 4, 2), torch.ones(len(a), dtype=torch.bool),
                                       err if self.with_err else None)

        c = PredictorTrainConfig(**{**TINY, "targets": "online", "max_target_err_px": 1.0})
        batch = {"pairs": torch.zeros(2, 5, 3, 240, 320, dtype=torch.uint8)}  # 2 sequences of 4 pairs
        eye = torch.eye(3, dtype=torch.float64)[None].expand(2, 3, 3)
        assert PredictionModule(c, Reports(bad=6), sigma=1.0).targets(eye, batch)[2].tolist() == [True, False]
        assert PredictionModule(c, Reports(), sigma=1.0).targets(eye, batch)[2].all()
        assert PredictionModule(c, Reports(bad=6, with_err=False), sigma=1.0).targets(eye, batch)[2].all()
        c0 = PredictorTrainConfig(**{**TINY, "targets": "online"})
        assert PredictionModule(c0, Reports(bad=6), sigma=1.0).targets(eye, batch)[2].all()  # off by default
