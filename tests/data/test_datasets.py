"""Dataset conventions: which files are videos of a dataset, their ids, excluded videos, AutoLaparo labels."""

import pytest

from endomotion.data.datasets import DATASETS, discover_videos, find_label_file, read_autolaparo_labels, video_number
from endomotion.errors import EndomotionError, UsageError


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


    def test_autolaparo_and_generic_names(self, tmp_path):
        for name in ("01.mp4", "02.MP4", "intro.mp4", ".hidden3.mp4", "notes.txt"):
            (tmp_path / name).write_bytes(b"x")
        assert DATASETS["autolaparo"].default_crop == "none" and DATASETS["cholec80"].default_crop == "auto"
        assert [v for v, _ in discover_videos([tmp_path], "autolaparo")] == ["01", "02"]  # clip numbers only
        assert [v for v, _ in discover_videos([tmp_path])] == ["01", "02", "intro"]       # generic: any video
        # a file named on the command line is taken even when its name does not fit the dataset's pattern
        assert discover_videos([tmp_path / "intro.mp4"], "autolaparo") == [("intro", tmp_path / "intro.mp4")]
        (tmp_path / "sub").mkdir()
        (tmp_path / "sub" / "01.mkv").write_bytes(b"x")
        with pytest.raises(UsageError, match="two videos have the id '01'"):
            discover_videos([tmp_path], "autolaparo")

    def test_label_file_found_in_or_beside_the_inputs(self, tmp_path):
        clips = tmp_path / "clips"
        clips.mkdir()
        assert find_label_file([clips]) is None
        (tmp_path / "camera_motion_label.txt").write_text("01\t1\n")
        assert find_label_file([clips]) == tmp_path / "camera_motion_label.txt"
        (clips / "laparoscope_motion_label.csv").write_text("Clip,Label\n1,0\n")
        assert find_label_file([clips]) == clips / "laparoscope_motion_label.csv"
