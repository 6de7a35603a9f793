"""Command-line interface: parses arguments, calls the library, turns known errors into one-line messages.

Exit codes: 0 success, 1 failed work, 2 usage error, 130 interrupted. ``--debug`` shows tracebacks.

One module per command group (``data``, ``estimation``, ``prediction``, ``evaluation``, ``deploy``, ``demo``), each
command's ``add_COMMAND(subparsers)`` beside its ``cmd_COMMAND(args)``; what they share is in ``_common``. Commands
import the library inside their function, so that building the parser (and ``--help``) imports no torch.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from .. import __version__
from ..errors import EndomotionError
from . import data, demo, deploy, drive, estimation, evaluation, prediction

__all__ = ["build_parser", "main"]

COMMANDS = (  # in the order of `endomotion --help`
    data.add_synth, data.add_fov, data.add_prepare, data.add_info,
    estimation.add_estimate, estimation.add_train_estimator, prediction.add_train,
    evaluation.add_evaluate, evaluation.add_report, estimation.add_segments, estimation.add_bench_estimators,
    evaluation.add_stats, deploy.add_live, deploy.add_export, demo.add_demo,
    drive.add_drive,
)


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="endomotion", formatter_class=argparse.ArgumentDefaultsHelpFormatter,
                                description="Learn where a laparoscope's camera should move next, from recorded "
                                            "surgery videos.")
    p.add_argument("--version", action="version", version=f"endomotion {__version__}")
    p.add_argument("--debug", action="store_true", help="show tracebacks on errors")
    sub = p.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    for add in COMMANDS:
        add(sub)
    return p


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

    from ..errors import first_line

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
