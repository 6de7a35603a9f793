"""The imitation loss: loss = MPD - lam * E|pred| (the sign rewards motion), and the row mask."""

import pytest
import torch

from endomotion.prediction.loss import prediction_loss


class TestLoss:
    def test_sign_rewards_motion(self):
        target = torch.zeros(4, 1, 4, 2)
        still = torch.zeros(4, 1, 4, 2)
        moving = torch.full((4, 1, 4, 2), 1.0)
        a = prediction_loss(still, target, lam=0.1)["loss"]
        b = prediction_loss(moving, target, lam=0.1)["loss"]
        # MPD(moving) = sqrt(2); the term subtracts 0.1 * sqrt(2)
        assert a.item() == pytest.approx(0.0) and b.item() == pytest.approx(2 ** 0.5 * 0.9, rel=1e-5)
        c = prediction_loss(moving, target, lam=0.1, sign=+1.0)["loss"]
        assert c.item() == pytest.approx(2 ** 0.5 * 1.1, rel=1e-5)

    def test_mask(self):
        t = torch.zeros(2, 1, 4, 2)
        p = torch.zeros(2, 1, 4, 2); p[1] = 100
        assert prediction_loss(p, t, lam=0.0, mask=torch.tensor([True, False]))["mpd"].item() == 0.0
