"""The live loop's two-graph onnxruntime predictor: exported and checked on a first start, read from the cache on
the next without building a torch model, the same predictions as torch either way."""

from __future__ import annotations

import pytest
import torch

from endomotion.live.split import OnnxImageBranchPredictor, cache_paths
from endomotion.prediction.checkpoint import load_predictor, save_predictor
from endomotion.prediction.model import MotionPredictor, predict

SIZE = (48, 64)


@pytest.mark.parametrize("history", [True, False])
def test_export_then_cached_start(tmp_path, monkeypatch, history):
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    torch.manual_seed(0)
    ck = tmp_path / "p.pt"
    model = MotionPredictor("resnet18", 4, 1, history=history, residual=1 if history else None)
    save_predictor(ck, model, {"dn": 2, "dc": 2, "input_size": list(SIZE), "sigma": 1.0, "fps": 25.0})
    ref, _ = load_predictor(ck)
    clip = torch.rand(2, 4, 3, *SIZE)
    hist = torch.randn(2, 3, 4, 2) * 4 if history else None
    with torch.no_grad():
        want = predict(ref, clip, hist, SIZE)
    first, meta = OnnxImageBranchPredictor.from_checkpoint(ck, threads=1)
    assert not first.cached and meta["input_size"] == list(SIZE)
    branch, head = cache_paths(ck, SIZE)
    assert branch.is_file() and head.is_file() == history

    import endomotion.prediction.checkpoint as pc

    def no_model(*a, **k):
        raise AssertionError("a cached start builds no torch model")

    monkeypatch.setattr(pc, "build_predictor", no_model)
    second, _ = OnnxImageBranchPredictor.from_checkpoint(ck, threads=1)
    assert second.cached and (second.recall, second.history) == (4, history)
    for p in (first, second):
        got = predict(p, clip, hist, SIZE)
        assert float((got - want).abs().max()) < 1e-3
        feats = p.image_features(clip)
        assert torch.allclose(predict(p, clip, hist, SIZE, features=feats), got)
    with pytest.raises(ValueError, match="graphs run at"):
        second.from_features(second.image_features(clip), hist, (96, 128))
