"""``endomotion drive``: one closed-loop drive of a simulated operation (``docs/closed-loop.md``)."""

from __future__ import annotations

from pathlib import Path

from ._common import FORMATTER, _positive_float, _size

CONTROLLERS = ("learned", "scripted", "reactive", "static")  # endomotion.drive.controllers.CONTROLLERS (no import)


def add_drive(sub) -> None:
    s = sub.add_parser("drive", help="closed loop: a controller (the learned live assistant, the scripted teacher, a "
                                     "reactive tip servo, a static camera) drives the camera of a simulated "
                                     "operation; writes drive.json, a timeline plot and optionally a video",
                       formatter_class=FORMATTER)
    s.add_argument("--controller", required=True, choices=CONTROLLERS,
                   help="learned: the live assistant of --checkpoint; scripted: the world's own camera assistant; "
                        "reactive: centres the active tip (given exactly) with a deadband; static: never moves")
    s.add_argument("--checkpoint", help="predictor.pt of `train` or `demo` (learned only)")
    s.add_argument("--seed", type=int, default=0, help="the operation (world, instruments) to simulate")
    s.add_argument("--seconds", type=_positive_float, default=60.0, help="length of the operation")
    s.add_argument("--preroll", type=float, default=3.0,
                   help="seconds the operation runs before the scored --seconds (the live assistant's warm-up)")
    s.add_argument("--out", type=Path, required=True, help="output folder (drive.json, timeline.png, timeline.npz)")
    s.add_argument("--video", action="store_true", help="also write drive.mp4: the camera's view with the tip marked")
    s.add_argument("--teacher", default="human", choices=["human", "smooth"],
                   help="scripted: the hand-held camera of the default world, or the smooth policy")
    s.add_argument("--view-angle", type=float, default=0.0, choices=[0.0, 30.0],
                   help="the scope's viewing angle in degrees (learned: the trocar model)")
    s.add_argument("--gain", type=_positive_float,
                   help="learned: servo gain lambda (1/s); default the feed-forward gain (the predicted motion in "
                        "the prediction's horizon)")
    s.add_argument("--size", type=_size, default=(360, 640), metavar="WxH",
                   help="rendered source frames (the demo predictor's training size)")
    s.add_argument("--estimator", default="guided_fast",  # a name of `estimate --estimator` (no choices: --help
                   help="learned: the live assistant's motion estimator")  # would import torch to list them)
    s.add_argument("--backend", default="onnxruntime", choices=["torch", "onnxruntime"],
                   help="learned: the live assistant's predictor backend")
    s.add_argument("--overwrite", action="store_true", help="replace an existing DIR/drive.json")
    s.set_defaults(func=cmd_drive)


def cmd_drive(args) -> int:
    from ..drive.run import DriveConfig, drive
    from ..utils.progress import RichProgress

    cfg = DriveConfig(controller=args.controller, seed=args.seed, seconds=args.seconds, preroll_s=args.preroll,
                      teacher=args.teacher, size=args.size, view_angle_deg=args.view_angle, gain=args.gain,
                      estimator=args.estimator, backend=args.backend)
    with RichProgress() as progress:
        res = drive(cfg, checkpoint=args.checkpoint, out=args.out, video=args.video, overwrite=args.overwrite,
                    progress=progress)
    m = res.summary
    lat = m.get("latency_ms")
    extra = f"; latency p50 {lat['p50']:.1f} ms, p99 {lat['p99']:.1f} ms" if lat else ""
    print(f"drive {m['controller']} seed {m['seed']}: {m['frames']} frames in {m['timing']['loop_s']:.1f} s; tip in "
          f"view {m['tip_in_view']:.3f}, central {m['tip_central']:.3f}, centring error {m['centring_error']:.3f}, "
          f"shaking {m['shaking']:.3f} px/frame^2, path {m['path_px']:.0f} px, {m['moves_per_min']:.1f} moves/min"
          + extra)
    for name in sorted(res.outputs):
        print(f"{name}: {res.outputs[name]}")
    return 0
