"""DeepEstimator: rescaling to the caller's resolution, chunking, invalid outputs, iterative refinement, resizing."""

from __future__ import annotations

import pytest
import torch
from torch import nn

from endomotion.estimation.base import Estimator
from endomotion.estimation.deep import DeepEstimator, resize_for_net
from endomotion.geometry import rescale_duv


class ConstNet(nn.Module):
    """Stands in for a HomographyNet: a fixed duv at whatever size it sees; records the sizes."""

    backbone_name = "fake"

    def __init__(self, duv: torch.Tensor):
        super().__init__()
        self.register_buffer("duv", duv.view(1, 4, 2))
        self.seen: list[tuple[int, ...]] = []

    def forward(self, a, b):
        self.seen.append(tuple(a.shape))
        return self.duv.expand(a.shape[0], 4, 2).clone()



def test_deep_estimator_rescales_to_the_callers_resolution():
    duv = torch.zeros(4, 2)
    duv[:, 0] = 5.0                                              # a pan right by 5 px at the net's size
    duv[2, 1] = -2.0
    net = ConstNet(duv)
    est = DeepEstimator(net, input_size=(120, 160), batch_size=2, channels_last=False)
    assert isinstance(est, Estimator)
    a = torch.rand(5, 3, 240, 320)
    out = est.estimate(a, a)
    assert all(s[-2:] == (120, 160) for s in net.seen) and [s[0] for s in net.seen] == [2, 2, 1]
    assert out.duv.shape == (5, 4, 2) and out.valid.all()
    assert torch.allclose(out.duv[:, :, 0], torch.full((5, 4), 5.0 * 319 / 159))
    assert torch.allclose(out.duv[:, 2, 1], torch.full((5,), -2.0 * 239 / 119))
    assert torch.allclose(out.duv, rescale_duv(duv.expand(5, 4, 2), (120, 160), (240, 320)))
    net.seen.clear()
    out = est.estimate(a[:, :, :120, :160], a[:, :, :120, :160])   # at the net's size: no resize, no scaling
    assert torch.allclose(out.duv, duv.expand(5, 4, 2))
    nan = ConstNet(torch.full((4, 2), float("nan")))
    bad = DeepEstimator(nan, input_size=(60, 80), channels_last=False).estimate(a[:2], a[:2])
    assert not bad.valid.any() and torch.isnan(bad.duv).all()


class HalfShiftNet(nn.Module):
    """Measures the translation of a bright blob (intensity centroids) and reports half of it: a deliberately
    weak estimator whose refinement has a known answer (1 - 0.5 ** (refine + 1) of the true shift)."""

    backbone_name = "fake"

    def forward(self, a, b):
        def centroid(img):
            w = img.sum(1)                                       # (n, h, w)
            ys, xs = torch.meshgrid(torch.arange(w.shape[1], dtype=w.dtype), torch.arange(w.shape[2], dtype=w.dtype),
                                    indexing="ij")
            m = w.sum((1, 2))
            return torch.stack([(w * xs).sum((1, 2)) / m, (w * ys).sum((1, 2)) / m], dim=-1)

        shift = 0.5 * (centroid(a) - centroid(b))               # duv of a translation: c_a - c_b
        return shift[:, None, :].expand(-1, 4, 2).contiguous()


def blob_pair(shift_xy, size=(60, 80), sigma=4.0):
    """Frame t with a Gaussian blob at the centre; frame t+dn after the camera moved by shift (scene moves -shift)."""
    h, w = size
    ys, xs = torch.meshgrid(torch.arange(h, dtype=torch.float32), torch.arange(w, dtype=torch.float32), indexing="ij")
    def img(cx, cy):
        g = torch.exp(-((xs - cx) ** 2 + (ys - cy) ** 2) / (2 * sigma**2))
        return g.expand(1, 3, h, w).clone()
    cx, cy = (w - 1) / 2, (h - 1) / 2
    return img(cx, cy), img(cx - shift_xy[0], cy - shift_xy[1])


@pytest.mark.parametrize("refine", [0, 1, 2, 3])
def test_refinement_composes_residuals_known_answer(refine):
    shift = (8.0, -4.0)
    a, b = blob_pair(shift)
    est = DeepEstimator(HalfShiftNet(), input_size=(60, 80), channels_last=False, refine=refine)
    out = est.estimate(a, b)
    expect = torch.tensor(shift) * (1 - 0.5 ** (refine + 1))
    assert out.valid.all()
    assert torch.allclose(out.duv[0], expect.expand(4, 2), atol=0.05), (out.duv[0], expect)


def test_refinement_keeps_invalid_pairs_invalid_and_rejects_negative_passes():
    nan = ConstNet(torch.full((4, 2), float("nan")))
    a = torch.rand(2, 3, 60, 80)
    out = DeepEstimator(nan, input_size=(60, 80), channels_last=False, refine=2).estimate(a, a)
    assert not out.valid.any() and torch.isnan(out.duv).all()
    assert len(nan.seen) == 3                                    # every pass ran, none produced a number
    with pytest.raises(ValueError, match="refine"):
        DeepEstimator(nan, input_size=(60, 80), refine=-1)



def test_resize_for_net_maps_corner_pixels_to_corner_pixels():
    ramp = torch.arange(320.0).view(1, 1, 1, 320).expand(1, 1, 240, 320).contiguous()
    small = resize_for_net(ramp, (120, 160))
    i = torch.arange(10, 150)
    assert torch.allclose(small[0, 0, 60, i], i * 319 / 159, atol=1e-3)   # x' = x (W'-1)/(W-1) inside

