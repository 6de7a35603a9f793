"""The motion predictor: a torchvision ResNet on N stacked recall frames that predicts the next M motions."""

from __future__ import annotations

import torch
import torchvision
from torch import Tensor, nn

__all__ = ["MotionPredictor", "BACKBONES", "motion_predictor"]

BACKBONES = ("resnet18", "resnet34", "resnet50")
_MEAN = (0.485, 0.456, 0.406)
_STD = (0.229, 0.224, 0.225)


class MotionPredictor(nn.Module):
    """ResNet with ``3 * recall`` input channels (time-major: frame 0 RGB, frame 1 RGB, ...) and ``8 * preview``
    outputs.

    ``forward(clip)`` takes the recall frames ``(B, N, 3, H, W)`` (float RGB in [0, 1], any ``H, W`` the network
    was trained at) and returns ``(B, M, 4, 2)``: motion ``k`` is from the last recall frame to preview frame
    ``k`` (cumulative, in the convention of ``docs/conventions.md``), in pixels of the input size.

    Args:
        backbone: ``resnet18`` | ``resnet34`` | ``resnet50`` (``weights=None``: no downloads; the paper started
            from ImageNet weights, which cannot be fetched here).
        recall: N. preview: M.
    """

    def __init__(self, backbone: str = "resnet34", recall: int = 14, preview: int = 1, *, fc_init_std: float = 1e-3):
        super().__init__()
        if backbone not in BACKBONES:
            raise ValueError(f"backbone must be one of {', '.join(BACKBONES)}, got {backbone!r}")
        self.backbone_name, self.recall, self.preview = backbone, int(recall), int(preview)
        net = getattr(torchvision.models, backbone)(weights=None)
        net.conv1 = nn.Conv2d(3 * self.recall, 64, kernel_size=7, stride=2, padding=3, bias=False)
        nn.init.kaiming_normal_(net.conv1.weight, mode="fan_out", nonlinearity="relu")
        net.fc = nn.Linear(net.fc.in_features, 8 * self.preview)
        nn.init.normal_(net.fc.weight, std=fc_init_std)
        nn.init.zeros_(net.fc.bias)
        self.net = net
        self.register_buffer("mean", torch.tensor(_MEAN * self.recall).view(1, -1, 1, 1), persistent=False)
        self.register_buffer("std", torch.tensor(_STD * self.recall).view(1, -1, 1, 1), persistent=False)

    def forward(self, clip: Tensor) -> Tensor:
        if clip.ndim != 5 or clip.shape[1] != self.recall or clip.shape[2] != 3:
            raise ValueError(f"clip must be (B, {self.recall}, 3, H, W), got {tuple(clip.shape)}")
        b = clip.shape[0]
        x = clip.flatten(1, 2)
        x = (x - self.mean) / self.std
        return self.net(x).view(b, self.preview, 4, 2)


def motion_predictor(backbone: str = "resnet34", recall: int = 14, preview: int = 1) -> MotionPredictor:
    """Builder, as torchvision's ``resnet34()``."""
    return MotionPredictor(backbone, recall, preview)
