"""Networks' shared parts: the ResNet builder with its ImageNet statistics (:mod:`.resnet`) and the checkpoint
format of the estimator and the predictor (:mod:`.checkpoint`)."""

from .checkpoint import (
    CHECKPOINT_KINDS,
    CHECKPOINT_VERSION,
    CheckpointKind,
    check_state_dict,
    is_torchscript_file,
    load_state_dict_checked,
    read_checkpoint,
    save_checkpoint,
)
from .resnet import BACKBONES, IMAGENET_MEAN, IMAGENET_STD, imagenet_statistics, init_regression_head, resnet_backbone

__all__ = [
    "BACKBONES",
    "IMAGENET_MEAN",
    "IMAGENET_STD",
    "imagenet_statistics",
    "init_regression_head",
    "resnet_backbone",
    "CHECKPOINT_KINDS",
    "CHECKPOINT_VERSION",
    "CheckpointKind",
    "check_state_dict",
    "is_torchscript_file",
    "load_state_dict_checked",
    "read_checkpoint",
    "save_checkpoint",
]
