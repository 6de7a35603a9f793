"""Splits by video with frame-count fractions, and the dataset conventions."""

import json

import numpy as np
import pytest

from endomotion.data.datasets import discover_videos, read_autolaparo_labels, video_number
from endomotion.data.splits import assign_splits, read_split_file, split_fractions
from endomotion.errors import EndomotionError, UsageError


class TestAssignSplits:
    def test_cholec80_like_fractions(self):
        rng = np.random.default_rng(1)
        frames = {f"video{i:02d}": int(rng.integers(20_000, 150_000)) for i in range(1, 77)}
        s = assign_splits(frames, seed=0)
        f = split_fractions(frames, s)
        assert abs(f["test"] - 0.2) <= 0.01 and abs(f["val"] - 0.2) <= 0.01
        assert set(s.values()) == {"train", "val", "test"}

    def test_deterministic_and_seeded(self):
        frames = {f"v{i}": 100 + 7 * i for i in range(30)}
        assert assign_splits(frames, seed=3) == assign_splits(frames, seed=3)
        assert assign_splits(frames, seed=3) != assign_splits(frames, seed=4)

    def test_few_videos_enumerates(self):
        frames = {"a": 500, "b": 500, "c": 500, "d": 500, "e": 500}
        s = assign_splits(frames)
        assert list(s.values()).count("test") == 1 and list(s.values()).count("val") == 1

    def test_bad_fraction(self):
        with pytest.raises(UsageError):
            assign_splits({"a": 1}, test=1.5)


class TestSplitFile:
    def test_json_forms(self, tmp_path):
        p = tmp_path / "s.json"
        p.write_text(json.dumps({"train": ["a"], "test": ["b"]}))
        assert read_split_file(p) == {"a": "train", "b": "test"}
        p.write_text(json.dumps({"a": "val"}))
        assert read_split_file(p) == {"a": "val"}

    def test_csv_and_errors(self, tmp_path):
        p = tmp_path / "s.csv"
        p.write_text("video,split\na,train\nb,test\n")
        assert read_split_file(p) == {"a": "train", "b": "test"}
        p.write_text("a,holdout\n")
        with pytest.raises(UsageError):
            read_split_file(p)
        with pytest.raises(UsageError, match="no such"):
            read_split_file(tmp_path / "none.csv")


class TestDatasets:
    def test_cholec80_exclusions(self, tmp_path):
        for i in (1, 2, 22, 40, 65, 80):
            (tmp_path / f"video{i:02d}.mp4").write_bytes(b"x")
        (tmp_path / "notes.txt").write_text("x")
        ids = [v for v, _ in discover_videos([tmp_path], "cholec80")]
        assert ids == ["video01", "video02"]

    def test_heichole_exclusions(self, tmp_path):
        for i in (1, 19, 21, 23, 24):
            (tmp_path / f"Hei-Chole{i}.mp4").write_bytes(b"x")
        assert [v for v, _ in discover_videos([tmp_path], "heichole")] == ["Hei-Chole1", "Hei-Chole24"]

    def test_errors(self, tmp_path):
        with pytest.raises(UsageError, match="no such"):
            discover_videos([tmp_path / "missing"])
        with pytest.raises(EndomotionError, match="no video files"):
            discover_videos([tmp_path])
        with pytest.raises(UsageError, match="unknown dataset"):
            discover_videos([tmp_path], "cholec81")

    def test_video_number(self):
        assert video_number("video07") == 7 and video_number("clip_003") == 3 and video_number("abc") is None

    def test_autolaparo_label_formats(self, tmp_path):
        csv = tmp_path / "laparoscope_motion_label.csv"
        csv.write_text("Clip,Label\n1,0\n2,3\n3,6\n")
        assert read_autolaparo_labels(csv) == {1: 0, 2: 3, 3: 6}
        txt = tmp_path / "camera_motion_label.txt"
        txt.write_text("clip\tlabel\n01\t1\n02\t5\n")
        assert read_autolaparo_labels(txt) == {1: 1, 2: 5}
        csv.write_text("Clip,Label\n1,9\n")
        with pytest.raises(EndomotionError, match="not one of 0..6"):
            read_autolaparo_labels(csv)
        csv.write_text("A,B\n1,2\n")
        with pytest.raises(EndomotionError, match="Clip, Label"):
            read_autolaparo_labels(csv)
