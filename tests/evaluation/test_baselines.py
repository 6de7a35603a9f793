"""The baselines: known answers of zero / Taylor O(0)-O(2), the constant-velocity Kalman filter and its fit, the
fitted autoregression."""

import numpy as np
import pytest
import torch

from endomotion.evaluation.baselines import BASELINES, ARMotion, KalmanCV, baseline_predictions, fit_ar, fit_kalman
from endomotion.prediction.taylor import linear_extrapolation, taylor


def _pan(x: torch.Tensor) -> torch.Tensor:
    """``(S, K)`` horizontal pans -> ``(S, K, 4, 2)`` motions."""
    d = torch.zeros(*x.shape, 4, 2, dtype=torch.float64)
    d[..., 0] = x[..., None]
    return d


def test_known_answers_on_a_linear_ramp():
    k = torch.arange(13, dtype=torch.float64)
    rec = _pan(torch.stack([1 + 0.5 * k, 3 - 0.25 * k]))
    out = baseline_predictions(rec, torch.ones(2, 13, dtype=torch.bool), 1, KalmanCV(q=1e-6, r=1.0))
    assert list(out) == list(BASELINES)
    nxt = torch.tensor([1 + 0.5 * 13, 3 - 0.25 * 13], dtype=torch.float64)
    torch.testing.assert_close(out["zero"], torch.zeros(2, 1, 4, 2, dtype=torch.float64))
    torch.testing.assert_close(out["taylor_o0"][:, 0, 0, 0], rec[:, -1, 0, 0])
    for m in ("taylor_o1", "taylor_o2", "kalman"):
        torch.testing.assert_close(out[m][:, 0, :, 0], nxt[:, None].expand(2, 4), atol=1e-4, rtol=0)


def test_kalman_skips_missing_motions():
    k = torch.arange(13, dtype=torch.float64)
    rec = _pan((2 + 0.3 * k)[None])
    valid = torch.ones(1, 13, dtype=torch.bool)
    valid[0, [3, 7, 12]] = False
    rec[0, 12] = float("nan")   # a failed estimate: neither the NaN nor a zero may pull the prediction
    p = KalmanCV(q=1e-6, r=1.0).predict(rec, valid)
    assert p[0, 0, 0, 0].item() == pytest.approx(2 + 0.3 * 13, abs=1e-3)


def test_kalman_smooths_noise_better_than_taylor_o1():
    g = torch.Generator().manual_seed(0)
    k = torch.arange(13, dtype=torch.float64)
    clean = 1 + 0.4 * k
    rec = _pan(clean + torch.randn(500, 13, generator=g, dtype=torch.float64))
    target = _pan(torch.full((500,), 1 + 0.4 * 13, dtype=torch.float64))
    out = baseline_predictions(rec, torch.ones(500, 13, dtype=torch.bool), 1, KalmanCV(q=1e-4, r=1.0))
    err = {m: (out[m][:, 0] - target).abs()[..., 0].mean().item() for m in ("kalman", "taylor_o1")}
    assert err["kalman"] < 0.5 * err["taylor_o1"]


def test_fit_chooses_small_process_noise_on_constant_velocity_and_large_on_random_walks():
    g = torch.Generator().manual_seed(1)
    k = torch.arange(14, dtype=torch.float64)
    cv = (0.5 * k + torch.randn(400, 1, generator=g, dtype=torch.float64)) + 0.5 * torch.randn(
        400, 14, generator=g, dtype=torch.float64)
    rw = torch.cumsum(torch.randn(400, 14, generator=g, dtype=torch.float64) * 3, dim=1)
    ok = torch.ones(400, 13, dtype=torch.bool)
    _, a = fit_kalman(_pan(cv[:, :13]), ok, _pan(cv[:, 13]))
    _, b = fit_kalman(_pan(rw[:, :13]), ok, _pan(rw[:, 13]))
    assert a["ratio"] < b["ratio"] and a["sequences"] == 400 and a["r"] > 0


def test_multi_step_is_composed_like_taylor():
    from endomotion.prediction.taylor import taylor

    rec = _pan(torch.arange(13, dtype=torch.float64)[None] * 0.2 + 1)
    out = baseline_predictions(rec, torch.ones(1, 13, dtype=torch.bool), 3, KalmanCV(q=1e-8, r=1.0))
    assert out["kalman"].shape == (1, 3, 4, 2)
    torch.testing.assert_close(out["kalman"], taylor(rec[:, -2:], 1, 3), atol=1e-3, rtol=0)
    torch.testing.assert_close(out["taylor_o1"], taylor(rec, 1, 3))


def test_bad_shapes():
    with pytest.raises(ValueError, match=r"\(S, K, 4, 2\)"):
        KalmanCV().predict(torch.zeros(3, 4, 2))
    with pytest.raises(ValueError, match="at least one"):
        fit_kalman(torch.zeros(0, 5, 4, 2), torch.zeros(0, 5, dtype=torch.bool), torch.zeros(0, 4, 2))
    assert np.isfinite(KalmanCV().predict(torch.zeros(1, 3, 4, 2)).numpy()).all()


def test_an_exact_kalman_fit_still_predicts_finite_motions():
    """Training motions the filter predicts exactly (residual 0) used to give r = q = 0 and NaN predictions."""
    recall = torch.ones(6, 5, 4, 2)
    kf, info = fit_kalman(recall, torch.ones(6, 5, dtype=torch.bool), torch.ones(6, 4, 2))
    assert info["train_mpd"] == 0 and kf.r == 1.0 and kf.q / kf.r == info["ratio"]
    assert torch.isfinite(kf.predict(recall)).all()


class TestAR:
    def test_fit_recovers_a_damped_repeat_last(self):
        """Motions of an AR(1) with a = 0.4 and unit noise: the fit finds a within 0.03, keeps order 1 (the higher
        orders gain less than the parsimony share) and beats zero and Taylor O(0) on held-out sequences."""
        g = torch.Generator().manual_seed(0)
        n, k = 4000, 14
        d = torch.zeros(n, k, dtype=torch.float64)
        d[:, 0] = torch.randn(n, generator=g, dtype=torch.float64)
        for t in range(1, k):
            d[:, t] = 0.4 * d[:, t - 1] + torch.randn(n, generator=g, dtype=torch.float64)
        x = _pan(d)
        ok = torch.ones(n, k - 1, dtype=torch.bool)
        coef, info = fit_ar(x[:3000, :-1], ok[:3000], x[:3000, -1])
        ar = ARMotion(coef)
        assert info["order"] == 1 and abs(ar.coef[0] - 0.4) < 0.03 and info["sequences"] == 3000
        out = baseline_predictions(x[3000:, :-1], ok[3000:], 1, KalmanCV(), ar=ar)
        err = {m: (out[m][:, 0] - x[3000:, -1]).norm(dim=-1).mean().item() for m in ("ar", "zero", "taylor_o0")}
        assert err["ar"] < err["zero"] < err["taylor_o0"]

    def test_linear_extrapolation_known_answers(self):
        k = torch.arange(13, dtype=torch.float64)
        rec = _pan(torch.stack([1 + 0.5 * k, 3 - 0.25 * k + 0.1 * k**2]))
        for order, coef in ((0, (1.0,)), (1, (2.0, -1.0)), (2, (2.5, -2.0, 0.5))):  # Taylor as an AR
            torch.testing.assert_close(linear_extrapolation(rec, coef, 3), taylor(rec, order, 3), atol=1e-9, rtol=0)
        torch.testing.assert_close(linear_extrapolation(rec, (0.5,))[:, 0], 0.5 * rec[:, -1])
        assert ARMotion().predict(rec).abs().max() == 0  # the unfitted default: no motion

    def test_bad_input(self):
        with pytest.raises(ValueError, match="1 to 3"):
            linear_extrapolation(torch.zeros(1, 5, 4, 2), (1, 2, 3, 4))
        with pytest.raises(ValueError, match="finite"):
            linear_extrapolation(torch.zeros(1, 5, 4, 2), (float("nan"),))
        with pytest.raises(ValueError, match="needs 3 past motions"):
            linear_extrapolation(torch.zeros(1, 2, 4, 2), (1, 0, 0))
        with pytest.raises(ValueError, match="at least one"):
            fit_ar(torch.zeros(0, 5, 4, 2), torch.zeros(0, 5, dtype=torch.bool), torch.zeros(0, 4, 2))
