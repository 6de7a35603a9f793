"""Camera-motion estimation: estimators by name (:func:`make_estimator`, :func:`build_estimators` in
:mod:`.registry`), the deep estimator (:mod:`.deep`), feature and LoFTR baselines (:mod:`.features`), the
offline motion table of a DB (:mod:`.offline`), and the estimator's training (:mod:`.train`, on pairs of
:mod:`.pairs` from the still segments of :mod:`.segments`).

Names are imported on first use, so that importing a light submodule does not load torch.
"""

from importlib import import_module

_LAZY = {"make_estimator": ".registry", "build_estimators": ".registry", "ESTIMATORS": ".registry",
         "estimate_db": ".offline", "train_estimator": ".train"}

__all__ = sorted(_LAZY)


def __getattr__(name: str):
    if name in _LAZY:
        return getattr(import_module(_LAZY[name], __name__), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
