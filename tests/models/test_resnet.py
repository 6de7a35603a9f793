"""The shared ResNet builder: layers, initialisation unchanged by the refactor (seeded state dicts against
golden values with a float32 tolerance), ImageNet statistics, errors."""

from __future__ import annotations

import pytest
import torch
import torchvision
from torch import nn

from endomotion.estimation.deep import HomographyNet
from endomotion.models.resnet import (
    BACKBONES,
    FEATURES,
    IMAGENET_MEAN,
    IMAGENET_STD,
    imagenet_statistics,
    init_regression_head,
    resnet_backbone,
)
from endomotion.prediction.model import MotionPredictor
from tests.golden import Golden, tree_mismatches

GOLDEN = Golden(__file__)
RTOL = 1e-5  # float32 weights drawn by torch's CPU kernels: last bits may differ by CPU, a changed draw does not


def state_summary(model: nn.Module) -> dict:
    """Per tensor of the state dict: dtype, shape, sum, sum of |w| and the first four values."""
    out = {}
    for k, v in sorted(model.state_dict().items()):
        a = v.detach().cpu().double()
        out[k] = {"dtype": str(v.dtype), "shape": list(v.shape), "sum": float(a.sum()),
                  "abs_sum": float(a.abs().sum()), "head": a.flatten()[:4].tolist()}
    return out


class TestSeededWeights:
    """Recorded on the code before models/resnet.py existed (torch 2.14.1, CPU; first as hashes of the bytes, which
    the recorded values still matched): the shared builder makes the same init calls in the same order, so a
    seeded model has the same weights as before."""

    @pytest.mark.parametrize("backbone", ["resnet18", "resnet34"])
    def test_homography_net(self, backbone):
        torch.manual_seed(0)
        GOLDEN.check(f"homography_net_{backbone}", state_summary(HomographyNet(backbone)), rtol=RTOL)

    @pytest.mark.parametrize("history", [False, True])
    def test_motion_predictor(self, history):
        torch.manual_seed(0)
        GOLDEN.check(f"motion_predictor_history_{history}",
                     state_summary(MotionPredictor("resnet18", recall=4, preview=2, history=history)), rtol=RTOL)

    def test_tolerance_catches_another_seed(self):
        torch.manual_seed(1)
        got = state_summary(HomographyNet("resnet18"))
        bad = tree_mismatches(got, GOLDEN.values["homography_net_resnet18"], atol=1e-7, rtol=RTOL)
        assert any("conv1.weight" in m for m in bad)


class TestResnetBackbone:
    @pytest.mark.parametrize("name", BACKBONES)
    def test_layers(self, name):
        net = resnet_backbone(name, 12, 16, fc_init_std=1e-3)
        ref = getattr(torchvision.models, name)(weights=None)
        c, r = net.conv1, ref.conv1
        assert isinstance(net, torchvision.models.ResNet)
        assert c.in_channels == 12 and c.bias is None
        assert (c.out_channels, c.kernel_size, c.stride, c.padding) == \
            (r.out_channels, r.kernel_size, r.stride, r.padding)
        assert net.fc.in_features == FEATURES[name] == ref.fc.in_features and net.fc.out_features == 16
        assert torch.count_nonzero(net.fc.bias) == 0 and net.fc.weight.std() < 2e-3
        with torch.no_grad():
            assert net.eval()(torch.rand(2, 12, 64, 64)).shape == (2, 16)

    def test_features_only(self):
        net = resnet_backbone("resnet18", 9, None)
        assert isinstance(net.fc, nn.Identity)
        with torch.no_grad():
            assert net.eval()(torch.rand(1, 9, 64, 64)).shape == (1, FEATURES["resnet18"])

    def test_errors(self):
        with pytest.raises(ValueError, match="unknown backbone 'vgg16'"):
            resnet_backbone("vgg16", 6, 8)
        with pytest.raises(ValueError, match="in_channels"):
            resnet_backbone("resnet18", 0, 8)
        with pytest.raises(ValueError, match="outputs"):
            resnet_backbone("resnet18", 6, 0)

    def test_init_regression_head(self):
        torch.manual_seed(0)
        layer = init_regression_head(nn.Linear(512, 8), 0.1)
        assert torch.equal(layer.bias.detach(), torch.zeros(8)) and 0.09 < float(layer.weight.detach().std()) < 0.11


class TestImagenetStatistics:
    def test_repeated_per_frame(self):
        mean, std = imagenet_statistics(3)
        assert mean.shape == std.shape == (1, 9, 1, 1) and mean.dtype == torch.float32
        assert torch.allclose(mean.view(3, 3), torch.tensor(IMAGENET_MEAN).expand(3, 3))
        assert torch.allclose(std.view(3, 3), torch.tensor(IMAGENET_STD).expand(3, 3))
        with pytest.raises(ValueError, match="frames"):
            imagenet_statistics(0)

    def test_both_models_normalise_with_them(self):
        net, pred = HomographyNet("resnet18"), MotionPredictor("resnet18", recall=4)
        assert torch.equal(net.mean, imagenet_statistics(2)[0]) and torch.equal(pred.std, imagenet_statistics(4)[1])
        assert not {"mean", "std"} & (set(net.state_dict()) | set(pred.state_dict()))   # constants, not state
