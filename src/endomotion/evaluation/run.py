"""One evaluation run, as ``endomotion evaluate`` and the demo do it: evaluate -> AutoLaparo labels (when the DB
has them) -> figures -> report, all written into one folder.

Layout of ``out``::

    results.json, results.md, per_sequence.parquet    :func:`~endomotion.evaluation.evaluate.write_outputs`
    vs_estimator/results.*                             with ``also_vs_estimator`` and the truth target
    autolaparo.json, autolaparo_displacement.png       when ``DB/labels.parquet`` exists
    config.yaml                                        what the evaluation was asked to do
    figures/*.png, figures/blend.mp4                   :func:`~endomotion.evaluation.evaluate.write_figures`
    report.html, report.md                             :func:`~endomotion.viz.report.write_report`
    outputs.json                                       every file above this run wrote (:mod:`endomotion.io.manifest`)
"""

from __future__ import annotations

import dataclasses
import shutil
from dataclasses import dataclass, field
from pathlib import Path

from ..io.manifest import OutputManifest
from ..io.motion_table import MotionTable, read_motion_table
from .evaluate import EvaluateConfig, EvaluationResult, evaluate, format_results, write_figures, write_outputs
from .summary import table_name

__all__ = ["EvaluationRun", "run_evaluation", "format_run"]


@dataclass
class EvaluationRun:
    """What :func:`run_evaluation` measured and wrote."""

    out: Path
    evaluation: EvaluationResult
    paths: dict[str, Path]                          # json, md, parquet of the main evaluation
    further: dict[str, EvaluationResult] = field(default_factory=dict)  # sub-folder -> evaluation (vs_estimator)
    autolaparo: dict | None = None                  # evaluate_autolaparo's result, when the DB has labels
    figures: list[Path] = field(default_factory=list)
    report: Path | None = None                      # report.html


def run_evaluation(db_root: str | Path, checkpoints: list[str | Path], *, motion: str | Path | MotionTable,
                   out: str | Path, config: EvaluateConfig | None = None, also_vs_estimator: bool = False,
                   tables: dict[str, str | Path | MotionTable] | None = None,
                   training_logs: list[Path] | None = None, extra_figures: list[Path] | None = None,
                   report: bool = True, report_title: str = "endomotion report",
                   further: dict[str, EvaluationResult] | None = None, overwrite: bool = False) -> EvaluationRun:
    """Evaluate ``checkpoints`` against the baselines and write everything into ``out`` (layout: module doc).

    ``out`` must be empty or absent, unless ``overwrite``: then the files an earlier evaluation listed in its
    ``manifest.json`` are removed first (and nothing else). Every file written is listed in ``out/outputs.json``;
    the report shows only those.

    Args:
        motion: the offline motion table (read once; the AutoLaparo scoring reuses it).
        config: what to score (split, target, inputs, sigma, device, checkpoint names).
        also_vs_estimator: with ``config.target == "truth"``, also score against the estimator's table (the
            paper's protocol) into ``out/vs_estimator``.
        tables: further methods as motion tables (see :func:`~endomotion.evaluation.evaluate.evaluate`).
        training_logs: Lightning ``metrics.csv`` files -> ``figures/training_curves.png``.
        extra_figures: PNGs copied into ``figures/`` (shown in the report).
        report: write ``report.html``/``report.md`` titled ``report_title``.
        further: evaluations made elsewhere (another DB: the demo's real-footage check) written into
            ``out/NAME`` and shown in the report under their ``results["title"]`` (or ``NAME``).
        overwrite: replace an earlier evaluation in ``out``.

    Raises:
        UsageError: ``out`` holds files and ``overwrite`` is not set; the errors of
        :func:`~endomotion.evaluation.evaluate.evaluate` and
        :func:`~endomotion.evaluation.autolaparo.evaluate_autolaparo`.
    """
    cfg = config or EvaluateConfig()
    db_root, out = Path(db_root), Path(out)
    manifest = OutputManifest.start(out, kind="endomotion evaluate", overwrite=overwrite)
    name = table_name(motion)
    table = motion if isinstance(motion, MotionTable) else read_motion_table(motion)
    ev = evaluate(db_root, checkpoints, motion=table, motion_name=name, config=cfg, tables=tables)
    run = EvaluationRun(out=out, evaluation=ev, paths=write_outputs(out, ev))
    manifest.add(*run.paths.values())
    manifest.add(_write_config(out / "config.yaml", cfg, checkpoints, name, tables))
    if also_vs_estimator and cfg.target == "truth":
        paper = evaluate(db_root, checkpoints, motion=table, motion_name=name, tables=tables,
                         config=dataclasses.replace(cfg, target="estimator"), reuse=ev)
        manifest.add(*write_outputs(out / "vs_estimator", paper).values())
        run.further["vs_estimator"] = paper
    for key, other in (further or {}).items():
        manifest.add(*write_outputs(out / key, other).values())
        run.further[key] = other
    if (db_root / "labels.parquet").is_file():
        run.autolaparo = _autolaparo(db_root, checkpoints, table, cfg, out, sigma=cfg.sigma)
        manifest.add(out / "autolaparo.json", out / "autolaparo_displacement.png")
    run.figures = write_figures(out, ev, db_root)
    if training_logs:
        from ..viz.plots import plot_training_curves

        run.figures.append(plot_training_curves(training_logs, out / "figures" / "training_curves.png"))
    for p in extra_figures or []:
        if Path(p).is_file():
            run.figures.append(Path(shutil.copyfile(p, out / "figures" / Path(p).name)))
    manifest.add(*run.figures)
    if report:
        from ..viz.report import write_report

        run.report, md = write_report(out, title=report_title)
        manifest.add(run.report, md)
    manifest.finish()
    return run


def _write_config(path: Path, cfg: EvaluateConfig, checkpoints, motion_name: str, tables) -> Path:
    """``config.yaml``: what this evaluation was asked to do (shown in the report)."""
    import yaml

    from ..io.atomic import atomic_write_text

    data = {"evaluate": dataclasses.asdict(cfg), "checkpoints": [str(c) for c in checkpoints],
            "motion": motion_name, "tables": {k: table_name(v) for k, v in (tables or {}).items()}}
    atomic_write_text(path, yaml.safe_dump(data, sort_keys=False))
    return path


def _autolaparo(db_root: Path, checkpoints, table: MotionTable, cfg: EvaluateConfig, out: Path,
                sigma: float | None = None) -> dict:
    from ..io.atomic import atomic_write_json
    from .autolaparo import evaluate_autolaparo, plot_displacements

    al = evaluate_autolaparo(db_root, checkpoints, motion=table, device=cfg.device, names=cfg.checkpoint_names or None,
                             sigma=sigma)
    atomic_write_json(out / "autolaparo.json", {k: v for k, v in al.items() if k != "clips"})
    plot_displacements(al, out / "autolaparo_displacement.png")
    return al


def format_run(run: EvaluationRun) -> str:
    """The tables of a run for the terminal: further evaluations first, then the main one, then AutoLaparo."""
    from .autolaparo import format_autolaparo

    parts = [(f"{e.results['title']}\n\n" if e.results.get("title") else "") + format_results(e.results) + "\n"
             for e in run.further.values()]
    parts.append(format_results(run.evaluation.results))
    if run.autolaparo is not None:
        parts.append("\n" + format_autolaparo(run.autolaparo))
    return "\n".join(parts)
