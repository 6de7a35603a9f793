"""The one NaN guard of the package's JSON files (io.atomic.finite_json) and the writers that use it."""

import json
import math

import numpy as np
import pytest

from endomotion.io.atomic import atomic_write_json, finite_json, json_text


def test_non_finite_floats_become_null_recursively():
    doc = {"a": math.nan, "b": [1.0, math.inf, {"c": -math.inf, "d": (np.float64("nan"), np.float32(2.5))}],
           "e": 3, "f": True, "g": "NaN", "h": None}
    assert finite_json(doc) == {"a": None, "b": [1.0, None, {"c": None, "d": [None, 2.5]}], "e": 3, "f": True,
                                "g": "NaN", "h": None}
    assert json_text({"x": math.nan}, indent=None) == '{"x": null}\n'


def test_atomic_write_json_is_strict_and_keeps_finite_output(tmp_path):
    p = tmp_path / "a.json"
    atomic_write_json(p, {"b": 1.5, "a": [math.nan, 2]})
    assert p.read_text() == '{\n  "b": 1.5,\n  "a": [\n    null,\n    2\n  ]\n}\n'
    json.loads(p.read_text(), parse_constant=lambda c: pytest.fail(c))
    atomic_write_json(p, {"x": [1]}, indent=1)
    assert p.read_text() == '{\n "x": [\n  1\n ]\n}\n'


def test_every_guard_is_the_same_function():
    from endomotion.evaluation import real_bench, summary

    assert real_bench.strict_json is finite_json and summary.finite_json is finite_json
    assert not hasattr(summary, "_num")
