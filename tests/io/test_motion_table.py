"""Motion table schema, round trip and bad input."""

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from endomotion.errors import MotionTableError
from endomotion.io.motion_table import (
    DUV_COLUMNS,
    MotionTable,
    find_motion_tables,
    motion_table_path,
    read_motion_table,
    write_motion_table,
)


def table(n=6):
    rng = np.random.default_rng(0)
    return MotionTable(["a"] * 3 + ["b"] * (n - 3), np.arange(n), 5, rng.normal(size=(n, 4, 2)), None,
                       {"producer": "test", "estimator": "truth"})


class TestMotionTable:
    def test_round_trip(self, tmp_path):
        t = table()
        write_motion_table(tmp_path / "m.parquet", t)
        r = read_motion_table(tmp_path / "m.parquet")
        assert r.videos() == ["a", "b"] and len(r) == 6
        np.testing.assert_array_equal(r.duv, t.duv.astype(np.float32))
        assert r.metadata["estimator"] == "truth" and r.resolution == (240, 320)
        schema = pq.read_schema(tmp_path / "m.parquet")
        assert schema.names == ["video", "frame", "step", *DUV_COLUMNS, "valid"]
        assert schema.field("tl_x").type == pa.float32()

    def test_column_order_is_tl_tr_br_bl_xy(self, tmp_path):
        duv = np.arange(8, dtype=np.float32).reshape(1, 4, 2)
        write_motion_table(tmp_path / "m.parquet", MotionTable(["v"], [0], 5, duv, None))
        row = pq.read_table(tmp_path / "m.parquet").to_pylist()[0]
        assert [row[c] for c in DUV_COLUMNS] == list(range(8))
        assert row["tr_x"] == 2 and row["bl_y"] == 7

    def test_lookup(self):
        t = table()
        assert t.lookup("b", np.array([4, 3, 9]), 5).tolist() == [4, 3, -1]
        assert t.lookup("zzz", np.array([0]), 5).tolist() == [-1]

    def test_err_px_round_trips_and_is_optional(self, tmp_path):
        t = table()
        assert t.err_px is None
        t.err_px = np.array([0.3, 2.5, np.nan, 0.4, 0.5, 0.6], np.float32)
        write_motion_table(tmp_path / "m.parquet", t)
        assert pq.read_schema(tmp_path / "m.parquet").names[-1] == "err_px"
        r = read_motion_table(tmp_path / "m.parquet")
        np.testing.assert_array_equal(r.err_px, t.err_px)
        np.testing.assert_array_equal(r.select(r.video == "a").err_px, t.err_px[:3])
        both = MotionTable.concat([r.for_video("b"), table().for_video("a")])  # one table without err_px
        assert np.allclose(both.err_px[:3], [0.4, 0.5, 0.6])
        assert np.isnan(both.err_px[3:]).all()

    def test_negative_err_px_is_refused(self, tmp_path):
        t = table()
        t.err_px = np.full(6, -1.0, np.float32)
        write_motion_table(tmp_path / "m.parquet", t)
        with pytest.raises(MotionTableError, match="err_px"):
            read_motion_table(tmp_path / "m.parquet")

    def test_invalid_rows_may_be_nan(self, tmp_path):
        duv = np.full((2, 4, 2), np.nan, dtype=np.float32); duv[0] = 0
        write_motion_table(tmp_path / "m.parquet", MotionTable(["v", "v"], [0, 1], 5, duv, [True, False]))
        r = read_motion_table(tmp_path / "m.parquet")
        assert r.valid.tolist() == [True, False]


class TestPaths:
    def test_default_path_and_glob(self, tmp_path):
        p = motion_table_path(tmp_path, "deep", 5)
        assert p == tmp_path / "motion_deep_step5.parquet"
        assert motion_table_path(str(tmp_path), "sift", 1).name == "motion_sift_step1.parquet"
        assert find_motion_tables(tmp_path, step=5) == []
        for name in ("sift", "deep"):
            write_motion_table(motion_table_path(tmp_path, name, 5), table())
        write_motion_table(motion_table_path(tmp_path, "deep", 1), table())
        (tmp_path / "truth.parquet").touch()
        assert find_motion_tables(tmp_path, step=5) == [tmp_path / "motion_deep_step5.parquet",
                                                        tmp_path / "motion_sift_step5.parquet"]
        assert find_motion_tables(tmp_path, 1) == [tmp_path / "motion_deep_step1.parquet"]


class TestBadInput:
    def test_missing_file(self, tmp_path):
        with pytest.raises(MotionTableError, match="no such"):
            read_motion_table(tmp_path / "x.parquet")

    def test_not_parquet(self, tmp_path):
        (tmp_path / "x.parquet").write_text("a,b\n1,2\n")
        with pytest.raises(MotionTableError, match="not a Parquet"):
            read_motion_table(tmp_path / "x.parquet")

    def test_wrong_columns(self, tmp_path):
        pq.write_table(pa.table({"video": ["a"], "frame": [0], "dx": [1.0]}), tmp_path / "x.parquet")
        with pytest.raises(MotionTableError, match="missing column"):
            read_motion_table(tmp_path / "x.parquet")

    def test_nan_in_valid_row(self, tmp_path):
        t = table(); t.duv[2, 1, 0] = np.nan
        write_motion_table(tmp_path / "x.parquet", t)
        with pytest.raises(MotionTableError, match="non-finite"):
            read_motion_table(tmp_path / "x.parquet")

    def test_failed_write_keeps_old_file(self, tmp_path, monkeypatch):
        p = tmp_path / "m.parquet"
        write_motion_table(p, table())
        before = p.read_bytes()

        def dies_half_way(tbl, where, **kw):
            open(where, "wb").write(b"PAR1 half")
            raise OSError("disk full")

        monkeypatch.setattr(pq, "write_table", dies_half_way)
        with pytest.raises(OSError):
            write_motion_table(p, table(8))
        assert p.read_bytes() == before
        assert sorted(x.name for x in tmp_path.iterdir()) == ["m.parquet"]


def arrow(**columns):
    """A two-row motion table as Arrow, with ``columns`` replaced."""
    cols = {"video": pa.array(["a", "a"]), "frame": pa.array([0, 1]), "step": pa.array([5, 5]),
            **{c: pa.array([0.0, 1.0], pa.float32()) for c in DUV_COLUMNS}}
    return pa.table({**cols, **columns})


@pytest.mark.parametrize("columns, message", [
    ({"frame": pa.array([0, None])}, "column 'frame' has 1 empty value"),
    ({"video": pa.array(["a", None])}, "column 'video' has 1 empty value"),
    ({"step": pa.array([None, 5])}, "column 'step' has 1 empty value"),
    ({"frame": pa.array([0.5, 1.0])}, "column 'frame' is double, expected integers"),
    ({"frame": pa.array(["0", "1"])}, "column 'frame' is string, expected integers"),
    ({"frame": pa.array([-1, 1])}, "negative frame index -1"),
    ({"frame": pa.array([3, 3])}, "1 duplicate row(s), e.g. video a, frame 3, step 5"),
    ({"tl_x": pa.array(["x", "y"])}, "wrong column types"),
])
def test_bad_columns_are_one_line(columns, message):
    with pytest.raises(MotionTableError) as e:
        MotionTable.from_arrow(arrow(**columns), source="m.parquet")
    assert str(e.value).startswith("m.parquet: ") and message in str(e.value) and "\n" not in str(e.value)


def test_lenient_where_the_meaning_is_clear():
    t = MotionTable.from_arrow(arrow(frame=pa.array([0.0, 1.0]), video=pa.array([7, 8])))  # whole floats, int ids
    assert t.frame.tolist() == [0, 1] and t.videos() == ["7", "8"]
    t = MotionTable.from_arrow(arrow(frame=pa.array([3, 3]), step=pa.array([5, 10])))  # two steps of one frame
    assert len(t) == 2


def test_bad_metadata():
    with pytest.raises(MotionTableError, match="metadata 'resolution' is 'abc', expected HxW"):
        MotionTable.from_arrow(arrow().replace_schema_metadata({"endomotion.resolution": "abc"}), source="m")
    with pytest.raises(MotionTableError, match="not UTF-8"):
        MotionTable.from_arrow(arrow().replace_schema_metadata({b"endomotion.x": b"\xff\xfe"}), source="m")
