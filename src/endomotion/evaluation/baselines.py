"""The baselines every evaluation reports: predictors of the next camera motion from the past motions alone.

All six see exactly what a learned predictor with history sees (the recall motions ``(S, N - 1, 4, 2)``, pixels
at 240x320, from the table named by ``inputs``) and predict the cumulative motions ``(S, M, 4, 2)``:

* ``zero``: no motion (the camera stays where it is).
* ``taylor_o0``: repeat the last motion, ``d_{K+1} = d_K``.
* ``taylor_o1``, ``taylor_o2``: Taylor extrapolation of order 1 and 2 (the paper's baselines,
  :func:`endomotion.prediction.taylor.taylor`).
* ``kalman``: a constant-velocity Kalman filter run over all recall motions, each of the 8 corner coordinates
  on its own, predicting ``x + k v`` for preview step ``k`` (the smoother's last state equals the filter's, so
  filtering is enough). Its one free parameter, the ratio of process to measurement noise, is fitted on the
  training split (:func:`fit_kalman`), or, without training sequences, kept at the default of :class:`KalmanCV`
  (never fitted on the scored sequences); missing (invalid) recall motions are skipped, not zero-filled.

The *best baseline* of a subset is the one of :data:`BASELINES` with the lowest mean MPD there.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import torch
from torch import Tensor

from .. import WORK_SIZE
from ..geometry import compose_sequence, mean_pairwise_distance
from ..prediction.taylor import fit_ar, linear_extrapolation, taylor

__all__ = ["BASELINES", "KalmanCV", "fit_kalman", "ARMotion", "fit_ar", "baseline_predictions"]

BASELINES: tuple[str, ...] = ("zero", "taylor_o0", "taylor_o1", "taylor_o2", "kalman", "ar")
"""Names of the baselines, in the order of the tables."""

_RATIOS = np.logspace(-4, 2, 25)   # candidate process / measurement noise ratios of fit_kalman
_DIFFUSE = 1e6                     # prior variance of position and velocity (px^2): effectively uninformative


@dataclass(frozen=True)
class KalmanCV:
    """A constant-velocity Kalman filter per corner coordinate.

    State ``[x, v]`` (motion of one coordinate between consecutive sequence frames, and its change per step),
    transition ``x += v``, process noise ``q`` times the piecewise-constant white-acceleration matrix
    ``[[1/4, 1/2], [1/2, 1]]``, measurement noise ``r`` (px^2). The predicted mean depends only on ``q / r``.
    """

    q: float = 0.1
    r: float = 1.0

    def predict(self, recall: Tensor, valid: Tensor | None = None, steps: int = 1,
                size: tuple[int, int] = WORK_SIZE) -> Tensor:
        """Cumulative motions ``(S, M, 4, 2)`` after filtering ``recall`` ``(S, K, 4, 2)``.

        Args:
            recall: past motions, pixels; non-finite entries count as missing.
            valid: ``(S, K)`` bool, ``False`` marks a missing motion (default: all finite ones).
            steps: ``M``, the number of preview steps (composed as in :func:`~endomotion.prediction.taylor.taylor`).
        """
        if recall.ndim != 4 or recall.shape[-2:] != (4, 2):
            raise ValueError(f"recall must be (S, K, 4, 2), got {tuple(recall.shape)}")
        z = recall.detach().to(torch.float64).flatten(2)                       # (S, K, 8)
        ok = torch.isfinite(z).all(-1)
        if valid is not None:
            ok &= torch.as_tensor(valid, dtype=torch.bool, device=z.device)
        z = torch.nan_to_num(z)
        s, k, _ = z.shape
        x = torch.zeros(s, 8, dtype=torch.float64)
        v = torch.zeros_like(x)
        pxx = torch.full_like(x, _DIFFUSE)
        pxv = torch.zeros_like(x)
        pvv = torch.full_like(x, _DIFFUSE)
        q, r = float(self.q), float(self.r)
        for t in range(k):
            if t:  # predict: x += v, P = F P F^T + Q
                x = x + v
                pxx, pxv, pvv = pxx + 2 * pxv + pvv + q / 4, pxv + pvv + q / 2, pvv + q
            m = ok[:, t, None].to(torch.float64)                               # update only where observed
            sk = pxx + r
            kx, kv = m * pxx / sk, m * pxv / sk
            innov = z[:, t] - x
            x, v = x + kx * innov, v + kv * innov
            pxx, pxv, pvv = (1 - kx) * pxx, (1 - kx) * pxv, pvv - kv * pxv
        # the filtered x estimates the last motion d_K; the next ones are x + v, x + 2v, ...
        per_step = torch.stack([x + (j + 1) * v for j in range(steps)], dim=1).reshape(s, steps, 4, 2)
        out = per_step.to(recall.dtype)
        return out if steps == 1 else compose_sequence(out, size)


def fit_kalman(recall: Tensor, valid: Tensor, target: Tensor) -> tuple[KalmanCV, dict]:
    """Fit the noise ratio ``q / r`` of :class:`KalmanCV` on training sequences.

    The ratio is the one of a log grid (1e-4 .. 1e2) with the lowest mean MPD between the one-step prediction
    and ``target``; ``r`` is then set to that filter's mean squared one-step residual per coordinate (a scale,
    reported only: the predicted mean depends on ``q / r`` alone), 1 where that residual is 0 (an exact fit).

    Args:
        recall: ``(S, K, 4, 2)`` recall motions of the training sequences (the same source as at evaluation).
        valid: ``(S, K)`` bool validity of ``recall``.
        target: ``(S, 4, 2)`` the next motion after each sequence's recall motions (same source).

    Returns:
        ``(filter, info)``; ``info`` holds ``ratio``, ``q``, ``r``, ``sequences`` and ``train_mpd``.
    """
    if len(recall) == 0:
        raise ValueError("fit_kalman needs at least one training sequence")
    scores = [float(mean_pairwise_distance(KalmanCV(q=a, r=1.0).predict(recall, valid)[:, 0], target).mean())
              for a in _RATIOS]
    best = int(np.argmin(scores))
    ratio = float(_RATIOS[best])
    resid = KalmanCV(q=ratio, r=1.0).predict(recall, valid)[:, 0].double() - target.double()
    r = float(resid.pow(2).mean())
    if not (math.isfinite(r) and r > 0):  # an exact fit: any scale gives the same mean, and r = 0 would be 0 / 0
        r = 1.0
    kf = KalmanCV(q=ratio * r, r=r)
    return kf, {"ratio": ratio, "q": kf.q, "r": kf.r, "sequences": int(len(recall)), "train_mpd": scores[best]}


@dataclass(frozen=True)
class ARMotion:
    """The ``ar`` baseline: ``d_{K+1} = sum_j coef[j] d_{K-j}`` (:func:`~endomotion.prediction.taylor.
    linear_extrapolation`). The default ``(0.0,)`` predicts no motion (the unfitted baseline)."""

    coef: tuple[float, ...] = (0.0,)

    def predict(self, recall: Tensor, steps: int = 1, size: tuple[int, int] = WORK_SIZE) -> Tensor:
        """``(S, M, 4, 2)`` from the recall motions ``(S, K, 4, 2)`` (px; zero where invalid)."""
        return linear_extrapolation(recall, self.coef, steps, size)


def baseline_predictions(recall: Tensor, valid: Tensor, steps: int, kalman: KalmanCV,
                         size: tuple[int, int] = WORK_SIZE, ar: ARMotion | None = None) -> dict[str, Tensor]:
    """The predictions ``(S, M, 4, 2)`` of every baseline of :data:`BASELINES`.

    Args:
        recall: ``(S, K, 4, 2)`` recall motions (``K >= 3``), zero where invalid.
        valid: ``(S, K)`` their validity (used by ``kalman``; the Taylor baselines use the last 1-3 motions, which
            every scored sequence has).
        steps: ``M``.
        kalman: the fitted filter (:func:`fit_kalman`).
        ar: the fitted autoregression (:func:`fit_ar`; ``None``: the unfitted default, no motion).
    """
    recall = torch.nan_to_num(recall)
    out = {"zero": torch.zeros(len(recall), steps, 4, 2, dtype=recall.dtype)}
    for order in range(3):
        out[f"taylor_o{order}"] = taylor(recall[:, -(order + 1):], order, steps, size)
    out["kalman"] = kalman.predict(recall, valid, steps, size)
    out["ar"] = (ar or ARMotion()).predict(recall, steps, size).to(recall.dtype)
    return out
