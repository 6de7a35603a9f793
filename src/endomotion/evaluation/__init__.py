"""Evaluation: predictors against the baselines (:mod:`.evaluate`), the whole flow of ``endomotion evaluate`` and
the demo (:func:`run_evaluation` in :mod:`.run`), AutoLaparo labels (:mod:`.autolaparo`), motion statistics
(:mod:`.stats`), the estimator benchmark (:mod:`.bench`) and an independent recomputation of an evaluation's
files (:mod:`.recompute`). The one results table is :mod:`endomotion.viz.tables` (re-exported by
:mod:`.results_table`).

Names are imported on first use, so that importing a light submodule does not load torch.
"""

from ..utils.lazy import lazy_exports

__getattr__, __all__ = lazy_exports(__name__, {
    "run_evaluation": ".run", "EvaluationRun": ".run",
    "EvaluateConfig": ".evaluate", "EvaluationResult": ".evaluate",
    "run_estimator_bench": ".bench",
})
