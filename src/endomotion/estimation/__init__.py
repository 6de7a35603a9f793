"""Camera-motion estimation: estimators by name (:func:`make_estimator`, :func:`build_estimators` in
:mod:`.registry`), the deep estimator (:mod:`.deep`), feature and LoFTR baselines (:mod:`.features`), the
offline motion table of a DB (:mod:`.offline`), and the estimator's training (:mod:`.train`, on pairs of
:mod:`.pairs` from the still segments of :mod:`.segments`).

Names are imported on first use, so that importing a light submodule does not load torch.
"""

from ..utils.lazy import lazy_exports

__getattr__, __all__ = lazy_exports(__name__, {
    "make_estimator": ".registry", "build_estimators": ".registry", "ESTIMATORS": ".registry",
    "estimate_db": ".offline", "train_estimator": ".train",
})
