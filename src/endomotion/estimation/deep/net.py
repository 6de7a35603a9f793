"""The network of Huber et al. (2022): a ResNet on two stacked RGB frames regressing the four-point motion.

:class:`HomographyNet` maps ``(img_t, img_tn)`` to ``duv`` ``(B, 4, 2)``, ``(x, y)`` pixels at the size it
sees, the corners of frame ``t+dn`` in frame ``t``'s coordinates minus the corners (``docs/conventions.md``).
Builders as torchvision's: :func:`homography_net` and :func:`homography_net18`, ``34``, ``50``.
"""

from __future__ import annotations

from typing import Any

import torch
from torch import Tensor, nn

from ...models.resnet import BACKBONES, imagenet_statistics, resnet_backbone

__all__ = ["BACKBONES", "HomographyNet", "homography_net", "homography_net18", "homography_net34", "homography_net50"]


class HomographyNet(nn.Module):
    """ResNet regressing the four-point motion between two frames.

    Args:
        backbone: ``resnet18``, ``resnet34`` (the paper's) or ``resnet50`` (torchvision, random weights;
            :func:`~endomotion.models.resnet.resnet_backbone`).
        fc_init_std: standard deviation of the last layer's weights (bias zero): the initial prediction is
            ``duv`` close to 0 (identity).

    ``forward(img_t, img_tn)`` takes two ``(B, 3, H, W)`` float RGB batches in [0, 1] (any ``H, W`` >= 32) and
    returns ``duv`` ``(B, 4, 2)`` in ``(x, y)`` pixels at ``(H, W)``: where the corners of ``img_tn`` lie in
    ``img_t``'s pixel coordinates, minus the corners. The first convolution takes the six channels
    ``[img_t, img_tn]``; inputs are normalised inside the module (per-channel ImageNet mean/std constants,
    not part of the ``state_dict``). State-dict keys are ``backbone.<torchvision resnet keys>``. Under
    autocast the last layer runs in float32 (bf16 would round outputs of ~30 px to 0.125 px).

    Raises:
        ValueError: unknown ``backbone``.
    """

    def __init__(self, backbone: str = "resnet34", *, fc_init_std: float = 1e-3):
        super().__init__()
        self.backbone_name = backbone
        self.backbone = resnet_backbone(backbone, 6, 8, fc_init_std=fc_init_std)
        mean, std = imagenet_statistics(2)
        self.register_buffer("mean", mean, persistent=False)
        self.register_buffer("std", std, persistent=False)

    def forward(self, img_t: Tensor, img_tn: Tensor) -> Tensor:
        x = torch.cat((img_t, img_tn), dim=1)
        x = (x - self.mean.to(x.dtype)) / self.std.to(x.dtype)
        n = self.backbone
        x = n.maxpool(n.relu(n.bn1(n.conv1(x))))
        x = torch.flatten(n.avgpool(n.layer4(n.layer3(n.layer2(n.layer1(x))))), 1)
        with torch.autocast(x.device.type, enabled=False):  # the regression head in float32 under autocast
            return n.fc(x.float()).view(-1, 4, 2)


def homography_net(backbone: str = "resnet34", **kwargs: Any) -> HomographyNet:
    """A :class:`HomographyNet` on ``backbone`` (random weights; never downloads anything)."""
    return HomographyNet(backbone, **kwargs)


def homography_net18(**kwargs: Any) -> HomographyNet:
    """:class:`HomographyNet` on ResNet-18."""
    return HomographyNet("resnet18", **kwargs)


def homography_net34(**kwargs: Any) -> HomographyNet:
    """:class:`HomographyNet` on ResNet-34 (the paper's)."""
    return HomographyNet("resnet34", **kwargs)


def homography_net50(**kwargs: Any) -> HomographyNet:
    """:class:`HomographyNet` on ResNet-50."""
    return HomographyNet("resnet50", **kwargs)
