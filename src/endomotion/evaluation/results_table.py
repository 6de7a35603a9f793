"""The results table of an evaluation (the paper's Table 2), rendered once for ``results.md``, the terminal and
the HTML/Markdown report.

Input is the ``results.json`` dict of :func:`~endomotion.evaluation.evaluate.summarize` (or the file read back):
one row per method, the anchor and all-sequence MPD (mean ± std) and the change against Taylor O(1).
"""

from __future__ import annotations

import html
from dataclasses import dataclass

__all__ = ["ResultsTable", "results_table", "results_caption", "results_counts", "wilcoxon_lines", "format_results"]

SUBSETS = ("anchor", "all")
HEADER = ("method", "anchor MPD (mean ± std)", "vs O(1)", "all MPD (mean ± std)", "vs O(1)")
HEADER_WITH_MEDIAN = ("method", "anchor MPD (mean ± std)", "median", "vs O(1)", "all MPD (mean ± std)", "median",
                      "vs O(1)")


@dataclass(frozen=True)
class ResultsTable:
    """Cells of the results table; ``best[i][j]``: cell ``(i, j)`` holds the lowest mean MPD of its subset."""

    header: tuple[str, ...]
    rows: list[list[str]]
    best: list[list[bool]]

    def markdown(self) -> list[str]:
        """The table as Markdown lines (no emphasis: the same text as ``results.md``)."""
        return ["| " + " | ".join(self.header) + " |", "|" + "---|" * len(self.header),
                *("| " + " | ".join(row) + " |" for row in self.rows)]

    def html(self, table_id: str) -> list[str]:
        """The table as HTML lines, the best mean of each subset in ``<td class="best">``."""
        e = html.escape
        out = [f'<table id="{e(table_id)}">', "<thead><tr>" + "".join(f"<th>{e(c)}</th>" for c in self.header)
               + "</tr></thead>", "<tbody>"]
        out += ["<tr>" + "".join(f'<td class="best">{e(c)}</td>' if b else f"<td>{e(c)}</td>" for c, b in zip(row, fl))
                + "</tr>" for row, fl in zip(self.rows, self.best)]
        return out + ["</tbody>", "</table>"]


def _methods(subsets: dict) -> list[str]:
    """Methods of the ``all`` subset, then any only in ``anchor``."""
    out: list[str] = []
    for s in ("all", "anchor"):
        out += [m for m in subsets.get(s, {}).get("methods", {}) if m not in out]
    return out


def _mean_std(e: dict) -> str:
    return f"{e.get('mean', float('nan')):.2f} ± {e.get('std', float('nan')):.2f}"


def _vs_o1(e: dict) -> str:
    return f"{100 * e.get('vs_taylor_o1', float('nan')):+.1f} %"


def _median(e: dict) -> str:
    return f"{e.get('median', float('nan')):.2f}"


def results_table(results: dict, *, median: bool = False) -> ResultsTable:
    """Rows ``method | anchor mean ± std | vs O(1) | all mean ± std | vs O(1)`` of ``results.json``; with
    ``median`` each subset also gets its median MPD after the mean (the report's layout)."""
    sub = results.get("subsets", {})
    methods = {s: sub.get(s, {}).get("methods", {}) for s in SUBSETS}
    best = {}
    for s in SUBSETS:
        means = [e.get("mean") for e in methods[s].values()]
        means = [v for v in means if isinstance(v, (int, float)) and v == v]
        best[s] = min(means) if means else None
    rows, flags = [], []
    for m in _methods(sub):
        row, fl = [m], [False]
        for s in SUBSETS:
            e = methods[s].get(m, {})
            is_best = best[s] is not None and e.get("mean") == best[s]
            row += [_mean_std(e), _median(e), _vs_o1(e)] if median else [_mean_std(e), _vs_o1(e)]
            fl += [is_best, False, False] if median else [is_best, False]
        rows.append(row)
        flags.append(fl)
    return ResultsTable(HEADER_WITH_MEDIAN if median else HEADER, rows, flags)


def results_caption(results: dict) -> str:
    """What the table measures: target, split, sigma and (for the truth target) where the recall motions came from."""
    target = results.get("target", "?")
    seen = "" if target == "estimator" else f", recall motions from the {results.get('inputs', 'target')}"
    sigma = results.get("sigma")
    sigma = f"{sigma:.2f}" if isinstance(sigma, (int, float)) else "?"
    return f"MPD in px at 240x320 against the {target} on split {results.get('split', '?')!r} (sigma {sigma} px{seen})"


def results_counts(results: dict) -> str:
    sub = results.get("subsets", {})
    return f"anchor sequences: {sub.get('anchor', {}).get('n', '?')}, all sequences: {sub.get('all', {}).get('n', '?')}"


def wilcoxon_lines(results: dict) -> list[str]:
    """One Markdown bullet per paired Wilcoxon test (``p`` only)."""
    sub = results.get("subsets", {})
    return [f"- Wilcoxon {s}: {k}: p = {w['p']:.2g}"
            for s in SUBSETS for k, w in sub.get(s, {}).get("wilcoxon", {}).items()]


def format_results(results: dict) -> str:
    """Caption, the Markdown table, the sequence counts and the Wilcoxon tests: ``results.md``."""
    return "\n".join([results_caption(results), "", *results_table(results).markdown(), "", results_counts(results),
                      *wilcoxon_lines(results)])
