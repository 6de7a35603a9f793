"""Field-of-view circle detection: synthetic frames with known circles, no-circle frames, the real clip,
temporal smoothing and determinism."""

from __future__ import annotations

import dataclasses
import math

import cv2
import numpy as np
import pytest

from endomotion.data.synth.fov import random_circle, render_fov_frame
from endomotion.errors import VideoError
from endomotion.fov import (
    Circle,
    FovConfig,
    VideoFov,
    combine_fits,
    detect_circle,
    detect_video,
    smooth_fits,
)
from endomotion.io.video import read_frames, write_video

SIZE = (720, 1280)

# case -> (circle kind, render options)
CASES = {
    "full": ("full", {}),
    "clipped": ("clipped", {}),
    "full_overlay_text": ("full", {"overlay": True, "text": True}),
    "clipped_overlay_text": ("clipped", {"overlay": True, "text": True}),
    "dark_full": ("full", {"dark": True}),
    "dark_clipped_text": ("clipped", {"dark": True, "text": True}),
    "corners_only": ("all", {}),
    "no_vignette": ("full", {"vignette": False}),
}


def errors(found: Circle, truth: Circle) -> tuple[float, float]:
    """(centre error, radius error) in source pixels."""
    centre = math.hypot(found.center_x - truth.center_x, found.center_y - truth.center_y)
    return centre, abs(found.radius - truth.radius)


def frame_for(case: str, seed: int, size: tuple[int, int] = SIZE) -> tuple[np.ndarray, Circle]:
    kind, kw = CASES[case]
    rng = np.random.default_rng(seed)
    circle = random_circle(rng, size, kind)
    return render_fov_frame(rng, size, circle, **kw), circle


class TestDetectCircle:
    @pytest.mark.parametrize("seed", [0, 1, 2])
    @pytest.mark.parametrize("case", list(CASES))
    def test_known_circle_within_3px(self, case, seed):
        frame, truth = frame_for(case, 100 + seed)
        found = detect_circle(frame)
        assert found is not None, f"{case}: no circle found"
        ec, er = errors(found, truth)
        assert ec <= 3.0 and er <= 3.0, f"{case}: centre error {ec:.2f} px, radius error {er:.2f} px"

    def test_mean_error_well_below_target(self):
        errs = [errors(detect_circle(f), c) for f, c in (frame_for("clipped_overlay_text", s) for s in range(6))]
        assert np.mean(errs, axis=0).max() < 1.5

    @pytest.mark.parametrize("size", [(1080, 1920), (480, 640), (240, 320)])
    def test_other_frame_sizes(self, size):
        frame, truth = frame_for("full_overlay_text", 7, size)
        found = detect_circle(frame)
        assert found is not None
        scale = size[0] / 720
        assert max(errors(found, truth)) <= 3.0 * max(scale, 1.0)

    def test_grey_input_matches_rgb(self):
        frame, _ = frame_for("clipped", 5)
        grey = cv2.cvtColor(frame, cv2.COLOR_RGB2GRAY)
        assert detect_circle(grey) == detect_circle(frame)

    @pytest.mark.parametrize("seed", [0, 1, 2])
    @pytest.mark.parametrize("opts", [{}, {"dark": True}, {"overlay": True, "text": True}])
    def test_texture_filling_the_frame_is_none(self, seed, opts):
        frame = render_fov_frame(np.random.default_rng(200 + seed), SIZE, full=True, **opts)
        assert detect_circle(frame) is None

    @pytest.mark.parametrize("value", [0, 128, 255])
    def test_uniform_frame_is_none(self, value):
        assert detect_circle(np.full((720, 1280, 3), value, np.uint8)) is None

    def test_black_noise_is_none(self):
        frame = np.random.default_rng(0).integers(0, 16, (720, 1280, 3), dtype=np.uint8)
        assert detect_circle(frame) is None

    def test_text_on_black_is_none(self):
        frame = np.zeros((720, 1280, 3), np.uint8)
        for y in range(60, 720, 90):
            cv2.putText(frame, "12:34:56 OLYMPUS ISO 800", (40, y), cv2.FONT_HERSHEY_SIMPLEX, 1.2, (255, 255, 255), 2)
        assert detect_circle(frame) is None

    def test_deterministic(self):
        frame, _ = frame_for("clipped_overlay_text", 11)
        a = detect_circle(frame)
        b = detect_circle(frame.copy())
        c = detect_circle(frame, config=FovConfig(seed=0))
        assert a == b == c

    def test_result_is_in_source_pixels(self):
        frame, truth = frame_for("full", 12)
        small = cv2.resize(frame, (640, 360), interpolation=cv2.INTER_AREA)
        found = detect_circle(small)
        assert found is not None
        # pixel-centre convention: x_small = (x + 0.5) / 2 - 0.5
        assert abs(found.center_x - ((truth.center_x + 0.5) / 2 - 0.5)) <= 1.5
        assert abs(found.radius - truth.radius / 2) <= 1.5

    @pytest.mark.parametrize(
        "bad",
        [
            np.zeros((720, 1280, 3), np.float32),
            np.zeros((720, 1280, 4), np.uint8),
            np.zeros((720,), np.uint8),
            np.zeros((8, 8, 3), np.uint8),
            [[0, 1], [2, 3]],
        ],
    )
    def test_bad_arrays_raise(self, bad):
        with pytest.raises(ValueError):
            detect_circle(bad)


class TestFovConfig:
    def test_defaults_documented_and_frozen(self):
        cfg = FovConfig()
        assert cfg.working_size == 320 and cfg.seed == 0
        with pytest.raises(dataclasses.FrozenInstanceError):
            cfg.seed = 1  # type: ignore[misc]

    @pytest.mark.parametrize(
        "kw", [{"working_size": 8}, {"n_rows": 1}, {"radius_range": (1.0, 0.5)}, {"smooth_window": 0},
               {"candidates_per_line": 0}, {"ransac_iterations": 0}]
    )
    def test_invalid_raises(self, kw):
        with pytest.raises(ValueError):
            FovConfig(**kw)

    def test_other_seed_still_finds_it(self):
        frame, truth = frame_for("clipped_overlay_text", 13)
        found = detect_circle(frame, config=FovConfig(seed=123))
        assert found is not None and max(errors(found, truth)) <= 3.0


class TestSmoothFits:
    C = Circle(640.0, 360.0, 400.0)

    def test_outlier_replaced(self):
        fits = [self.C] * 4 + [Circle(700.0, 300.0, 300.0)] + [self.C] * 4
        out = smooth_fits(fits)
        assert len(out) == 9
        assert all(c == self.C for c in out)

    def test_none_interpolated_from_neighbours(self):
        fits = [Circle(600.0, 360.0, 400.0), Circle(610.0, 360.0, 400.0), None, Circle(630.0, 360.0, 400.0),
                Circle(640.0, 360.0, 400.0)]
        out = smooth_fits(fits, window=1)
        assert out[2] == Circle(620.0, 360.0, 400.0)
        assert out[:2] + out[3:] == fits[:2] + fits[3:]

    def test_ends_held_and_all_none(self):
        out = smooth_fits([None, None, self.C, None])
        assert out == [self.C] * 4
        assert smooth_fits([None, None]) == [None, None]
        assert smooth_fits([]) == []

    def test_running_median_smooths_jitter(self):
        rng = np.random.default_rng(0)
        fits = [Circle(640.0 + rng.normal(0, 1.0), 360.0, 400.0) for _ in range(40)]
        out = smooth_fits(fits, window=5)
        raw = np.std([c.center_x for c in fits])
        assert np.std([c.center_x for c in out]) < raw

    def test_pure(self):
        fits = [self.C, None, self.C]
        before = list(fits)
        smooth_fits(fits)
        assert fits == before

    @pytest.mark.parametrize("kw", [{"window": 0}, {"z": 0.0}])
    def test_bad_arguments(self, kw):
        with pytest.raises(ValueError):
            smooth_fits([self.C], **kw)


class TestCombineFits:
    C = Circle(640.0, 360.0, 400.0)

    def test_median_of_inliers(self):
        fits = [Circle(640.0 + d, 360.0, 400.0 + d) for d in (-1, 0, 1)] + [Circle(100.0, 100.0, 200.0), None]
        assert combine_fits(fits) == self.C

    def test_too_few(self):
        assert combine_fits([self.C, None, None, None, None]) is None
        assert combine_fits([]) is None
        assert combine_fits([None]) is None


@pytest.fixture(scope="module")
def synthetic_video(tmp_path_factory):
    """A 16-frame 360x640 video (H.264) with a known circle clipped at the top and bottom."""
    rng = np.random.default_rng(0)
    truth = Circle(319.5, 179.5, 215.0)
    frames = [render_fov_frame(rng, (360, 640), truth, text=True) for _ in range(16)]
    path = tmp_path_factory.mktemp("fov") / "clip.mp4"
    write_video(path, frames, fps=25)
    return path, truth


class TestDetectVideo:
    def test_finds_known_circle(self, synthetic_video):
        path, truth = synthetic_video
        res = detect_video(path, frames=8)
        assert isinstance(res, VideoFov)
        assert res.frame_indices == [0, 2, 4, 6, 9, 11, 13, 15]
        assert len(res.per_frame) == len(res.smoothed) == len(res.inliers) == 8
        assert res.frame_size == (360, 640)
        assert res.detection_rate == 1.0
        assert res.circle is not None and max(errors(res.circle, truth)) <= 2.0
        assert all(max(errors(c, truth)) <= 3.0 for c in res.smoothed)

    def test_every_frame(self, synthetic_video):
        path, _ = synthetic_video
        res = detect_video(path, frames=None)
        assert res.frame_indices == list(range(16))

    def test_more_samples_than_frames(self, synthetic_video):
        path, _ = synthetic_video
        assert detect_video(path, frames=100).frame_indices == list(range(16))

    def test_no_circle_video(self, tmp_path):
        rng = np.random.default_rng(1)
        path = tmp_path / "full.mp4"
        write_video(path, [render_fov_frame(rng, (360, 640), full=True) for _ in range(6)], fps=25)
        res = detect_video(path, frames=None)
        assert res.circle is None
        assert res.smoothed == [None] * 6 and not any(res.inliers)

    def test_errors(self, tmp_path, synthetic_video):
        with pytest.raises(VideoError):
            detect_video(tmp_path / "missing.mp4")
        with pytest.raises(ValueError):
            detect_video(synthetic_video[0], frames=0)


class TestRealClip:
    """``endo.mp4``: 1280x720, circle clipped at the top and bottom, radius about 567 px. Its centre really
    moves during the clip (x about 610-628, y about 383-401 px), the radius stays within a pixel."""

    def test_circle_found_and_plausible(self, endo_fov):
        c = endo_fov.circle
        assert c is not None
        assert endo_fov.detection_rate >= 0.9
        assert 550 <= c.radius <= 585
        assert 595 <= c.center_x <= 640 and 375 <= c.center_y <= 415
        assert c.center_y - c.radius < 0 and c.center_y + c.radius > 719  # clipped at top and bottom

    def test_per_frame_consistent(self, endo_fov):
        arr = np.array([[c.center_x, c.center_y, c.radius] for c in endo_fov.per_frame if c is not None])
        std = arr.std(axis=0)
        assert std[2] < 1.5, f"radius std {std[2]:.2f} px"
        assert std[0] < 10 and std[1] < 10, f"centre std {std[:2]} px"
        assert np.abs(np.diff(arr, axis=0)).max() < 15  # no jumps between neighbouring samples
        assert sum(endo_fov.inliers) >= 0.9 * len(arr)

    def test_frame_fit_matches_video(self, endo_mp4, endo_fov):
        f = read_frames(endo_mp4, [0])[0]
        c = detect_circle(f)
        assert c is not None
        assert abs(c.radius - endo_fov.circle.radius) < 2.0
        assert c == endo_fov.per_frame[0]
