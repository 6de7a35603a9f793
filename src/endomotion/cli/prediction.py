"""Prediction command: ``train``."""

from __future__ import annotations

from pathlib import Path

from ._common import FORMATTER, RESTART_HELP, _command_line, _options, _quiet_lightning


def add_train(sub) -> None:
    s = sub.add_parser("train", help="train the camera-motion predictor (imitation learning)",
                       formatter_class=FORMATTER)
    s.add_argument("db", type=Path)
    s.add_argument("--motion", type=Path, required=True, help="offline motion table of the DB (estimate, step = dn)")
    s.add_argument("--preset", default="cholec80",
                   help="cholec80, heichole, autolaparo, demo, images_estimator, or a YAML file")
    s.add_argument("--set", nargs="+", metavar="KEY=VALUE",
                   help="override options, e.g. backbone=resnet18 epochs=5 geometric.hflip=0")
    s.add_argument("--out", type=Path, help="run folder (default: runs/predictor)")
    s.add_argument("--restart", action="store_true", help=RESTART_HELP)
    s.set_defaults(func=cmd_train)


def cmd_train(args) -> int:
    _quiet_lightning()
    from ..prediction.train import PredictorTrainConfig, train_predictor

    run = train_predictor(args.db, args.motion, _options(args, PredictorTrainConfig), command=_command_line(),
                          restart=args.restart)
    print(f"run: {run}  (predictor: {run / 'predictor.pt'})")
    return 0
