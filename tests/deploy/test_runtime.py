"""The runners of exported models: drop-ins for MotionPredictor (predict() runs them unchanged) and HomographyNet
(inside a DeepEstimator), their checks, and one-line errors for files that are not what they should be."""

from __future__ import annotations

import sys

import pytest
import torch

from endomotion import WORK_SIZE
from endomotion.deploy import OnnxHomographyNet, OnnxPredictor, TorchScriptPredictor, load_exported
from endomotion.deploy.export import quiet_tracing
from endomotion.errors import CheckpointError, UsageError
from endomotion.estimation.deep import DeepEstimator
from endomotion.geometry import mean_pairwise_distance
from endomotion.prediction.model import predict

from .conftest import SIZE


def one_line(e: pytest.ExceptionInfo) -> str:
    msg = str(e.value)
    assert "\n" not in msg and msg, msg
    return msg


class TestPredictor:
    @pytest.mark.parametrize("fmt", ["onnx", "torchscript"])
    def test_predict_runs_it_unchanged(self, predictor_ckpts, exported, fmt):
        _, model = predictor_ckpts["residual"]
        runner, _ = load_exported(exported["residual", fmt], kind="predictor", threads=1)
        assert isinstance(runner, OnnxPredictor if fmt == "onnx" else TorchScriptPredictor)
        assert (runner.recall, runner.preview, runner.history, runner.residual, runner.backbone_name) == \
            (4, 1, True, 1, "resnet18") and runner.input_size == SIZE and runner.eval() is runner
        g = torch.Generator().manual_seed(1)
        clip, hist = torch.rand(2, 4, 3, *SIZE, generator=g), torch.randn(2, 3, 4, 2, generator=g) * 10
        with torch.no_grad():
            want = predict(model, clip, hist, SIZE)
        got = predict(runner, clip, hist, SIZE)                # history and output at 240x320
        assert mean_pairwise_distance(got, want).mean() <= 0.01 * WORK_SIZE[1] / SIZE[1]

    def test_checks_as_the_module(self, exported):
        runner = OnnxPredictor(exported["residual", "onnx"], threads=1)
        assert runner.session.get_session_options().intra_op_num_threads == 1
        clip = torch.rand(1, 4, 3, *SIZE)
        with pytest.raises(ValueError, match=r"clip must be \(B, 4, 3, 48, 64\)"):
            runner(torch.rand(1, 4, 3, 96, 128), torch.zeros(1, 3, 4, 2))
        with pytest.raises(ValueError, match="history must be"):
            runner(clip)
        with pytest.raises(ValueError, match="takes no motion history"):
            OnnxPredictor(exported["plain", "onnx"], threads=1)(clip, torch.zeros(1, 3, 4, 2))
        with pytest.raises(UsageError, match="CPU only"):
            runner.to("cuda")
        assert runner.to("cpu") is runner


class TestEstimator:
    def test_a_deep_estimator_around_the_onnx_net(self, exported):
        est, meta = load_exported(exported["estimator", "onnx"], threads=1)
        assert isinstance(est, DeepEstimator) and isinstance(est.model, OnnxHomographyNet)
        assert est.name == "deep-resnet18-onnx" and est.amp_dtype is None and meta["kind"] == "estimator"
        out = est.estimate(torch.rand(3, 3, 240, 320), torch.rand(3, 3, 240, 320))
        assert out.duv.shape == (3, 4, 2) and out.valid.all()
        with pytest.raises(ValueError, match="two \\(B, 3, H, W\\) batches"):
            est.model(torch.rand(1, 3, 60, 80), torch.rand(1, 3, 60, 82))


class TestErrors:
    def test_wrong_kind(self, exported):
        with pytest.raises(CheckpointError) as e:
            load_exported(exported["estimator", "onnx"], kind="predictor")
        assert "is an exported estimator, not a motion predictor" in one_line(e)
        with pytest.raises(CheckpointError) as e:
            load_exported(exported["residual", "torchscript"], kind="estimator")
        assert "is an exported motion predictor, not an estimator" in one_line(e)
        with pytest.raises(CheckpointError, match="is a TorchScript file"):
            OnnxPredictor(exported["residual", "torchscript"])

    def test_not_exported_models(self, predictor_ckpts, tmp_path):
        (tmp_path / "notes.txt").write_text("hello")
        with quiet_tracing():
            torch.onnx.export(torch.nn.Linear(2, 2), (torch.zeros(1, 2),), tmp_path / "foreign.onnx", dynamo=False)
        cases = {tmp_path / "missing.onnx": "no such exported model",
                 predictor_ckpts["plain"][0]: "is a PyTorch checkpoint, not an exported model",
                 tmp_path / "notes.txt": "not an exported model",
                 tmp_path / "foreign.onnx": "not an exported endomotion model (no metadata 'endomotion.meta')"}
        for path, want in cases.items():
            with pytest.raises(CheckpointError) as e:
                load_exported(path)
            assert want in one_line(e) and path.name in str(e.value)

    def test_onnxruntime_missing(self, exported, monkeypatch):
        monkeypatch.setitem(sys.modules, "onnxruntime", None)   # import onnxruntime raises ImportError
        with pytest.raises(UsageError) as e:
            OnnxPredictor(exported["residual", "onnx"])
        assert "onnxruntime is not installed" in one_line(e)
