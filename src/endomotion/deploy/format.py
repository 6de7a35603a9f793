"""The exported-model file format shared by :mod:`.export` (which writes it) and :mod:`.runtime` (which reads it).

Its constants (formats, suffixes, the metadata's ``format`` tag, version and where it is stored), the file digest
of the checkpoint recorded in the metadata (:func:`file_sha256`), the tracer's and loader's warnings silenced
(:func:`quiet_tracing`) and the optional ``onnx`` / ``onnxruntime`` imports (:func:`require`).

Both modules import this one and :mod:`.export` imports :mod:`.runtime` (its check runs the graph on
onnxruntime), never the reverse: the dependency runs one way (``tests/test_import_cycles.py``).
"""

from __future__ import annotations

import contextlib
import hashlib
import os
import warnings

import torch

from ..errors import UsageError

__all__ = ["EXPORT_FORMATS", "EXPORT_FORMAT", "EXPORT_VERSION", "META_KEY", "META_FILE", "DEFAULT_OPSET",
           "SUFFIXES", "file_sha256", "quiet_tracing", "require"]

EXPORT_FORMATS = ("onnx", "torchscript")
"""The formats :func:`~endomotion.deploy.export.export_model` writes."""
SUFFIXES = {"onnx": ".onnx", "torchscript": ".ts"}
"""The default file suffix of each format."""
EXPORT_FORMAT = "endomotion-export"
"""The ``format`` tag in an exported model's metadata."""
EXPORT_VERSION = 1
"""The version of the exported models' metadata this library writes and reads."""
META_KEY = "endomotion.meta"
"""The ONNX ``metadata_props`` key holding the metadata as JSON."""
META_FILE = "meta.json"
"""The TorchScript extra file holding the metadata as JSON."""
DEFAULT_OPSET = 17
"""ONNX opset of the export (the legacy TorchScript-based exporter, ``dynamo=False``: no onnxscript needed)."""


def file_sha256(path: str | os.PathLike) -> str:
    """sha256 (hex) of a file's bytes."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


@contextlib.contextmanager
def quiet_tracing():
    """The tracer's notes on the modules' shape checks (constants in the graph, as intended), the legacy ONNX
    exporter's and TorchScript's deprecation notices (torch 2.9+), silenced."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", torch.jit.TracerWarning)
        warnings.filterwarnings("ignore", message=".*legacy TorchScript-based ONNX export.*")
        warnings.filterwarnings("ignore", category=DeprecationWarning, module=r"torch\.onnx.*")
        warnings.filterwarnings("ignore", category=FutureWarning, module=r"torch\.jit.*")  # TorchScript's notice
        yield


def require(name: str):
    """``onnx`` / ``onnxruntime``; a one-line :class:`UsageError` when it is not installed."""
    import importlib

    try:
        return importlib.import_module(name)
    except ImportError:
        raise UsageError(f"{name} is not installed (pip install {name}); the TorchScript format needs only "
                         "torch") from None
