"""The imitation loss: mean pairwise corner distance minus a motion reward.

``loss = MPD(pred, target) - lam * E[ corner_norm(pred) ]`` with ``lam = 0.1`` (``sign = -1``) by default.
The paper's text writes ``+ lam`` but says the term discourages predicting the identity ("no motion"); its
code subtracts, which is what discourages it: the reward grows with the predicted motion. ``sign`` and ``lam``
are configurable (``sign = +1`` reproduces the text literally, ``lam = 0`` turns the term off).
"""

from __future__ import annotations

from torch import Tensor

from ..geometry import corner_norm, mean_pairwise_distance

__all__ = ["prediction_loss"]


def prediction_loss(pred: Tensor, target: Tensor, *, lam: float = 0.1, sign: float = -1.0,
                    mask: Tensor | None = None) -> dict[str, Tensor]:
    """Loss terms.

    Args:
        pred, target: ``(B, M, 4, 2)`` in pixels at 240x320.
        lam: weight of the motion term. sign: -1 (reward motion, the paper's code) or +1.
        mask: ``(B,)`` bool, rows to use (e.g. where the target is valid).

    Returns:
        ``{"loss", "mpd", "norm"}`` (scalars).
    """
    if mask is not None:
        pred, target = pred[mask], target[mask]
    mpd = mean_pairwise_distance(pred, target).mean()
    norm = corner_norm(pred).mean()
    return {"loss": mpd + sign * lam * norm, "mpd": mpd, "norm": norm}
