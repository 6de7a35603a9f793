"""The motion predictor: a torchvision ResNet on N stacked recall frames that predicts the next M motions,
optionally conditioned on the recall frames' own motions (``history=True``, beyond the paper)."""

from __future__ import annotations

import os
from collections.abc import Sequence

import torch
from torch import Tensor, nn

from .. import WORK_SIZE
from ..geometry import rescale_duv
from ..models.resnet import BACKBONES, FEATURES, imagenet_statistics, init_regression_head, resnet_backbone
from .initialise import INITS, initialise
from .taylor import check_coefficients, linear_extrapolation, taylor

__all__ = ["MotionPredictor", "BACKBONES", "motion_predictor", "predict"]

HISTORY_UNITS = 16.0  # the history branch reads and writes motions in units of (input width / 16) pixels
_HIDDEN = 256


class MotionPredictor(nn.Module):
    """ResNet with ``3 * recall`` input channels (time-major: frame 0 RGB, frame 1 RGB, ...) and ``8 * preview``
    outputs.

    ``forward(clip, history=None)`` takes the recall frames ``(B, N, 3, H, W)`` (float RGB in [0, 1], any
    ``H, W`` the network was trained at) and returns ``(B, M, 4, 2)``: motion ``k`` is from the last recall
    frame to preview frame ``k`` (cumulative, in the convention of ``docs/conventions.md``), in pixels of the
    input size.

    With ``history=True`` (ours, not the paper's) the network also takes the ``N - 1`` motions between
    consecutive recall frames, ``history`` ``(B, N - 1, 4, 2)`` in pixels of the input size (what the
    estimator measured; the same motions the Taylor baselines extrapolate). They pass through a small MLP
    whose features are concatenated with the pooled image features before a two-layer head; inputs and
    outputs of that path are scaled by ``W / 16`` so one model works at any input size.

    With ``residual=K`` (ours; needs ``history``) the network predicts a correction to the Taylor O(K)
    extrapolation of the history, and the output is that extrapolation plus the correction. With the head's
    last layer initialised near zero, training starts at the baseline it must beat instead of at "no motion".

    How the ResNet starts (``init``, :mod:`~endomotion.prediction.initialise`):

    - ``scratch`` (default): torchvision's initialisation, a Kaiming-normal first convolution and a last layer
      near zero (predictions start near "no motion"); nothing is read.
    - ``imagenet``: torchvision's ImageNet weights (the paper's start) for every backbone layer, from
      torchvision's cache or ``init_weights`` (a torchvision ResNet state dict); the first convolution is the
      ImageNet kernel ``(64, 3, 7, 7)`` tiled over the ``N`` frames and divided by ``N``; the last layer (or the
      history head) keeps the regression initialisation. Never downloads: not cached is a one-line error.
    - ``estimator``: a deep estimator's ResNet (``init_weights``, default the shipped checkpoint; its backbone
      must be ``backbone``) for every backbone layer; its first convolution ``(64, 6, 7, 7)`` goes on the last
      recall pair (frames ``N - 2``, ``N - 1``), zeros on the other frames. Without ``history`` its last layer is
      copied too (output block ``m`` gets ``m + 1`` times it): at initialisation, with ``M = 1``, the predictor
      answers exactly the estimator's motion of the last recall pair (Taylor O(0), "repeat last") at the
      estimator's input size. At another input size it starts at that pair's motion as the estimator measures
      it at this size (not rescaled): a good start anyway. With ``history`` the image features so initialised
      go to the history head, which keeps its own initialisation.

    Args:
        backbone: ``resnet18`` | ``resnet34`` | ``resnet50``.
        recall: N. preview: M. history: condition on the recall motions.
        residual: ``None``; the Taylor order (0, 1, 2) whose extrapolation of the history the output corrects; or
            the 1-3 coefficients of a linear autoregression of the history (:func:`~endomotion.prediction.taylor.
            linear_extrapolation`: the ``ar`` baseline fitted on the training motions, ``residual: auto``).
        fc_init_std: standard deviation of the last layer's weights (bias zero): predictions start near 0.
        init: ``scratch`` | ``imagenet`` | ``estimator`` (above). init_weights: the file ``init`` reads
            (``None``: torchvision's cache, or the shipped estimator). What was read is in ``init_source``
            (``{"init", "init_weights": file name, "init_sha256"}``, for the checkpoint's metadata).

    Raises:
        ValueError: unknown ``backbone`` or ``init``.
        ConfigError: ``init_weights`` with ``scratch``; an estimator of another backbone.
        CheckpointError: the weights to start from are missing (ImageNet: not cached), unreadable or do not fit.
    """

    def __init__(self, backbone: str = "resnet34", recall: int = 14, preview: int = 1, *, history: bool = False,
                 residual: int | Sequence[float] | None = None, fc_init_std: float = 1e-3, init: str = "scratch",
                 init_weights: str | os.PathLike | None = None):
        super().__init__()
        self.backbone_name, self.recall, self.preview = backbone, int(recall), int(preview)
        self.history = bool(history)
        self.residual = _residual(residual, self.history, self.recall)
        if init not in INITS:
            raise ValueError(f"init must be one of {', '.join(INITS)}, got {init!r}")
        # with history the ResNet returns its pooled features and the head below is the last layer
        self.net = resnet_backbone(backbone, 3 * self.recall, None if self.history else 8 * self.preview,
                                   fc_init_std=fc_init_std)
        if self.history:
            self.history_net = nn.Sequential(nn.Linear(8 * (self.recall - 1), _HIDDEN), nn.ReLU(inplace=True),
                                             nn.Linear(_HIDDEN, _HIDDEN), nn.ReLU(inplace=True))
            self.head = nn.Sequential(nn.Linear(FEATURES[backbone] + _HIDDEN, _HIDDEN), nn.ReLU(inplace=True),
                                      nn.Linear(_HIDDEN, 8 * self.preview))
            init_regression_head(self.head[-1], fc_init_std)
        mean, std = imagenet_statistics(self.recall)
        self.register_buffer("mean", mean, persistent=False)
        self.register_buffer("std", std, persistent=False)
        self.init_source = initialise(self, init, init_weights)

    def forward(self, clip: Tensor, history: Tensor | None = None) -> Tensor:
        return self.from_features(self.image_features(clip), history, (clip.shape[-2], clip.shape[-1]))

    def image_features(self, clip: Tensor) -> Tensor:
        """The image branch alone: ``clip`` ``(B, N, 3, H, W)`` -> the ResNet's output ``(B, F)`` (pooled features
        with history, else the ``8 M`` outputs). It does not depend on the recall motions, so a live loop can run
        it while the newest motion is being measured (:meth:`from_features` finishes)."""
        if clip.ndim != 5 or clip.shape[1] != self.recall or clip.shape[2] != 3:
            raise ValueError(f"clip must be (B, {self.recall}, 3, H, W), got {tuple(clip.shape)}")
        return self.net((clip.flatten(1, 2) - self.mean) / self.std)

    def from_features(self, features: Tensor, history: Tensor | None, size: tuple[int, int]) -> Tensor:
        """The rest of :meth:`forward` from :meth:`image_features` ``(B, F)`` and the history ``(B, N - 1, 4, 2)``
        (px of the input ``size`` ``(H, W)``): ``(B, M, 4, 2)``."""
        b = features.shape[0]
        if not self.history:
            if history is not None:
                raise ValueError("this predictor takes no motion history (it was built with history=False)")
            return features.view(b, self.preview, 4, 2)
        if history is None or history.shape != (b, self.recall - 1, 4, 2):
            got = None if history is None else tuple(history.shape)
            raise ValueError(f"history must be (B, {self.recall - 1}, 4, 2) recall motions, got {got}")
        unit = size[1] / HISTORY_UNITS
        dtype = features.dtype if features.dtype in (torch.float32, torch.float64) else torch.float32  # autocast
        h = self.history_net(history.to(dtype).flatten(1) / unit)
        out = self.head(torch.cat([features, h], dim=1))
        out = (out * unit).view(b, self.preview, 4, 2)
        if isinstance(self.residual, int):
            out = out + taylor(history.to(out.dtype), self.residual, self.preview,
                               (int(size[0]), int(size[1]))).to(out.dtype)
        elif self.residual is not None:
            out = out + linear_extrapolation(history.to(out.dtype), self.residual, self.preview,
                                             (int(size[0]), int(size[1]))).to(out.dtype)
        return out


def _residual(residual, history: bool, recall: int) -> int | list[float] | None:
    """The checked ``residual`` of :class:`MotionPredictor`: ``None``, a Taylor order or a list of coefficients."""
    if residual is None:
        return None
    if isinstance(residual, (int, float)) and not isinstance(residual, bool) and float(residual).is_integer():
        order, need = int(residual), int(residual) + 1
        ok = order in (0, 1, 2)
    else:
        try:
            order, ok = [float(c) for c in check_coefficients(residual, "residual")], True
        except ValueError:
            order, ok = None, False
        need = len(order) if ok else 0
    if not ok or not history or recall - 1 < need:
        raise ValueError(f"residual must be None, a Taylor order 0, 1, 2 or 1-3 autoregression coefficients (with "
                         f"history and enough recall motions), got {residual!r} with history={history}")
    return order


def predict(model: MotionPredictor, recall: Tensor, history: Tensor | None = None,
            input_size: tuple[int, int] | None = None, *, features: Tensor | None = None) -> Tensor:
    """Run ``model`` with motions at 240x320: ``history`` ``(B, N - 1, 4, 2)`` in pixels at 240x320 (ignored by
    a model without history), ``recall`` ``(B, N, 3, h, w)`` at the model's input size; returns ``(B, M, 4, 2)``
    in pixels at 240x320. ``features``: ``model.image_features(recall)`` computed already (the live loop runs
    it beside the estimator); the result is the same."""
    size = tuple(input_size or recall.shape[-2:])
    hist = None
    if model.history:
        if history is None:
            raise ValueError("this predictor needs the recall motions (history)")
        hist = rescale_duv(history.to(recall.device, recall.dtype), WORK_SIZE, size)
    out = model(recall, hist) if features is None else model.from_features(features, hist, size)
    return rescale_duv(out, size, WORK_SIZE)


def motion_predictor(backbone: str = "resnet34", recall: int = 14, preview: int = 1, *,
                     history: bool = False, residual: int | None = None, init: str = "scratch",
                     init_weights: str | os.PathLike | None = None) -> MotionPredictor:
    """Builder, as torchvision's ``resnet34()``."""
    return MotionPredictor(backbone, recall, preview, history=history, residual=residual, init=init,
                           init_weights=init_weights)
