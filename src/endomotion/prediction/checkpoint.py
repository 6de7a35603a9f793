"""Predictor checkpoints on the shared format of :mod:`endomotion.models.checkpoint` (kind ``predictor``:
plain containers and tensors only, ``torch.load(weights_only=True)``), carrying what evaluation must check
(N, M, dn, input size, resolution, convention) and where the model came from."""

from __future__ import annotations

import math
import os
from pathlib import Path

import torch

from .. import __version__
from ..errors import CheckpointError
from ..models import checkpoint as ck
from .model import BACKBONES, MotionPredictor

__all__ = ["save_predictor", "load_predictor", "read_predictor", "build_predictor", "FORMAT"]

FORMAT = ck.CHECKPOINT_KINDS["predictor"].format
RESOLUTION = "240x320"  # the resolution of the motions a predictor answers in (predict)


def save_predictor(path: str | os.PathLike, model: MotionPredictor, meta: dict) -> Path:
    """Write ``{"format": "endomotion-predictor", "version": 1, "state_dict", "meta"}`` atomically; ``meta``
    gets the model's ``backbone``, ``recall``, ``preview``, ``history`` and the ``resolution``."""
    meta = {**meta, "backbone": model.backbone_name, "recall": model.recall, "preview": model.preview,
            "history": model.history, "residual": model.residual, "resolution": RESOLUTION,
            "library_version": __version__}
    return ck.save_checkpoint(path, "predictor", model.state_dict(), meta)


def load_predictor(path: str | os.PathLike, device: str | torch.device = "cpu") -> tuple[MotionPredictor, dict]:
    """Load a predictor (``save_predictor`` file or a Lightning checkpoint of ``endomotion train``).

    Returns:
        ``(model, meta)``: the model on ``device`` in eval mode, its metadata.

    Raises:
        CheckpointError: missing file, not a checkpoint, another model's checkpoint, another version or
            convention, a missing or bad field, weights that do not fit (one line naming file and field).
    """
    sd, meta = read_predictor(path)
    return build_predictor(sd, meta, path).to(device).eval(), meta


def build_predictor(state_dict: dict, meta: dict, path: str | os.PathLike) -> MotionPredictor:
    """The model of :func:`read_predictor`'s ``(state_dict, meta)`` of ``path`` (named in errors), on the CPU."""
    model = MotionPredictor(meta["backbone"], meta["recall"], meta["preview"], history=meta["history"],
                            residual=meta["residual"])
    what = (f"MotionPredictor({meta['backbone']}, recall={meta['recall']}, preview={meta['preview']}, "
            f"history={meta['history']}, residual={meta['residual']})")
    ck.load_state_dict_checked(model, state_dict, Path(path), what)
    return model


def read_predictor(path: str | os.PathLike) -> tuple[dict, dict]:
    """``(state_dict, meta)`` of a predictor checkpoint, its metadata checked, without building the model (a live
    start from cached exported graphs: :mod:`endomotion.live.split`). Raises as :func:`load_predictor`."""
    p = Path(path)
    sd, meta = ck.read_checkpoint(p, "predictor")
    meta.setdefault("resolution", RESOLUTION)
    meta["history"] = bool(meta.get("history", False))
    meta["residual"] = res = meta.get("residual")
    order = isinstance(res, int) and not isinstance(res, bool) and res in (0, 1, 2)
    coefs = (isinstance(res, list) and 1 <= len(res) <= 3
             and all(isinstance(c, (int, float)) and not isinstance(c, bool) and math.isfinite(c) for c in res))
    if res is not None and (not (order or coefs) or not meta["history"]):
        raise CheckpointError(f"{p}: field 'meta.residual' is {res!r}, expected null, a Taylor order 0, 1, 2 or 1-3 "
                              "autoregression coefficients (with history)")
    if meta.get("backbone") not in BACKBONES:
        raise CheckpointError(f"{p}: field 'meta.backbone' is {meta.get('backbone')!r}, "
                              f"expected one of {', '.join(BACKBONES)}")
    for field in ("recall", "preview"):
        if not isinstance(meta.get(field), int) or isinstance(meta.get(field), bool):
            raise CheckpointError(f"{p}: field 'meta.{field}' is {meta.get(field)!r}, expected an integer")
    return sd, meta
