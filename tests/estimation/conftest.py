"""Fixtures of the estimation tests (helpers in ``scenes.py``)."""

import pytest

from .scenes import make_db, scene_frames, smooth_frames


@pytest.fixture()
def db(tmp_path):
    """A DB with a 20-frame still video (`still_a`, the endoscopic crops when present) and a 6-frame moving one."""
    frames = scene_frames(20)
    other = smooth_frames(6, seed=1)
    return make_db(tmp_path / "db", {"still_a": (frames, {"synth": {"camera": "still"}}),
                                     "moving": (other, {"synth": {"camera": "policy"}})})
