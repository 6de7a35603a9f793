"""Motion metrics: mean pairwise corner distance, corner norm and the displacement of the image centre."""

import pytest
import torch

from endomotion.geometry import center_displacement, corner_norm, homography_to_duv, mean_pairwise_distance

SIZE = (240, 320)


class TestMetrics:
    def test_mpd_known_answer(self):
        a = torch.zeros(4, 2)[None]
        b = torch.tensor([[[3.0, 4.0], [0, 0], [0, 0], [0, 0]]])
        assert mean_pairwise_distance(a, b).item() == pytest.approx(1.25)
        assert corner_norm(b).item() == pytest.approx(1.25)

    def test_center_displacement(self):
        d = torch.zeros(2, 4, 2); d[0, :, 0] = 10; d[1, :, 1] = -6
        c = center_displacement(d, SIZE)
        torch.testing.assert_close(c, torch.tensor([[10.0, 0.0], [0.0, -6.0]]), atol=1e-4, rtol=0)
        n = center_displacement(d, SIZE, normalize=True)
        torch.testing.assert_close(n, torch.tensor([[10 / 159.5, 0.0], [0.0, -6 / 119.5]]), atol=1e-5, rtol=0)

    def test_center_displacement_zoom_is_zero(self):
        s = 0.7
        c = torch.tensor([159.5, 119.5], dtype=torch.float64)
        H = torch.eye(3, dtype=torch.float64); H[0, 0] = H[1, 1] = s; H[:2, 2] = c * (1 - s)
        duv = homography_to_duv(H, SIZE)[None]
        assert center_displacement(duv, SIZE).abs().max() < 1e-9
