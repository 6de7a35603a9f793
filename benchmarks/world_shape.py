"""The shape of the synthetic world's camera motion beside real footage's (issue 25): no rendering, ground truth.

    python benchmarks/world_shape.py [--modes smooth human] [--videos 8] [--seconds 30] [--seed 0]
        [--real NAME=motion_guided_step5.parquet ...] [--plot shape.png] [--json shape.json]

Per camera mode, simulates ``--videos`` videos (``endomotion.data.synth.simulate``, the demo's frame size, frame
rate and tool draw; seeds ``video_seeds(seed, videos)`` as ``endomotion synth``) and takes the ground truth at
``dn = 5`` (``ground_truth_duv``). σ comes from the first ``--train`` videos' truth (the training split), as the
project computes it. Each ``--real`` table (an estimated real video, ``endomotion estimate``) uses σ from all its
videos. Prints :func:`endomotion.evaluation.shape.format_shape` and the issue's targets for the synthetic modes:
median step-to-step correlation <= 0.60, on anchors O(1) >= 1.15 x zero and O(2) >= 1.20 x O(1), anchors 5-45 %
of the sequences (N = 14, dn = dc = 5).
"""

from __future__ import annotations

import os

for _v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_v, "1")

import argparse  # noqa: E402
import json  # noqa: E402
import sys  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _common import machine_header  # noqa: E402

STEP = 5
TARGETS = {"correlation_median": ("<=", 0.60), "o1_over_zero": (">=", 1.15), "o2_over_o1": (">=", 1.20),
           "anchor_share": ("in", (0.05, 0.45))}


def world_table(mode: str, seed: int, videos: int, seconds: float, size=(360, 640), fps: float = 25.0):
    """The ground-truth motion table (dn = 5) of ``videos`` simulated videos of camera ``mode``."""
    from endomotion.data.synth import SynthConfig, ground_truth_duv, simulate, video_seeds
    from endomotion.io.motion_table import MotionTable

    cfg = SynthConfig(size=tuple(size), fps=fps, seconds=seconds, camera=mode)
    parts = []
    for k, s in enumerate(video_seeds(seed, videos)):
        tr = simulate(cfg, s)
        duv = ground_truth_duv(tr.camera, STEP, tr.crop_box)
        parts.append(MotionTable(np.full(len(duv), f"{mode}_{k:03d}", dtype=object), np.arange(len(duv)), STEP,
                                 duv, None, {"producer": "benchmarks/world_shape.py"}))
    return MotionTable.concat(parts)


def check(shape) -> dict[str, bool]:
    out = {}
    for k, (op, v) in TARGETS.items():
        x = getattr(shape, k)
        out[k] = bool(x <= v if op == "<=" else x >= v if op == ">=" else v[0] <= x <= v[1])
    return out


def main(argv=None) -> int:
    from endomotion.evaluation.shape import format_shape, motion_shape, plot_shape
    from endomotion.io.motion_table import read_motion_table

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--modes", nargs="+", default=["smooth", "human"], help="synth camera modes")
    ap.add_argument("--videos", type=int, default=8)
    ap.add_argument("--train", type=int, default=None, help="videos sigma comes from (default: 3/4 of --videos)")
    ap.add_argument("--seconds", type=float, default=30.0)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--real", nargs="*", default=[], metavar="NAME=TABLE", help="real motion tables to compare")
    ap.add_argument("--plot", type=Path, help="write the overlay plot here (PNG)")
    ap.add_argument("--json", type=Path, help="write the shapes (MotionShape.to_dict) here")
    args = ap.parse_args(argv)

    n_train = args.train if args.train is not None else max(1, (3 * args.videos) // 4)
    tables, train = {}, {}
    for m in args.modes:
        t = tables[m] = world_table(m, args.seed, args.videos, args.seconds)
        train[m] = t.videos()[:n_train]
    for spec in args.real:
        name, _, path = spec.rpartition("=")
        tables[name or Path(path).stem] = read_motion_table(path)
    shapes = motion_shape(tables, train_videos=train, step=STEP)
    print(machine_header())
    print(f"synthetic: {args.videos} videos x {args.seconds:g} s, 640x360 at 25 fps, seed {args.seed}, "
          f"sigma from the first {n_train} videos' truth\n")
    print(format_shape(shapes))
    for m in args.modes:
        ok = check(shapes[m])
        s = shapes[m]
        print(f"{m}: targets " + ", ".join(f"{k} {getattr(s, k):.3f} {'ok' if v else 'MISSED'}" for k, v in ok.items())
              + f"; per-video step corr {np.round(sorted(s.correlation.values()), 2).tolist()}")
    if args.plot:
        plot_shape(shapes, args.plot, title=f"camera motion shape (synthetic seed {args.seed})")
        print(f"wrote {args.plot}")
    if args.json:
        args.json.write_text(json.dumps({k: v.to_dict() for k, v in shapes.items()}, indent=1))
        print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
