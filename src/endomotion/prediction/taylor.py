"""Taylor baselines: extrapolate the past motion.

With the recall motions ``d_1 .. d_K`` (``d_K`` the last, between the last two recall frames):

* O(1): ``d_{K+1} = d_K + Δd_K = 2 d_K - d_{K-1}``
* O(2): ``d_{K+1} = d_K + Δd_K + Δ²d_K / 2`` with ``Δ²d_K = d_K - 2 d_{K-1} + d_{K-2}``

(a Taylor series whose derivatives are backward differences, as in the paper; it is exact for constant
velocity, not for constant acceleration). For ``M > 1`` preview steps the extrapolation is rolled out step by step
and the steps are composed, so the baselines predict the same cumulative motions as the predictor.
"""

from __future__ import annotations

import math

import torch
from torch import Tensor

from ..geometry import compose_sequence, mean_pairwise_distance

__all__ = ["taylor", "taylor_o1", "taylor_o2", "linear_extrapolation", "check_coefficients", "fit_ar"]


def _step(d: Tensor, order: int) -> Tensor:
    """Next motion from the history ``d`` ``(B, K, 4, 2)``."""
    if order == 0:
        return d[:, -1]
    d1 = d[:, -1] - d[:, -2]
    if order == 1:
        return d[:, -1] + d1
    d2 = d[:, -1] - 2 * d[:, -2] + d[:, -3]
    return d[:, -1] + d1 + 0.5 * d2


def taylor(recall_duv: Tensor, order: int, steps: int = 1, size: tuple[int, int] = (240, 320)) -> Tensor:
    """Extrapolated cumulative motions.

    Args:
        recall_duv: ``(B, K, 4, 2)`` consecutive recall motions (``K >= order + 1``).
        order: 0 (constant), 1 or 2.
        steps: M.

    Returns:
        ``(B, M, 4, 2)``: motion from the last recall frame to preview frame ``k`` (composed for ``k > 1``).
    """
    if recall_duv.ndim != 4 or recall_duv.shape[-2:] != (4, 2):
        raise ValueError(f"recall_duv must be (B, K, 4, 2), got {tuple(recall_duv.shape)}")
    if recall_duv.shape[1] < order + 1:
        raise ValueError(f"Taylor O({order}) needs {order + 1} past motions, got {recall_duv.shape[1]}")
    hist = recall_duv
    out = []
    for _ in range(steps):
        nxt = _step(hist, order)
        out.append(nxt)
        hist = torch.cat([hist, nxt[:, None]], dim=1)
    per_step = torch.stack(out, dim=1)
    return per_step if steps == 1 else compose_sequence(per_step, size)


def taylor_o1(recall_duv: Tensor, steps: int = 1, size: tuple[int, int] = (240, 320)) -> Tensor:
    return taylor(recall_duv, 1, steps, size)


def taylor_o2(recall_duv: Tensor, steps: int = 1, size: tuple[int, int] = (240, 320)) -> Tensor:
    return taylor(recall_duv, 2, steps, size)


def check_coefficients(coef, what: str = "coefficients") -> tuple[float, ...]:
    """``coef`` as a tuple of 1 to 3 finite floats, or ``ValueError``."""
    try:
        out = tuple(float(c) for c in coef)
    except (TypeError, ValueError):
        raise ValueError(f"{what} must be a list of 1 to 3 numbers, got {coef!r}") from None
    if not 1 <= len(out) <= 3 or not all(math.isfinite(c) for c in out) or any(isinstance(c, bool) for c in coef):
        raise ValueError(f"{what} must be a list of 1 to 3 finite numbers, got {coef!r}")
    return out


def linear_extrapolation(recall_duv: Tensor, coef, steps: int = 1, size: tuple[int, int] = (240, 320)) -> Tensor:
    """A linear autoregression of the motion, ``d_{K+1} = a_1 d_K + a_2 d_{K-1} + ... + a_p d_{K-p+1}``, the same
    coefficients for every corner coordinate, rolled out and composed for ``M > 1`` as :func:`taylor`.

    ``coef = (a,)`` is a damped repeat-last (``a = 1``: Taylor O(0)); ``(2, -1)`` is Taylor O(1); the fitted
    coefficients of :func:`~endomotion.evaluation.baselines.fit_ar` give the ``ar`` baseline.

    Args:
        recall_duv: ``(B, K, 4, 2)`` consecutive recall motions (``K >= p``).
        coef: ``(p,)`` numbers, ``a_1`` (on the last motion) first, ``1 <= p <= 3``.
        steps: M.

    Returns:
        ``(B, M, 4, 2)``: motion from the last recall frame to preview frame ``k`` (composed for ``k > 1``).
    """
    coef = check_coefficients(coef)
    if recall_duv.ndim != 4 or recall_duv.shape[-2:] != (4, 2):
        raise ValueError(f"recall_duv must be (B, K, 4, 2), got {tuple(recall_duv.shape)}")
    p = len(coef)
    if recall_duv.shape[1] < p:
        raise ValueError(f"an AR({p}) extrapolation needs {p} past motions, got {recall_duv.shape[1]}")
    hist = list(recall_duv[:, -p:].unbind(1))  # oldest first
    out = []
    for _ in range(steps):
        nxt = sum(a * hist[-1 - j] for j, a in enumerate(coef))
        out.append(nxt)
        hist = [*hist[1:], nxt]
    per_step = torch.stack(out, dim=1)
    return per_step if steps == 1 else compose_sequence(per_step, size)


AR_ORDERS = (1, 2, 3)
"""The orders :func:`fit_ar` tries."""
AR_PARSIMONY = 0.005
""":func:`fit_ar` keeps the lowest order whose training MPD is within this share of the best order's."""


def fit_ar(recall: Tensor, valid: Tensor, target: Tensor) -> tuple[tuple[float, ...], dict]:
    """Fit the coefficients of :func:`linear_extrapolation` on training sequences: for each order ``p`` of
    :data:`AR_ORDERS`, the least-squares coefficients over the sequences whose last ``p`` recall motions are valid
    (all 8 corner coordinates pooled); then the lowest order whose mean MPD on those sequences is within
    :data:`AR_PARSIMONY` of the best one's.

    Args:
        recall: ``(S, K, 4, 2)`` recall motions of the training sequences (the same source as at evaluation).
        valid: ``(S, K)`` bool validity of ``recall``.
        target: ``(S, 4, 2)`` the next motion after each sequence's recall motions (same source).

    Returns:
        ``(coef, info)``; ``info`` holds ``coef``, ``order``, ``sequences``, ``train_mpd`` and per order
        ``orders: {p: {"coef", "train_mpd"}}``.
    """
    if len(recall) == 0:
        raise ValueError("fit_ar needs at least one training sequence")
    z = torch.nan_to_num(recall.detach().to(torch.float64))
    y = target.detach().to(torch.float64)
    ok_t = torch.isfinite(y).flatten(1).all(1)
    fits = {}
    for p in AR_ORDERS:
        if z.shape[1] < p:
            break
        rows = ok_t & torch.as_tensor(valid, dtype=torch.bool)[:, -p:].all(1)
        if int(rows.sum()) < p:
            continue
        x = torch.stack([z[rows, -1 - j].flatten() for j in range(p)], dim=1)    # (8 S', p)
        coef = torch.linalg.lstsq(x, y[rows].flatten()[:, None]).solution[:, 0]
        pred = linear_extrapolation(z[rows], coef.tolist())[:, 0]
        fits[p] = {"coef": [float(c) for c in coef], "train_mpd": float(mean_pairwise_distance(pred, y[rows]).mean()),
                   "sequences": int(rows.sum())}
    if not fits:
        raise ValueError("fit_ar: no training sequence has a valid target and its last recall motion")
    best = min(f["train_mpd"] for f in fits.values())
    order = min(p for p, f in fits.items() if f["train_mpd"] <= best * (1 + AR_PARSIMONY))
    chosen = fits[order]
    return tuple(chosen["coef"]), {"coef": chosen["coef"], "order": order, "sequences": chosen["sequences"],
                                             "train_mpd": chosen["train_mpd"],
                                             "orders": {str(p): {"coef": f["coef"], "train_mpd": f["train_mpd"]}
                                                        for p, f in fits.items()}}
