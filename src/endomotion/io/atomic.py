"""Atomic file output: write to a temporary file beside the target, rename into place on success.

JSON is written strict (:func:`finite_json`): a NaN or infinite float becomes ``null``, never the ``NaN`` token
that strict readers (browsers, jq, ``json.loads(parse_constant=...)``) refuse. This is the one NaN guard of the
package's JSON files.
"""

from __future__ import annotations

import contextlib
import errno
import json
import math
import numbers
import os
import tempfile
from collections.abc import Iterator
from pathlib import Path

__all__ = ["atomic_path", "atomic_write_bytes", "atomic_write_text", "atomic_write_json", "finite_json", "json_text"]

_DISK_FULL = (errno.ENOSPC, errno.EDQUOT, errno.EFBIG)


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; on success it replaces ``path``, on error it is removed.

    The target is never half-written: readers see either the old file or the complete new one.
    """
    target = Path(path)
    target.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".tmp" + target.suffix, dir=target.parent)
    os.close(fd)
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(tmp, 0o666 & ~umask)  # mkstemp creates 0600; outputs get the usual permissions
    tmp_path = Path(tmp)
    try:
        yield tmp_path
        os.replace(tmp_path, target)
    except BaseException as e:
        with contextlib.suppress(FileNotFoundError):
            tmp_path.unlink()
        if isinstance(e, OSError) and e.errno in _DISK_FULL and e.filename is None:
            e.filename = str(target)  # write() does not say which file: the message names it ("disk full writing X")
        raise


def atomic_write_bytes(path: str | os.PathLike, data: bytes) -> None:
    with atomic_path(path) as tmp:
        tmp.write_bytes(data)


def atomic_write_text(path: str | os.PathLike, text: str) -> None:
    atomic_write_bytes(path, text.encode("utf-8"))


def finite_json(obj):
    """``obj`` with every non-finite float (NaN, ±inf; numpy floats too) replaced by ``None`` (JSON ``null``),
    recursively through dicts, lists and tuples (tuples become lists, as JSON has them); anything else as is."""
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: finite_json(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [finite_json(v) for v in obj]
    if isinstance(obj, numbers.Real) and not isinstance(obj, numbers.Integral):  # numpy float32, ...
        x = float(obj)
        return x if math.isfinite(x) else None
    return obj


def json_text(obj, *, indent: int | None = 2) -> str:
    """Strict JSON text of ``obj`` (:func:`finite_json`, ``allow_nan=False``), keys in their order, a final
    newline."""
    return json.dumps(finite_json(obj), indent=indent, sort_keys=False, allow_nan=False) + "\n"


def atomic_write_json(path: str | os.PathLike, obj, *, indent: int | None = 2) -> None:
    """Write ``obj`` as strict JSON (:func:`json_text`: non-finite floats as ``null``) to ``path``, atomically."""
    atomic_write_text(path, json_text(obj, indent=indent))
