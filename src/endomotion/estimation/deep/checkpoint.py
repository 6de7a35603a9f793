"""Estimator checkpoints: :func:`save_estimator` / :func:`load_estimator` on the shared format of
:mod:`endomotion.models.checkpoint` (kind ``estimator``: ``{"format": "endomotion-estimator", "version": 1,
"state_dict", "meta"}``, plain data only, read with ``torch.load(weights_only=True)``), also reading the
Lightning checkpoints of :mod:`endomotion.estimation.train`; :func:`load_weights_into` for fine-tuning.
"""

from __future__ import annotations

import os
from pathlib import Path

import torch
from torch import Tensor

from ... import WORK_SIZE
from ...errors import CheckpointError
from ...geometry import Size
from ...models import checkpoint as ck
from .net import BACKBONES, HomographyNet
from .runner import DeepEstimator

__all__ = ["CHECKPOINT_FORMAT", "CHECKPOINT_VERSION", "CONVENTION", "save_estimator", "load_estimator",
           "load_weights_into", "read_checkpoint"]

CONVENTION = ck.CONVENTION
"""The motion convention tag stored in checkpoints and motion tables (``docs/conventions.md``)."""

CHECKPOINT_FORMAT = ck.CHECKPOINT_KINDS["estimator"].format
CHECKPOINT_VERSION = ck.CHECKPOINT_VERSION


def save_estimator(path: str | os.PathLike, model: HomographyNet, meta: dict | None = None, *,
                   half: bool = False) -> Path:
    """Write an estimator checkpoint atomically (:func:`~endomotion.models.checkpoint.save_checkpoint`).

    The file is a ``torch.save`` of plain containers and tensors only (no pickled classes)::

        {"format": "endomotion-estimator", "version": 1,
         "state_dict": {...},            # HomographyNet.state_dict(), fp16 floats if half
         "meta": {"backbone", "input_size", "rho", "convention": "endomotion-duv-xy-v1",
                  "trained_on", "command", "metrics", "dtype", "library_version", "created", ...}}

    Args:
        path: output file (``.pt``).
        model: the network.
        meta: metadata; ``backbone`` and ``convention`` are filled in, ``input_size`` defaults to 240x320.
        half: store floating-point tensors in float16 (half the size: ~22 MB for ResNet-18); they are loaded
            back into a float32 model.

    Returns:
        ``path``.

    Raises:
        ValueError: ``meta["backbone"]`` differs from the model's.
    """
    m = dict(meta or {})
    backbone = getattr(model, "backbone_name", None)
    if m.get("backbone") not in (None, backbone):
        raise ValueError(f"meta backbone {m['backbone']!r} differs from the model's {backbone!r}")
    m["backbone"] = backbone
    m.setdefault("input_size", list(WORK_SIZE))
    return ck.save_checkpoint(path, "estimator", model.state_dict(), m, half=half)


def read_checkpoint(path: str | os.PathLike) -> tuple[dict[str, Tensor], dict]:
    """``(state_dict, meta)`` of an estimator checkpoint or a Lightning checkpoint of ``train-estimator``
    (:func:`~endomotion.models.checkpoint.read_checkpoint` of kind ``estimator``; ``weights_only=True``).

    Raises:
        CheckpointError: missing file, not a PyTorch file, unknown layout or format, unsupported version.
    """
    return ck.read_checkpoint(path, "estimator")


def _infer_backbone(sd: dict[str, Tensor]) -> str | None:
    if "backbone.layer1.0.conv3.weight" in sd:
        return "resnet50"
    if "backbone.layer1.2.conv1.weight" in sd:
        return "resnet34"
    if "backbone.layer1.1.conv1.weight" in sd:
        return "resnet18"
    return None


def _checkpoint_backbone(sd: dict[str, Tensor], meta: dict, p: Path) -> str:
    """The backbone named in ``meta``, else inferred from the state dict's keys; one-line error if unknown."""
    backbone = meta.get("backbone") or _infer_backbone(sd)
    if backbone not in BACKBONES:
        raise CheckpointError(f"{p}: field 'meta.backbone' is {backbone!r}, expected one of {', '.join(BACKBONES)}")
    return backbone


def _load_checked(model: HomographyNet, sd: dict[str, Tensor], p: Path) -> None:
    ck.load_state_dict_checked(model, sd, p, f"HomographyNet({model.backbone_name})")


def load_weights_into(model: HomographyNet, path: str | os.PathLike) -> dict:
    """Initialise ``model`` from an estimator checkpoint (fine-tuning); returns the checkpoint's metadata.

    Raises:
        CheckpointError: unreadable checkpoint, a backbone other than ``model``'s, keys or shapes that differ.
    """
    p = Path(path)
    sd, meta = read_checkpoint(p)
    backbone = _checkpoint_backbone(sd, meta, p)
    if backbone != model.backbone_name:
        raise CheckpointError(f"{p}: is a {backbone} estimator, the network to initialise is a {model.backbone_name}")
    _load_checked(model, sd, p)
    return meta


def load_estimator(path: str | os.PathLike, device: str | torch.device = "cpu", *,
                   input_size: Size | None = None, batch_size: int = 32, amp: str | None = "default",
                   channels_last: bool = True, refine: int | None = None) -> DeepEstimator:
    """Load a :class:`~.runner.DeepEstimator` from :func:`save_estimator`'s file or a Lightning checkpoint.

    Args:
        path: checkpoint file.
        device: where the network runs.
        input_size: override the checkpoint's ``input_size`` (the size the net was trained at).
        amp, refine: see :class:`~.runner.DeepEstimator`; by default the checkpoint's recommended inference
            settings (``meta["inference"]``: ``{"amp", "refine"}``, chosen on the benchmark when it was
            shipped), else float32 and one pass.
        batch_size, channels_last: see :class:`~.runner.DeepEstimator`.

    Raises:
        CheckpointError: missing or unreadable file, wrong format, a state dict that does not fit the network
            (one line naming the first problem), bad inference settings.
    """
    p = Path(path)
    sd, meta = read_checkpoint(p)
    model = HomographyNet(_checkpoint_backbone(sd, meta, p))
    _load_checked(model, sd, p)
    size = input_size or tuple(meta.get("input_size") or WORK_SIZE)
    if len(size) != 2:
        raise CheckpointError(f"{p}: field 'meta.input_size' is {size!r}, expected (H, W)")
    meta.setdefault("path", str(p))
    inference = meta.get("inference") if isinstance(meta.get("inference"), dict) else {}
    if amp == "default":
        amp = inference.get("amp")
    if refine is None:
        refine = int(inference.get("refine") or 0)
    try:
        return DeepEstimator(model, input_size=(int(size[0]), int(size[1])), device=device, batch_size=batch_size,
                             amp=amp, channels_last=channels_last, refine=refine, meta=meta)
    except ValueError as e:
        raise CheckpointError(f"{p}: {e}") from None
