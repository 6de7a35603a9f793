"""Taylor baselines O(1) and O(2): known answers, multi-step composition, too short a history."""

import pytest
import torch

from endomotion.prediction.taylor import taylor, taylor_o1, taylor_o2


class TestTaylor:
    def hist(self, values):
        d = torch.zeros(1, len(values), 4, 2)
        d[0, :, :, 0] = torch.tensor(values, dtype=torch.float32)[:, None]
        return d

    def test_o1_linear_extrapolation(self):
        out = taylor_o1(self.hist([1.0, 2.0, 4.0]))
        assert out.shape == (1, 1, 4, 2) and torch.allclose(out[..., 0], torch.tensor(6.0))  # 2*4 - 2

    def test_o2(self):
        # d = 1, 2, 4: Δ = 2, Δ² = 1  ->  4 + 2 + 0.5
        assert torch.allclose(taylor_o2(self.hist([1.0, 2.0, 4.0]))[..., 0], torch.tensor(6.5))

    def test_exact_on_polynomials(self):
        assert torch.allclose(taylor_o1(self.hist([0.0, 3.0, 6.0]))[..., 0], torch.tensor(9.0))
        # O(2) is the Taylor series with backward differences as derivatives (the paper's), so on the
        # quadratic 0, .5, 2, 4.5 it gives 4.5 + 2.5 + 1/2 = 7.5, not the polynomial's 8
        q = [k * k / 2 for k in range(4)]
        assert torch.allclose(taylor_o2(self.hist(q))[..., 0], torch.tensor(7.5))

    def test_multi_step_composes(self):
        out = taylor(self.hist([1.0, 1.0]), 1, steps=3)
        assert out.shape == (1, 3, 4, 2)
        assert torch.allclose(out[0, :, 0, 0], torch.tensor([1.0, 2.0, 3.0]), atol=1e-4)  # pans add up

    def test_needs_history(self):
        with pytest.raises(ValueError):
            taylor_o2(self.hist([1.0, 2.0]))
