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
