"""Golden values that hold on every x86-64 CPU: arrays and JSON trees compared with a stated tolerance.

Float results that pass through numpy/OpenBLAS or torch kernels (``np.linalg.inv``, SIMD ``sin``/``exp``, conv
initialisers) differ in their last bits between CPUs (AVX-512 or not, Intel or AMD), so their raw bytes cannot be
hashed. A golden value here is the data itself, made small:

- a float array becomes its shape, its sum and sum of absolute values over *every* element, and the rows at a
  fixed stride (:func:`array_summary`); compared with ``rtol = RTOL`` and ``atol = ATOL``;
- an image becomes its block means on a coarse grid (:func:`image_summary`); compared with ``atol = IMAGE_ATOL``
  gray levels, so a pixel off by one somewhere passes and a changed scene does not;
- integers, booleans and strings are compared exactly; floats inside JSON trees (events, sidecars) with the
  float tolerance.

The tolerances are far above the kernels' last-bit differences (about 1e-13 relative) and far below what any
real change of the generator gives (a changed seed or constant moves positions by pixels):
``TestTolerance`` in ``tests/data/synth/test_golden.py`` shows both.

Recording: ``ENDOMOTION_RECORD_GOLDEN=1 pytest FILE`` writes the golden JSON next to the test instead of
comparing; do it only for a deliberate change of what the values pin, and say so in the commit.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
from pathlib import Path
from typing import Any

import numpy as np

RTOL = 1e-8  # relative tolerance of float values (kernels differ by ~1e-13 relative)
ATOL = 1e-7  # absolute tolerance of float values (pixels, radians, unitless)
IMAGE_ATOL = 0.05  # gray levels of one block mean (one pixel off by one in a 16x16 block moves it by 0.004)
STRIDE = 50  # rows kept of a long array (one every 2 s at 25 fps); the sums still cover every row
IMAGE_GRID = (6, 8)  # blocks of an image summary (rows, columns)
RECORD = os.environ.get("ENDOMOTION_RECORD_GOLDEN") == "1"


def _sig(x: float) -> float:
    """A float kept to 13 significant digits (well inside RTOL; shorter JSON)."""
    return float(f"{x:.13g}")


def array_summary(a: Any, stride: int = STRIDE) -> dict:
    """Shape, dtype kind, sum, sum of |a| and every ``stride``-th row of a float array ``a`` (rows = first axis);
    shape and an exact hash of an integer or boolean one."""
    a = np.asarray(a)
    if a.dtype.kind in "biu":  # integers do not depend on float kernels: an exact hash
        digest = hashlib.sha256(np.ascontiguousarray(a.astype(np.int64)).tobytes()).hexdigest()[:16]
        return {"shape": list(a.shape), "kind": a.dtype.kind, "sha256": digest}
    a = a.astype(np.float64)
    rows = a[::stride] if a.ndim else a
    return {"shape": list(a.shape), "kind": "f", "sum": _sig(float(a.sum())), "abs_sum": _sig(float(np.abs(a).sum())),
            "rows": np.vectorize(_sig, otypes=[float])(rows).tolist() if rows.size else rows.tolist()}


def image_summary(img: Any, grid: tuple[int, int] = IMAGE_GRID) -> dict:
    """Block means of an ``(H, W[, C])`` image on a ``grid`` of blocks (the last rows/columns that do not fill a
    block are left out), rounded to 1/1000 of a gray level."""
    img = np.asarray(img)
    h, w = img.shape[:2]
    bh, bw = h // grid[0], w // grid[1]
    x = img[: bh * grid[0], : bw * grid[1]].astype(np.float64)
    x = x.reshape(grid[0], bh, grid[1], bw, *img.shape[2:]).mean(axis=(1, 3))
    return {"shape": list(img.shape), "kind": "image", "blocks": np.round(x, 3).tolist()}


def tree_mismatches(got: Any, want: Any, path: str = "", atol: float = ATOL, rtol: float = RTOL) -> list[str]:
    """Where ``got`` and ``want`` (JSON-like trees: dicts, lists, numbers, strings) differ beyond the tolerance
    (``|got - want| <= max(rtol * max(|got|, |want|), atol)`` for floats, exact for the rest); ``[]`` when they
    agree. An image summary's blocks are compared with ``IMAGE_ATOL``."""
    if isinstance(want, dict):
        if not isinstance(got, dict) or set(got) != set(want):
            return [f"{path}: keys {sorted(got) if isinstance(got, dict) else type(got).__name__} != {sorted(want)}"]
        if want.get("kind") == "image":
            atol = IMAGE_ATOL
        return [m for k in sorted(want) for m in tree_mismatches(got[k], want[k], f"{path}/{k}", atol, rtol)]
    if isinstance(want, list):
        if not isinstance(got, list) or len(got) != len(want):
            return [f"{path}: length {len(got) if isinstance(got, list) else type(got).__name__} != {len(want)}"]
        out: list[str] = []
        for i, (g, w) in enumerate(zip(got, want)):
            out += tree_mismatches(g, w, f"{path}[{i}]", atol, rtol)
            if len(out) > 20:
                break
        return out
    if isinstance(want, float) and not isinstance(got, bool) and isinstance(got, (int, float)):
        ok = math.isnan(got) if math.isnan(want) else math.isclose(got, want, rel_tol=rtol, abs_tol=atol)
        return [] if ok else [f"{path}: {got!r} != {want!r}"]
    return [] if got == want and type(got) is type(want) else [f"{path}: {got!r} != {want!r}"]


def jsonable(obj: Any) -> Any:
    """``obj`` as plain JSON types (numpy scalars to Python numbers, tuples to lists)."""
    return json.loads(json.dumps(obj, default=lambda o: o.item() if hasattr(o, "item") else list(o)))


class Golden:
    """The golden values of one test module, stored as JSON beside it (``{module}.json``)."""

    def __init__(self, test_file: str | os.PathLike):
        self.path = Path(test_file).with_suffix(".json")
        self.values = json.loads(self.path.read_text()) if self.path.is_file() else {}

    def check(self, name: str, got: dict, *, atol: float = ATOL, rtol: float = RTOL) -> None:
        """Compare ``got`` (a JSON-like tree) with the stored values of ``name`` (tolerances as
        :func:`tree_mismatches`); or store them when recording."""
        got = jsonable(got)
        if RECORD:
            self.values = json.loads(self.path.read_text()) if self.path.is_file() else {}
            self.values[name] = got
            tmp = self.path.with_suffix(".json.tmp")
            lines = ",\n".join(f"{json.dumps(k)}: {json.dumps(v, sort_keys=True, separators=(',', ':'))}"
                                for k, v in sorted(self.values.items()))
            tmp.write_text("{\n" + lines + "\n}\n")  # one case a line
            tmp.replace(self.path)
            return
        assert name in self.values, f"no golden values for {name!r} in {self.path} (record them, see tests/golden.py)"
        bad = tree_mismatches(got, self.values[name], name, atol, rtol)
        assert not bad, "golden values differ beyond the tolerance:\n" + "\n".join(bad[:20])
