"""Every ``>>>`` example in the library runs (``# doctest: +SKIP`` marks the ones that need files)."""

from __future__ import annotations

import doctest
import importlib
import pkgutil

import pytest

import endomotion

MODULES = sorted(m.name for m in pkgutil.walk_packages(endomotion.__path__, "endomotion.")
                 if not m.name.endswith("__main__"))


def test_geometry_has_examples():
    finder = doctest.DocTestFinder()
    n = sum(len(t.examples) for name in ("endomotion.geometry.homography", "endomotion.geometry.metrics")
            for t in finder.find(importlib.import_module(name)))
    assert n >= 8


@pytest.mark.parametrize("name", MODULES)
def test_examples_run(name):
    module = importlib.import_module(name)
    res = doctest.testmod(module, optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE,
                          extraglobs={"torch": importlib.import_module("torch")}, verbose=False)
    assert res.failed == 0, f"{res.failed} of {res.attempted} examples of {name} failed (python -m doctest -v)"
