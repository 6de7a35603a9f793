"""The one ResNet builder of the library: a torchvision ResNet with its first convolution rebuilt for stacked
frames and its last layer for a regression target, and the ImageNet statistics that normalise its inputs.

:class:`~endomotion.estimation.deep.HomographyNet` stacks two frames (6 channels, 8 outputs),
:class:`~endomotion.prediction.model.MotionPredictor` ``N`` frames (``3 N`` channels, ``8 M`` outputs, or a
head of its own). Both build here, with the same initialisation: torchvision's, then Kaiming-normal for the
new first convolution and ``N(0, fc_init_std)`` weights with zero bias for the last layer (a prediction near
0 at the start of training).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import torch
from torch import Tensor, nn

if TYPE_CHECKING:
    import torchvision

__all__ = [
    "BACKBONES",
    "FEATURES",
    "IMAGENET_MEAN",
    "IMAGENET_STD",
    "imagenet_statistics",
    "init_regression_head",
    "resnet_backbone",
]

BACKBONES = ("resnet18", "resnet34", "resnet50")
"""torchvision ResNets the estimator and the predictor can be built on."""

FEATURES = {"resnet18": 512, "resnet34": 512, "resnet50": 2048}
"""Width of each backbone's pooled features (the last layer's ``in_features``)."""

IMAGENET_MEAN = (0.485, 0.456, 0.406)
"""Per-channel RGB mean of ImageNet (torchvision's preprocessing), for inputs in [0, 1]."""

IMAGENET_STD = (0.229, 0.224, 0.225)
"""Per-channel RGB standard deviation of ImageNet."""


def imagenet_statistics(frames: int) -> tuple[Tensor, Tensor]:
    """``(mean, std)``, each ``(1, 3 * frames, 1, 1)`` float32: the ImageNet statistics repeated for ``frames``
    stacked RGB frames (time-major: frame 0 RGB, frame 1 RGB, ...), for ``(x - mean) / std``.

    Models keep them as non-persistent buffers: constants, not part of the ``state_dict``.

    Example:
        >>> mean, std = imagenet_statistics(2)
        >>> mean.shape, mean[0, 3, 0, 0].item() == mean[0, 0, 0, 0].item()
        (torch.Size([1, 6, 1, 1]), True)
    """
    if int(frames) < 1:
        raise ValueError(f"frames must be >= 1, got {frames}")
    n = int(frames)
    return torch.tensor(IMAGENET_MEAN * n).view(1, -1, 1, 1), torch.tensor(IMAGENET_STD * n).view(1, -1, 1, 1)


def init_regression_head(layer: nn.Linear, std: float) -> nn.Linear:
    """Initialise a regression output layer in place: weights ``N(0, std)``, bias zero; returns ``layer``."""
    nn.init.normal_(layer.weight, std=std)
    nn.init.zeros_(layer.bias)
    return layer


def resnet_backbone(name: str, in_channels: int, outputs: int | None, *,
                    fc_init_std: float = 1e-3) -> torchvision.models.ResNet:
    """A torchvision ResNet ``name`` (random weights; never downloads anything) for stacked frames.

    Args:
        name: one of :data:`BACKBONES`.
        in_channels: channels of the input, ``3 * frames``; the first convolution is rebuilt for them (same
            width, kernel, stride and padding as torchvision's) and initialised Kaiming-normal (``fan_out``).
        outputs: units of the last layer ``fc`` (``N(0, fc_init_std)`` weights, zero bias:
            :func:`init_regression_head`); ``None``: ``fc`` is an ``nn.Identity`` and the network returns its
            pooled features, ``(B, FEATURES[name])``, for a head of the caller's (which initialises it).
        fc_init_std: standard deviation of the last layer's weights.

    Returns:
        The ResNet: ``(B, in_channels, H, W)`` -> ``(B, outputs)`` (or ``(B, FEATURES[name])``).

    Raises:
        ValueError: unknown ``name``, ``in_channels`` or ``outputs`` below 1.

    Example:
        >>> net = resnet_backbone("resnet18", 6, 8)
        >>> net.conv1.in_channels, net.fc.out_features
        (6, 8)
    """
    if name not in BACKBONES:
        raise ValueError(f"unknown backbone {name!r} (choose from {', '.join(BACKBONES)})")
    if int(in_channels) < 1 or (outputs is not None and int(outputs) < 1):
        raise ValueError(f"in_channels and outputs must be >= 1, got {in_channels} and {outputs}")
    import torchvision  # here: importing it costs ~3 s (torch._dynamo), which a live start without a build skips

    net = getattr(torchvision.models, name)(weights=None)
    old = net.conv1
    net.conv1 = nn.Conv2d(int(in_channels), old.out_channels, kernel_size=old.kernel_size, stride=old.stride,
                          padding=old.padding, bias=False)
    nn.init.kaiming_normal_(net.conv1.weight, mode="fan_out", nonlinearity="relu")
    if outputs is None:
        net.fc = nn.Identity()
    else:
        net.fc = init_regression_head(nn.Linear(net.fc.in_features, int(outputs)), fc_init_std)
    return net
