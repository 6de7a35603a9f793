"""Data commands: ``synth``, ``fov``, ``prepare``, ``info``."""

from __future__ import annotations

import json
import sys
from pathlib import Path

from ..utils.machine import usable_cores
from ._common import (
    CAMERA_MODES,
    CROP_MODES,
    DATASETS,
    FORMATTER,
    SPLITS,
    TRUNCATED_MODES,
    _add_choice,
    _positive_float,
    _positive_int,
    _size,
)


def add_synth(sub) -> None:
    s = sub.add_parser("synth", help="write synthetic laparoscopy videos with exact ground-truth motion",
                       formatter_class=FORMATTER)
    s.add_argument("out", type=Path, help="output folder")
    s.add_argument("--videos", type=_positive_int, default=4, help="number of videos")
    s.add_argument("--seconds", type=_positive_float, default=20.0, help="length of each video")
    s.add_argument("--seed", type=int, default=0, help="seed (different seeds give disjoint videos)")
    s.add_argument("--size", type=_size, default=(720, 1280), help="frame size WIDTHxHEIGHT")
    s.add_argument("--fps", type=_positive_float, default=25.0)
    s.add_argument("--step", type=_positive_int, default=5, help="frame step of the ground-truth motion table")
    _add_choice(s, "--camera", choices=CAMERA_MODES, default="human",
                   help="human: a hand-held laparoscope (the assistant's decisions carried out by a hand: jerky "
                        "sub-moves, overshoot, tremor, breathing; calibrated on real footage, docs/real-motion.md); "
                        "smooth (= policy): the minimum-jerk camera assistant of the earlier figures; still: camera "
                        "fixed, tools and tissue move")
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
    s.add_argument("--hand-set", nargs="+", metavar="KEY=VALUE",
                   help="hand options of --camera human (HandMotion), values as YAML, e.g. tremor=0.004 split_prob=0.6")
    s.add_argument("--tools-set", nargs="+", metavar="KEY=VALUE",
                   help="instrument options (ToolMotion), values as YAML, e.g. far_prob=0.9 work_duration=[1,2]")
    s.add_argument("--prefix", default="synth", help="video id prefix")
    s.set_defaults(func=cmd_synth)


def _synth_config(args):
    """The :class:`SynthConfig` of ``synth``'s options, ``--policy-set``, ``--hand-set`` and ``--tools-set``
    (``KEY=VALUE`` items, values parsed as YAML, as ``train --set``) setting fields of its ``policy``, ``hand`` and
    ``tool_motion``."""
    from ..config import load_config, parse_overrides
    from ..data.synth import SynthConfig
    from ..errors import ConfigError

    fields = {"size": list(args.size), "fps": args.fps, "seconds": args.seconds, "step": args.step,
              "camera": args.camera, "overlay": not args.no_overlay, "texture": [str(p) for p in args.texture or []],
              "flap": args.flap, "flap_px": args.flap_px}
    for flag, group, items in (("--policy-set", "policy", args.policy_set), ("--hand-set", "hand", args.hand_set),
                               ("--tools-set", "tool_motion", args.tools_set)):
        if items:
            try:
                fields[group] = parse_overrides(items)
            except ConfigError as e:
                raise ConfigError(f"{flag} {e}") from None
    return load_config(SynthConfig, None, fields, where="synth")


def cmd_synth(args) -> int:
    from ..data.synth import synthesize
    from ..utils.progress import RichProgress

    cfg = _synth_config(args)
    with RichProgress() as progress:
        vids = synthesize(args.out, videos=args.videos, seconds=args.seconds, seed=args.seed, config=cfg,
                          prefix=args.prefix, progress=progress)
    print(f"wrote {len(vids)} synthetic video(s) to {args.out}")
    return 0


def add_fov(sub) -> None:
    s = sub.add_parser("fov", help="detect the circular field of view of a video; prints JSON",
                       formatter_class=FORMATTER)
    s.add_argument("video", type=Path)
    s.add_argument("--per-frame", action="store_true", help="one JSON object per line per frame")
    s.add_argument("--samples", type=_positive_int, default=32, help="frames sampled for the video-level circle")
    s.set_defaults(func=cmd_fov)


def cmd_fov(args) -> int:
    from ..fov.detect import detect_video

    res = detect_video(args.video, frames=None if args.per_frame else args.samples)
    if args.per_frame:
        for i, c in zip(res.frame_indices, res.per_frame):
            print(json.dumps({"frame": i, **(c.to_dict() if c else {"circle": None})}))
    else:
        print(json.dumps(res.circle.to_dict() if res.circle else {"circle": None}))
    return 0


def add_prepare(sub) -> None:
    s = sub.add_parser("prepare", help="crop videos to 240x320 and store them in a frame database with splits",
                       formatter_class=FORMATTER)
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


def cmd_prepare(args) -> int:
    from ..data.prepare import PrepareConfig, prepare
    from ..utils.progress import RichProgress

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


def add_info(sub) -> None:
    s = sub.add_parser("info", help="summarise a frame database", formatter_class=FORMATTER)
    s.add_argument("db", type=Path)
    s.add_argument("--json", action="store_true", help="print the raw manifest.json instead")
    s.set_defaults(func=cmd_info)


def cmd_info(args) -> int:
    from ..io.summary import describe_database

    summary = describe_database(args.db)
    print(json.dumps(summary.manifest, indent=2) if args.json else summary.format())
    return 0
