"""MotionPredictor: shapes, time-major frame stacking, bad input, and the motion-history branch."""

import pytest
import torch

from endomotion.prediction.model import MotionPredictor, predict
from endomotion.prediction.taylor import taylor

from ..conftest import last_motion_predictor


class TestModel:
    @pytest.mark.parametrize("backbone", ["resnet18", "resnet34", "resnet50"])
    def test_shapes(self, backbone):
        m = MotionPredictor(backbone, recall=14, preview=2).eval()
        assert m.net.conv1.in_channels == 42 and m.net.fc.out_features == 16
        with torch.no_grad():
            out = m(torch.rand(2, 14, 3, 64, 80))
        assert out.shape == (2, 2, 4, 2)

    def test_time_major_stacking(self):
        m = MotionPredictor("resnet18", recall=3).eval()
        seen = {}
        def hook(mod, inp, out):
            seen["x"] = inp[0]

        m.net.conv1.register_forward_hook(hook)
        clip = torch.zeros(1, 3, 3, 32, 32)
        clip[0, 1, 2] = 1.0  # frame 1, blue
        m(clip)
        x = seen["x"] * m.std + m.mean
        assert torch.allclose(x[0, 5], torch.ones(32, 32)) and x[0, [0, 1, 2, 3, 4, 6, 7, 8]].abs().max() < 1e-6

    def test_bad_input(self):
        with pytest.raises(ValueError):
            MotionPredictor("resnet18", recall=4)(torch.rand(1, 3, 3, 32, 32))
        with pytest.raises(ValueError):
            MotionPredictor("vgg16")


class TestHistory:
    def test_shapes_and_errors(self):
        m = MotionPredictor("resnet18", recall=5, preview=2, history=True).eval()
        clip, hist = torch.rand(3, 5, 3, 48, 64), torch.randn(3, 4, 4, 2)
        with torch.no_grad():
            assert m(clip, hist).shape == (3, 2, 4, 2)
        with pytest.raises(ValueError, match="history must be"):
            m(clip)
        with pytest.raises(ValueError, match="history must be"):
            m(clip, hist[:, 1:])
        with pytest.raises(ValueError, match="takes no motion history"):
            MotionPredictor("resnet18", recall=5)(clip, hist)
        with pytest.raises(ValueError, match="needs the recall motions"):
            predict(m, clip)

    def test_known_answer_and_resolution_independence(self):
        m = last_motion_predictor(recall=4)
        hist = torch.randn(2, 3, 4, 2) * 10  # pixels at 240x320
        for size in ((48, 64), (120, 160), (240, 320)):
            with torch.no_grad():
                out = predict(m, torch.rand(2, 4, 3, *size), hist, size)
            torch.testing.assert_close(out[:, 0], hist[:, -1], atol=1e-4, rtol=1e-4)

    def test_history_changes_the_prediction(self):
        m = MotionPredictor("resnet18", recall=4, history=True, fc_init_std=0.1).eval()
        clip = torch.rand(1, 4, 3, 48, 64)
        with torch.no_grad():
            a, b = m(clip, torch.zeros(1, 3, 4, 2)), m(clip, torch.full((1, 3, 4, 2), 5.0))
        assert (a - b).abs().max() > 1e-3


class TestResidual:
    @pytest.mark.parametrize("order", [0, 1, 2])
    def test_starts_at_the_taylor_extrapolation(self, order):
        m = MotionPredictor("resnet18", recall=5, preview=2, history=True, residual=order, fc_init_std=0.0).eval()
        hist = torch.randn(2, 4, 4, 2) * 8  # pixels at 240x320
        with torch.no_grad():
            out = predict(m, torch.rand(2, 5, 3, 48, 64), hist, (48, 64))
        torch.testing.assert_close(out, taylor(hist, order, 2, (240, 320)), atol=1e-3, rtol=1e-4)

    def test_the_correction_is_learned_on_top(self):
        m = MotionPredictor("resnet18", recall=4, history=True, residual=1, fc_init_std=0.1).eval()
        clip, hist = torch.rand(1, 4, 3, 48, 64), torch.randn(1, 3, 4, 2)
        with torch.no_grad():
            assert (m(clip, hist) - taylor(hist, 1, 1, (48, 64))).abs().max() > 1e-3

    def test_needs_history_and_a_known_order(self):
        with pytest.raises(ValueError, match="residual"):
            MotionPredictor("resnet18", recall=4, residual=1)
        with pytest.raises(ValueError, match="residual"):
            MotionPredictor("resnet18", recall=4, history=True, residual=3)
