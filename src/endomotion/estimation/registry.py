"""Build an estimator by name: ``deep`` (shipped or given weights), ``sift``, ``magsac``, ``orb``, ``loftr``."""

from __future__ import annotations

from importlib import resources
from pathlib import Path

from ..errors import EndomotionError, UsageError
from .base import Estimator

__all__ = ["ESTIMATORS", "make_estimator", "default_estimator_path"]

ESTIMATORS = ("deep", "sift", "magsac", "orb", "loftr")
DEFAULT_WEIGHTS = "estimator_default.pt"


def default_estimator_path() -> Path:
    """The estimator checkpoint shipped with the package (see ``docs/estimator.md``)."""
    return Path(str(resources.files("endomotion") / "weights" / DEFAULT_WEIGHTS))


def make_estimator(name: str, *, weights: str | Path | None = None, device: str = "cpu", **kw) -> Estimator:
    """An :class:`~endomotion.estimation.base.Estimator` by name.

    Args:
        name: one of :data:`ESTIMATORS`.
        weights: ``deep``: an endomotion estimator checkpoint, a Lightning checkpoint of ``train-estimator``,
            or the authors' TorchScript file (``h_est_48_resnet_34_*.pt``); default the shipped checkpoint.
            ``loftr``: kornia LoFTR weights (required, never downloaded).
        device: ``cpu``, ``cuda``, ``cuda:1``...
        kw: options of the estimator, e.g. ``amp``/``refine`` for ``deep``
            (:func:`~endomotion.estimation.deep.load_estimator`).
    """
    if name == "deep":
        from .deep import is_torchscript_file, load_authors_torchscript, load_estimator

        path = Path(weights) if weights else default_estimator_path()
        if not path.is_file():
            raise EndomotionError(f"{path}: no such estimator weights file")
        if is_torchscript_file(path):
            kw.pop("amp", None)  # the authors' model runs in float32
            return load_authors_torchscript(path, device=device, **{k: v for k, v in kw.items() if v is not None})
        return load_estimator(path, device=device, **kw)
    if name in ("sift", "magsac", "orb"):
        if weights:
            raise UsageError(f"--weights does not apply to the {name} estimator")
        from .features import make_feature_estimator

        return make_feature_estimator(name, **kw)
    if name == "loftr":
        from .features import LoFTREstimator

        return LoFTREstimator(weights, device=device, **kw)
    raise UsageError(f"unknown estimator {name!r} (choose from {', '.join(ESTIMATORS)})")
