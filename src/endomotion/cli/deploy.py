"""Deployment commands: ``live``, ``export``."""

from __future__ import annotations

import sys
from pathlib import Path

from ._common import EXPORT_FORMATS, FORMATTER, _add_choice, _Choices, _floats, _positive_float, _positive_int


def add_live(sub) -> None:
    s = sub.add_parser("live", help="run a predictor on a live stream or a video: a predicted motion, its label and a "
                                    "visual-servo twist every few frames (JSONL, overlay video, ROS 2 bag)",
                       formatter_class=FORMATTER)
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


def cmd_live(args) -> int:
    from ..live.assistant import LiveConfig, ServoConfig
    from ..live.run import run_live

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


def add_export(sub) -> None:
    s = sub.add_parser("export", help="export a predictor or estimator checkpoint to ONNX or TorchScript "
                                      "(the network alone; docs/export.md)", formatter_class=FORMATTER)
    s.add_argument("checkpoint", type=Path, help="predictor.pt, estimator.pt or a Lightning .ckpt of training")
    _add_choice(s, "--format", choices=EXPORT_FORMATS, default="onnx",
                help="onnx: for onnxruntime; torchscript: a traced module (TorchScript is deprecated in torch 2.9+)")
    s.add_argument("--out", type=Path, help="output file (default: CHECKPOINT with .onnx / .ts)")
    s.add_argument("--opset", type=_positive_int, default=17, help="ONNX opset")
    s.add_argument("--overwrite", action="store_true", help="replace an existing output file")
    s.set_defaults(func=cmd_export)


def cmd_export(args) -> int:
    from ..deploy.export import export_model

    out = export_model(args.checkpoint, args.out, args.format, opset=args.opset, overwrite=args.overwrite)
    print(f"exported {out} ({out.stat().st_size / 1e6:.1f} MB, {args.format})")
    return 0
