"""Build an estimator by name: ``guided`` (the default: the deep network's motion refined by guided tracking),
``deep`` (shipped or given weights), ``sift``, ``magsac``, ``orb``, ``loftr``."""

from __future__ import annotations

import functools
import itertools
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path

from ..errors import EndomotionError, UsageError
from .base import Estimator

__all__ = ["ESTIMATORS", "DEFAULT_ESTIMATOR", "DEEP_ESTIMATORS", "EstimatorSet", "LazyEstimator", "build_estimators",
           "make_estimator",
           "default_estimator_path", "shipped_weights_hash"]

ESTIMATORS = ("guided", "guided_fast", "deep", "sift", "magsac", "orb", "loftr")
DEFAULT_ESTIMATOR = "guided"
GUIDED_FAST = {"max_corners": 100, "window": 15, "network": "never", "identity_min_shift": float("inf")}
"""``guided_fast``: the guided estimator with 100 corners, a 15 px tracking window, no network and no second
tracking from no motion on ambiguous pairs: one tracking pass per pair, about a third of ``guided``'s time and no
spikes (the live assistant's default; docs/live.md)."""
"""What ``estimate``, ``train --targets online``, the demo and ``evaluate`` use unless told otherwise."""
DEEP_ESTIMATORS = ("guided", "guided_fast", "deep")
"""Estimators with a network (``--weights``, ``--amp`` and ``--refine`` apply to it)."""
DEFAULT_WEIGHTS = "estimator_default.pt"


def default_estimator_path() -> Path:
    """The estimator checkpoint shipped with the package (see ``docs/estimator.md``)."""
    return Path(str(resources.files("endomotion") / "weights" / DEFAULT_WEIGHTS))


@functools.cache
def shipped_weights_hash() -> str:
    """:func:`~endomotion.estimation.offline.weights_hash` of the shipped estimator's network (the ``weights``
    that ``estimate`` records in a motion table's metadata when it used the shipped checkpoint)."""
    from .base import network_of
    from .offline import weights_hash

    return weights_hash(network_of(make_estimator("deep")))


class LazyEstimator:
    """``make_estimator(name, **kw)``, built on its first use (an estimate, an attribute such as ``model``).

    ``guided_fast`` never runs its network; its prior is one of these, so a live start does not load it."""

    def __init__(self, name: str, **kw):
        self._args, self._est = (name, kw), None

    def _built(self) -> Estimator:
        if self._est is None:
            name, kw = self._args
            self._est = make_estimator(name, **kw)
        return self._est

    def estimate(self, img_t, img_tn):
        return self._built().estimate(img_t, img_tn)

    def __getattr__(self, key: str):
        if key.startswith("__") or key in ("_args", "_est"):
            raise AttributeError(key)
        return getattr(self._built(), key)

    def __getstate__(self) -> dict:
        return {"_args": self._args, "_est": self._est}

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state)


def _weights_file(weights: str | Path | None) -> Path:
    """The deep network's weights file (default the shipped one); a missing file is a one-line error."""
    path = Path(weights) if weights else default_estimator_path()
    if not path.is_file():
        raise EndomotionError(f"{path}: no such estimator weights file")
    return path


def make_estimator(name: str, *, weights: str | Path | None = None, device: str = "cpu", **kw) -> Estimator:
    """An :class:`~endomotion.estimation.base.Estimator` by name.

    Args:
        name: one of :data:`ESTIMATORS`.
        weights: ``guided`` (its network) and ``deep``: an endomotion estimator checkpoint, a Lightning checkpoint of
            ``train-estimator``, or the authors' TorchScript file (``h_est_48_resnet_34_*.pt``); default the shipped
            checkpoint.
            ``loftr``: kornia LoFTR weights (required, never downloaded).
        device: ``cpu``, ``cuda``, ``cuda:1``...
        kw: options of the estimator, e.g. ``amp``/``refine`` for ``deep``
            (:func:`~endomotion.estimation.deep.load_estimator`).
    """
    if name == "guided":
        from .guided import GuidedEstimator

        return GuidedEstimator(make_estimator("deep", weights=weights, device=device, **kw))
    if name == "guided_fast":
        from .guided import GuidedEstimator

        # it never runs its network: built when something asks for it (a fingerprint), not at every live start;
        # a missing weights file is still an error now
        est = GuidedEstimator(LazyEstimator("deep", weights=_weights_file(weights), device=device, **kw),
                              **GUIDED_FAST)
        est.name = "guided_fast"
        return est
    if name == "deep":
        from .deep import is_torchscript_file, load_authors_torchscript, load_estimator

        path = _weights_file(weights)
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


@dataclass
class EstimatorSet:
    """Estimators of a benchmark, by row label."""

    estimators: dict[str, Estimator] = field(default_factory=dict)
    timing_only: frozenset[str] = frozenset()  # labels timed but not scored (LoFTR with random weights)
    notes: list[str] = field(default_factory=list)  # estimators left out, and why


def build_estimators(names: list[str], *, weights: list[str | Path] | None = None, amp: list[str] | None = None,
                     refine: list[int] | None = None, loftr_weights: str | Path | None = None,
                     loftr_random: bool = False, device: str = "cpu") -> EstimatorSet:
    """The rows of ``bench-estimators``: one estimator per name, and for ``deep`` one per combination of
    ``weights`` x ``amp`` x ``refine`` (``None``: the checkpoint's recommendation), labelled
    ``"deep-resnet34 (2 passes, bf16)"`` (the weights' file name after the estimator's when there are several).

    ``loftr`` needs ``loftr_weights``; without them it is left out (a note says so), or with ``loftr_random``
    timed with random weights (its cost does not depend on them) and not scored.
    """
    import torch

    out = EstimatorSet()
    timing_only = set()
    for name in names:
        if name == "loftr" and not loftr_weights:
            if loftr_random:
                from .features import LoFTREstimator

                e = LoFTREstimator(None, device=device, allow_random=True)
                e.name = "loftr_ransac (random weights)"
                out.estimators[e.name] = e
                timing_only.add(e.name)
            else:
                out.notes.append("loftr skipped (give --loftr-weights to include it, or --loftr-random to time it)")
            continue
        if name in DEEP_ESTIMATORS:
            many = len(weights or []) > 1
            for w, a, r in itertools.product(weights or [None], amp or [None], refine or [None]):
                e = make_estimator(name, weights=w, device=device,
                                   **{k: v for k, v in (("amp", a), ("refine", r)) if v is not None})
                net = getattr(e, "prior", e)
                dtype = {None: "fp32", torch.bfloat16: "bf16", torch.float16: "fp16"}[net.amp_dtype]
                passes = net.refine + 1
                label = f"{e.name} {Path(w).name}" if many else e.name
                parts = ([net.name] if net is not e else []) + [f"{passes} pass{'es' if passes > 1 else ''}", dtype]
                out.estimators[f"{label} ({', '.join(parts)})"] = e
            continue
        e = make_estimator(name, weights=loftr_weights if name == "loftr" else None, device=device)
        out.estimators[e.name] = e
    out.timing_only = frozenset(timing_only)
    return out
