"""Command-line interface: parses arguments, calls the library, turns known errors into one-line messages.

Exit codes: 0 success, 1 failed work, 2 usage error, 130 interrupted. ``--debug`` shows tracebacks.
"""

from __future__ import annotations

import argparse
import functools
import importlib
import json
import sys
from collections.abc import Sequence
from pathlib import Path

from . import __version__
from .errors import EndomotionError, UsageError
from .utils.machine import usable_cores


def _size(text: str) -> tuple[int, int]:
    """``WIDTHxHEIGHT`` (as video people write it) -> ``(H, W)``."""
    try:
        w, h = (int(x) for x in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected WIDTHxHEIGHT like 1280x720, got {text!r}") from None
    if w < 16 or h < 16 or w % 2 or h % 2:
        raise argparse.ArgumentTypeError(f"size must be even and at least 16x16, got {text!r}")
    return h, w


class _Choices(Sequence):
    """A choice list imported from the library module that defines it, when argparse first looks at it: building
    the parser imports nothing (``estimation.deep`` pulls in torch, seconds on a small machine), and only the
    ``--help`` or the parsing of a command that offers the choice pays for the import."""

    def __init__(self, module: str, name: str):
        self.module, self.name = module, name

    @functools.cached_property
    def values(self) -> tuple:
        return tuple(getattr(importlib.import_module(self.module, __package__), self.name))  # a dict: its keys

    def __getitem__(self, i):
        return self.values[i]

    def __len__(self) -> int:
        return len(self.values)

    def __repr__(self) -> str:  # as --help shows a default
        return repr(list(self.values))


def _add_choice(parser, *flags: str, choices: _Choices, **kw) -> argparse.Action:
    """``parser.add_argument(*flags, choices=choices, **kw)``, with the choices set after the action is made
    (``add_argument`` formats the metavar to check it, which would import the choices' module)."""
    action = parser.add_argument(*flags, **kw)
    action.choices = choices
    return action


AMP_CHOICES = _Choices(".estimation.deep", "AMP_CHOICES")
ESTIMATORS = _Choices(".estimation.registry", "ESTIMATORS")
SPLITS = _Choices(".data.splits", "SPLITS")
DATASETS = _Choices(".data.datasets", "DATASETS")
CROP_MODES = _Choices(".data.prepare", "CROP_MODES")
TRUNCATED_MODES = _Choices(".data.prepare", "TRUNCATED_MODES")
CAMERA_MODES = _Choices(".data.synth", "CAMERA_MODES")
EVALUATION_TARGETS = _Choices(".evaluation.evaluate", "TARGETS")
EVALUATION_INPUTS = _Choices(".evaluation.evaluate", "INPUTS")
EXPORT_FORMATS = _Choices(".deploy.export", "EXPORT_FORMATS")


def _add_deep_options(s, many: bool = False) -> None:
    """``--amp``/``--refine`` of the deep estimator (``many``: several values, one benchmark row each)."""
    n = {"nargs": "+"} if many else {}
    _add_choice(s, "--amp", choices=AMP_CHOICES, **n,
                   help="deep: autocast dtype (auto: bf16 on CUDA with bf16 and on CPUs with native bf16; "
                        "default: the checkpoint's recommendation)")
    s.add_argument("--refine", type=_nonnegative_int, **n,
                   help="deep: residual refinement passes after the first (default: the checkpoint's recommendation)")


def _checked(cast, ok, what: str):
    """An argparse ``type``: ``cast(text)``, rejected with "expected WHAT" unless ``ok(value)``."""
    def parse(text: str):
        try:
            v = cast(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected {what}, got {text!r}") from None
        if not ok(v):
            raise argparse.ArgumentTypeError(f"expected {what}, got {text!r}")
        return v
    return parse


_positive_int = _checked(int, lambda v: v > 0, "a positive integer")
_nonnegative_int = _checked(int, lambda v: v >= 0, "an integer >= 0")
_positive_float = _checked(float, lambda v: v > 0, "a positive number")


# -- commands -----------------------------------------------------------------------------------------

def _synth_config(args):
    """The :class:`SynthConfig` of ``synth``'s options, ``--policy-set`` and ``--tools-set`` (``KEY=VALUE`` items,
    values parsed as YAML, as ``train --set``) setting fields of its ``policy`` and ``tool_motion``."""
    from .config import load_config, parse_overrides
    from .data.synth import SynthConfig
    from .errors import ConfigError

    fields = {"size": list(args.size), "fps": args.fps, "seconds": args.seconds, "step": args.step,
              "camera": args.camera, "overlay": not args.no_overlay, "texture": [str(p) for p in args.texture or []],
              "flap": args.flap, "flap_px": args.flap_px}
    for flag, group, items in (("--policy-set", "policy", args.policy_set),
                               ("--tools-set", "tool_motion", args.tools_set)):
        if items:
            try:
                fields[group] = parse_overrides(items)
            except ConfigError as e:
                raise ConfigError(f"{flag} {e}") from None
    return load_config(SynthConfig, None, fields, where="synth")


def cmd_synth(args) -> int:
    from .data.synth import synthesize
    from .utils.progress import RichProgress

    cfg = _synth_config(args)
    with RichProgress() as progress:
        vids = synthesize(args.out, videos=args.videos, seconds=args.seconds, seed=args.seed, config=cfg,
                          prefix=args.prefix, progress=progress)
    print(f"wrote {len(vids)} synthetic video(s) to {args.out}")
    return 0


def cmd_fov(args) -> int:
    from .fov.detect import detect_video

    res = detect_video(args.video, frames=None if args.per_frame else args.samples)
    if args.per_frame:
        for i, c in zip(res.frame_indices, res.per_frame):
            print(json.dumps({"frame": i, **(c.to_dict() if c else {"circle": None})}))
    else:
        print(json.dumps(res.circle.to_dict() if res.circle else {"circle": None}))
    return 0


def cmd_prepare(args) -> int:
    from .data.prepare import PrepareConfig, prepare
    from .utils.progress import RichProgress

    cfg = PrepareConfig(dataset=args.dataset, crop=args.crop, quality=args.quality, split_seed=args.seed,
                        split_file=args.split_file, labels=args.labels, truncated=args.truncated)
    with RichProgress() as progress:
        rep = prepare(args.inputs, args.out, cfg, progress=progress, workers=args.workers, shard=args.shard)
    _print_prepare(rep)
    return 1 if rep.failed and not (rep.prepared or rep.skipped) else 0


def _print_prepare(rep) -> None:
    shard = f"shard {rep.shard[0]}/{rep.shard[1]}: " if rep.shard else ""
    if not rep.complete:
        print(f"database {rep.db}: incomplete, {rep.videos} videos ({rep.frames} frames) prepared, "
              f"{len(rep.pending)} pending ({shard}{len(rep.prepared)} prepared, {len(rep.skipped)} already there, "
              f"{len(rep.failed)} failed); splits are assigned when the last shard finishes")
        for vid, why in rep.failed.items():
            print(f"failed: {vid}: {why}", file=sys.stderr)
        return
    counts = {s: sum(1 for v in rep.splits.values() if v == s) for s in SPLITS}
    print(f"database {rep.db}: {len(rep.splits)} videos, {rep.frames} frames "
          f"({shard}{len(rep.prepared)} prepared, {len(rep.skipped)} already there, {len(rep.failed)} failed)")
    print("splits: " + ", ".join(f"{s} {counts[s]} videos ({100 * rep.fractions.get(s, 0):.1f} %)" for s in counts)
          + "  [val as a share of non-test frames]")
    for vid, why in rep.failed.items():
        print(f"failed: {vid}: {why}", file=sys.stderr)
    for w in rep.warnings:
        print(f"warning: {w}", file=sys.stderr)


def cmd_info(args) -> int:
    from .io.summary import describe_database

    summary = describe_database(args.db)
    print(json.dumps(summary.manifest, indent=2) if args.json else summary.format())
    return 0


def cmd_estimate(args) -> int:
    _quiet_lightning()
    from .estimation.offline import EstimateConfig, estimate_db
    from .estimation.registry import make_estimator
    from .io.motion_table import motion_table_path

    device = _device(args)
    est = make_estimator(args.estimator, weights=args.weights, device=device, **_deep_options(args))
    out = args.out or motion_table_path(args.db, args.estimator, args.step)
    devices = args.devices
    if device.startswith("cuda:"):  # one chosen card
        devices = [int(device.split(":", 1)[1])]
    cfg = EstimateConfig(step=args.step, batch_size=args.batch_size, num_workers=args.workers, devices=devices,
                         num_nodes=args.num_nodes, strategy=args.strategy, split=args.split,
                         accelerator="gpu" if device.startswith("cuda") else "cpu")
    table = estimate_db(args.db, est, out, cfg)
    if table is not None:
        from .evaluation.stats import err_px_summary

        valid = int(table.valid.sum())
        err = err_px_summary(table)
        print(f"wrote {out}: {len(table)} pairs of {len(table.videos())} videos, {valid} valid "
              f"({100 * valid / max(1, len(table)):.1f} %), estimator {est.name}"
              f"{'' if err is None else ', ' + err.brief()}")
    return 0


def _deep_options(args) -> dict:
    """``--amp``/``--refine`` for the deep estimator (absent: the checkpoint's recommended settings)."""
    from .estimation.registry import DEEP_ESTIMATORS

    if getattr(args, "estimator", "deep") not in DEEP_ESTIMATORS:
        if args.amp is not None or args.refine is not None:
            raise UsageError("--amp and --refine apply to the guided and deep estimators only")
        return {}
    return _given(amp=args.amp, refine=args.refine)


def _given(**options) -> dict:
    """The options that were given (not None)."""
    return {k: v for k, v in options.items() if v is not None}


def _device(args) -> str:
    """``--device``, else ``cuda`` when available, else ``cpu``."""
    return args.device or ("cuda" if _cuda() else "cpu")


def _cuda() -> bool:
    import torch

    return torch.cuda.is_available()


def _options(args, cls):
    """``cls`` from its defaults, the preset (if any), the ``--set`` overrides, then ``--out``."""
    from .config import load_config, parse_overrides

    overrides = parse_overrides(args.set or [])
    if args.out:
        overrides["out_dir"] = str(args.out)
    return load_config(cls, args.preset, overrides)


def _command_line() -> str:
    return " ".join(["endomotion", *sys.argv[1:]])


def cmd_train_estimator(args) -> int:
    _quiet_lightning()
    from .estimation.train import EstimatorTrainConfig, train_estimator

    cfg = _options(args, EstimatorTrainConfig)
    if args.textures:
        import dataclasses

        cfg = dataclasses.replace(cfg, textures=[str(p) for p in args.textures])
    if args.db is None and args.segments:
        raise UsageError("--segments needs the frame store (DB) it indexes")
    if args.db is None and not cfg.textures:
        raise UsageError("train-estimator needs a frame store (DB) or --textures (folders, images, .npy, videos)")
    path = train_estimator(args.db, args.segments, cfg, command=_command_line(), restart=args.restart)
    print(f"estimator: {path}")
    return 0


def cmd_train(args) -> int:
    _quiet_lightning()
    from .prediction.train import PredictorTrainConfig, train_predictor

    run = train_predictor(args.db, args.motion, _options(args, PredictorTrainConfig), command=_command_line(),
                          restart=args.restart)
    print(f"run: {run}  (predictor: {run / 'predictor.pt'})")
    return 0


def cmd_evaluate(args) -> int:
    _quiet_lightning()
    from .evaluation.evaluate import EvaluateConfig
    from .evaluation.run import format_run, run_evaluation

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


def cmd_report(args) -> int:
    from .viz.report import write_report

    html, md = write_report(args.run_dir)
    print(f"report: {html}\nsummary: {md}")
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
    from .io.motion_table import find_motion_tables

    found = find_motion_tables(db, step=5)
    if not found:
        raise UsageError(f"{db}: no motion table found (run `endomotion estimate {db}` or give --motion)")
    return found[0]


def cmd_segments(args) -> int:
    from .estimation.segments import find_still_segments, write_segments_csv
    from .io.motion_table import read_motion_table

    segs = find_still_segments(read_motion_table(args.motion), threshold=args.threshold, min_length=args.min_length)
    write_segments_csv(args.out, segs)
    frames = sum(b - a + 1 for _, a, b in segs)
    print(f"wrote {args.out}: {len(segs)} still segments, {frames} frames")
    return 0


def cmd_bench_estimators(args) -> int:
    if args.real and args.db is not None:
        raise UsageError("--db and --real exclude each other (--real benchmarks videos without labels)")
    _quiet_lightning()
    from .estimation.registry import build_estimators
    from .evaluation.bench import run_estimator_bench
    from .utils.progress import RichProgress

    device = _device(args)
    ests = build_estimators(args.estimators, weights=args.weights, amp=args.amp, refine=args.refine,
                            loftr_weights=args.loftr_weights, loftr_random=args.loftr_random, device=device)
    for note in ests.notes:
        print(f"note: {note}", file=sys.stderr)
    if args.real:
        from .evaluation.real_bench import run_real_bench

        scored = {k: e for k, e in ests.estimators.items() if k not in ests.timing_only}
        _, table = run_real_bench(args.real, scored, step=args.step, pairs=args.pairs, device=device,
                                  agree_px=args.agree_px, gain_min_px=args.gain_min_px, out=args.out)
        print(table)
        return 0
    _, table = run_estimator_bench(ests.estimators, db=args.db, timing_only=ests.timing_only,
                                   pairs=args.pairs or 600, seed=args.seed, device=device, videos=args.videos,
                                   still_videos=args.still_videos, out=args.out, progress=RichProgress)
    print(table)
    return 0


def cmd_stats(args) -> int:
    from .evaluation.stats import format_distribution, motion_distribution, write_stats_plots
    from .io.motion_table import read_motion_table

    stats = motion_distribution(read_motion_table(args.motion), sigma=args.sigma)
    print(format_distribution(stats))
    if args.plot:
        for p in write_stats_plots(stats, args.plot, title=Path(args.motion).name):
            print(f"plot: {p}")
    if args.json:
        from .io.atomic import atomic_write_json
        atomic_write_json(args.json, stats.to_dict())
    return 0


def cmd_export(args) -> int:
    from .deploy.export import export_model

    out = export_model(args.checkpoint, args.out, args.format, opset=args.opset, overwrite=args.overwrite)
    print(f"exported {out} ({out.stat().st_size / 1e6:.1f} MB, {args.format})")
    return 0


def cmd_demo(args) -> int:
    _quiet_lightning()
    from .demo import run_demo

    return run_demo(args.out, videos=args.video, seed=args.seed, quick=args.quick, overwrite=args.overwrite)


def _floats(n: int, what: str):
    """An argparse ``type``: ``n`` comma-separated finite numbers."""
    def parse(text: str) -> tuple[float, ...]:
        try:
            vals = tuple(float(x) for x in text.split(","))
        except ValueError:
            vals = ()
        if len(vals) != n or not all(v == v and abs(v) != float("inf") for v in vals):
            raise argparse.ArgumentTypeError(f"expected {what}, got {text!r}")
        return vals
    return parse


def cmd_live(args) -> int:
    from .live.assistant import LiveConfig, ServoConfig
    from .live.run import run_live

    servo = ServoConfig(gain=args.gain, depth=args.depth, max_err_px=args.max_err_px, timeout_s=args.timeout,
                        view_angle_deg=args.view_angle, max_v=args.max_v, max_w=args.max_w)
    cfg = LiveConfig(crop=args.crop, every=args.every, intrinsics=args.intrinsics, hfov_deg=args.hfov, servo=servo)
    summary = run_live(args.source, args.checkpoint, estimator=args.estimator, weights=args.weights,
                       backend=args.backend, config=cfg, out=args.out, overlay=args.overlay, ros2_bag=args.ros2_bag,
                       realtime=args.realtime, topic=args.topic, fps=args.fps, threads=args.threads,
                       stall_timeout_s=args.stall_timeout, overwrite=args.overwrite, max_frames=args.max_frames)
    print(summary.line(), file=sys.stderr if str(args.out) == "-" else sys.stdout)
    for name, path in summary.outputs.items():
        print(f"{name}: {path}", file=sys.stderr if str(args.out) == "-" else sys.stdout)
    return 0


# -- parser -------------------------------------------------------------------------------------------

RESTART_HELP = ("start over: remove the run folder's checkpoints, logs and exported model (nothing else); "
                "without it a rerun resumes from checkpoints/last.ckpt, only if the settings match")


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="endomotion", description=__doc__.splitlines()[0] if __doc__ else None,
                                formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.description = "Learn where a laparoscope's camera should move next, from recorded surgery videos."
    p.add_argument("--version", action="version", version=f"endomotion {__version__}")
    p.add_argument("--debug", action="store_true", help="show tracebacks on errors")
    sub = p.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    fmt = argparse.ArgumentDefaultsHelpFormatter

    s = sub.add_parser("synth", help="write synthetic laparoscopy videos with exact ground-truth motion",
                       formatter_class=fmt)
    s.add_argument("out", type=Path, help="output folder")
    s.add_argument("--videos", type=_positive_int, default=4, help="number of videos")
    s.add_argument("--seconds", type=_positive_float, default=20.0, help="length of each video")
    s.add_argument("--seed", type=int, default=0, help="seed (different seeds give disjoint videos)")
    s.add_argument("--size", type=_size, default=(720, 1280), help="frame size WIDTHxHEIGHT")
    s.add_argument("--fps", type=_positive_float, default=25.0)
    s.add_argument("--step", type=_positive_int, default=5, help="frame step of the ground-truth motion table")
    _add_choice(s, "--camera", choices=CAMERA_MODES, default="policy",
                   help="policy: camera-assistant motion; still: camera fixed, tools and tissue move")
    s.add_argument("--texture", nargs="+", type=Path,
                   help="images, videos or .npy frame stacks to build the tissue from")
    s.add_argument("--no-overlay", action="store_true", help="no burnt-in status text in the black border")
    s.add_argument("--flap", type=float, default=0.0,
                   help="area (fraction of the crop region) of one independently moving tissue flap; 0 = none")
    s.add_argument("--flap-px", type=_positive_float, default=60.0,
                   help="peak flap displacement over the background, px at 1280 width")
    s.add_argument("--policy-set", nargs="+", metavar="KEY=VALUE",
                   help="camera-assistant options (CameraPolicy), values as YAML, e.g. reaction_delay=[0.1,0.2] "
                        "zoom_in_prob=0 cue=1")
    s.add_argument("--tools-set", nargs="+", metavar="KEY=VALUE",
                   help="instrument options (ToolMotion), values as YAML, e.g. far_prob=0.9 work_duration=[1,2]")
    s.add_argument("--prefix", default="synth", help="video id prefix")
    s.set_defaults(func=cmd_synth)

    s = sub.add_parser("fov", help="detect the circular field of view of a video; prints JSON", formatter_class=fmt)
    s.add_argument("video", type=Path)
    s.add_argument("--per-frame", action="store_true", help="one JSON object per line per frame")
    s.add_argument("--samples", type=_positive_int, default=32, help="frames sampled for the video-level circle")
    s.set_defaults(func=cmd_fov)

    s = sub.add_parser("prepare", help="crop videos to 240x320 and store them in a frame database with splits",
                       formatter_class=fmt)
    s.add_argument("inputs", nargs="+", type=Path, help="video files and/or folders")
    s.add_argument("--out", type=Path, required=True, help="database folder")
    _add_choice(s, "--dataset", choices=DATASETS, default="generic")
    _add_choice(s, "--crop", choices=CROP_MODES, default=None,
                   help="auto: circle if found else whole frame; circle: fail without one; none: whole frame "
                        "(default: auto, none for autolaparo)")
    s.add_argument("--quality", type=_positive_int, default=90, help="JPEG quality of the store")
    s.add_argument("--seed", type=int, default=0, help="split seed")
    s.add_argument("--split-file", help="fixed split: JSON or CSV (video,split)")
    s.add_argument("--labels", help="AutoLaparo label file (default: found beside the clips)")
    _add_choice(s, "--truncated", choices=TRUNCATED_MODES, default="keep",
                help="a video that decodes fewer frames than its container promises, or fails part-way, is "
                     "reported; keep: store the frames it has, marked truncated; skip: store nothing (failed)")
    s.add_argument("--workers", type=_positive_int, default=usable_cores(),
                   help="worker processes, one video each (1: all in this process); the default is the usable cores")
    s.add_argument("--shard", metavar="I/N",
                   help="only the videos whose index in the sorted input list is I mod N (0-based: 0/N ... N-1/N; "
                        "e.g. one per SLURM array task); the DB is complete once every shard is done")
    s.set_defaults(func=cmd_prepare)

    s = sub.add_parser("info", help="summarise a frame database", formatter_class=fmt)
    s.add_argument("db", type=Path)
    s.add_argument("--json", action="store_true", help="print the raw manifest.json instead")
    s.set_defaults(func=cmd_info)

    s = sub.add_parser("estimate", help="estimate camera motion of every frame pair of a database -> motion table",
                       formatter_class=fmt)
    s.add_argument("db", type=Path)
    _add_choice(s, "--estimator", choices=ESTIMATORS, default="guided",
                help="motion estimator (guided: the deep network's motion refined by guided tracking; "
                     "docs/estimator.md)")
    s.add_argument("--weights", help="guided/deep: estimator checkpoint or the authors' TorchScript file (default: "
                                     "shipped); "
                                     "loftr: kornia LoFTR weights (required)")
    s.add_argument("--step", type=_positive_int, default=5, help="frame step dn of the pairs (t, t+dn)")
    _add_deep_options(s)
    s.add_argument("--out", type=Path, help="output Parquet (default: DB/motion_ESTIMATOR_stepN.parquet)")
    _add_choice(s, "--split", choices=SPLITS, help="only videos of this split")
    s.add_argument("--batch-size", type=_positive_int)
    s.add_argument("--workers", type=int, help="DataLoader worker processes (features run in them)")
    s.add_argument("--device", help="cpu, cuda, cuda:1 (default: cuda if available)")
    s.add_argument("--devices", default="auto", help="devices per node (DDP when > 1)")
    s.add_argument("--num-nodes", type=_positive_int, default=1)
    s.add_argument("--strategy", default="auto", help="Lightning strategy: auto, ddp, ddp_spawn")
    s.set_defaults(func=cmd_estimate)

    s = sub.add_parser("train-estimator", help="train the deep homography estimator on still-camera clips and "
                                               "real still images", formatter_class=fmt)
    s.add_argument("db", type=Path, nargs="?", help="frame store with still-camera videos (optional with --textures)")
    s.add_argument("--textures", nargs="+", metavar="PATH",
                   help="real still images as texture sources (pairs of one image twice): folders, images, .npy "
                        "stacks (N, H, W, 3) uint8, videos; replaces the preset's textures")
    s.add_argument("--segments", help="CSV video,start_frame,end_frame of still-camera segments (end inclusive); "
                                      "default: the DB's synthetic --camera still videos")
    s.add_argument("--preset",
                   help="YAML preset (configs/estimator/): default, finetune, shading, real, paper, or a file")
    s.add_argument("--set", nargs="+", metavar="KEY=VALUE", help="override options, e.g. epochs=5 backbone=resnet18")
    s.add_argument("--out", type=Path, help="run folder (default: runs/estimator)")
    s.add_argument("--restart", action="store_true", help=RESTART_HELP)
    s.set_defaults(func=cmd_train_estimator)

    s = sub.add_parser("train", help="train the camera-motion predictor (imitation learning)", formatter_class=fmt)
    s.add_argument("db", type=Path)
    s.add_argument("--motion", type=Path, required=True, help="offline motion table of the DB (estimate, step = dn)")
    s.add_argument("--preset", default="cholec80",
                   help="cholec80, heichole, autolaparo, demo, images_estimator, or a YAML file")
    s.add_argument("--set", nargs="+", metavar="KEY=VALUE",
                   help="override options, e.g. backbone=resnet18 epochs=5 geometric.hflip=0")
    s.add_argument("--out", type=Path, help="run folder (default: runs/predictor)")
    s.add_argument("--restart", action="store_true", help=RESTART_HELP)
    s.set_defaults(func=cmd_train)

    s = sub.add_parser("evaluate", help="predictors vs the baselines (zero, Taylor O(0)-O(2), Kalman) on a split, "
                                        "with block-bootstrap intervals: the paper's Table 2", formatter_class=fmt)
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

    s = sub.add_parser("report", help="write the self-contained HTML report (and Markdown) of an evaluation folder",
                       formatter_class=fmt)
    s.add_argument("run_dir", type=Path, help="folder with results.json (the --out of evaluate)")
    s.set_defaults(func=cmd_report)

    s = sub.add_parser("segments", help="find still-camera segments in a (feature-estimator) motion table -> CSV",
                       formatter_class=fmt)
    s.add_argument("motion", type=Path)
    s.add_argument("--out", type=Path, required=True)
    s.add_argument("--threshold", type=_positive_float, default=1.0, help="still below this mean corner norm (px)")
    s.add_argument("--min-length", type=_positive_int, default=25, help="shortest segment (frames)")
    s.set_defaults(func=cmd_segments)

    s = sub.add_parser("bench-estimators",
                       help="accuracy/speed/memory of the estimators on synthetic ground truth (or --real video)",
                       formatter_class=fmt)
    s.add_argument("--db", type=Path, help="a DB with truth.parquet (default: synthesize a small one)")
    _add_choice(s, "--estimators", nargs="+", default=ESTIMATORS, choices=ESTIMATORS)
    s.add_argument("--weights", nargs="+", help="deep estimator weights, one set of rows per file (default: shipped)")
    _add_deep_options(s, many=True)
    s.add_argument("--loftr-weights", help="kornia LoFTR weights (LoFTR is skipped without them)")
    s.add_argument("--loftr-random", action="store_true",
                   help="without --loftr-weights: time LoFTR's network with random weights (speed and memory only, "
                        "not scored; its cost does not depend on the weights)")
    s.add_argument("--real", nargs="+", type=Path, metavar="VIDEO",
                   help="benchmark on these real videos without labels instead (feature-consensus agreement, "
                        "forward-backward and cycle consistency, photometric residual; docs/estimator.md)")
    s.add_argument("--pairs", type=_positive_int,
                   help="moving-camera pairs (and a quarter as many still-camera pairs), default 600; "
                        "--real: pairs per video, evenly spaced (default: every frame t)")
    s.add_argument("--step", type=_positive_int, default=5, help="--real: pairs (t, t+step) and (t+step, t+2 step)")
    s.add_argument("--agree-px", type=_positive_float, default=1.0,
                   help="--real: feature estimators form the consensus where they agree within this MPD (px)")
    s.add_argument("--gain-min-px", type=_positive_float, default=5.0,
                   help="--real: the gain uses consensus motions of at least this mean corner norm (px)")
    s.add_argument("--videos", type=_positive_int, default=8, help="without --db: policy videos to synthesise")
    s.add_argument("--still-videos", type=_positive_int, default=2, help="without --db: still-camera videos")
    s.add_argument("--seed", type=int, default=0, help="seeds the synthetic DB and the choice of pairs")
    s.add_argument("--device")
    s.add_argument("--out", type=Path, help="folder for estimators.md and estimators.json "
                                           "(--real: results.json, table.md and real_bench.png)")
    s.set_defaults(func=cmd_bench_estimators)

    s = sub.add_parser("stats", help="motion statistics of a motion table: sigma, class distribution, bar chart "
                                     "(and the err_px distribution where the table has one)",
                       formatter_class=fmt)
    s.add_argument("motion", type=Path, help="motion table (Parquet)")
    s.add_argument("--sigma", type=_positive_float, help="static threshold (default: std of the mean corner norm)")
    s.add_argument("--plot", type=Path,
                   help="bar chart PNG (a table with err_px also gets its histogram beside it, NAME_err_px.png)")
    s.add_argument("--json", type=Path, help="write the distribution as JSON")
    s.set_defaults(func=cmd_stats)

    s = sub.add_parser("live", help="run a predictor on a live stream or a video: a predicted motion, its label and a "
                                    "visual-servo twist every few frames (JSONL, overlay video, ROS 2 bag)",
                       formatter_class=fmt)
    s.add_argument("source", help="a video file, /dev/videoN, a stream URL (rtsp://...), a folder of images, or a "
                                  "ROS 1/2 bag (with --topic)")
    s.add_argument("--checkpoint", required=True, help="predictor.pt of `train` (or an .onnx of `export` with "
                                                       "--backend onnxruntime)")
    _add_choice(s, "--estimator", default="guided_fast", choices=_Choices(".estimation.registry", "ESTIMATORS"),
                help="motion estimator of the recall frames (guided_fast: guided with 150 corners and no network "
                     "pass, bounded time per pair)")
    s.add_argument("--weights", help="the estimator's network weights (default: the shipped ones)")
    s.add_argument("--crop", default="auto", choices=["auto", "circle", "none"],
                   help="auto: the circular field of view if found, else the whole frame")
    s.add_argument("--every", type=_positive_int, help="frames between predictions (default: the checkpoint's dc)")
    s.add_argument("--out", help="JSONL of the predictions (docs/live.md), '-' for stdout")
    s.add_argument("--overlay", help="overlay video: the predicted view in yellow over the live view")
    s.add_argument("--ros2-bag", help="ROS 2 bag of geometry_msgs/TwistStamped and the duv (needs rosbags)")
    s.add_argument("--realtime", action="store_true",
                   help="read a file at its frame rate, dropping frames only when behind")
    s.add_argument("--backend", default="onnxruntime", choices=["torch", "onnxruntime"],
                   help="onnxruntime: an .onnx of `export`, or a .pt whose image branch is exported on the fly and "
                        "runs beside the estimator (the faster on a CPU); torch: the checkpoint as it is")
    s.add_argument("--topic", help="image topic of a ROS bag")
    s.add_argument("--fps", type=_positive_float, help="frame rate of a folder of images (default 25)")
    s.add_argument("--intrinsics", type=_floats(4, "fx,fy,cx,cy"), metavar="FX,FY,CX,CY",
                   help="camera intrinsics in pixels of the SOURCE frame (default: from --hfov)")
    s.add_argument("--hfov", type=_positive_float, default=70.0,
                   help="horizontal field of view in degrees across the field-of-view circle (the frame without one)")
    s.add_argument("--gain", type=_positive_float, default=0.5, help="servo gain lambda (1/s)")
    s.add_argument("--depth", type=_positive_float, default=0.1, help="distance to the tissue d* (m): scales v")
    s.add_argument("--max-err-px", type=_positive_float, default=2.0,
                   help="deadband: zero twist when the estimator's err_px is above this")
    s.add_argument("--timeout", type=_positive_float, default=0.5, help="watchdog: seconds without a prediction")
    s.add_argument("--max-v", type=_positive_float, default=0.02, help="saturation of |v| (m/s)")
    s.add_argument("--max-w", type=_positive_float, default=0.3, help="saturation of |w| (rad/s)")
    s.add_argument("--view-angle", type=float, default=0.0, help="the scope's viewing angle (degrees, 0 or 30)")
    s.add_argument("--threads", type=_positive_int,
                   help="torch threads (default: 1 beside the estimator with the torch backend, else all cores)")
    s.add_argument("--stall-timeout", type=_positive_float, default=5.0,
                   help="seconds without a frame after which a live stream counts as ended")
    s.add_argument("--max-frames", type=_positive_int, help="stop after this many frames")
    s.add_argument("--overwrite", action="store_true", help="replace existing output files")
    s.set_defaults(func=cmd_live)

    s = sub.add_parser("export", help="export a predictor or estimator checkpoint to ONNX or TorchScript "
                                      "(the network alone; docs/export.md)", formatter_class=fmt)
    s.add_argument("checkpoint", type=Path, help="predictor.pt, estimator.pt or a Lightning .ckpt of training")
    _add_choice(s, "--format", choices=EXPORT_FORMATS, default="onnx",
                help="onnx: for onnxruntime; torchscript: a traced module (TorchScript is deprecated in torch 2.9+)")
    s.add_argument("--out", type=Path, help="output file (default: CHECKPOINT with .onnx / .ts)")
    s.add_argument("--opset", type=_positive_int, default=17, help="ONNX opset")
    s.add_argument("--overwrite", action="store_true", help="replace an existing output file")
    s.set_defaults(func=cmd_export)

    s = sub.add_parser("demo", help="run the whole pipeline on the embedded default (synthetic data)",
                       formatter_class=fmt)
    s.add_argument("--out", type=Path, default=Path("demo-run"),
                   help="run folder (a rerun with the same settings resumes it)")
    s.add_argument("--video", nargs="+", type=Path, help="use these videos instead of synthetic ones")
    s.add_argument("--seed", type=int, default=0)
    s.add_argument("--quick", action="store_true", help="tiny data, for smoke tests")
    s.add_argument("--overwrite", action="store_true",
                   help="start over in a folder of other settings (removes only the demo's own outputs)")
    s.set_defaults(func=cmd_demo)
    return p


def _quiet_lightning() -> None:
    """Keep the terminal for our own output: Lightning's tips and known third-party deprecation notes off.
    (Lightning sets its loggers to INFO when imported, so this imports it first; only commands that train or
    predict call it.)"""
    import logging
    import warnings

    import lightning  # noqa: F401

    for name in ("lightning.pytorch", "lightning.fabric", "lightning"):
        logging.getLogger(name).setLevel(logging.WARNING)
    warnings.filterwarnings("ignore", message=".*treespec.*")
    warnings.filterwarnings("ignore", message=".*does not have many workers.*")
    warnings.filterwarnings("ignore", message=".*smaller than the logging interval.*")


def main(argv: list[str] | None = None) -> int:
    for stream in (sys.stdout, sys.stderr):  # file names need not be UTF-8: print them escaped, never fail on them
        try:
            stream.reconfigure(errors="backslashreplace")
        except (AttributeError, ValueError, OSError):
            pass
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # output piped into `head` and the like
        import os
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0
    except Exception as e:  # every error ends as one line (--debug: the traceback)
        if args.debug:
            raise
        code, message = _error_line(e)
        print(f"error: {message}", file=sys.stderr)
        return code


_DEBUG_HINT = " (run with --debug for details)"


def _error_line(e: Exception) -> tuple[int, str]:
    """``(exit code, one-line message)`` of an error: our own errors as they are; the rest (OS, OpenCV, torch and
    Lightning, out of memory, a missing key...) as exit code 1, at most ~160 characters, with a hint to --debug."""
    import errno

    from .errors import first_line

    if isinstance(e, EndomotionError):
        return e.exit_code, first_line(e, 500)

    text = first_line(e)
    code = getattr(e, "errno", None)
    if code in (errno.ENOSPC, errno.EDQUOT) or "No space left on device" in str(e):  # OSError, Arrow, torch
        where = f" writing {e.filename}" if getattr(e, "filename", None) else ""
        text = f"{'disk quota exceeded' if code == errno.EDQUOT else 'disk full (no space left on device)'}{where}"
    elif isinstance(e, OSError) and e.strerror and e.filename:
        text = f"{e.filename}: {e.strerror}"[:160]
    elif isinstance(e, MemoryError):
        text = f"out of memory{': ' + text if str(e) else ''}; try a smaller --batch-size or fewer --workers"
    elif type(e).__module__ == "cv2":  # cv2.error, matched without importing OpenCV
        text = first_line(RuntimeError(f"OpenCV error in {e.func}: {e.err}") if getattr(e, "func", None) else e)
    elif isinstance(e, RuntimeError) and "out of memory" in text.lower():  # torch.cuda.OutOfMemoryError
        text = f"{first_line(e, 100)}; try a smaller --batch-size"
    elif isinstance(e, KeyError):
        text = f"missing key {first_line(e, 60)}{_where(e)}"
    elif not isinstance(e, (OSError, ValueError, RuntimeError)):  # TypeError, AttributeError...: most likely a bug
        text = f"{type(e).__name__}: {first_line(e, 100)}{_where(e)}"
    return 1, text + _DEBUG_HINT


def _where(e: BaseException) -> str:
    """`` in io/summary.py:62``: the innermost frame of this package the error passed through (below ``main``)."""
    tb, found = e.__traceback__.tb_next if e.__traceback__ else None, None
    while tb is not None:
        path = Path(tb.tb_frame.f_code.co_filename)
        if "endomotion" in path.parts:
            inner = path.parts[len(path.parts) - path.parts[::-1].index("endomotion"):]
            found = f"{'/'.join(inner)}:{tb.tb_lineno}"
        tb = tb.tb_next
    return f" in {found}" if found else ""


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
