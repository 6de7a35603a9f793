"""Shared fixtures: paths to the test data beside the checkout (skipped with a reason when absent)."""

from __future__ import annotations

from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
SHARED_DATA = (REPO / ".." / "shared" / "data").resolve()


@pytest.fixture(scope="session")
def endo_mp4() -> Path:
    p = SHARED_DATA / "endo.mp4"
    if not p.is_file():
        pytest.skip(f"test clip not found at {p} (expected ../shared/data/endo.mp4 beside the checkout)")
    return p


@pytest.fixture(scope="session")
def endo_crops():
    import numpy as np

    p = SHARED_DATA / "endo_crops_240x320.npy"
    if not p.is_file():
        pytest.skip(f"test crops not found at {p} (expected ../shared/data/endo_crops_240x320.npy)")
    return np.load(p)
