"""Still segments: from a DB's still videos and from CSV (checked against the DB), temporal train/val split."""

from __future__ import annotations

import pytest

from endomotion.errors import EndomotionError
from endomotion.estimation.pair_dataset import StillPairDataset
from endomotion.estimation.segments import read_segments_csv, split_segments, still_segments_from_db, validate_segments

from .scenes import db  # noqa: F401  (fixture)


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
