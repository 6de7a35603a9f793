"""The results tables, now in :mod:`endomotion.viz.tables` (so the report needs no import from evaluation);
these names stay importable from here."""

from ..viz.tables import ResultsTable, comparison_table, format_results, results_caption, results_counts, results_table

__all__ = ["ResultsTable", "results_table", "comparison_table", "results_caption", "results_counts",
           "format_results"]
