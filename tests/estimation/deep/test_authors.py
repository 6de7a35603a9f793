"""The authors' TorchScript adapter: calling convention, (row, col) and W/H corners converted to our convention."""

from __future__ import annotations

import math

import pytest
import torch
from torch import nn

from endomotion.errors import EndomotionError
from endomotion.estimation.base import Estimator
from endomotion.estimation.deep import authors_duv_to_duv, duv_to_authors_duv, load_authors_torchscript, load_estimator
from endomotion.geometry import homography_to_duv


class FakeAuthorsNet(nn.Module):
    """A traced stand-in for h_est_48_resnet_34: ``forward(img, wrp)`` -> a fixed (row, col) duv times
    ``mean(wrp) - mean(img)`` (so swapping the arguments flips the sign)."""

    def __init__(self, duv_rc: torch.Tensor):
        super().__init__()
        self.register_buffer("d", duv_rc.view(1, 4, 2).float())

    def forward(self, img, wrp):
        s = (wrp.mean(dim=(1, 2, 3)) - img.mean(dim=(1, 2, 3))).view(-1, 1, 1)
        return self.d * s


def _trace(module, path):
    ex = (torch.zeros(1, 3, 240, 320), torch.ones(1, 3, 240, 320))
    torch.jit.trace(module.eval(), ex).save(str(path))
    return path


@pytest.mark.filterwarnings("ignore::FutureWarning")  # torch.jit.trace/load are deprecated in torch 2.x
def test_authors_torchscript_adapter_converts_to_our_convention(tmp_path):
    zeros, ones = torch.zeros(2, 3, 240, 320), torch.ones(2, 3, 240, 320)
    # pan right by 7 px: their duv is (row, col) = (0, 7) at every corner; ours is (x, y) = (7, 0)
    pan = torch.tensor([[0.0, 7.0]] * 4)
    est = load_authors_torchscript(_trace(FakeAuthorsNet(pan), tmp_path / "pan.pt"))
    assert isinstance(est, Estimator)
    out = est.estimate(zeros, ones)                              # img_t first, img_tn second
    expect = torch.tensor([[7.0, 0.0]] * 4).expand(2, 4, 2)
    assert out.valid.all() and torch.allclose(out.duv, expect, atol=1e-4)
    assert torch.allclose(est.estimate(ones, zeros).duv, -expect, atol=1e-4)   # argument order matters
    big = est.estimate(torch.zeros(1, 3, 480, 640), torch.ones(1, 3, 480, 640)).duv
    assert torch.allclose(big[..., 0], torch.full((1, 4), 7.0 * 639 / 319), atol=1e-3)   # rescaled

    # a zoom with rotation: their W/H corners differ from ours, the motion must not
    c, s, k = math.cos(0.05), math.sin(0.05), 1.1
    cx, cy = 159.5, 119.5
    A = torch.tensor([[k * c, -k * s, 0.0], [k * s, k * c, 0.0], [0.0, 0.0, 1.0]], dtype=torch.float64)
    T = torch.tensor([[1, 0, cx], [0, 1, cy], [0, 0, 1]], dtype=torch.float64)
    H = T @ A @ torch.linalg.inv(T)
    H[0, 2] += 3.0
    ours = homography_to_duv(H[None], (240, 320)).float()
    theirs = duv_to_authors_duv(ours)
    assert not torch.allclose(theirs.flip(-1), ours, atol=0.05)   # naive flipping would be wrong
    assert torch.allclose(authors_duv_to_duv(theirs), ours, atol=1e-3)
    est = load_authors_torchscript(_trace(FakeAuthorsNet(theirs[0]), tmp_path / "zoom.pt"))
    assert torch.allclose(est.estimate(zeros, ones).duv, ours.expand(2, 4, 2), atol=1e-3)

    with pytest.raises(EndomotionError):
        load_authors_torchscript(tmp_path / "nope.pt")
    (tmp_path / "text.pt").write_text("nope")
    with pytest.raises(EndomotionError):
        load_authors_torchscript(tmp_path / "text.pt")
    with pytest.raises(EndomotionError, match="TorchScript"):
        load_estimator(tmp_path / "pan.pt")
