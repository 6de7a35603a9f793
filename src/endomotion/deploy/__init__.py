"""Deployment: export the predictor and the estimator network to ONNX or TorchScript and run them on
onnxruntime (CPU) or TorchScript with the torch path's own pre- and post-processing (``docs/export.md``).

* :mod:`.format`: the file format both share (constants, :func:`~.format.file_sha256`,
  :func:`~.format.quiet_tracing`, the optional onnx / onnxruntime imports);
* :mod:`.runtime`: :func:`load_exported`, :class:`OnnxPredictor`, :class:`TorchScriptPredictor`,
  :class:`OnnxHomographyNet`, :func:`read_exported_meta`;
* :mod:`.export`: :func:`export_model` (``endomotion export``), :func:`export_meta` (its check runs the graph
  with :mod:`.runtime`'s session: ``export -> runtime -> format``, one way).
"""

from __future__ import annotations

from .export import (
    DEFAULT_OPSET,
    EXPORT_FORMAT,
    EXPORT_FORMATS,
    EXPORT_VERSION,
    default_export_path,
    export_meta,
    export_model,
)
from .runtime import (
    OnnxHomographyNet,
    OnnxPredictor,
    TorchScriptPredictor,
    default_threads,
    exported_format,
    load_exported,
    read_exported_meta,
)

__all__ = [
    "DEFAULT_OPSET",
    "EXPORT_FORMAT",
    "EXPORT_FORMATS",
    "EXPORT_VERSION",
    "OnnxHomographyNet",
    "OnnxPredictor",
    "TorchScriptPredictor",
    "default_export_path",
    "default_threads",
    "export_meta",
    "export_model",
    "exported_format",
    "load_exported",
    "read_exported_meta",
]
