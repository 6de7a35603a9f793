"""uint8 HWC frames -> float CHW tensors; float RGB -> uint8 gray, both roundings; evenly spaced frame indices
(known answers)."""

import cv2
import numpy as np
import pytest
import torch

from endomotion.io.frames import GRAY_WEIGHTS, evenly_spaced, frames_to_tensor, gray_uint8


def frames(t=3, h=4, w=5, seed=0):
    return np.random.default_rng(seed).integers(0, 256, size=(t, h, w, 3), dtype=np.uint8)


class TestFramesToTensor:
    def test_known_answer(self):
        x = np.zeros((1, 2, 2, 3), dtype=np.uint8)
        x[0, 0, 1] = (255, 51, 0)                                  # pixel (y=0, x=1)
        t = frames_to_tensor(x)
        assert t.shape == (1, 3, 2, 2) and t.dtype == torch.float32
        assert t[0, :, 0, 1].tolist() == [1.0, pytest.approx(0.2), 0.0] and t.sum() == pytest.approx(1.2)

    def test_identical_to_the_permute_it_replaces(self):
        x = frames()
        old = torch.from_numpy(x).permute(0, 3, 1, 2).float().div_(255)
        new = frames_to_tensor(x)
        assert torch.equal(new, old) and new.stride() == old.stride()
        assert torch.equal(frames_to_tensor(x[0]), torch.from_numpy(x[0]).permute(2, 0, 1).float() / 255.0)

    def test_uint8_keeps_values_contiguous(self):
        x = frames()
        t = frames_to_tensor(x, dtype=torch.uint8)
        assert t.dtype == torch.uint8 and t.is_contiguous()
        assert torch.equal(t, torch.from_numpy(x).permute(0, 3, 1, 2))

    def test_float_input_is_not_rescaled(self):
        x = frames().astype(np.float64) / 255
        t = frames_to_tensor(x[0])
        assert t.dtype == torch.float32 and torch.allclose(t, torch.from_numpy(x[0]).permute(2, 0, 1).float())
        assert frames_to_tensor(x, dtype=torch.float64).dtype == torch.float64

    def test_device(self):
        assert frames_to_tensor(frames(), device="cpu").device.type == "cpu"

    @pytest.mark.parametrize("bad", [np.zeros((4, 5), np.uint8), np.zeros((2, 3, 4, 5), np.uint8),
                                     np.zeros((1, 2, 2, 2, 3), np.uint8), np.zeros((2, 2, 3), np.int64)])
    def test_bad_input(self, bad):
        with pytest.raises(ValueError):
            frames_to_tensor(bad)
        with pytest.raises(ValueError):
            frames_to_tensor(np.zeros((2, 2, 3), np.float32), dtype=torch.uint8)


def _old_features_gray(img):
    """``estimation.features.to_gray_uint8`` before issue 24 (the SIFT / ORB baselines' bytes), verbatim."""
    rgb = (img.detach().to("cpu", torch.float32).clamp(0, 1) * 255.0).round().to(torch.uint8)
    rgb = np.ascontiguousarray(rgb.permute(1, 2, 0).numpy())
    return cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY)


def _old_guided_gray(img):
    """``estimation.guided.gray_uint8`` before issue 24 (the guided estimator's and live loop's bytes), verbatim."""
    x = img.detach().float()
    g = x[:, 0] * 0.299 + x[:, 1] * 0.587 + x[:, 2] * 0.114
    g = g.mul_(255.0).round_().clamp_(0, 255)
    return np.ascontiguousarray(g.to("cpu", torch.uint8).numpy())


def _all_colours() -> torch.Tensor:
    """The 2^24 uint8 RGB colours as one ``(1, 3, 4096, 4096)`` float image (as frames_to_tensor gives)."""
    v = torch.arange(256**3, dtype=torch.int32)
    rgb = torch.stack([v // 65536, (v // 256) % 256, v % 256]).to(torch.uint8)
    return rgb.view(1, 3, 4096, 4096).float() / 255.0


class TestGrayUint8:
    @pytest.mark.parametrize("seed", range(3))
    def test_each_rounding_gives_the_bytes_of_the_function_it_replaces(self, seed):
        g = torch.Generator().manual_seed(seed)
        on_grid = torch.randint(0, 256, (3, 3, 37, 53), generator=g).float() / 255.0   # decoded frames
        off_grid = torch.rand(3, 3, 37, 53, generator=g) * 1.2 - 0.1                   # warped, out of range
        for x in (on_grid, off_grid):
            assert np.array_equal(gray_uint8(x), _old_guided_gray(x))
            assert np.array_equal(gray_uint8(x[1]), _old_guided_gray(x[1:2])[0])
            want = np.stack([_old_features_gray(i) for i in x])
            assert np.array_equal(gray_uint8(x, opencv=True), want)
            assert np.array_equal(gray_uint8(x[1], opencv=True), want[1])
        assert gray_uint8(on_grid).dtype == np.uint8 and gray_uint8(on_grid[0], opencv=True).shape == (37, 53)

    def test_the_two_roundings_differ_so_each_caller_keeps_its_own(self):
        """Over all 2^24 colours the float sum (guided, live) and OpenCV's fixed point on rounded channels (SIFT,
        ORB) differ by 1 on about 0.13 % of them: one rounding for both would move the figures of the other."""
        x = _all_colours()
        diff = gray_uint8(x)[0].astype(np.int16) - gray_uint8(x, opencv=True)[0]
        assert np.abs(diff).max() == 1
        assert 0.0005 < np.count_nonzero(diff) / diff.size < 0.005
        assert GRAY_WEIGHTS == (0.299, 0.587, 0.114)

    def test_extremes(self):
        for opencv in (False, True):
            assert gray_uint8(torch.ones(3, 4, 5), opencv=opencv).max() == 255
            assert gray_uint8(torch.zeros(2, 3, 4, 5), opencv=opencv).shape == (2, 4, 5)
        assert gray_uint8(torch.zeros(0, 3, 4, 5), opencv=True).shape == (0, 4, 5)

    @pytest.mark.parametrize("shape", [(4, 5), (1, 4, 4, 5), (2, 1, 3, 4, 5)])
    def test_bad_shape(self, shape):
        for opencv in (False, True):
            with pytest.raises(ValueError, match="3, H, W"):
                gray_uint8(torch.zeros(shape), opencv=opencv)


class TestEvenlySpaced:
    def test_known_answers(self):
        assert evenly_spaced(10, 4).tolist() == [0, 3, 6, 9]
        assert evenly_spaced(100, 7).tolist() == [0, 16, 33, 50, 66, 82, 99]
        assert evenly_spaced(7, 5).tolist() == [0, 2, 3, 4, 6]           # 1.5 and 4.5 round to even
        assert evenly_spaced(5, 12).tolist() == [0, 1, 2, 3, 4]          # all frames
        assert evenly_spaced(1, 12).tolist() == [0]
        assert evenly_spaced(0, 3).tolist() == [] and evenly_spaced(5, 0).tolist() == []
        assert evenly_spaced(10, 4).dtype == np.int64

    def test_same_as_the_three_call_sites_before(self):
        for count in range(0, 80):
            for n in range(0, 30):
                got = evenly_spaced(count, n)
                assert np.array_equal(got, np.unique(np.linspace(0, count - 1, min(n, count)).round().astype(int)))
                if count > n >= 1:                                    # fov.detect: frames < frame_count
                    assert np.array_equal(got, np.unique(np.round(np.linspace(0, count - 1, n)).astype(np.int64)))
            want = set(np.linspace(0, max(0, count - 1), min(12, max(1, count))).round().astype(int).tolist())
            assert evenly_spaced(max(1, count), 12).tolist() == sorted(want)  # data.synth's texture frames

    def test_bad_input(self):
        with pytest.raises(ValueError):
            evenly_spaced(-1, 3)
        with pytest.raises(ValueError):
            evenly_spaced(3, -1)
