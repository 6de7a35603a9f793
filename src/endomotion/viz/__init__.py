"""Visualisation: yellow/blue alignment blends of predicted motions, training curves, result bar charts and a
self-contained HTML report of a run directory (``blend``, ``plots``, ``report``)."""
