"""The residual start of a history predictor chosen on the training motions (``residual: auto`` or ``ar``; ours).

A predictor with ``residual`` outputs a baseline's extrapolation of its recall motions plus a learned correction,
so it starts at that baseline instead of at "no motion" (:class:`~endomotion.prediction.model.MotionPredictor`).
Which baseline is a property of the motion: on the smooth synthetic camera Taylor O(1) is a good start, on a
hand-held laparoscope (and on real footage, docs/real-motion.md) extrapolating the last motion is worse than not
moving at all, and a damped repeat-last is best. :func:`choose_residual` scores no motion, Taylor O(0)-O(2) and the
least-squares autoregression (:func:`~endomotion.prediction.taylor.fit_ar`, the ``ar`` baseline of ``evaluate``)
on every training sequence (every start, the first preview step) and returns the start with the lowest mean
corner distance; ``ar`` returns that fit whatever the others score.
"""

from __future__ import annotations

import torch
from torch import Tensor

from ..geometry import mean_pairwise_distance
from .taylor import fit_ar, linear_extrapolation, taylor

__all__ = ["choose_residual"]


def choose_residual(duv: Tensor, recall: int, mode: str = "auto") -> tuple[int | list[float] | None, dict]:
    """The residual of a predictor from its training sequences' motions.

    Args:
        duv: ``(S, N + M - 1, 4, 2)`` every training sequence's pair motions, px at 240x320, all valid
            (:func:`~endomotion.prediction.history_fit.history_sequences`).
        recall: N.
        mode: ``"auto"`` (the lowest training error of no motion, Taylor O(0)-O(2) and the fitted AR) or ``"ar"``.

    Returns:
        ``(residual, info)``: ``None`` (no motion), a Taylor order, or the AR coefficients; ``info`` (for
        ``residual.json``) holds the ``choice``, its ``residual``, per candidate its training ``mpd`` and the
        ``ar`` fit.
    """
    if mode not in ("auto", "ar"):
        raise ValueError(f"mode must be auto or ar, got {mode!r}")
    r = int(recall) - 1
    hist, target = duv[:, :r].double(), duv[:, r].double()
    coef, ar_info = fit_ar(hist, torch.ones(hist.shape[:2], dtype=torch.bool), target)
    preds: dict[str, tuple[int | list[float] | None, Tensor]] = {"zero": (None, torch.zeros_like(target))}
    for order in range(3):
        preds[f"taylor_o{order}"] = (order, taylor(hist, order)[:, 0])
    preds["ar"] = (list(coef), linear_extrapolation(hist, coef)[:, 0])
    mpd = {k: float(mean_pairwise_distance(p, target).mean()) for k, (_, p) in preds.items()}
    choice = "ar" if mode == "ar" else min(mpd, key=mpd.get)
    return preds[choice][0], {"mode": mode, "choice": choice, "residual": preds[choice][0], "sequences": len(duv),
                              "mpd": mpd, "ar": ar_info}
