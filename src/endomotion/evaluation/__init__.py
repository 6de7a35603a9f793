"""Evaluation: predictors against the baselines (:mod:`.evaluate`), the whole flow of ``endomotion evaluate`` and
the demo (:func:`run_evaluation` in :mod:`.run`), AutoLaparo labels (:mod:`.autolaparo`), motion statistics
(:mod:`.stats`), the estimator benchmark (:mod:`.bench`) and the one results table (:mod:`.results_table`).

Names are imported on first use, so that importing a light submodule does not load torch.
"""

from importlib import import_module

_LAZY = {"run_evaluation": ".run", "EvaluationRun": ".run", "evaluate": ".evaluate", "EvaluateConfig": ".evaluate",
         "EvaluationResult": ".evaluate", "run_estimator_bench": ".bench"}

__all__ = sorted(_LAZY)


def __getattr__(name: str):
    if name in _LAZY:
        return getattr(import_module(_LAZY[name], __name__), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
