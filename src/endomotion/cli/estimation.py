"""Motion-estimation commands: ``estimate``, ``train-estimator``, ``segments``, ``bench-estimators``."""

from __future__ import annotations

import sys
from pathlib import Path

from ..errors import UsageError
from ._common import (
    ESTIMATORS,
    FORMATTER,
    RESTART_HELP,
    SPLITS,
    _add_choice,
    _add_deep_options,
    _command_line,
    _deep_options,
    _device,
    _options,
    _positive_float,
    _positive_int,
    _quiet_lightning,
)


def add_estimate(sub) -> None:
    s = sub.add_parser("estimate", help="estimate camera motion of every frame pair of a database -> motion table",
                       formatter_class=FORMATTER)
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


def cmd_estimate(args) -> int:
    _quiet_lightning()
    from ..estimation.offline import EstimateConfig, estimate_db
    from ..estimation.registry import make_estimator
    from ..io.motion_table import motion_table_path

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
        from ..evaluation.stats import err_px_summary

        valid = int(table.valid.sum())
        err = err_px_summary(table)
        print(f"wrote {out}: {len(table)} pairs of {len(table.videos())} videos, {valid} valid "
              f"({100 * valid / max(1, len(table)):.1f} %), estimator {est.name}"
              f"{'' if err is None else ', ' + err.brief()}")
    return 0


def add_train_estimator(sub) -> None:
    s = sub.add_parser("train-estimator", help="train the deep homography estimator on still-camera clips and "
                                               "real still images", formatter_class=FORMATTER)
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


def cmd_train_estimator(args) -> int:
    _quiet_lightning()
    from ..estimation.train import EstimatorTrainConfig, train_estimator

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


def add_segments(sub) -> None:
    s = sub.add_parser("segments", help="find still-camera segments in a (feature-estimator) motion table -> CSV",
                       formatter_class=FORMATTER)
    s.add_argument("motion", type=Path)
    s.add_argument("--out", type=Path, required=True)
    s.add_argument("--threshold", type=_positive_float, default=1.0, help="still below this mean corner norm (px)")
    s.add_argument("--min-length", type=_positive_int, default=25, help="shortest segment (frames)")
    s.set_defaults(func=cmd_segments)


def cmd_segments(args) -> int:
    from ..estimation.segments import find_still_segments, write_segments_csv
    from ..io.motion_table import read_motion_table

    segs = find_still_segments(read_motion_table(args.motion), threshold=args.threshold, min_length=args.min_length)
    write_segments_csv(args.out, segs)
    frames = sum(b - a + 1 for _, a, b in segs)
    print(f"wrote {args.out}: {len(segs)} still segments, {frames} frames")
    return 0


def add_bench_estimators(sub) -> None:
    s = sub.add_parser("bench-estimators",
                       help="accuracy/speed/memory of the estimators on synthetic ground truth (or --real video)",
                       formatter_class=FORMATTER)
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


def cmd_bench_estimators(args) -> int:
    if args.real and args.db is not None:
        raise UsageError("--db and --real exclude each other (--real benchmarks videos without labels)")
    _quiet_lightning()
    from ..estimation.registry import build_estimators
    from ..evaluation.bench import run_estimator_bench
    from ..utils.progress import RichProgress

    device = _device(args)
    ests = build_estimators(args.estimators, weights=args.weights, amp=args.amp, refine=args.refine,
                            loftr_weights=args.loftr_weights, loftr_random=args.loftr_random, device=device)
    for note in ests.notes:
        print(f"note: {note}", file=sys.stderr)
    if args.real:
        from ..evaluation.real_bench import run_real_bench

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
