"""Predictor checkpoints: plain containers and tensors only (``torch.load(weights_only=True)``), carrying
what evaluation must check (N, M, dn, input size, resolution, convention) and where the model came from."""

from __future__ import annotations

import os
from pathlib import Path

import torch

from .. import __version__
from ..errors import EndomotionError
from ..io.atomic import atomic_path
from ..io.motion_table import CONVENTION
from .model import BACKBONES, MotionPredictor

__all__ = ["save_predictor", "load_predictor", "FORMAT"]

FORMAT = "endomotion-predictor"


def save_predictor(path: str | os.PathLike, model: MotionPredictor, meta: dict) -> Path:
    """Write ``{"format", "version", "state_dict", "meta"}`` atomically."""
    meta = {**meta, "backbone": model.backbone_name, "recall": model.recall, "preview": model.preview,
            "history": model.history, "convention": CONVENTION, "resolution": "240x320", "library_version": __version__}
    with atomic_path(path) as tmp:
        torch.save({"format": FORMAT, "version": 1, "state_dict": model.state_dict(), "meta": meta}, tmp)
    return Path(path)


def load_predictor(path: str | os.PathLike, device: str | torch.device = "cpu") -> tuple[MotionPredictor, dict]:
    """Load a predictor (``save_predictor`` file or a Lightning checkpoint of ``endomotion train``).

    Raises:
        EndomotionError: missing file, not a checkpoint, another model's checkpoint, wrong shapes.
    """
    p = Path(path)
    if not p.is_file():
        raise EndomotionError(f"{p}: no such checkpoint")
    try:
        ck = torch.load(p, map_location="cpu", weights_only=True)
    except Exception as e:  # noqa: BLE001 - torch raises many kinds for foreign files
        raise EndomotionError(f"{p}: not a readable checkpoint ({type(e).__name__})") from None
    if not isinstance(ck, dict):
        raise EndomotionError(f"{p}: not an endomotion predictor checkpoint")
    if ck.get("format") == FORMAT:
        sd, meta = ck["state_dict"], dict(ck.get("meta", {}))
    elif "state_dict" in ck and "hyper_parameters" in ck and "config" in ck["hyper_parameters"]:
        cfg = ck["hyper_parameters"]["config"]
        sd = {k[len("model."):]: v for k, v in ck["state_dict"].items() if k.startswith("model.")}
        meta = {"backbone": cfg["backbone"], "recall": cfg["recall"], "preview": cfg["preview"], "dn": cfg["dn"],
                "history": bool(cfg.get("history", False)),
                "input_size": cfg["input_size"], "sigma": ck["hyper_parameters"].get("sigma"),
                "convention": CONVENTION, "resolution": "240x320"}
    else:
        kind = ck.get("format", "unknown")
        raise EndomotionError(f"{p}: not a motion predictor checkpoint (format {kind!r}); "
                              f"an estimator checkpoint goes to --weights of estimate")
    if meta.get("convention", CONVENTION) != CONVENTION:
        raise EndomotionError(f"{p}: convention {meta['convention']!r} is not {CONVENTION!r}")
    if meta.get("backbone") not in BACKBONES:
        raise EndomotionError(f"{p}: unknown backbone {meta.get('backbone')!r}")
    model = MotionPredictor(meta["backbone"], int(meta["recall"]), int(meta["preview"]),
                           history=bool(meta.get("history", False)))
    try:
        model.load_state_dict(sd)
    except RuntimeError as e:
        raise EndomotionError(f"{p}: weights do not fit a {meta['backbone']} predictor "
                              f"({str(e).splitlines()[0][:120]})") from None
    return model.to(device).eval(), meta
