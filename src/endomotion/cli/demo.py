"""The ``demo`` command."""

from __future__ import annotations

from pathlib import Path

from ._common import FORMATTER, _quiet_lightning


def add_demo(sub) -> None:
    s = sub.add_parser("demo", help="run the whole pipeline on the embedded default (synthetic data)",
                       formatter_class=FORMATTER)
    s.add_argument("--out", type=Path, default=Path("demo-run"),
                   help="run folder (a rerun with the same settings resumes it)")
    s.add_argument("--video", nargs="+", type=Path, help="use these videos instead of synthetic ones")
    s.add_argument("--seed", type=int, default=0)
    s.add_argument("--quick", action="store_true", help="tiny data, for smoke tests")
    s.add_argument("--camera", choices=("human", "smooth"), default="human",
                   help="the synthetic camera: human (hand-held, calibrated on real footage; the default) or smooth "
                        "(the minimum-jerk assistant of the earlier figures)")
    real = s.add_mutually_exclusive_group()
    real.add_argument("--real", type=Path,
                      help="real clip of the real-footage check (default: ../shared/data/endo.mp4 when it exists)")
    real.add_argument("--no-real", action="store_true", help="no real-footage check")
    s.add_argument("--overwrite", action="store_true",
                   help="start over in a folder of other settings (removes only the demo's own outputs)")
    s.set_defaults(func=cmd_demo)


def cmd_demo(args) -> int:
    _quiet_lightning()
    from dataclasses import replace

    from ..demo import DemoConfig, run_demo

    real = None if args.no_real else (args.real if args.real is not None else "default")
    config = replace(DemoConfig.quick() if args.quick else DemoConfig(), camera=args.camera)
    return run_demo(args.out, videos=args.video, seed=args.seed, quick=args.quick, overwrite=args.overwrite,
                    real=real, config=config)
