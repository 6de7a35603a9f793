"""Atomic output: a failed write leaves neither a file under the final name nor a temporary file; a finished one
replaces an existing file whole."""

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
