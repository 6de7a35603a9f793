"""`describe_database`: what `endomotion info` prints, from a manifest and the files beside it."""

import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from endomotion.errors import StoreError
from endomotion.io.store import FrameStore, VideoEntry
from endomotion.io.summary import describe_database


@pytest.fixture
def db(tmp_path):
    entries = [VideoEntry("a", "a.mp4", 25.0, 100, "train", circle={"center_x": 160, "center_y": 120, "radius": 110}),
               VideoEntry("b", "b.mp4", 30.0, 50, "train"), VideoEntry("c", "c.mp4", 25.0, 40, "test")]
    FrameStore.write_manifest(tmp_path, entries, dataset="generic", crop="auto", producer="endomotion test", complete=True,
                              split={"seed": 3, "test_fraction": 0.2, "val_fraction": 0.1, "file": None,
                                     "achieved": {"train": 0.79, "val": 0.0, "test": 0.21}})
    pq.write_table(pa.table({"x": list(range(7))}), tmp_path / "motion_deep_step5.parquet")
    pq.write_table(pa.table({"video": ["c"], "label": [1]}), tmp_path / "labels.parquet")
    return tmp_path


def test_summary(db):
    s = describe_database(db)
    assert s.frames == 190 and [e.id for e in s.split_videos()["train"]] == ["a", "b"]
    assert s.tables == {"motion_deep_step5.parquet": 7} and s.labels == 1
    text = s.format()
    assert text.splitlines()[0].startswith(f"database {db}: 3 videos, 190 frames at 320x240")
    assert "split seed 3 (targets test 20 %, val 10 %): train 79.0 %, val 0.0 %, test 21.0 %" in text
    assert "train: 2 videos, 150 frames @ 25/30 fps" in text and "val: 0 videos, 0 frames" in text
    assert "circle (160, 120) r=110" in text and "no circle" in text
    assert "motion tables: motion_deep_step5.parquet (7 pairs)" in text
    assert "AutoLaparo labels: labels.parquet (1 clips)" in text


def test_not_a_database(tmp_path):
    with pytest.raises(StoreError, match="no such database"):
        describe_database(tmp_path / "nope")
