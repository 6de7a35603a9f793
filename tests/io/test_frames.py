"""uint8 HWC frames -> float CHW tensors; evenly spaced frame indices (known answers)."""

import numpy as np
import pytest
import torch

from endomotion.io.frames import evenly_spaced, frames_to_tensor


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
