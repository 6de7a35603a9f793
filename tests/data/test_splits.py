"""Splits by video with frame-count fractions, and split files."""

import json

import numpy as np
import pytest

from endomotion.data.splits import assign_splits, read_split_file, split_fractions
from endomotion.errors import UsageError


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
