"""Small predictors with random weights (ResNet-18 at 48x64, N = 4) saved with ``save_predictor``, the shipped
estimator, and their exports, made once per session (each export takes a few seconds on 2 cores)."""

from __future__ import annotations

import pytest
import torch

PREDICTORS = {  # name: (preview, history, residual)
    "residual": (1, True, 1),
    "plain": (1, False, None),
    "preview2": (2, True, 1),
}
SIZE = (48, 64)


@pytest.fixture(scope="session")
def predictor_ckpts(tmp_path_factory):
    """``{name: (path, model)}``: predictors whose last layer is initialised wide enough (std 0.05) that their
    outputs are pixels, not hundredths."""
    from endomotion.prediction.checkpoint import save_predictor
    from endomotion.prediction.model import MotionPredictor

    d = tmp_path_factory.mktemp("predictors")
    out = {}
    for i, (name, (preview, history, residual)) in enumerate(PREDICTORS.items()):
        torch.manual_seed(i)
        m = MotionPredictor("resnet18", 4, preview, history=history, residual=residual, fc_init_std=0.05).eval()
        path = save_predictor(d / f"{name}.pt", m, {"input_size": list(SIZE), "dn": 2, "dc": 2, "sigma": 1.25,
                                                     "fps": 25.0})
        out[name] = (path, m)
    return out


@pytest.fixture(scope="session")
def exported(predictor_ckpts, tmp_path_factory):
    """``{(name, format): path}`` for the predictors (ONNX all, TorchScript the first) and the shipped estimator
    (``("estimator", format)``)."""
    from endomotion.deploy import export_model
    from endomotion.estimation.registry import default_estimator_path

    d = tmp_path_factory.mktemp("exported")
    out = {}
    for name, (path, _) in predictor_ckpts.items():
        for fmt in ("onnx", "torchscript") if name == "residual" else ("onnx",):
            out[name, fmt] = export_model(path, d / f"{name}.{fmt}", fmt)
    for fmt in ("onnx", "torchscript"):
        out["estimator", fmt] = export_model(default_estimator_path(), d / f"estimator.{fmt}", fmt)
    return out
