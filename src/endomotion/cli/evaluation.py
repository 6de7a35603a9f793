"""Evaluation commands: ``evaluate``, ``report``, ``stats``."""

from __future__ import annotations

from pathlib import Path

from ..errors import UsageError
from ._common import (
    EVALUATION_INPUTS,
    EVALUATION_TARGETS,
    FORMATTER,
    SPLITS,
    _add_choice,
    _device,
    _positive_float,
    _positive_int,
    _quiet_lightning,
)


def add_evaluate(sub) -> None:
    s = sub.add_parser("evaluate", help="predictors vs the baselines (zero, Taylor O(0)-O(2), Kalman) on a split, "
                                        "with block-bootstrap intervals: the paper's Table 2",
                       formatter_class=FORMATTER)
    s.add_argument("db", type=Path)
    s.add_argument("--checkpoint", nargs="*", default=[], help="predictor.pt or Lightning .ckpt files of `train`")
    s.add_argument("--names", nargs="*", help="names of the checkpoints in the table")
    s.add_argument("--motion", type=Path, help="offline motion table (default: DB/motion_*_step5.parquet)")
    _add_choice(s, "--split", default="test", choices=SPLITS)
    _add_choice(s, "--target", default="estimator", choices=EVALUATION_TARGETS,
                   help="compare with the estimator's motion table or the synthetic ground truth")
    _add_choice(s, "--inputs", default="estimator", choices=EVALUATION_INPUTS,
                   help="with --target truth: the recall motions the baselines and history predictors extrapolate "
                        "come, as deployed, from the estimator's table (--motion), or from the truth (target: "
                        "perfect perception)")
    s.add_argument("--sigma", type=_positive_float,
                   help="static threshold of the subsets (default: from the target table's train split)")
    s.add_argument("--predictions", nargs="+", metavar="NAME=FILE",
                   help="further methods as motion tables (the motion from each sequence's last recall frame)")
    s.add_argument("--bootstrap", type=_positive_int, default=2000, help="block-bootstrap replicates")
    s.add_argument("--seed", type=int, default=0, help="seed of the bootstrap")
    s.add_argument("--device")
    s.add_argument("--out", type=Path, default=Path("runs/evaluate"))
    s.add_argument("--overwrite", action="store_true",
                   help="replace an earlier evaluation in --out (removes only the files it listed)")
    s.add_argument("--no-report", action="store_true", help="skip the HTML report")
    s.set_defaults(func=cmd_evaluate)


def cmd_evaluate(args) -> int:
    _quiet_lightning()
    from ..evaluation.evaluate import EvaluateConfig
    from ..evaluation.run import format_run, run_evaluation

    run = run_evaluation(args.db, args.checkpoint, motion=args.motion or _default_motion(args.db), out=args.out,
                         config=EvaluateConfig(split=args.split, target=args.target, inputs=args.inputs,
                                               sigma=args.sigma, bootstrap=args.bootstrap, seed=args.seed,
                                               device=_device(args), checkpoint_names=args.names or []),
                         tables=_named_files(args.predictions or [], "--predictions"),
                         report=not args.no_report, overwrite=args.overwrite)
    print(format_run(run))
    if run.report is not None:
        print(f"\nreport: {run.report}")
    print(f"results: {run.paths['json']}  per sequence: {run.paths['parquet']}")
    return 0


def _named_files(items: list[str], option: str) -> dict[str, Path]:
    """``NAME=FILE`` items -> ``{NAME: FILE}``; a one-line UsageError for a malformed item or a missing file."""
    out: dict[str, Path] = {}
    for item in items:
        name, sep, path = item.partition("=")
        if not sep or not name or not path:
            raise UsageError(f"{option} takes NAME=FILE, got {item!r}")
        if not Path(path).is_file():
            raise UsageError(f"{option} {name}: no file {path}")
        out[name] = Path(path)
    return out


def _default_motion(db: Path) -> Path:
    from ..io.motion_table import find_motion_tables

    found = find_motion_tables(db, step=5)
    if not found:
        raise UsageError(f"{db}: no motion table found (run `endomotion estimate {db}` or give --motion)")
    return found[0]


def add_report(sub) -> None:
    s = sub.add_parser("report", help="write the self-contained HTML report (and Markdown) of an evaluation folder",
                       formatter_class=FORMATTER)
    s.add_argument("run_dir", type=Path, help="folder with results.json (the --out of evaluate)")
    s.set_defaults(func=cmd_report)


def cmd_report(args) -> int:
    from ..viz.report import write_report

    html, md = write_report(args.run_dir)
    print(f"report: {html}\nsummary: {md}")
    return 0


def add_stats(sub) -> None:
    s = sub.add_parser("stats", help="motion statistics of a motion table: sigma, class distribution, bar chart "
                                     "(and the err_px distribution where the table has one); --shape: the motion's "
                                     "shape side by side for several tables",
                       formatter_class=FORMATTER)
    s.add_argument("motion", type=Path, nargs="?", help="motion table (Parquet)")
    s.add_argument("--shape", type=Path, nargs="+", metavar="TABLE",
                   help="motion tables of any source (synthetic truth.parquet, an estimated real video's table): "
                        "sigma, static/anchor/still shares, step-to-step correlation, autocorrelation up to 2 s, "
                        "zero/O(0)/O(1)/O(2) on anchors and their ratios, moves (docs/real-motion.md); sigma from "
                        "the DB's training split when the table lies in a DB that has one, else from all its videos")
    s.add_argument("--names", nargs="+", help="with --shape: the tables' names in the table and the plot")
    s.add_argument("--fps", type=_positive_float, default=25.0,
                   help="with --shape: source frame rate (lags and durations in seconds)")
    s.add_argument("--sigma", type=_positive_float, help="static threshold (default: std of the mean corner norm)")
    s.add_argument("--plot", type=Path,
                   help="bar chart PNG (a table with err_px also gets its histogram beside it, NAME_err_px.png); "
                        "with --shape: one PNG overlaying the tables")
    s.add_argument("--json", type=Path, help="write the distribution (with --shape: every table's shape) as JSON")
    s.set_defaults(func=cmd_stats)


def _train_videos_of(table_path: Path) -> list[str] | None:
    """The training split of the DB a motion table lies in, or ``None`` (not in a DB, or no training videos)."""
    from ..io.store import MANIFEST, FrameStore

    if not (table_path.parent / MANIFEST).is_file():
        return None
    train = [e.id for e in FrameStore(table_path.parent).videos("train")]
    return train or None


def cmd_shape(args) -> int:
    from ..evaluation.shape import format_shape, motion_shape, plot_shape
    from ..io.motion_table import read_motion_table

    if args.motion is not None:
        raise UsageError("stats: give the tables after --shape, not before it")
    names = args.names or [f"{p.parent.name}/{p.stem}" for p in args.shape]
    if len(names) != len(args.shape) or len(set(names)) != len(names):
        raise UsageError(f"stats --names: {len(args.shape)} distinct names needed, got {args.names}")
    tables = {n: read_motion_table(p) for n, p in zip(names, args.shape)}
    train = {n: t for n, p in zip(names, args.shape) if (t := _train_videos_of(p)) is not None}
    shapes = motion_shape(tables, sigma=args.sigma, train_videos=train, fps=args.fps)
    print(format_shape(shapes))
    if args.plot:
        plot_shape(shapes, args.plot)
        print(f"plot: {args.plot}")
    if args.json:
        from ..io.atomic import atomic_write_json
        atomic_write_json(args.json, {n: s.to_dict() for n, s in shapes.items()})
    return 0


def cmd_stats(args) -> int:
    if args.shape:
        return cmd_shape(args)
    if args.motion is None:
        raise UsageError("stats: a motion table is needed (or --shape TABLE ...)")
    if args.names:
        raise UsageError("stats: --names goes with --shape")
    from ..evaluation.stats import format_distribution, motion_distribution, write_stats_plots
    from ..io.motion_table import read_motion_table

    stats = motion_distribution(read_motion_table(args.motion), sigma=args.sigma)
    print(format_distribution(stats))
    if args.plot:
        for p in write_stats_plots(stats, args.plot, title=Path(args.motion).name):
            print(f"plot: {p}")
    if args.json:
        from ..io.atomic import atomic_write_json
        atomic_write_json(args.json, stats.to_dict())
    return 0
