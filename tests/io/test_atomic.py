"""Atomic output: a failed write leaves neither a file under the final name nor a temporary file; a finished one
replaces an existing file whole."""

import errno
import json
import os

import pytest

from endomotion.io.atomic import atomic_path, atomic_write_bytes, atomic_write_json, atomic_write_text


def test_failed_write_leaves_nothing(tmp_path):
    target = tmp_path / "out" / "table.parquet"
    with pytest.raises(RuntimeError), atomic_path(target) as tmp:
        assert tmp.parent == target.parent and tmp.name.startswith(".table.parquet.") and tmp.suffix == ".parquet"
        tmp.write_bytes(b"half")
        raise RuntimeError("disk full")
    assert list(target.parent.iterdir()) == []


def test_failed_write_keeps_the_old_file(tmp_path):
    target = tmp_path / "a.txt"
    target.write_text("old")
    with pytest.raises(KeyboardInterrupt), atomic_path(target) as tmp:
        tmp.write_text("new but unfinis")
        raise KeyboardInterrupt
    assert target.read_text() == "old" and [p.name for p in tmp_path.iterdir()] == ["a.txt"]


def test_existing_file_is_replaced_whole(tmp_path):
    target = tmp_path / "a.json"
    target.write_text("x" * 10_000)
    atomic_write_json(target, {"b": 1, "a": [1, 2]})
    assert target.read_text() == '{\n  "b": 1,\n  "a": [\n    1,\n    2\n  ]\n}\n'
    assert json.loads(target.read_text()) == {"b": 1, "a": [1, 2]}
    atomic_write_text(target, "é")
    assert target.read_bytes() == "é".encode()
    atomic_write_bytes(target, b"\x00\x01")
    assert target.read_bytes() == b"\x00\x01" and [p.name for p in tmp_path.iterdir()] == ["a.json"]


def test_usual_permissions(tmp_path):
    umask = os.umask(0o022)
    try:
        atomic_write_text(tmp_path / "p.txt", "x")
    finally:
        os.umask(umask)
    assert (tmp_path / "p.txt").stat().st_mode & 0o777 == 0o644  # not mkstemp's 0600


def _disk_full_after_half(self, data):
    """``Path.write_bytes`` on a full disk: half the bytes land, then ENOSPC (write() names no file)."""
    with open(self, "wb") as f:
        f.write(data[: len(data) // 2])
    raise OSError(errno.ENOSPC, "No space left on device")


def test_disk_full_leaves_no_final_and_no_temporary_file(tmp_path, monkeypatch):
    import pathlib

    monkeypatch.setattr(pathlib.Path, "write_bytes", _disk_full_after_half)
    target = tmp_path / "out" / "summary.json"
    with pytest.raises(OSError) as e:
        atomic_write_json(target, {"a": list(range(1000))})
    assert e.value.errno == errno.ENOSPC and e.value.filename == str(target)  # the message names the file
    assert list(target.parent.iterdir()) == []


def test_disk_full_keeps_the_old_file(tmp_path):
    target = tmp_path / "table.parquet"
    target.write_bytes(b"old")
    with pytest.raises(OSError) as e, atomic_path(target) as tmp:
        tmp.write_bytes(b"new, half")
        raise OSError(errno.ENOSPC, "No space left on device")
    assert e.value.filename == str(target)
    assert target.read_bytes() == b"old" and [p.name for p in tmp_path.iterdir()] == ["table.parquet"]
    with pytest.raises(OSError) as e, atomic_path(target):  # other errors keep what they say
        raise FileNotFoundError(errno.ENOENT, "No such file or directory", "input.mp4")
    assert e.value.filename == "input.mp4"


def test_disk_full_through_the_cli(tmp_path, monkeypatch, capsys):
    import pathlib

    from endomotion import cli
    from endomotion.cli import data as cli_data

    out = tmp_path / "stats.json"
    monkeypatch.setattr(cli_data, "cmd_info", lambda args: atomic_write_json(out, {"a": 1}))  # a command that writes
    monkeypatch.setattr(pathlib.Path, "write_bytes", _disk_full_after_half)
    assert cli.main(["info", "db"]) == 1
    assert capsys.readouterr().err == (f"error: disk full (no space left on device) writing {out} "
                                       "(run with --debug for details)\n")
    assert list(tmp_path.iterdir()) == []
