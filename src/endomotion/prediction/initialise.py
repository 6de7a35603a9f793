"""How a :class:`~endomotion.prediction.model.MotionPredictor`'s ResNet starts (``init``).

- ``scratch``: torchvision's initialisation, Kaiming-normal first convolution, near-zero last layer
  (:func:`~endomotion.models.resnet.resnet_backbone`); nothing is read.
- ``imagenet``: torchvision's ImageNet weights (``IMAGENET1K_V1``) for every backbone layer, read from
  torchvision's cache or from a file; the first convolution gets the ImageNet kernel ``(64, 3, 7, 7)`` tiled over
  the ``N`` stacked frames and divided by ``N`` (:func:`stacked_conv1`), the last layer keeps the regression
  initialisation.
- ``estimator``: a deep estimator checkpoint (:class:`~endomotion.estimation.deep.HomographyNet`, default the
  shipped one) for every backbone layer; its first convolution ``(64, 6, 7, 7)`` (``[img_t | img_tn]``) is put on
  the last recall pair, frames ``N - 2`` and ``N - 1``, with zeros on the other frames (:func:`pair_conv1`), and
  without ``history`` its last layer is copied too: the predictor starts by answering the estimator's motion of
  the last recall pair (Taylor O(0), "repeat last").

Nothing here downloads: a missing ImageNet cache file is a one-line
:class:`~endomotion.errors.CheckpointError` naming the expected path.
"""

from __future__ import annotations

import hashlib
import os
from pathlib import Path

import torch
from torch import Tensor

from ..errors import CheckpointError, ConfigError
from ..models.resnet import FEATURES

__all__ = ["INITS", "imagenet_cache_path", "imagenet_weights", "initialise", "pair_conv1", "stacked_conv1"]

INITS = ("scratch", "imagenet", "estimator")
"""The ways a predictor's ResNet can start."""

_IMAGENET_WEIGHTS = {"resnet18": "ResNet18_Weights", "resnet34": "ResNet34_Weights", "resnet50": "ResNet50_Weights"}


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def imagenet_cache_path(backbone: str) -> Path:
    """Where torchvision keeps ``backbone``'s ImageNet weights (``IMAGENET1K_V1``):
    ``torch.hub.get_dir()/checkpoints/<torchvision's file name>``, e.g. ``.../resnet34-b627a593.pth``."""
    import torchvision

    url = getattr(torchvision.models, _IMAGENET_WEIGHTS[backbone]).IMAGENET1K_V1.url
    return Path(torch.hub.get_dir()) / "checkpoints" / os.path.basename(url)


def imagenet_weights(backbone: str, path: str | os.PathLike | None = None) -> tuple[dict[str, Tensor], Path]:
    """The state dict of a torchvision ImageNet ResNet ``backbone`` and the file it came from.

    Args:
        backbone: ``resnet18`` | ``resnet34`` | ``resnet50``.
        path: a plain state dict of a torchvision ResNet (``torch.load(weights_only=True)``); ``None``:
            torchvision's cache file (:func:`imagenet_cache_path`), which must exist: nothing is downloaded.

    Raises:
        CheckpointError: the cache file is missing (the message names it and says to pass ``init_weights``), the
            file is not a plain PyTorch state dict.
    """
    from ..models.checkpoint import _load_plain

    if path is None:
        p = imagenet_cache_path(backbone)
        if not p.is_file():
            raise CheckpointError(f"init: imagenet: torchvision's ImageNet weights for {backbone} are not cached at "
                                  f"{p} and nothing is downloaded here; put the file there or pass "
                                  f"init_weights: PATH (a torchvision {backbone} state dict)")
    else:
        p = Path(path)
        if not p.is_file():
            raise CheckpointError(f"{p}: no such file (init_weights of init: imagenet, a torchvision {backbone} "
                                  "state dict)")
    sd = _load_plain(p)
    if isinstance(sd, dict) and isinstance(sd.get("state_dict"), dict):
        sd = sd["state_dict"]
    if not isinstance(sd, dict) or not all(isinstance(v, Tensor) for v in sd.values()):
        raise CheckpointError(f"{p}: not a state dict of a torchvision {backbone} (expected a dict of tensors)")
    return sd, p


def stacked_conv1(weight: Tensor, frames: int) -> Tensor:
    """ImageNet's first convolution ``(C, 3, k, k)`` for ``frames`` stacked RGB frames: tiled over the frames
    (time-major, as the predictor stacks them) and divided by ``frames``, ``(C, 3 * frames, k, k)``.

    Each frame gets the same RGB filter at ``1 / N`` of its weight, so a clip of ``N`` equal frames gives exactly
    ImageNet's first-layer response to that frame (the usual inflation of 2D weights to stacked frames).

    Example:
        >>> w = stacked_conv1(torch.ones(64, 3, 7, 7), 4)
        >>> tuple(w.shape), w[0, 11, 0, 0].item()
        ((64, 12, 7, 7), 0.25)
    """
    return weight.repeat(1, int(frames), 1, 1) / int(frames)


def pair_conv1(weight: Tensor, frames: int) -> Tensor:
    """The estimator's first convolution ``(C, 6, k, k)`` (``[img_t | img_tn]``) for ``frames`` stacked frames:
    ``img_t``'s half on frame ``frames - 2``, ``img_tn``'s on frame ``frames - 1``, zeros on the other frames'
    channels; ``(C, 3 * frames, k, k)``. The convolution then computes the estimator's first layer on the last
    pair, whatever the other frames hold.

    Example:
        >>> w = pair_conv1(torch.ones(64, 6, 7, 7), 4)
        >>> tuple(w.shape), w[:, :6].abs().sum().item(), w[:, 6:].min().item()
        ((64, 12, 7, 7), 0.0, 1.0)
    """
    out = weight.new_zeros(weight.shape[0], 3 * int(frames), *weight.shape[2:])
    out[:, -6:] = weight
    return out


def _check_source(own: dict[str, Tensor], sd: dict[str, Tensor], prefix: str, shapes: dict[str, tuple], p: Path,
                  what: str) -> None:
    """``sd`` holds exactly the backbone keys of ``own`` (under ``prefix``) plus ``fc``, with ``own``'s shapes but
    for the ones in ``shapes``; a one-line :class:`CheckpointError` naming the first problem otherwise."""
    want = {prefix + k: tuple(v.shape) for k, v in own.items() if not k.startswith("fc.")}
    want.update({prefix + k: s for k, s in shapes.items()})
    missing, unexpected = sorted(set(want) - set(sd)), sorted(set(sd) - set(want) - {prefix + "fc.weight",
                                                                                      prefix + "fc.bias"})
    if missing or unexpected:
        first = f"missing {missing[0]}" if missing else f"unexpected {unexpected[0]}"
        raise CheckpointError(f"{p}: is not {what} ({len(missing)} missing, {len(unexpected)} unexpected keys; "
                              f"{first})")
    for k, s in want.items():
        if tuple(sd[k].shape) != s:
            raise CheckpointError(f"{p}: is not {what}: wrong shape for {k}: {tuple(sd[k].shape)}, it needs {s}")


def _copy_backbone(net: torch.nn.Module, sd: dict[str, Tensor], prefix: str, conv1: Tensor) -> None:
    """Copy every backbone tensor but ``conv1`` and ``fc`` from ``sd`` (keys under ``prefix``), then ``conv1``."""
    own = net.state_dict()
    new = {k: sd[prefix + k].to(v.dtype) for k, v in own.items() if not k.startswith(("fc.", "conv1."))}
    new["conv1.weight"] = conv1.to(own["conv1.weight"].dtype)
    net.load_state_dict({**own, **new})


def _from_imagenet(model, path: str | os.PathLike | None) -> Path:
    name = model.backbone_name
    sd, p = imagenet_weights(name, path)
    own = model.net.state_dict()
    k = own["conv1.weight"].shape[-1]
    _check_source(own, sd, "", {"conv1.weight": (own["conv1.weight"].shape[0], 3, k, k)}, p,
                  f"a torchvision {name} state dict")
    with torch.no_grad():
        _copy_backbone(model.net, sd, "", stacked_conv1(sd["conv1.weight"].float(), model.recall))
    return p


def _from_estimator(model, path: str | os.PathLike | None) -> Path:
    from ..estimation.deep.checkpoint import _checkpoint_backbone, read_checkpoint

    if path is None:
        from ..estimation.registry import default_estimator_path

        path = default_estimator_path()
    p = Path(path)
    sd, meta = read_checkpoint(p)
    backbone = _checkpoint_backbone(sd, meta, p)
    if backbone != model.backbone_name:
        raise ConfigError(f"init: estimator: {p} is a {backbone} estimator, the predictor's backbone is "
                          f"{model.backbone_name}: set backbone: {backbone} or give another init_weights")
    own = model.net.state_dict()
    c, _, k, _ = own["conv1.weight"].shape
    feats = FEATURES[backbone]
    _check_source(own, sd, "backbone.", {"conv1.weight": (c, 6, k, k), "fc.weight": (8, feats), "fc.bias": (8,)},
                  p, f"a {backbone} HomographyNet checkpoint")
    with torch.no_grad():
        _copy_backbone(model.net, sd, "backbone.", pair_conv1(sd["backbone.conv1.weight"].float(), model.recall))
        if not model.history:  # fc (8 M, F): block m answers (m + 1) x the last pair's motion
            w, b = sd["backbone.fc.weight"].float(), sd["backbone.fc.bias"].float()
            steps = torch.arange(1, model.preview + 1, dtype=w.dtype)
            model.net.fc.weight.copy_((steps[:, None, None] * w).reshape(-1, w.shape[1]))
            model.net.fc.bias.copy_((steps[:, None] * b).reshape(-1))
    return p


def initialise(model, init: str, weights: str | os.PathLike | None = None) -> dict:
    """Initialise ``model`` (a freshly built :class:`~endomotion.prediction.model.MotionPredictor`) in place.

    Args:
        model: the predictor; its backbone, ``recall`` ``N``, ``preview`` ``M`` and ``history`` decide the shapes.
        init: ``scratch`` (nothing changes), ``imagenet`` or ``estimator`` (see the module's docstring).
        weights: ``imagenet``: a torchvision ResNet state dict (default: torchvision's cache file);
            ``estimator``: an estimator checkpoint (default: the shipped one). Must be ``None`` for ``scratch``.

    Returns:
        What to record in the checkpoint's metadata: ``{"init", "init_weights" (the source file's name, or
        None), "init_sha256" (its SHA-256, or None)}``.

    Raises:
        ValueError: unknown ``init``. ConfigError: ``weights`` with ``scratch``; an estimator of another backbone.
        CheckpointError: the source is missing (ImageNet: not cached), unreadable or of another architecture.
    """
    if init not in INITS:
        raise ValueError(f"init must be one of {', '.join(INITS)}, got {init!r}")
    if init == "scratch":
        if weights is not None:
            raise ConfigError("init_weights is set but init is scratch: nothing would read it "
                              "(use init: imagenet or init: estimator, or init_weights: null)")
        return {"init": "scratch", "init_weights": None, "init_sha256": None}
    p = _from_imagenet(model, weights) if init == "imagenet" else _from_estimator(model, weights)
    return {"init": init, "init_weights": p.name, "init_sha256": _sha256(p)}
