"""Run exported models (:mod:`.export`) for inference: onnxruntime (CPU) or TorchScript.

* :class:`OnnxPredictor` / :class:`TorchScriptPredictor` behave as a
  :class:`~endomotion.prediction.model.MotionPredictor` in eval mode: ``model(clip, history=None)`` ->
  ``(B, M, 4, 2)``, with ``recall``, ``preview``, ``history``, ``residual``, ``backbone_name``, so
  :func:`endomotion.prediction.model.predict` runs them unchanged.
* :class:`OnnxHomographyNet` behaves as a :class:`~endomotion.estimation.deep.HomographyNet`:
  ``net(img_t, img_tn)`` -> ``(B, 4, 2)``; :func:`load_exported` puts it (or the TorchScript module) into a
  :class:`~endomotion.estimation.deep.DeepEstimator`, so resizing to the input size, batching, refinement
  and the rescaling of ``duv`` are the torch path's own code.
* :func:`load_exported` ``(path) -> (runner, meta)`` for either kind and format; :func:`read_exported_meta`.
"""

from __future__ import annotations

import json
import os
import zipfile
from pathlib import Path
from typing import Any

import torch
from torch import Tensor

from ..errors import CheckpointError, UsageError
from ..models import checkpoint as ck
from ..utils.machine import usable_cores
from .format import EXPORT_FORMAT, EXPORT_VERSION, META_FILE, META_KEY, quiet_tracing, require

__all__ = ["OnnxPredictor", "TorchScriptPredictor", "OnnxHomographyNet", "load_exported", "read_exported_meta",
           "exported_format", "default_threads"]


def default_threads() -> int:
    """onnxruntime's default intra-op threads here: ``min(2, usable cores)`` (a live loop shares the CPU with
    decoding and the estimator)."""
    return max(1, min(2, usable_cores()))


# ------------------------------------------------------------------------------------------------ files
def exported_format(path: str | os.PathLike) -> str:
    """``onnx`` or ``torchscript``: what kind of exported file ``path`` is.

    Raises:
        CheckpointError: missing file; a PyTorch checkpoint (not exported); not an ONNX or TorchScript file.
    """
    p = Path(path)
    if not p.is_file():
        raise CheckpointError(f"{p}: no such exported model")
    if ck.is_torchscript_file(p):
        return "torchscript"
    if zipfile.is_zipfile(p):
        raise CheckpointError(f"{p}: is a PyTorch checkpoint, not an exported model (export it with "
                              "`endomotion export`)")
    with open(p, "rb") as f:
        head = f.read(64)
    if head[:1] != b"\x08":  # an ONNX ModelProto starts with field 1 (ir_version, a varint)
        raise CheckpointError(f"{p}: not an exported model (neither ONNX nor TorchScript)")
    return "onnx"


def _parse_meta(text: str | None, p: Path, where: str) -> dict:
    if not text:
        raise CheckpointError(f"{p}: not an exported endomotion model (no {where})")
    try:
        meta = json.loads(text)
    except ValueError:
        raise CheckpointError(f"{p}: {where} is not JSON") from None
    if not isinstance(meta, dict) or meta.get("format") != EXPORT_FORMAT:
        got = meta.get("format") if isinstance(meta, dict) else None
        raise CheckpointError(f"{p}: field 'format' is {got!r}, expected {EXPORT_FORMAT!r}")
    if meta.get("version") != EXPORT_VERSION:
        raise CheckpointError(f"{p}: field 'version' is {meta.get('version')!r}, this library reads {EXPORT_VERSION}")
    if meta.get("convention") != ck.CONVENTION:
        raise CheckpointError(f"{p}: field 'convention' is {meta.get('convention')!r}, this library reads "
                              f"{ck.CONVENTION!r}")
    if meta.get("kind") not in ck.CHECKPOINT_KINDS:
        raise CheckpointError(f"{p}: field 'kind' is {meta.get('kind')!r}, expected one of "
                              f"{', '.join(ck.CHECKPOINT_KINDS)}")
    size = meta.get("input_size")
    if not (isinstance(size, list) and len(size) == 2 and all(isinstance(v, int) and v > 0 for v in size)):
        raise CheckpointError(f"{p}: field 'input_size' is {size!r}, expected [H, W]")
    if meta["kind"] == "predictor":
        for field in ("recall", "preview"):
            if not isinstance(meta.get(field), int) or isinstance(meta.get(field), bool):
                raise CheckpointError(f"{p}: field '{field}' is {meta.get(field)!r}, expected an integer")
    return meta


def _onnx_meta(p: Path) -> dict:
    onnx = require("onnx")
    try:
        proto = onnx.load_model(str(p), load_external_data=False)
    except Exception as e:  # noqa: BLE001 - protobuf raises several kinds for foreign files
        raise CheckpointError(f"{p}: not a readable ONNX file ({type(e).__name__})") from None
    props = {e.key: e.value for e in proto.metadata_props}
    return _parse_meta(props.get(META_KEY), p, f"metadata {META_KEY!r}")


def _torchscript_load(p: Path, device: str | torch.device = "cpu") -> tuple[torch.jit.ScriptModule, dict]:
    extra = {META_FILE: ""}
    try:
        with quiet_tracing():
            module = torch.jit.load(str(p), map_location=device, _extra_files=extra)
    except Exception as e:  # noqa: BLE001 - torch raises many kinds for foreign archives
        raise CheckpointError(f"{p}: not a loadable TorchScript file ({type(e).__name__})") from None
    text = extra[META_FILE]
    return module.eval(), _parse_meta(text.decode() if isinstance(text, bytes) else text, p, f"extra file {META_FILE}")


def _torchscript_meta(p: Path) -> dict:
    """The metadata of a TorchScript file, read from its archive without loading the module."""
    try:
        with zipfile.ZipFile(p) as z:
            name = next((n for n in z.namelist() if n.split("/", 1)[-1] == f"extra/{META_FILE}"), None)
            text = z.read(name).decode("utf-8") if name else None
    except (zipfile.BadZipFile, OSError, UnicodeDecodeError) as e:
        raise CheckpointError(f"{p}: not a readable TorchScript file ({type(e).__name__})") from None
    return _parse_meta(text, p, f"extra file {META_FILE}")


def read_exported_meta(path: str | os.PathLike) -> dict:
    """The metadata of an exported model (:func:`~endomotion.deploy.export.export_meta`).

    Raises:
        CheckpointError: missing file, not an exported endomotion model, another version or convention.
    """
    p = Path(path)
    return _onnx_meta(p) if exported_format(p) == "onnx" else _torchscript_meta(p)


# ------------------------------------------------------------------------------------------------ onnxruntime
def _onnx_session(model: str | os.PathLike | bytes, threads: int | None, spin: bool = False):
    """A CPU :class:`onnxruntime.InferenceSession` with ``threads`` intra-op threads (default
    :func:`default_threads`), one inter-op thread, all graph optimisations; ``spin=False``: its threads sleep
    between calls instead of spinning (onnxruntime's default spins, taking cores from torch, decoding and the
    estimator in the same loop)."""
    ort = require("onnxruntime")
    so = ort.SessionOptions()
    so.intra_op_num_threads = int(threads or default_threads())
    so.inter_op_num_threads = 1
    so.add_session_config_entry("session.intra_op.allow_spinning", "1" if spin else "0")
    so.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
    so.log_severity_level = 3
    src = model if isinstance(model, bytes) else str(model)
    return ort.InferenceSession(src, sess_options=so, providers=["CPUExecutionProvider"])


def _run_session(session, names: list[str], inputs: tuple[Tensor, ...]) -> Tensor:
    """``session`` on float32 copies of ``inputs`` (any device) -> ``duv`` on the first input's device."""
    feed = {n: x.detach().to("cpu", torch.float32).contiguous().numpy() for n, x in zip(names, inputs)}
    out = session.run(["duv"], feed)[0]
    return torch.from_numpy(out).to(inputs[0].device)


def _check_cpu(device: str | torch.device, what: str) -> None:
    if torch.device(device).type != "cpu":
        raise UsageError(f"the onnxruntime {what} runs on the CPU only, not {device}")


class _ExportedPredictor:
    """What both exported predictors share: the attributes of a MotionPredictor and the checks of its forward."""

    training = False

    def __init__(self, meta: dict):
        self.meta = dict(meta)
        self.backbone_name = meta.get("backbone")
        self.recall, self.preview = int(meta["recall"]), int(meta["preview"])
        self.history = bool(meta.get("history", False))
        self.residual = meta.get("residual")
        self.input_size: tuple[int, int] = (int(meta["input_size"][0]), int(meta["input_size"][1]))

    def __call__(self, clip: Tensor, history: Tensor | None = None) -> Tensor:
        """``clip`` ``(B, N, 3, H, W)`` float in [0, 1] at ``input_size``, ``history`` ``(B, N - 1, 4, 2)`` px of
        the input size (models with history only) -> ``duv`` ``(B, M, 4, 2)`` float32 px of the input size, on
        ``clip``'s device.

        Raises:
            ValueError: shapes that do not fit (as MotionPredictor.forward), history given to a model without.
        """
        h, w = self.input_size
        if clip.ndim != 5 or tuple(clip.shape[1:]) != (self.recall, 3, h, w):
            raise ValueError(f"clip must be (B, {self.recall}, 3, {h}, {w}), got {tuple(clip.shape)}")
        if not self.history:
            if history is not None:
                raise ValueError("this predictor takes no motion history (it was built with history=False)")
            return self._run((clip,))
        if history is None or tuple(history.shape) != (clip.shape[0], self.recall - 1, 4, 2):
            got = None if history is None else tuple(history.shape)
            raise ValueError(f"history must be (B, {self.recall - 1}, 4, 2) recall motions, got {got}")
        return self._run((clip, history))

    def _run(self, inputs: tuple[Tensor, ...]) -> Tensor:
        raise NotImplementedError

    def eval(self) -> _ExportedPredictor:
        """Itself (always in inference mode), for code written for a torch module."""
        return self

    def __repr__(self) -> str:
        return (f"{type(self).__name__}({self.backbone_name}, recall={self.recall}, preview={self.preview}, "
                f"history={self.history}, residual={self.residual}, input_size={self.input_size})")


class OnnxPredictor(_ExportedPredictor):
    """An exported predictor on onnxruntime (CPU), a drop-in for ``MotionPredictor`` at inference.

    Args:
        path: ``.onnx`` file of :func:`~endomotion.deploy.export.export_model` (kind ``predictor``).
        threads: onnxruntime intra-op threads (default :func:`default_threads`).

    Attributes:
        recall, preview, history, residual, backbone_name, input_size, meta: from the file's metadata.
        session: the ``onnxruntime.InferenceSession``.

    Raises:
        CheckpointError: not an exported predictor. UsageError: onnxruntime is not installed.
    """

    def __init__(self, path: str | os.PathLike, *, threads: int | None = None):
        p = Path(path)
        if exported_format(p) != "onnx":
            raise CheckpointError(f"{p}: is a TorchScript file, not an ONNX model (use TorchScriptPredictor)")
        meta = _onnx_meta(p)
        _expect_kind(meta, "predictor", p)
        super().__init__(meta)
        self.path = p
        self.session = _onnx_session(p, threads)
        self._names = [i.name for i in self.session.get_inputs()]

    def _run(self, inputs: tuple[Tensor, ...]) -> Tensor:
        return _run_session(self.session, self._names, inputs)

    def to(self, device: str | torch.device) -> OnnxPredictor:
        """Itself for ``cpu`` (inputs on another device are copied to the CPU and the output back).

        Raises:
            UsageError: another device.
        """
        _check_cpu(device, "predictor")
        return self


class TorchScriptPredictor(_ExportedPredictor):
    """An exported (traced) predictor on TorchScript, a drop-in for ``MotionPredictor`` at inference.

    Args:
        path: ``.ts`` file of :func:`~endomotion.deploy.export.export_model` (kind ``predictor``).
        device: where it runs (``torch.set_num_threads`` sets its CPU threads, as for any torch module).

    Raises:
        CheckpointError: not an exported predictor.
    """

    def __init__(self, path: str | os.PathLike, *, device: str | torch.device = "cpu"):
        p = Path(path)
        if exported_format(p) != "torchscript":
            raise CheckpointError(f"{p}: is an ONNX model, not a TorchScript file (use OnnxPredictor)")
        self.module, meta = _torchscript_load(p, device)
        _expect_kind(meta, "predictor", p)
        super().__init__(meta)
        self.path = p

    def _run(self, inputs: tuple[Tensor, ...]) -> Tensor:
        dev = next(self.module.parameters()).device
        with torch.inference_mode():
            out = self.module(*(x.to(dev, torch.float32) for x in inputs))
        return out.to(inputs[0].device)

    def to(self, device: str | torch.device) -> TorchScriptPredictor:
        self.module.to(device)
        return self


class OnnxHomographyNet:
    """The estimator network on onnxruntime (CPU), a drop-in for ``HomographyNet`` at inference (and as the
    network of a :class:`~endomotion.estimation.deep.DeepEstimator`, with ``amp=None, channels_last=False``).

    ``net(img_t, img_tn)``: two ``(B, 3, H, W)`` float RGB batches in [0, 1] -> ``duv`` ``(B, 4, 2)`` float32 in
    pixels at ``(H, W)`` (any size; the network was trained at ``meta["input_size"]``).

    Args:
        path: ``.onnx`` file of :func:`~endomotion.deploy.export.export_model` (kind ``estimator``).
        threads: onnxruntime intra-op threads (default :func:`default_threads`).

    Raises:
        CheckpointError: not an exported estimator. UsageError: onnxruntime is not installed.
    """

    training = False

    def __init__(self, path: str | os.PathLike, *, threads: int | None = None):
        p = Path(path)
        if exported_format(p) != "onnx":
            raise CheckpointError(f"{p}: is a TorchScript file, not an ONNX model")
        self.meta = _onnx_meta(p)
        _expect_kind(self.meta, "estimator", p)
        self.path = p
        self.backbone_name = self.meta.get("backbone")
        self.session = _onnx_session(p, threads)
        self._names = [i.name for i in self.session.get_inputs()]

    def __call__(self, img_t: Tensor, img_tn: Tensor) -> Tensor:
        if img_t.ndim != 4 or img_t.shape[1] != 3 or img_t.shape != img_tn.shape:
            raise ValueError(f"img_t and img_tn must be two (B, 3, H, W) batches, got {tuple(img_t.shape)} "
                             f"and {tuple(img_tn.shape)}")
        return _run_session(self.session, self._names, (img_t, img_tn))

    def eval(self) -> OnnxHomographyNet:
        return self

    def to(self, device: str | torch.device | None = None, **kwargs: Any) -> OnnxHomographyNet:
        """Itself for ``cpu`` (and memory formats, which do not apply).

        Raises:
            UsageError: another device.
        """
        if device is not None and not isinstance(device, torch.dtype):
            _check_cpu(device, "estimator network")
        return self

    def __repr__(self) -> str:
        return f"OnnxHomographyNet({self.backbone_name}, {self.path.name})"


def _expect_kind(meta: dict, kind: str | None, p: Path) -> None:
    if kind is not None and meta["kind"] != kind:
        raise CheckpointError(f"{p}: is an exported {ck.CHECKPOINT_KINDS[meta['kind']].label}, not "
                              f"{ck.CHECKPOINT_KINDS[kind].a_label}")


# ------------------------------------------------------------------------------------------------ loading
def load_exported(path: str | os.PathLike, *, kind: str | None = None, threads: int | None = None,
                  device: str | torch.device = "cpu", refine: int | None = None,
                  batch_size: int = 32) -> tuple[Any, dict]:
    """Load an exported model (``.onnx`` or TorchScript ``.ts`` of :func:`~endomotion.deploy.export.export_model`).

    Args:
        path: the file.
        kind: ``predictor`` | ``estimator``: the kind expected (an error if it is the other); default either.
        threads: onnxruntime intra-op threads (default :func:`default_threads`; TorchScript: ignored, torch's
            global ``torch.set_num_threads`` applies).
        device: TorchScript only (onnxruntime runs on the CPU).
        refine, batch_size: estimator: the :class:`~endomotion.estimation.deep.DeepEstimator`'s (``refine``
            default: the checkpoint's recommendation, ``meta["inference"]["refine"]``, else 0).

    Returns:
        ``(runner, meta)``: a predictor (:class:`OnnxPredictor` / :class:`TorchScriptPredictor`), or for an
        estimator a :class:`~endomotion.estimation.deep.DeepEstimator` (float32) whose ``.model`` is the
        :class:`OnnxHomographyNet` or the TorchScript module; and the file's metadata.

    Raises:
        CheckpointError: missing file, not an exported endomotion model, another kind than ``kind``.
        UsageError: unknown ``kind``, onnxruntime not installed (ONNX), a device other than the CPU (ONNX).
    """
    if kind is not None and kind not in ck.CHECKPOINT_KINDS:
        raise UsageError(f"unknown kind {kind!r} (choose from {', '.join(ck.CHECKPOINT_KINDS)})")
    p = Path(path)
    fmt = exported_format(p)
    if fmt == "onnx":
        _check_cpu(device, "backend")
        meta = _onnx_meta(p)
        _expect_kind(meta, kind, p)
        if meta["kind"] == "predictor":
            runner = OnnxPredictor(p, threads=threads)
            return runner, runner.meta
        net: Any = OnnxHomographyNet(p, threads=threads)
        return _deep_estimator(net, meta, "onnx", device, refine, batch_size, channels_last=False), meta
    meta = _torchscript_meta(p)
    _expect_kind(meta, kind, p)
    if meta["kind"] == "predictor":
        runner = TorchScriptPredictor(p, device=device)
        return runner, runner.meta
    module, meta = _torchscript_load(p, device)
    return _deep_estimator(module, meta, "torchscript", device, refine, batch_size, channels_last=True), meta


def _deep_estimator(net, meta: dict, backend: str, device, refine: int | None, batch_size: int, *,
                    channels_last: bool):
    from ..estimation.deep.runner import DeepEstimator

    inference = meta.get("inference") if isinstance(meta.get("inference"), dict) else {}
    if refine is None:
        refine = int(inference.get("refine") or 0)
    return DeepEstimator(net, input_size=tuple(meta["input_size"]), device=device, batch_size=batch_size, amp=None,
                         channels_last=channels_last, refine=refine, meta=meta,
                         name=f"deep-{meta.get('backbone', 'resnet')}-{backend}")
