"""The residual start chosen on the training motions (``residual: auto | ar``): the choice, the model with fitted
coefficients, its checkpoint, and a training run that records it."""

from __future__ import annotations

import json

import pytest
import torch

from endomotion.errors import ConfigError
from endomotion.prediction.checkpoint import load_predictor, save_predictor
from endomotion.prediction.config import PredictorTrainConfig
from endomotion.prediction.model import MotionPredictor, predict
from endomotion.prediction.residual import choose_residual
from endomotion.prediction.taylor import linear_extrapolation
from tests.conftest import TINY


def _pans(x: torch.Tensor) -> torch.Tensor:
    d = torch.zeros(*x.shape, 4, 2, dtype=torch.float64)
    d[..., 0] = x[..., None]
    return d


def _ar1(n: int, k: int, a: float, seed: int = 0) -> torch.Tensor:
    g = torch.Generator().manual_seed(seed)
    d = torch.zeros(n, k, dtype=torch.float64)
    d[:, 0] = torch.randn(n, generator=g, dtype=torch.float64) * 4
    for t in range(1, k):
        d[:, t] = a * d[:, t - 1] + torch.randn(n, generator=g, dtype=torch.float64) * 4
    return _pans(d)


class TestChoice:
    def test_a_jerky_hand_gets_the_damped_autoregression(self):
        res, info = choose_residual(_ar1(3000, 6, 0.4), recall=5)
        assert info["choice"] == "ar" and len(res) == 1 and abs(res[0] - 0.4) < 0.03
        assert info["mpd"]["ar"] < info["mpd"]["zero"] < info["mpd"]["taylor_o0"] < info["mpd"]["taylor_o1"]

    def test_a_constant_pan_gets_taylor_o1_and_still_motion_none(self):
        k = torch.arange(6, dtype=torch.float64)
        ramp = _pans(torch.stack([1 + 0.5 * k + 0.1 * i for i in range(20)]))
        assert choose_residual(ramp, recall=5)[0] == 1
        assert choose_residual(torch.zeros(10, 6, 4, 2), recall=5)[0] is None  # nothing beats no motion

    def test_ar_mode_keeps_the_fit(self):
        k = torch.arange(6, dtype=torch.float64)
        res, info = choose_residual(_pans(torch.stack([1 + 0.5 * k + 0.1 * i for i in range(20)])), 5, "ar")
        assert info["choice"] == "ar" and isinstance(res, list)
        with pytest.raises(ValueError, match="mode"):
            choose_residual(torch.zeros(2, 6, 4, 2), 5, "best")


class TestModelAndCheckpoint:
    def test_starts_at_the_fitted_extrapolation(self):
        coef = [0.45, 0.1]
        m = MotionPredictor("resnet18", recall=5, preview=2, history=True, residual=coef, fc_init_std=0.0).eval()
        hist = torch.randn(2, 4, 4, 2) * 8
        with torch.no_grad():
            out = predict(m, torch.rand(2, 5, 3, 48, 64), hist, (48, 64))
        torch.testing.assert_close(out, linear_extrapolation(hist, coef, 2, (240, 320)), atol=1e-3, rtol=1e-4)

    def test_round_trip(self, tmp_path):
        m = MotionPredictor("resnet18", recall=4, history=True, residual=[0.4], fc_init_std=0.1)
        save_predictor(tmp_path / "p.pt", m, {"dn": 5, "dc": 5, "input_size": [48, 64]})
        m2, meta = load_predictor(tmp_path / "p.pt")
        assert meta["residual"] == [0.4] and m2.residual == [0.4]

    @pytest.mark.parametrize("bad", [[], [1, 2, 3, 4], [float("nan")], "ar"])
    def test_bad_coefficients(self, bad):
        with pytest.raises(ValueError, match="residual"):
            MotionPredictor("resnet18", recall=4, history=True, residual=bad)

    def test_config(self):
        for ok in ("auto", "ar", [0.4, 0.1], 2, None):
            assert PredictorTrainConfig(history=True, residual=ok).residual == ok
        for bad in ("best", [0.4, 0.1, 0.0, 0.0], True):
            with pytest.raises(ConfigError, match="residual"):
                PredictorTrainConfig(history=True, residual=bad)
        with pytest.raises(ConfigError, match="history"):
            PredictorTrainConfig(residual="auto")


@pytest.mark.slow
def test_a_run_resolves_auto_on_its_training_motions(pred_db, tmp_path, capsys):
    from endomotion.prediction.train import train_predictor

    opts = {**TINY, "out_dir": str(tmp_path / "run"), "history": True, "residual": "auto", "targets": "table",
            "limit_train_batches": 2, "limit_val_batches": 1, "augment": False}
    run = train_predictor(pred_db, pred_db / "truth.parquet", opts)
    info = json.loads((run / "residual.json").read_text())
    assert info["choice"] == min(info["mpd"], key=info["mpd"].get) and info["sequences"] > 0
    _, meta = load_predictor(run / "predictor.pt")
    assert meta["residual"] == info["residual"]
    assert "residual start:" in capsys.readouterr().err
