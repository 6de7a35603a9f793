"""The tables of an evaluation, rendered once for ``results.md``, the terminal and the HTML/Markdown report.

Here in :mod:`endomotion.viz` (it reads a dict and writes text: no evaluation code), so that the report
(:mod:`.report`) and :mod:`endomotion.evaluation` (``results.md``; ``evaluation.results_table`` re-exports these
names) both use it without an import up the layers.

Input is the ``results.json`` dict of :func:`~endomotion.evaluation.summary.summarize` (or the file read back):

* :func:`results_table`: one row per method (baselines, then learned methods), one column per subset, cells
  ``mean [95 % interval]`` of the MPD; the lowest mean of each subset is flagged.
* :func:`comparison_table`: one row per learned method and subset, its relative difference to the subset's best
  baseline and to Taylor O(1) with their intervals (negative is better).
"""

from __future__ import annotations

import html
from dataclasses import dataclass

__all__ = ["SUBSET_ORDER", "ResultsTable", "results_table", "comparison_table", "results_caption", "results_counts",
           "format_results"]


SUBSET_ORDER: tuple[str, ...] = ("anchor", "onset", "still", "all")
"""Column order of the subsets (that of :data:`endomotion.evaluation.summary.SUBSETS`; a test keeps them equal);
any other subset of a ``results.json`` follows."""


@dataclass(frozen=True)
class ResultsTable:
    """Cells of a table; ``best[i][j]``: cell ``(i, j)`` holds the lowest mean MPD of its subset."""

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


def _subsets(results: dict) -> list[str]:
    sub = results.get("subsets", {})
    return [s for s in SUBSET_ORDER if s in sub] + [s for s in sub if s not in SUBSET_ORDER]


def _methods(results: dict) -> list[str]:
    """Baselines, then learned methods, then any other method of a subset."""
    out = [*results.get("baselines", []), *results.get("models", [])]
    for s in results.get("subsets", {}).values():
        out += [m for m in s.get("methods", {}) if m not in out]
    return list(dict.fromkeys(out))


def _is_num(v) -> bool:
    return isinstance(v, (int, float)) and v == v


def _ci(ci, spec: str = ".2f", scale: float = 1.0) -> str:
    if not (isinstance(ci, (list, tuple)) and len(ci) == 2 and all(_is_num(c) for c in ci)):
        return ""
    return f" [{format(scale * ci[0], spec)}, {format(scale * ci[1], spec)}]"


def _mean_ci(e: dict) -> str:
    m = e.get("mean")
    return "–" if not _is_num(m) else f"{m:.2f}{_ci(e.get('ci95'))}"


def _rel(e: dict | None) -> str:
    if not isinstance(e, dict) or not _is_num(e.get("rel")):
        return "–"
    return f"{100 * e['rel']:+.1f} %{_ci(e.get('ci95'), '+.1f', 100.0)}"


def results_table(results: dict) -> ResultsTable:
    """Rows ``method | anchor | onset | still | all`` of ``results.json``, cells ``mean [ci95]`` (px)."""
    sub = results.get("subsets", {})
    subsets = _subsets(results)
    best = {}
    for s in subsets:
        means = [e.get("mean") for e in sub[s].get("methods", {}).values() if _is_num(e.get("mean"))]
        best[s] = min(means) if means else None
    header = ("method", *(f"{s} (n={sub[s].get('n', '?')})" for s in subsets))
    rows, flags = [], []
    models = set(results.get("models", []))
    for m in _methods(results):
        row, fl = [f"{m} (learned)" if m in models else m], [False]
        for s in subsets:
            e = sub[s].get("methods", {}).get(m, {})
            row.append(_mean_ci(e))
            fl.append(best[s] is not None and e.get("mean") == best[s])
        rows.append(row)
        flags.append(fl)
    return ResultsTable(header, rows, flags)


def comparison_table(results: dict) -> ResultsTable:
    """Rows ``learned method | subset | best baseline | vs best baseline [ci95] | vs taylor_o1 [ci95]``."""
    sub = results.get("subsets", {})
    rows = []
    for m in results.get("models", []):
        for s in _subsets(results):
            e = sub[s].get("methods", {}).get(m)
            if e is None:
                continue
            vb = e.get("vs_best_baseline") or {}
            rows.append([m, s, str(vb.get("baseline") or "–"), _rel(vb), _rel(e.get("vs_taylor_o1"))])
    header = ("method", "subset", "best baseline", "vs best baseline [95 % CI]", "vs taylor_o1 [95 % CI]")
    return ResultsTable(header, rows, [[False] * len(header) for _ in rows])


def results_caption(results: dict) -> str:
    """What the tables measure: target, inputs, split, σ and its source, how the intervals were made, and, when
    the Kalman baseline kept its default noise ratio (no training sequences), that it was not fitted."""
    target = results.get("target", "?")
    inputs = results.get("inputs", "estimator")
    seen = ("recall motions from the estimator (as deployed)" if inputs == "estimator"
            else f"recall motions from the {target} (PERFECT PERCEPTION, not what a deployed system sees)")
    sigma = results.get("sigma")
    sigma = f"{sigma:.2f}" if _is_num(sigma) else "?"
    iv = results.get("intervals", {})
    how = (f"; 95 % intervals: {iv.get('method', '?')}, blocks of {iv.get('block_sequences', '?')} sequences, "
           f"{iv.get('replicates', '?')} replicates (none below {iv.get('min_sequences', '?')} sequences)"
           if iv else "")
    kalman = results.get("kalman") or {}
    kf = (f"; Kalman baseline {kalman.get('fitted_on', 'not fitted: its default noise ratio')}"
          if isinstance(kalman, dict) and kalman.get("default") else "")
    ar = results.get("ar") or {}
    if isinstance(ar, dict) and ar.get("default"):
        kf += f"; AR baseline {ar.get('fitted_on', 'not fitted: no motion')}"
    return (f"MPD in px at 240x320 against the {target} on split {results.get('split', '?')!r}, {seen}; "
            f"sigma {sigma} px ({results.get('sigma_source', '?')}){how}{kf}")


def results_counts(results: dict) -> str:
    sub = results.get("subsets", {})
    return ", ".join(f"{s} sequences: {sub[s].get('n', '?')}" for s in _subsets(results))


def format_results(results: dict) -> str:
    """Caption, the MPD table, the comparison of learned methods with the baselines, and the counts: ``results.md``."""
    parts = [results_caption(results), "", *results_table(results).markdown()]
    if results.get("models"):
        parts += ["", *comparison_table(results).markdown()]
    return "\n".join([*parts, "", results_counts(results)])
