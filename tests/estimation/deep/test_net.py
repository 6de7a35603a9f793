"""HomographyNet: shapes, the builders, torchvision's forward, the float32 head under autocast."""

from __future__ import annotations

import pytest
import torch

from endomotion.estimation.deep import HomographyNet, homography_net, homography_net18


@pytest.mark.parametrize("backbone", ["resnet18", "resnet34", "resnet50"])
def test_model_shapes(backbone):
    torch.manual_seed(0)
    net = homography_net(backbone).eval()
    assert net.backbone.conv1.in_channels == 6 and net.backbone.fc.out_features == 8
    x = torch.rand(2, 3, 64, 80)
    with torch.no_grad():
        out = net(x, x.flip(-1))
    assert out.shape == (2, 4, 2) and out.dtype == torch.float32
    with torch.no_grad():
        start = net.train()(x, x.flip(-1))                        # as training starts (batch statistics)
    assert start.abs().max() < 0.5                                # last layer starts near zero: ~identity
    assert not any(k in net.state_dict() for k in ("mean", "std"))  # normalisation constants are not state
    with pytest.raises(ValueError):
        HomographyNet("vgg16")



def test_forward_is_torchvisions_and_the_head_stays_float32_under_autocast():
    torch.manual_seed(0)
    net = homography_net18().eval()
    with torch.no_grad():
        net.backbone.fc.weight.normal_(std=0.05)
        net.backbone.fc.bias.uniform_(-30, 30)                   # outputs of tens of pixels
    a, b = torch.rand(2, 3, 64, 80), torch.rand(2, 3, 64, 80)
    with torch.no_grad():
        x = (torch.cat([a, b], 1) - net.mean) / net.std
        assert torch.allclose(net(a, b), net.backbone(x).view(-1, 4, 2), atol=1e-5)
        ref = net(a, b)
        with torch.autocast("cpu", dtype=torch.bfloat16):
            low = net(a, b)
    assert low.dtype == torch.float32
    assert (low - ref).abs().max() < 0.5 and not torch.equal(low, ref)   # bf16 body, float32 head

