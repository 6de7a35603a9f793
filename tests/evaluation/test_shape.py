"""The motion shape (issue 25): known answers for the correlation, the anchor baselines, moves, and the outputs."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from endomotion.evaluation.shape import (
    autocorrelation,
    format_shape,
    motion_shape,
    plot_shape,
    shape_of,
    step_correlation,
)
from endomotion.io.motion_table import MotionTable

N = 200  # frames of motion (pairs (t, t+5)) per video


def table(duv: np.ndarray, video: str = "a") -> MotionTable:
    duv = np.broadcast_to(np.asarray(duv, np.float64), (N, 4, 2))
    return MotionTable(np.full(N, video, dtype=object), np.arange(N), 5, duv, None)


def pan(x: float, y: float = 0.0) -> np.ndarray:
    return np.tile(np.array([x, y], np.float64), (4, 1))


def test_constant_motion_correlates_fully_and_o1_is_exact():
    s = shape_of(table(pan(3.0, 4.0)), sigma=1.0)
    assert s.correlation_median == pytest.approx(1.0)
    assert np.allclose(s.autocorrelation, 1.0)
    assert s.errors["zero"] == pytest.approx(5.0)
    for b in ("taylor_o0", "taylor_o1", "taylor_o2"):
        assert s.errors[b] == pytest.approx(0.0, abs=1e-9)
    assert s.o1_over_zero == pytest.approx(0.0, abs=1e-9)
    # starts 0, 5, ... while the target row s + 13 * 5 exists: 27 sequences, all anchors, none still
    assert s.sequences == 27 and s.anchors == 27
    assert s.anchor_share == 1.0 and s.still_share == 0.0 and s.static_share == 0.0
    # one move per phase spanning the whole chain: 40 steps of 0.2 s
    assert s.move_durations_s == [pytest.approx(8.0)] * 5


def test_alternating_motion_anticorrelates():
    sign = np.where((np.arange(N) // 5) % 2 == 0, 1.0, -1.0)
    duv = sign[:, None, None] * pan(2.0)[None]
    s = shape_of(table(duv), sigma=1.0)
    assert s.correlation_median == pytest.approx(-1.0)
    assert s.lags_s[5] == pytest.approx(0.2) and s.autocorrelation[5] == pytest.approx(-1.0)
    # d_{t+1} = -d_t: zero errs by |d| = 2, O(0) by 2 |d|, O(1) = 3 d_t -> 4 |d|, O(2) = 5 d_t -> 6 |d|
    assert s.errors["zero"] == pytest.approx(2.0)
    assert s.errors["taylor_o0"] == pytest.approx(4.0)
    assert s.errors["taylor_o1"] == pytest.approx(8.0)
    assert s.errors["taylor_o2"] == pytest.approx(12.0)
    assert s.o1_over_zero == pytest.approx(4.0) and s.o2_over_o1 == pytest.approx(1.5)


def test_step_correlation_of_series():
    d = np.stack([pan(1.0), pan(-1.0)] * 10)
    assert step_correlation(d) == pytest.approx(-1.0)
    assert autocorrelation(d, [0, 1, 2]) == pytest.approx([1.0, -1.0, 1.0])
    assert math.isnan(step_correlation(np.zeros((5, 4, 2))))


def test_still_sigma_and_moves():
    norms = np.zeros(N)
    norms[100:110] = 10.0  # one 10-frame move: 2 steps in every phase, the targets of 2 of the 27 sequences
    s = shape_of(table(norms[:, None, None] * pan(1.0)[None]), still_px=0.5)
    assert s.sigma == pytest.approx(float(np.std(norms)))
    assert s.sigma_source == "all videos"
    assert sorted(set(np.round(s.move_durations_s, 6))) == [0.4]
    assert all(n == pytest.approx(10.0) for n in s.move_norms)
    assert s.anchors == 2 and s.still_share == pytest.approx(1.0 - s.anchor_share)
    assert sum(s.norm_counts) == N


def test_invalid_rows_are_skipped_and_sigma_from_train_videos():
    a, b = table(pan(1.0), "a"), table(pan(3.0), "b")
    b.valid[:] = False
    b.valid[:100] = True
    shapes = motion_shape({"ab": MotionTable.concat([a, b])}, train_videos={"ab": ["a"]})
    s = shapes["ab"]
    assert s.sigma == pytest.approx(0.0, abs=1e-6) and s.sigma_source == "train videos"
    assert s.videos == 2 and s.pairs == 300
    assert s.correlation == {"a": pytest.approx(1.0), "b": pytest.approx(1.0)}


def test_outputs(tmp_path):
    shapes = motion_shape({"const": table(pan(1.0)), "half": table(pan(0.5))}, sigma={"const": 0.5})
    assert shapes["const"].sigma == 0.5 and shapes["half"].sigma_source == "all videos"
    d = shapes["const"].to_dict()
    json.dumps(d, allow_nan=False)
    assert d["o2_over_o1"] is None  # 0 / 0
    text = format_shape(shapes)
    assert "| const |" in text and "| half |" in text and "0.5 px" in text
    plot_shape(shapes, tmp_path / "shape.png")
    assert (tmp_path / "shape.png").stat().st_size > 1000
