"""Still segments: found in a motion table, from a DB's still videos and from CSV (checked against the DB),
temporal train/val split."""

from __future__ import annotations

import numpy as np
import pytest

from endomotion.errors import EndomotionError
from endomotion.estimation.pair_dataset import StillPairDataset
from endomotion.estimation.segments import (
    find_still_segments,
    read_segments_csv,
    segment_frame_mask,
    split_segments,
    still_segments_from_db,
    validate_segments,
)
from endomotion.io.motion_table import MotionTable, read_motion_table


def test_segments_from_db_and_csv(db, tmp_path):
    assert still_segments_from_db(db) == [("still_a", 0, 19)]
    assert still_segments_from_db(db, split="test") == []
    csv = tmp_path / "segs.csv"
    csv.write_text("video,start_frame,end_frame,note\nstill_a,0,9,x\nmoving,1,5,y\n")
    assert read_segments_csv(csv, db) == [("still_a", 0, 9), ("moving", 1, 5)]
    assert read_segments_csv(csv) == [("still_a", 0, 9), ("moving", 1, 5)]

    bad = {
        "missing": None,
        "cols": "video,start\nstill_a,0\n",
        "int": "video,start_frame,end_frame\nstill_a,zero,9\n",
        "video": "video,start_frame,end_frame\nnope,0,9\n",
        "range": "video,start_frame,end_frame\nstill_a,0,20\n",
        "order": "video,start_frame,end_frame\nstill_a,9,3\n",
    }
    for name, text in bad.items():
        p = tmp_path / f"{name}.csv"
        if text is not None:
            p.write_text(text)
        with pytest.raises(EndomotionError) as e:
            read_segments_csv(p, db)
        assert "\n" not in str(e.value)
    with pytest.raises(EndomotionError):
        validate_segments(db, [("still_a", -1, 3)])
    with pytest.raises(EndomotionError):
        StillPairDataset(db, [])


def test_split_segments():
    tr, va = split_segments([("a", 0, 99), ("b", 0, 2)], 0.1)
    assert tr == [("a", 0, 89), ("b", 0, 2)] and va == [("a", 90, 99)]
    tr, va = split_segments([("a", 0, 9)], 0.1)                   # too short for a split: the tail anyway
    assert tr == [("a", 0, 8)] and va == [("a", 9, 9)]
    assert split_segments([("a", 0, 9)], 0.0) == ([("a", 0, 9)], [])


class TestStillSegments:
    def table(self, norms, valid=None):
        n = len(norms)
        duv = np.zeros((n, 4, 2), np.float32)
        duv[:, :, 0] = np.asarray(norms)[:, None]
        return MotionTable(["v"] * n, np.arange(n), 5, duv, valid)

    def test_runs(self):
        norms = [0] * 30 + [5] * 3 + [0] * 5 + [9] + [0.2] * 30
        segs = find_still_segments(self.table(norms), threshold=1.0, min_length=25)
        # end inclusive: the last still pair (29, 34) reaches frame 34; the 5-pair run at 33 is too short
        assert segs == [("v", 0, 34), ("v", 39, 73)]
        m = segment_frame_mask(segs, "v", 80)
        assert m[0] and m[34] and not m[35] and m[39] and m[73] and not m[74]

    def test_invalid_breaks_runs(self):
        valid = np.ones(60, bool); valid[30] = False
        segs = find_still_segments(self.table([0] * 60, valid), min_length=10)
        assert [(a, b) for _, a, b in segs] == [(0, 34), (31, 64)]

    def test_on_synthetic_truth(self, tiny_db):
        truth = read_motion_table(tiny_db / "truth.parquet")
        segs = find_still_segments(truth, threshold=0.01, min_length=10)
        for v, a, b in segs:
            rows = (truth.video == v) & (truth.frame >= a) & (truth.frame + 5 <= b)
            assert np.abs(truth.duv[rows]).max() == 0
