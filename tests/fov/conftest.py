"""Shared by the field-of-view tests: the detection on the real clip (``endo.mp4``, skipped when absent), once for
the folder."""

from __future__ import annotations

import pytest

from endomotion.fov import detect_video


@pytest.fixture(scope="package")
def endo_fov(endo_mp4):
    return detect_video(endo_mp4, frames=32)
