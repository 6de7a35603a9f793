"""The error hierarchy and its exit codes, as the CLI's ``main`` turns them into one-line messages."""

import pytest

from endomotion import cli
from endomotion.errors import (
    CheckpointError,
    ConfigError,
    EndomotionError,
    MotionTableError,
    StoreError,
    UsageError,
    VideoError,
    first_line,
)

WORK_ERRORS = (VideoError, StoreError, MotionTableError, CheckpointError)


def test_hierarchy_and_exit_codes():
    assert EndomotionError.exit_code == 1 and UsageError.exit_code == 2
    for e in WORK_ERRORS:
        assert issubclass(e, EndomotionError) and not issubclass(e, UsageError) and e("x").exit_code == 1
    assert issubclass(ConfigError, UsageError) and ConfigError("x").exit_code == 2


def failing_info(monkeypatch, error: BaseException) -> None:
    """Make ``endomotion info`` raise ``error`` (the parser binds the command function when main builds it)."""
    def fail(args):
        raise error

    monkeypatch.setattr(cli, "cmd_info", fail)


@pytest.mark.parametrize("error, code", [(EndomotionError, 1), *((e, 1) for e in WORK_ERRORS), (UsageError, 2),
                                         (ConfigError, 2)])
def test_main_prints_one_line_and_returns_the_exit_code(monkeypatch, capsys, error, code):
    failing_info(monkeypatch, error("db: no such database"))
    assert cli.main(["info", "db"]) == code
    assert capsys.readouterr().err == "error: db: no such database\n"


def test_unexpected_os_error_interrupt_and_debug(monkeypatch, capsys):
    failing_info(monkeypatch, PermissionError("permission denied: db"))
    assert cli.main(["info", "db"]) == 1
    assert capsys.readouterr().err == "error: permission denied: db (run with --debug for details)\n"
    failing_info(monkeypatch, KeyboardInterrupt())
    assert cli.main(["info", "db"]) == 130 and capsys.readouterr().err == "interrupted\n"
    failing_info(monkeypatch, StoreError("db: no such database"))
    with pytest.raises(StoreError):  # --debug: the traceback instead of the message
        cli.main(["--debug", "info", "db"])


def test_first_line():
    assert first_line(ValueError("bad value\n  detail\n")) == "bad value"
    assert first_line(ValueError("\n\n  x")) == "x"
    assert first_line(KeyError()) == "KeyError"
    assert first_line(RuntimeError("y" * 500), limit=10) == "y" * 10
