"""Predictor checkpoints: round trips (with and without motion history), bad files, version, Lightning files."""

import pytest
import torch

from endomotion.errors import EndomotionError
from endomotion.prediction.checkpoint import load_predictor, save_predictor
from endomotion.prediction.model import MotionPredictor


class TestCheckpoint:
    def test_round_trip(self, tmp_path):
        m = MotionPredictor("resnet18", recall=4, preview=1)
        save_predictor(tmp_path / "p.pt", m, {"dn": 2, "input_size": [48, 64]})
        m2, meta = load_predictor(tmp_path / "p.pt")
        assert meta["recall"] == 4 and meta["dn"] == 2 and meta["convention"].startswith("endomotion")
        x = torch.rand(1, 4, 3, 48, 64)
        with torch.no_grad():
            assert torch.allclose(m.eval()(x), m2(x))

    def test_history_round_trip(self, tmp_path):
        m = MotionPredictor("resnet18", recall=4, history=True)
        save_predictor(tmp_path / "h.pt", m, {"dn": 2, "input_size": [48, 64]})
        m2, meta = load_predictor(tmp_path / "h.pt")
        assert meta["history"] is True and m2.history
        x, h = torch.rand(1, 4, 3, 48, 64), torch.randn(1, 3, 4, 2)
        with torch.no_grad():
            assert torch.allclose(m.eval()(x, h), m2(x, h))

    def test_residual_round_trip(self, tmp_path):
        m = MotionPredictor("resnet18", recall=4, history=True, residual=2, fc_init_std=0.1)
        save_predictor(tmp_path / "r.pt", m, {"dn": 2, "input_size": [48, 64]})
        m2, meta = load_predictor(tmp_path / "r.pt")
        assert meta["residual"] == 2 and m2.residual == 2
        x, h = torch.rand(1, 4, 3, 48, 64), torch.randn(1, 3, 4, 2)
        with torch.no_grad():
            assert torch.allclose(m.eval()(x, h), m2(x, h))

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
