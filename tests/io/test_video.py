"""Video decoding/encoding and every bad input."""

import numpy as np
import pytest

from endomotion.errors import VideoError
from endomotion.fov import CropBox, apply_crop
from endomotion.io.video import iter_cropped_frames, iter_frames, probe, read_frames, sample_keyframes, write_video


def _frames(n=12, h=64, w=96, seed=0):
    rng = np.random.default_rng(seed)
    base = rng.integers(40, 215, (h // 16, w // 16, 3), dtype=np.uint8)
    import cv2
    big = cv2.GaussianBlur(cv2.resize(base, (w, h), interpolation=cv2.INTER_CUBIC), (0, 0), 3)
    return [np.roll(big, i, axis=1) for i in range(n)]


@pytest.fixture(scope="module")
def small_mp4(tmp_path_factory):
    p = tmp_path_factory.mktemp("vid") / "clip.mp4"
    write_video(p, _frames(), fps=25)
    return p


class TestProbeAndDecode:
    def test_probe(self, small_mp4):
        info = probe(small_mp4)
        assert (info.height, info.width, info.frame_count) == (64, 96, 12)
        assert info.fps == pytest.approx(25)

    def test_iter_frames_and_resize(self, small_mp4):
        fr = list(iter_frames(small_mp4))
        assert len(fr) == 12 and fr[0].shape == (64, 96, 3) and fr[0].dtype == np.uint8
        small = list(iter_frames(small_mp4, size=(32, 48), start=2, stop=5))
        assert len(small) == 3 and small[0].shape == (32, 48, 3)

    def test_encode_decode_close(self, small_mp4):
        src = _frames()
        dec = list(iter_frames(small_mp4))
        assert np.abs(dec[3].astype(int) - src[3]).mean() < 6

    def test_read_frames(self, small_mp4):
        got = read_frames(small_mp4, [5, 1, 5])
        assert got.shape == (3, 64, 96, 3)
        assert np.array_equal(got[0], got[2])
        with pytest.raises(VideoError, match="beyond the end"):
            read_frames(small_mp4, [100])

    def test_cropped_matches_rgb_crop(self, small_mp4):
        box = CropBox(8, 4, 64, 48, (24, 32))
        a = list(iter_cropped_frames(small_mp4, box))
        b = [apply_crop(f, box) for f in iter_frames(small_mp4)]
        assert len(a) == len(b) == 12 and a[0].shape == (24, 32, 3)
        assert np.abs(a[4].astype(int) - b[4]).mean() < 4  # YUV-plane path vs full RGB path

    def test_sample_keyframes(self, small_mp4):
        idx, fr = sample_keyframes(small_mp4, 3)
        assert idx[0] == 0 and len(idx) == len(fr) >= 1 and fr[0].shape == (64, 96, 3)

    def test_cropped_with_box_from_first_frames(self, small_mp4):
        seen = []

        def box(head):
            seen.append(len(head))
            return CropBox(0, 0, 96, 64, (32, 48))

        fr = list(iter_cropped_frames(small_mp4, box, lookahead=5))
        assert seen == [5] and len(fr) == 12  # one pass, no frame lost or repeated
        ref = list(iter_cropped_frames(small_mp4, CropBox(0, 0, 96, 64, (32, 48))))
        assert all(np.array_equal(a, b) for a, b in zip(fr, ref))

    @pytest.mark.parametrize("suffix", [".avi", ".mkv"])
    def test_other_containers(self, tmp_path, suffix):
        p = tmp_path / f"c{suffix}"
        write_video(p, _frames(5), fps=10, codec="mpeg4")
        assert probe(p).frame_count == 5 and len(list(iter_frames(p))) == 5

    def test_real_clip(self, endo_mp4):
        info = probe(endo_mp4)
        assert (info.width, info.height, info.frame_count) == (1280, 720, 250) and info.fps == pytest.approx(25)


class TestBadInput:
    def test_missing(self, tmp_path):
        with pytest.raises(VideoError, match="no such file"):
            probe(tmp_path / "nope.mp4")

    def test_empty(self, tmp_path):
        p = tmp_path / "empty.mp4"; p.write_bytes(b"")
        with pytest.raises(VideoError, match="empty"):
            probe(p)

    def test_not_a_video(self, tmp_path):
        p = tmp_path / "text.mp4"; p.write_text("hello, I am not a video\n" * 50)
        with pytest.raises(VideoError):
            probe(p)

    def test_directory(self, tmp_path):
        with pytest.raises(VideoError, match="directory"):
            probe(tmp_path)

    def test_corrupt_garbage(self, tmp_path):
        p = tmp_path / "junk.mkv"; p.write_bytes(np.random.default_rng(0).bytes(20000))
        with pytest.raises(VideoError):
            list(iter_frames(p))

    def test_truncated_ends_early_without_crash(self, small_mp4, tmp_path):
        data = small_mp4.read_bytes()
        p = tmp_path / "trunc.mp4"; p.write_bytes(data[: len(data) // 2])
        try:
            fr = list(iter_frames(p))
        except VideoError:
            return  # an mp4 cut before its index is unreadable: a clear error is right too
        assert len(fr) <= 12

    def test_failed_finish_keeps_existing_file(self, tmp_path):
        p = tmp_path / "keep.mp4"
        p.write_bytes(b"precious")
        with pytest.raises(VideoError, match="no frames"):
            write_video(p, [])
        assert p.read_bytes() == b"precious" and sorted(x.name for x in tmp_path.iterdir()) == ["keep.mp4"]

    def test_writer_is_atomic(self, tmp_path):
        p = tmp_path / "out.mp4"
        with pytest.raises(RuntimeError):
            def gen():
                yield _frames(1)[0]
                raise RuntimeError("boom")
            write_video(p, gen())
        assert not p.exists() and not list(tmp_path.iterdir())
