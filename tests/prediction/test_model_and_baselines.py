"""Predictor shapes, Taylor baselines (known answers), loss sign, checkpoints."""

import pytest
import torch

from endomotion.errors import EndomotionError
from endomotion.prediction.checkpoint import load_predictor, save_predictor
from endomotion.prediction.loss import prediction_loss
from endomotion.prediction.model import MotionPredictor, predict
from endomotion.prediction.module import needed_pairs
from endomotion.prediction.taylor import taylor, taylor_o1, taylor_o2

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

    def test_checkpoint_round_trip(self, tmp_path):
        m = MotionPredictor("resnet18", recall=4, history=True)
        save_predictor(tmp_path / "h.pt", m, {"dn": 2, "input_size": [48, 64]})
        m2, meta = load_predictor(tmp_path / "h.pt")
        assert meta["history"] is True and m2.history
        x, h = torch.rand(1, 4, 3, 48, 64), torch.randn(1, 3, 4, 2)
        with torch.no_grad():
            assert torch.allclose(m.eval()(x, h), m2(x, h))


class TestTaylor:
    def hist(self, values):
        d = torch.zeros(1, len(values), 4, 2)
        d[0, :, :, 0] = torch.tensor(values, dtype=torch.float32)[:, None]
        return d

    def test_o1_linear_extrapolation(self):
        out = taylor_o1(self.hist([1.0, 2.0, 4.0]))
        assert out.shape == (1, 1, 4, 2) and torch.allclose(out[..., 0], torch.tensor(6.0))  # 2*4 - 2

    def test_o2(self):
        # d = 1, 2, 4: Δ = 2, Δ² = 1  ->  4 + 2 + 0.5
        assert torch.allclose(taylor_o2(self.hist([1.0, 2.0, 4.0]))[..., 0], torch.tensor(6.5))

    def test_exact_on_polynomials(self):
        assert torch.allclose(taylor_o1(self.hist([0.0, 3.0, 6.0]))[..., 0], torch.tensor(9.0))
        # O(2) is the Taylor series with backward differences as derivatives (the paper's), so on the
        # quadratic 0, .5, 2, 4.5 it gives 4.5 + 2.5 + 1/2 = 7.5, not the polynomial's 8
        q = [k * k / 2 for k in range(4)]
        assert torch.allclose(taylor_o2(self.hist(q))[..., 0], torch.tensor(7.5))

    def test_multi_step_composes(self):
        out = taylor(self.hist([1.0, 1.0]), 1, steps=3)
        assert out.shape == (1, 3, 4, 2)
        assert torch.allclose(out[0, :, 0, 0], torch.tensor([1.0, 2.0, 3.0]), atol=1e-4)  # pans add up

    def test_needs_history(self):
        with pytest.raises(ValueError):
            taylor_o2(self.hist([1.0, 2.0]))

    def test_needed_pairs(self):
        assert needed_pairs(14, 1) == (10, 14)  # pairs 10..12 for Taylor, pair 13 = last recall -> preview
        assert needed_pairs(4, 2) == (0, 5)
        assert needed_pairs(14, 1, history=True) == (0, 14)  # a history predictor sees all recall pairs


class TestLoss:
    def test_sign_rewards_motion(self):
        target = torch.zeros(4, 1, 4, 2)
        still = torch.zeros(4, 1, 4, 2)
        moving = torch.full((4, 1, 4, 2), 1.0)
        a = prediction_loss(still, target, lam=0.1)["loss"]
        b = prediction_loss(moving, target, lam=0.1)["loss"]
        # MPD(moving) = sqrt(2); the term subtracts 0.1 * sqrt(2)
        assert a.item() == pytest.approx(0.0) and b.item() == pytest.approx(2 ** 0.5 * 0.9, rel=1e-5)
        c = prediction_loss(moving, target, lam=0.1, sign=+1.0)["loss"]
        assert c.item() == pytest.approx(2 ** 0.5 * 1.1, rel=1e-5)

    def test_mask(self):
        t = torch.zeros(2, 1, 4, 2)
        p = torch.zeros(2, 1, 4, 2); p[1] = 100
        assert prediction_loss(p, t, lam=0.0, mask=torch.tensor([True, False]))["mpd"].item() == 0.0


class TestCheckpoint:
    def test_round_trip(self, tmp_path):
        m = MotionPredictor("resnet18", recall=4, preview=1)
        save_predictor(tmp_path / "p.pt", m, {"dn": 2, "input_size": [48, 64]})
        m2, meta = load_predictor(tmp_path / "p.pt")
        assert meta["recall"] == 4 and meta["dn"] == 2 and meta["convention"].startswith("endomotion")
        x = torch.rand(1, 4, 3, 48, 64)
        with torch.no_grad():
            assert torch.allclose(m.eval()(x), m2(x))

    def test_bad_files(self, tmp_path):
        (tmp_path / "t.pt").write_text("text")
        with pytest.raises(EndomotionError, match="not a readable checkpoint"):
            load_predictor(tmp_path / "t.pt")
        torch.save({"format": "endomotion-estimator", "state_dict": {}}, tmp_path / "e.pt")
        with pytest.raises(EndomotionError, match="not a motion predictor"):
            load_predictor(tmp_path / "e.pt")
        m = MotionPredictor("resnet18", recall=4)
        save_predictor(tmp_path / "p.pt", m, {})
        ck = torch.load(tmp_path / "p.pt", weights_only=True)
        ck["meta"]["recall"] = 5
        torch.save(ck, tmp_path / "p5.pt")
        with pytest.raises(EndomotionError, match="do not fit"):
            load_predictor(tmp_path / "p5.pt")
        with pytest.raises(EndomotionError, match="no such"):
            load_predictor(tmp_path / "none.pt")

    def test_version_is_checked(self, tmp_path):
        save_predictor(tmp_path / "p.pt", MotionPredictor("resnet18", recall=4), {})
        ck = torch.load(tmp_path / "p.pt", weights_only=True)
        ck["version"] = 2
        torch.save(ck, tmp_path / "v2.pt")
        with pytest.raises(EndomotionError, match=r"v2\.pt: field 'version' is 2, this library reads 1"):
            load_predictor(tmp_path / "v2.pt")

    def test_lightning_checkpoint(self, tmp_path):
        m = MotionPredictor("resnet18", recall=4, preview=2, history=True)
        cfg = {"backbone": "resnet18", "recall": 4, "preview": 2, "dn": 2, "history": True, "input_size": [48, 64]}
        torch.save({"epoch": 0, "state_dict": {f"model.{k}": v for k, v in m.state_dict().items()},
                    "hyper_parameters": {"config": cfg, "sigma": 2.0}}, tmp_path / "last.ckpt")
        m2, meta = load_predictor(tmp_path / "last.ckpt")
        assert meta["sigma"] == 2.0 and meta["resolution"] == "240x320" and m2.history and m2.preview == 2
        x, h = torch.rand(1, 4, 3, 48, 64), torch.randn(1, 3, 4, 2)
        with torch.no_grad():
            assert torch.allclose(m.eval()(x, h), m2(x, h))
