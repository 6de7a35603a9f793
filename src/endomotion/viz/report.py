"""A run directory's report: one self-contained HTML page (images inlined as data URIs, inline CSS, no
external resources) and a Markdown twin."""

from __future__ import annotations

import base64
import datetime as _dt
import html
import json
import subprocess
from pathlib import Path

from ..errors import EndomotionError
from ..io.atomic import atomic_write_text
from ..io.manifest import listed_files
from ..utils.machine import machine_line
from .tables import comparison_table, format_results, results_caption, results_counts, results_table

__all__ = ["write_report", "library_commit", "find_figures"]

_CSS = """
body { font-family: system-ui, -apple-system, "Segoe UI", Helvetica, Arial, sans-serif; margin: 2em auto;
       max-width: 1100px; padding: 0 1em; color: #222; line-height: 1.4; }
h1 { font-size: 1.6em; margin-bottom: 0.2em; }
h2 { font-size: 1.2em; margin-top: 1.6em; border-bottom: 1px solid #ddd; }
table { border-collapse: collapse; margin: 0.6em 0; font-size: 0.92em; }
th, td { border: 1px solid #ccc; padding: 0.3em 0.7em; text-align: right; }
th { background: #f2f2f2; } td:first-child, th:first-child { text-align: left; }
td.best { font-weight: bold; background: #eef6ee; }
.meta { color: #555; font-size: 0.9em; }
pre { background: #f7f7f7; border: 1px solid #ddd; padding: 0.8em; overflow-x: auto; font-size: 0.85em; }
figure { display: inline-block; margin: 0.6em 1em 0.6em 0; vertical-align: top; }
img.figure-img { max-width: 100%; border: 1px solid #ddd; }
figcaption { font-size: 0.85em; color: #555; text-align: center; }
"""

# Lets a headless browser test check that every figure decoded: on load, the body gets
# data-images-loaded / data-images-total.
_SCRIPT = """
window.addEventListener('load', function () {
  var imgs = document.querySelectorAll('img.figure-img');
  var ok = 0;
  for (var i = 0; i < imgs.length; i++) { if (imgs[i].complete && imgs[i].naturalWidth > 0) { ok++; } }
  document.body.dataset.imagesLoaded = String(ok);
  document.body.dataset.imagesTotal = String(imgs.length);
});
"""


def library_commit() -> str:
    """``git rev-parse HEAD`` in the package's source directory, or ``"unknown"``."""
    src = Path(__file__).resolve().parents[1]
    try:
        r = subprocess.run(["git", "rev-parse", "HEAD"], cwd=src, capture_output=True, text=True, timeout=10)
    except (OSError, subprocess.SubprocessError):
        return "unknown"
    sha = r.stdout.strip()
    return sha if r.returncode == 0 and sha else "unknown"


def find_figures(run_dir: Path) -> list[Path]:
    """The PNGs this run wrote (its ``outputs.json``) in ``run_dir`` and ``run_dir/figures/``: top level first,
    sorted by name within each folder. Files of earlier runs, never listed, are never shown.

    Raises:
        EndomotionError: ``run_dir`` has no manifest.
    """
    return _figures(run_dir, _listed(run_dir))


def _figures(run_dir: Path, files: list[Path]) -> list[Path]:
    pngs = [p for p in files if p.suffix == ".png" and p.parent in (run_dir, run_dir / "figures")]
    return sorted(pngs, key=lambda p: (p.parent != run_dir, p.name))


def _listed(run_dir: Path) -> list[Path]:
    files = listed_files(run_dir)
    if files is None:
        raise EndomotionError(f"no outputs.json in {run_dir}: not written by this version's `endomotion evaluate`; "
                              f"evaluate again into a new --out")
    return files


def _read_results(run_dir: Path) -> dict:
    p = run_dir / "results.json"
    if not p.is_file():
        raise EndomotionError(f"no results.json in {run_dir}: run `endomotion evaluate ... --out {run_dir}` first")
    try:
        results = json.loads(p.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        raise EndomotionError(f"{p}: not readable JSON ({str(e).splitlines()[0]})") from None
    if not isinstance(results, dict) or not isinstance(results.get("subsets"), dict):
        raise EndomotionError(f"{p}: not a results.json of `endomotion evaluate` (no 'subsets')")
    return results


def _html_results(results: dict, table_id: str) -> list[str]:
    """Caption, results table (:mod:`.tables`) and sequence counts as HTML lines."""
    e = html.escape
    out = [f"<p>{e(results_caption(results))}</p>", *results_table(results).html(table_id)]
    if results.get("models"):
        out += ["<p>Learned methods against the baselines (relative MPD difference, negative is better):</p>",
                *comparison_table(results).html(f"{table_id}-comparison")]
    return [*out, f'<p class="meta">{e(results_counts(results))}</p>']


def _md_results(results: dict) -> list[str]:
    """The same as Markdown lines: the text of ``results.md``."""
    return format_results(results).split("\n")


def write_report(run_dir: Path, *, title: str = "endomotion report") -> tuple[Path, Path]:
    """Write ``run_dir/report.html`` (self-contained) and ``run_dir/report.md``.

    Content: the results tables of ``results.json`` (and of the further evaluations in sub-folders this run wrote),
    every PNG this run wrote in ``run_dir`` and ``run_dir/figures/`` (listed in its ``outputs.json``) as a
    figure captioned with its file name, ``config.yaml`` (if this run wrote one), the machine/versions line and
    the data and commit ids (the DB of ``results.json``, the library's git commit or ``unknown``).

    Returns:
        ``(html_path, md_path)``.

    Raises:
        EndomotionError: ``run_dir`` has no (readable) ``results.json`` or no ``outputs.json``.
    """
    run_dir = Path(run_dir)
    results = _read_results(run_dir)
    listed = _listed(run_dir)  # what this run wrote: the only files shown
    figures = _figures(run_dir, listed)
    config_path = run_dir / "config.yaml"
    config = (config_path.read_text(encoding="utf-8", errors="replace") if config_path in listed
              else None)
    versions = machine_line()
    commit = library_commit()
    db = str(results.get("db", "unknown"))
    db_name = Path(db).name or db
    created = _dt.datetime.now().astimezone().strftime("%Y-%m-%d %H:%M %Z")
    more = [(p.parent.name, _read_results(p.parent)) for p in listed
            if p.name == "results.json" and p.parent.parent == run_dir]
    ids = [("database", f"{db_name} ({db})" if db_name != db else db), ("library commit", commit),
           ("library version", str(results.get("library_version", "unknown"))), ("run directory", str(run_dir))]

    e = html.escape
    h: list[str] = ["<!DOCTYPE html>", '<html lang="en">', "<head>", '<meta charset="utf-8">',
                    '<meta name="viewport" content="width=device-width, initial-scale=1">',
                    f"<title>{e(title)}</title>", f"<style>{_CSS}</style>", f"<script>{_SCRIPT}</script>",
                    "</head>", "<body>", f"<h1>{e(title)}</h1>",
                    f'<p class="meta">{e(run_dir.name)} · {e(created)}</p>',
                    "<h2>Results</h2>", *_html_results(results, "results-table")]
    for name, res in more:  # further evaluations of the same run (e.g. against the estimator)
        h += [f"<h3>{e(res.get('title') or name)}</h3>", *_html_results(res, f"results-table-{name}")]
    h.append("<h2>Figures</h2>")
    if not figures:
        h.append("<p>No figures (PNG files) in the run directory.</p>")
    for p in figures:
        name = p.relative_to(run_dir).as_posix()
        data = base64.b64encode(p.read_bytes()).decode("ascii")
        h.append(f'<figure><img class="figure-img" src="data:image/png;base64,{data}" alt="{e(name)}">'
                 f"<figcaption>{e(name)}</figcaption></figure>")
    h.append("<h2>Configuration</h2>")
    h.append(f'<pre id="config">{e(config)}</pre>' if config is not None
             else "<p>No config.yaml in the run directory.</p>")
    h += ["<h2>Versions and ids</h2>", '<table id="ids-table">', "<tbody>"]
    h += [f"<tr><th>{e(k)}</th><td>{e(v)}</td></tr>" for k, v in [*ids, ("machine and versions", versions)]]
    h += ["</tbody>", "</table>", "</body>", "</html>", ""]

    md: list[str] = [f"# {title}", "", f"{run_dir.name} · {created}", "", "## Results", "", *_md_results(results)]
    for name, res in more:
        md += ["", f"### {res.get('title') or name}", "", *_md_results(res)]
    md += ["", "## Figures", ""]
    md += [f"![{p.relative_to(run_dir).as_posix()}]({p.relative_to(run_dir).as_posix()})" for p in figures] or \
          ["No figures (PNG files) in the run directory."]
    md += ["", "## Configuration", ""]
    md += ["```yaml", config.rstrip("\n"), "```"] if config is not None else ["No config.yaml in the run directory."]
    md += (["", "## Versions and ids", ""] + [f"- {k}: {v}" for k, v in ids]
           + [f"- machine and versions: {versions}", ""])

    html_path, md_path = run_dir / "report.html", run_dir / "report.md"
    atomic_write_text(html_path, "\n".join(h))
    atomic_write_text(md_path, "\n".join(md))
    return html_path, md_path
