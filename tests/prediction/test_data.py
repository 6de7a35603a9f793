"""PairMotions: the motions of a sequence's consecutive pairs looked up in a motion table (known answers)."""

import numpy as np
import pytest

from endomotion.errors import MotionTableError
from endomotion.io.motion_table import MotionTable
from endomotion.prediction.data import PairMotions


def table():
    """Video a: pairs at frames 0, 1, 2 (frame 1 invalid) with step 2, and one step-3 row; video b: frame 0."""
    duv = np.arange(5 * 8, dtype=np.float32).reshape(5, 4, 2)
    return MotionTable(["a", "a", "a", "a", "b"], [0, 1, 2, 0, 0], [2, 2, 2, 3, 2], duv,
                       [True, False, True, True, True])


def test_known_answer():
    t = table()
    duv, valid = PairMotions(t, 2)("a", np.array([0, 1, 2, 3]))  # three pairs: frames 0-1, 1-2, 2-3
    assert duv.shape == (3, 4, 2) and duv.dtype == np.float32
    np.testing.assert_array_equal(duv, t.duv[:3])  # the step-3 row of frame 0 is not used
    assert valid.tolist() == [True, False, True]


def test_frames_past_the_table_and_unknown_videos_are_invalid():
    pm = PairMotions(table(), 2)
    duv, valid = pm("a", np.array([2, 3, 4, 5]))
    np.testing.assert_array_equal(duv[0], table().duv[2])
    assert np.isnan(duv[1:]).all() and valid.tolist() == [True, False, False]
    duv, valid = pm("b", np.array([0, 1]))
    np.testing.assert_array_equal(duv[0], table().duv[4])
    assert valid.tolist() == [True]
    duv, valid = pm("nope", np.array([0, 1, 2]))
    assert duv.shape == (2, 4, 2) and np.isnan(duv).all() and not valid.any()


def test_step_must_be_in_the_table():
    with pytest.raises(MotionTableError, match="no pairs with step 5 .*its steps: \\[2, 3\\]"):
        PairMotions(table(), 5)
