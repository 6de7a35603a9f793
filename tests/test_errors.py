"""The error hierarchy and its exit codes, as the CLI's ``main`` turns them into one-line messages."""

import pytest

from endomotion import cli
from endomotion.cli import data as cli_data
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

    monkeypatch.setattr(cli_data, "cmd_info", fail)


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


DEBUG = " (run with --debug for details)"


def _cv2_error():
    import cv2
    import numpy as np

    try:
        cv2.resize(np.zeros((0, 0, 3), np.uint8), (3, 3))
    except cv2.error as e:
        return e
    raise AssertionError("cv2.resize of an empty image did not fail")


@pytest.mark.parametrize("error, line", [
    (RuntimeError("Error(s) in loading state_dict for PredictionModule:\n\tMissing key(s): model.fc"),
     "Error(s) in loading state_dict for PredictionModule:"),
    (KeyError("frames"), "missing key 'frames'"),
    (MemoryError(), "out of memory; try a smaller --batch-size or fewer --workers"),
    (OSError(28, "No space left on device", "db/frames/a.jpgs"), "disk full (no space left on device) writing db/frames/a.jpgs"),
    (OSError(28, "No space left on device"), "disk full (no space left on device)"),
    (RuntimeError("[enforce fail at inline_container.cc:603] . unexpected pos; No space left on device"),
     "disk full (no space left on device)"),
    (PermissionError(13, "Permission denied", "db/manifest.json"), "db/manifest.json: Permission denied"),
    (RuntimeError("CUDA out of memory. Tried to allocate 2.00 GiB\nmore"),
     "CUDA out of memory. Tried to allocate 2.00 GiB; try a smaller --batch-size"),
    (ValueError("bad value\nsecond line"), "bad value"),
])
def test_other_errors_are_one_line_exit_1(monkeypatch, capsys, error, line):
    failing_info(monkeypatch, error)
    assert cli.main(["info", "db"]) == 1
    assert capsys.readouterr().err == f"error: {line}{DEBUG}\n"


def test_opencv_error_without_importing_it_in_the_cli(monkeypatch, capsys):
    failing_info(monkeypatch, _cv2_error())
    assert cli.main(["info", "db"]) == 1
    assert capsys.readouterr().err == f"error: OpenCV error in resize: !ssize.empty(){DEBUG}\n"


def test_a_bug_names_its_type_and_place(monkeypatch, capsys):
    from endomotion.config import deep_merge

    def fail(args):
        deep_merge(None, {"a": 1})  # TypeError inside the package

    monkeypatch.setattr(cli_data, "cmd_info", fail)
    assert cli.main(["info", "db"]) == 1
    err = capsys.readouterr().err
    assert err.startswith("error: TypeError: ") and " in config.py:" in err and err.endswith(f"{DEBUG}\n")
    with pytest.raises(TypeError):
        cli.main(["--debug", "info", "db"])


def test_long_messages_are_cut(monkeypatch, capsys):
    failing_info(monkeypatch, RuntimeError("x" * 1000))
    assert cli.main(["info", "db"]) == 1
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and len(err) <= len("error: ") + 160 + len(DEBUG) + 1
