"""Typed exceptions of the library. Only :mod:`endomotion.cli` turns them into messages and exit codes."""

from __future__ import annotations


class EndomotionError(Exception):
    """Base class: the requested work failed for a reason the user can act on (exit code 1)."""

    exit_code = 1


class UsageError(EndomotionError):
    """The command line or a configuration is malformed (exit code 2)."""

    exit_code = 2


class VideoError(EndomotionError):
    """A video cannot be opened or decoded (missing, empty, corrupt, truncated, not a video)."""


class StoreError(EndomotionError):
    """A frame store (database) is missing, incomplete or inconsistent."""


class MotionTableError(EndomotionError):
    """A motion table has the wrong schema, NaNs, or does not match what it is used with."""


class ConfigError(UsageError):
    """A configuration file or preset is invalid."""


class CheckpointError(EndomotionError):
    """A checkpoint is missing or unreadable, of another kind, format, version or convention, holds pickled
    objects, or does not fit its network. The message names the file and the field."""


class EvaluationError(EndomotionError):
    """An evaluation's numbers cannot be trusted: a baseline with a non-finite mean, or files that disagree with
    an independent recomputation. The message names the method (and the subset or file)."""


def first_line(error: BaseException, limit: int = 160) -> str:
    """The first non-empty line of ``error``'s message (its type's name if it has none), at most ``limit``
    characters: for one-line messages that quote a third-party exception."""
    return (str(error).strip().splitlines() or [type(error).__name__])[0][:limit]
