"""The history warm start: it learns a rule Taylor cannot know, leaves the images without say, and a training run
does it once (a resumed run does not redo it)."""

import json

import numpy as np
import pytest
import torch

from endomotion import WORK_SIZE
from endomotion.errors import ConfigError
from endomotion.geometry import mean_pairwise_distance
from endomotion.prediction.config import PredictorTrainConfig
from endomotion.prediction.history_fit import fit_history
from endomotion.prediction.model import MotionPredictor, predict
from endomotion.prediction.taylor import taylor

from ..conftest import TINY


def _decelerating(n: int, recall: int, seed: int = 0) -> torch.Tensor:
    """``(n, recall, 4, 2)`` translations that halve every step: O(1) extrapolates a constant step, the truth is half."""
    g = torch.Generator().manual_seed(seed)
    v0 = (torch.rand(n, 1, 2, generator=g) * 2 - 1) * 24.0
    scale = 0.5 ** torch.arange(recall, dtype=torch.float32)[None, :, None]
    return (v0 * scale)[:, :, None, :].expand(n, recall, 4, 2).contiguous()


def _cfg(**kw) -> PredictorTrainConfig:
    base = dict(backbone="resnet18", input_size=(48, 64), recall=6, history=True, residual=1, sampler="uniform",
                augment=False, history_fit_steps=300, history_fit_batch=64, history_fit_lr=3e-3, lam=0.0)
    return PredictorTrainConfig(**{**base, **kw})


class TestFitHistory:
    def test_learns_what_taylor_cannot_and_the_images_have_no_say(self):
        torch.manual_seed(0)
        cfg = _cfg()
        model = MotionPredictor("resnet18", 6, 1, history=True, residual=1)
        train, test = _decelerating(512, 6, seed=0), _decelerating(128, 6, seed=1)
        info = fit_history(model, train, np.zeros(len(train), bool), cfg)
        assert info["steps"] == 300 and info["sequences"] == 512 and info["mpd_last"] < 0.5 * info["mpd_first"]
        model.eval()
        hist, target = test[:, :5], test[:, 5:]
        clip = torch.rand(len(test), 6, 3, 48, 64)
        with torch.no_grad():
            pred = predict(model, clip, hist)
            other = predict(model, torch.rand_like(clip), hist)
        err = mean_pairwise_distance(pred, target).mean()
        o1 = mean_pairwise_distance(taylor(hist, 1, 1, WORK_SIZE), target).mean()
        assert err < 0.3 * o1                    # O(1) overshoots a halving step; the fit learnt the halving
        torch.testing.assert_close(pred, other)  # image-feature weights zeroed: the frames change nothing yet
        assert torch.all(model.head[0].weight[:, :512] == 0)

    def test_augmented_and_weighted_sampling_run_and_are_seeded(self):
        cfg = _cfg(augment=True, sampler="weighted", history_fit_steps=20)
        duv = _decelerating(64, 6)
        anchors = np.arange(64) < 8
        outs = []
        for _ in range(2):
            torch.manual_seed(0)
            m = MotionPredictor("resnet18", 6, 1, history=True, residual=1)
            fit_history(m, duv, anchors, cfg)
            outs.append(m.head[-1].weight.detach().clone())
        torch.testing.assert_close(outs[0], outs[1])

    def test_needs_history_and_valid_options(self):
        with pytest.raises(ValueError, match="history"):
            fit_history(MotionPredictor("resnet18", 6, 1), _decelerating(4, 6), np.zeros(4, bool), _cfg())
        with pytest.raises(ConfigError, match="history_fit_steps needs history"):
            PredictorTrainConfig(history_fit_steps=10)
        with pytest.raises(ConfigError, match="history_fit"):
            PredictorTrainConfig(history=True, history_fit_steps=-1)
        with pytest.raises(ConfigError, match="history_fit"):
            PredictorTrainConfig(history=True, history_fit_lr=0.0)


@pytest.mark.slow
class TestInTraining:
    def test_run_fits_once_and_resume_does_not_refit(self, pred_db, tmp_path, capsys):
        from endomotion.prediction.train import train_predictor

        opts = {**TINY, "out_dir": str(tmp_path / "run"), "history": True, "residual": 1, "targets": "table",
                "history_fit_steps": 30, "limit_train_batches": 2, "limit_val_batches": 1, "augment": False,
                "random_offset": False}
        run = train_predictor(pred_db, pred_db / "truth.parquet", opts)
        info = json.loads((run / "history_fit.json").read_text())
        assert info["steps"] == 30 and info["sequences"] > 0
        assert "history fit: 30 steps" in capsys.readouterr().err
        train_predictor(pred_db, pred_db / "truth.parquet", {**opts, "epochs": 2})  # resumed: no second fit
        assert "history fit" not in capsys.readouterr().err
