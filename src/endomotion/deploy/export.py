"""Export a predictor or estimator checkpoint to ONNX or TorchScript (:func:`export_model`).

The exported graph is the pure network, taking exactly the tensors the torch module takes:

* predictor (:class:`~endomotion.prediction.model.MotionPredictor` ``.forward``): ``clip`` ``(B, N, 3, H, W)``
  float32 RGB in [0, 1] at the model's ``input_size``, and, for a model with history, ``history``
  ``(B, N - 1, 4, 2)`` in pixels of the input size; returns ``duv`` ``(B, M, 4, 2)`` in pixels of the input size
  (with ``residual``, the Taylor extrapolation is inside the graph). ``H, W`` are fixed (the history branch
  scales by ``W / 16``), the batch axis is dynamic.
* estimator (:class:`~endomotion.estimation.deep.HomographyNet` ``.forward``): ``img_t``, ``img_tn``
  ``(B, 3, H, W)`` float32 RGB in [0, 1]; returns ``duv`` ``(B, 4, 2)`` in pixels at ``(H, W)``. Batch, height and
  width are dynamic; ``meta["input_size"]`` is the size the network was trained at, which the runner resizes to
  (resizing, refinement and rescaling stay in Python, shared with the torch path: :mod:`.runtime`).

Both carry the metadata of :func:`export_meta` (ONNX: ``metadata_props["endomotion.meta"]``; TorchScript: the
extra file ``meta.json``), read back by :func:`~endomotion.deploy.runtime.read_exported_meta`. The format's
constants and helpers live in :mod:`.format` (re-exported here).
"""

from __future__ import annotations

import io
import json
import os
import time
from pathlib import Path

import torch
from torch import Tensor, nn

from .. import __version__
from ..errors import CheckpointError, EndomotionError, UsageError
from ..geometry import mean_pairwise_distance
from ..io.atomic import atomic_path
from ..models import checkpoint as ck
from .format import (
    DEFAULT_OPSET,
    EXPORT_FORMAT,
    EXPORT_FORMATS,
    EXPORT_VERSION,
    META_FILE,
    META_KEY,
    SUFFIXES,
    file_sha256,
    quiet_tracing,
    require,
)
from .runtime import _onnx_session, _run_session

__all__ = ["EXPORT_FORMATS", "EXPORT_FORMAT", "EXPORT_VERSION", "META_KEY", "META_FILE", "DEFAULT_OPSET",
           "SUFFIXES", "export_model", "export_meta", "default_export_path", "file_sha256", "quiet_tracing"]

_INPUTS = {"predictor": ("clip", "history"), "estimator": ("img_t", "img_tn")}
_MODEL_KEYS = {
    "predictor": ("backbone", "recall", "preview", "history", "residual", "dn", "dc", "fps", "sigma", "resolution",
                  "targets", "estimator"),
    "estimator": ("backbone", "rho", "inference"),
}
CHECK_TOLERANCE_PX = 0.01
"""The largest mean corner difference (px) between the exported graph and the torch module :func:`export_model`
accepts on its check."""


def default_export_path(checkpoint: str | os.PathLike, format: str = "onnx") -> Path:
    """``checkpoint`` with the format's suffix (``predictor.pt`` -> ``predictor.onnx`` / ``predictor.ts``)."""
    _check_format(format)
    return Path(checkpoint).with_suffix(SUFFIXES[format])


def _check_format(format: str) -> None:
    if format not in EXPORT_FORMATS:
        raise UsageError(f"unknown export format {format!r} (choose from {', '.join(EXPORT_FORMATS)})")


def export_meta(kind: str, meta: dict, *, input_size: tuple[int, int], backend: str, checkpoint: Path,
                sha256: str, opset: int | None = None) -> dict:
    """The metadata of an exported model (plain JSON types)::

        {"format": "endomotion-export", "version": 1, "kind": "predictor" | "estimator",
         "backend": "onnx" | "torchscript", "inputs": [...], "outputs": ["duv"], "input_size": [H, W],
         "backbone", ...,                       # predictor: recall, preview, history, residual, dn, dc, fps,
                                                # sigma, resolution, targets, estimator; estimator: rho, inference
         "convention": "endomotion-duv-xy-v1", "library_version", "torch_version", "opset" (ONNX),
         "checkpoint": {"name", "sha256", "library_version", "created"}, "exported"}

    Fields absent from the checkpoint's ``meta`` are left out (``fps`` is not written by training yet).
    """
    inputs = list(_INPUTS[kind]) if kind == "estimator" or meta.get("history") else [_INPUTS[kind][0]]
    out = {"format": EXPORT_FORMAT, "version": EXPORT_VERSION, "kind": kind, "backend": backend,
           "inputs": inputs, "outputs": ["duv"], "input_size": [int(input_size[0]), int(input_size[1])]}
    out.update({k: meta[k] for k in _MODEL_KEYS[kind] if k in meta})
    out.update(convention=ck.CONVENTION, library_version=__version__, torch_version=torch.__version__)
    if opset is not None:
        out["opset"] = int(opset)
    out["checkpoint"] = {"name": checkpoint.name, "sha256": sha256, "library_version": meta.get("library_version"),
                         "created": meta.get("created")}
    out["exported"] = time.strftime("%Y-%m-%dT%H:%M:%S%z")
    return ck.plain(out)


def _load(checkpoint: Path, kind: str, input_size) -> tuple[nn.Module, dict, tuple[int, int]]:
    """``(network in eval mode on the CPU, checkpoint meta, input size)``."""
    if kind == "predictor":
        from ..prediction.checkpoint import load_predictor

        model, meta = load_predictor(checkpoint)
        size = input_size or meta.get("input_size")
        if size is None:
            raise CheckpointError(f"{checkpoint}: field 'meta.input_size' is missing (give input_size)")
    else:
        from ..estimation.deep.checkpoint import load_estimator

        est = load_estimator(checkpoint, amp=None, channels_last=False)
        model, meta, size = est.model, est.meta, input_size or est.input_size
    if not (isinstance(size, (list, tuple)) and len(size) == 2 and all(isinstance(v, int) and v > 0 for v in size)):
        raise CheckpointError(f"{checkpoint}: field 'meta.input_size' is {size!r}, expected (H, W)")
    return model.eval(), meta, (int(size[0]), int(size[1]))


def _example(kind: str, model: nn.Module, size: tuple[int, int], batch: int, seed: int = 0) -> tuple[Tensor, ...]:
    """Inputs of ``batch`` items: frames uniform in [0, 1]; history motions of a few pixels."""
    g = torch.Generator().manual_seed(seed)
    h, w = size
    if kind == "estimator":
        return torch.rand(batch, 3, h, w, generator=g), torch.rand(batch, 3, h, w, generator=g)
    clip = torch.rand(batch, model.recall, 3, h, w, generator=g)
    if not model.history:
        return (clip,)
    return clip, torch.randn(batch, model.recall - 1, 4, 2, generator=g) * (w / 32)


def _dynamic_axes(kind: str, names: list[str]) -> dict[str, dict[int, str]]:
    axes = {n: {0: "batch"} for n in [*names, "duv"]}
    if kind == "estimator":  # the ResNet pools globally: any size (the runner resizes to meta's input_size)
        for n in names:
            axes[n].update({2: "height", 3: "width"})
    return axes


def _onnx_bytes(model: nn.Module, example: tuple[Tensor, ...], names: list[str], kind: str, opset: int, *,
                output: str = "duv") -> bytes:
    """The ONNX graph of ``model`` traced on ``example`` (legacy exporter, batch axis dynamic; an estimator's
    height and width too); ``output`` names its one output."""
    f = io.BytesIO()
    axes = _dynamic_axes(kind, names)
    if output != "duv":
        axes[output] = axes.pop("duv")
    with quiet_tracing(), torch.no_grad():
        torch.onnx.export(model, example, f, dynamo=False, opset_version=int(opset), input_names=names,
                          output_names=[output], dynamic_axes=axes, do_constant_folding=True)
    return f.getvalue()


def _check(kind: str, model: nn.Module, run, size: tuple[int, int], what: str) -> float:
    """Mean corner difference (px) between ``run(*inputs)`` and the torch module at batch 2 (the export traced
    batch 1); :class:`EndomotionError` above :data:`CHECK_TOLERANCE_PX`."""
    x = _example(kind, model, size, 2, seed=1)
    with torch.no_grad():
        want, got = model(*x), run(*x)
    mpd = float(mean_pairwise_distance(got.reshape(want.shape).double(), want.double()).max())
    if not mpd <= CHECK_TOLERANCE_PX:
        raise EndomotionError(f"the {what} export differs from the torch model by {mpd:.3g} px "
                              f"(tolerance {CHECK_TOLERANCE_PX} px); not written")
    return mpd


def export_model(checkpoint: str | os.PathLike, out: str | os.PathLike | None = None, format: str = "onnx", *,
                 kind: str | None = None, opset: int = DEFAULT_OPSET, input_size: tuple[int, int] | None = None,
                 overwrite: bool = False, check: bool = True) -> Path:
    """Export the network of a predictor or estimator checkpoint (ours or a Lightning checkpoint of our training).

    Args:
        checkpoint: ``endomotion-predictor`` or ``endomotion-estimator`` file, e.g. the shipped estimator
            (:func:`~endomotion.estimation.registry.default_estimator_path`).
        out: output file, written atomically; default the checkpoint with ``.onnx`` / ``.ts``
            (:func:`default_export_path`).
        format: ``onnx`` or ``torchscript`` (a traced module).
        kind: ``predictor`` | ``estimator``; default read from the checkpoint (an error if it differs).
        opset: ONNX opset.
        input_size: ``(H, W)`` overriding ``meta["input_size"]`` (the predictor's graph is fixed to it).
        overwrite: replace an existing ``out``.
        check: run the exported graph on a batch of 2 random inputs (the export traces batch 1) and refuse to
            write it if its ``duv`` differs from the torch module's by more than :data:`CHECK_TOLERANCE_PX`
            (mean corner distance); the difference is stored as ``meta["check_mpd_px"]``.

    Returns:
        ``out``.

    Raises:
        CheckpointError: missing or unreadable checkpoint, of another kind than ``kind``, no input size.
        UsageError: unknown ``format`` or ``kind``, ``out`` exists (and not ``overwrite``) or is the checkpoint,
            onnx or onnxruntime missing.
        EndomotionError: the exported graph does not reproduce the torch module (``check``).
    """
    _check_format(format)
    p = Path(checkpoint)
    found = ck.checkpoint_kind(p)
    if kind is not None and kind not in ck.CHECKPOINT_KINDS:
        raise UsageError(f"unknown kind {kind!r} (choose from {', '.join(ck.CHECKPOINT_KINDS)})")
    if kind is not None and kind != found:
        raise CheckpointError(f"{p}: is {ck.CHECKPOINT_KINDS[found].a_label} checkpoint, "
                              f"not {ck.CHECKPOINT_KINDS[kind].a_label} checkpoint")
    kind = found
    out = Path(out) if out is not None else default_export_path(p, format)
    if out.resolve() == p.resolve():
        raise UsageError(f"{out}: is the checkpoint itself; give another output file")
    if out.exists() and not overwrite:
        raise UsageError(f"{out}: exists (overwrite it with --overwrite / overwrite=True)")
    model, meta, size = _load(p, kind, input_size)
    example = _example(kind, model, size, 1)
    names = list(_INPUTS[kind][: len(example)])
    em = export_meta(kind, meta, input_size=size, backend=format, checkpoint=p, sha256=file_sha256(p),
                     opset=opset if format == "onnx" else None)
    label = ck.CHECKPOINT_KINDS[kind].label
    if format == "onnx":
        onnx = require("onnx")
        data = _onnx_bytes(model, example, names, kind, opset)
        if check:
            session = _onnx_session(data, threads=None)
            em["check_mpd_px"] = _check(kind, model, lambda *x: _run_session(session, names, x), size,
                                        f"ONNX {label}")
        proto = onnx.load_model_from_string(data)
        proto.producer_name, proto.producer_version = "endomotion", __version__
        proto.doc_string = f"endomotion {label}: {', '.join(names)} -> duv (see docs/export.md)"
        del proto.metadata_props[:]
        entry = proto.metadata_props.add()
        entry.key, entry.value = META_KEY, json.dumps(em)
        with atomic_path(out) as tmp:
            onnx.save_model(proto, str(tmp))
    else:
        with quiet_tracing(), torch.no_grad():
            traced = torch.jit.trace(model, example, check_trace=False)
        if check:
            em["check_mpd_px"] = _check(kind, model, lambda *x: traced(*x), size, f"TorchScript {label}")
        with atomic_path(out) as tmp, quiet_tracing():
            torch.jit.save(traced, str(tmp), _extra_files={META_FILE: json.dumps(em)})
    return out
