"""What the command groups share: argparse types, lazily imported choice lists and the options or settings that
several commands take (``--amp``/``--refine``, ``--device``, ``--preset``/``--set``/``--out``)."""

from __future__ import annotations

import argparse
import functools
import importlib
import sys
from collections.abc import Sequence

from ..errors import UsageError

FORMATTER = argparse.ArgumentDefaultsHelpFormatter  # of every command's parser

RESTART_HELP = ("start over: remove the run folder's checkpoints, logs and exported model (nothing else); "
                "without it a rerun resumes from checkpoints/last.ckpt, only if the settings match")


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
    """A choice list imported from the library module that defines it (``module`` relative to the
    ``endomotion`` package), when argparse first looks at it: building the parser imports nothing
    (``estimation.deep`` pulls in torch, seconds on a small machine), and only the ``--help`` or the parsing of a
    command that offers the choice pays for the import."""

    def __init__(self, module: str, name: str):
        self.module, self.name = module, name

    @functools.cached_property
    def values(self) -> tuple:
        return tuple(getattr(importlib.import_module(self.module, "endomotion"), self.name))  # a dict: its keys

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


def _add_deep_options(s, many: bool = False) -> None:
    """``--amp``/``--refine`` of the deep estimator (``many``: several values, one benchmark row each)."""
    n = {"nargs": "+"} if many else {}
    _add_choice(s, "--amp", choices=AMP_CHOICES, **n,
                   help="deep: autocast dtype (auto: bf16 on CUDA with bf16 and on CPUs with native bf16; "
                        "default: the checkpoint's recommendation)")
    s.add_argument("--refine", type=_nonnegative_int, **n,
                   help="deep: residual refinement passes after the first (default: the checkpoint's recommendation)")


def _deep_options(args) -> dict:
    """``--amp``/``--refine`` for the deep estimator (absent: the checkpoint's recommended settings)."""
    from ..estimation.registry import DEEP_ESTIMATORS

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
    from ..config import load_config, parse_overrides

    overrides = parse_overrides(args.set or [])
    if args.out:
        overrides["out_dir"] = str(args.out)
    return load_config(cls, args.preset, overrides)


def _command_line() -> str:
    return " ".join(["endomotion", *sys.argv[1:]])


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
