"""Visualisation: yellow/blue alignment blends of predicted motions, training curves, result bar charts, the
results tables of ``results.md`` and a self-contained HTML report of a run directory (``blend``, ``plots``,
``tables``, ``report``)."""
