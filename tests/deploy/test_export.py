"""export_model: ONNX and TorchScript graphs that reproduce the torch modules (predictors with and without history,
M = 2 with the Taylor composition inside the graph, the shipped estimator) at another batch size than traced, the
metadata they carry, its errors, and the `endomotion export` command."""

from __future__ import annotations

import json
import shutil

import pytest
import torch

from endomotion.cli import main
from endomotion.deploy import export as ex
from endomotion.deploy import export_model, load_exported, read_exported_meta
from endomotion.errors import CheckpointError, EndomotionError, UsageError
from endomotion.estimation.registry import default_estimator_path
from endomotion.geometry import mean_pairwise_distance

from .conftest import SIZE

TOL_PX = 0.01  # mean corner distance, px of the input size


def inputs(model, batch: int = 3, seed: int = 7):
    g = torch.Generator().manual_seed(seed)
    clip = torch.rand(batch, model.recall, 3, *SIZE, generator=g)
    hist = torch.randn(batch, model.recall - 1, 4, 2, generator=g) * 3 if model.history else None
    return clip, hist


def frame_pairs(batch: int = 2):
    """Consecutive real frames at 240x320 (the test crops beside the checkout), else smooth random texture and the
    same shifted by 5 px."""
    import numpy as np

    from ..conftest import SHARED_DATA

    p = SHARED_DATA / "endo_crops_240x320.npy"
    if p.is_file():
        x = torch.from_numpy(np.load(p)[: batch + 1]).permute(0, 3, 1, 2).float() / 255
        return x[:-1], x[1:]
    g = torch.Generator().manual_seed(3)
    a = torch.nn.functional.interpolate(torch.rand(batch, 3, 30, 40, generator=g), size=(240, 320), mode="bicubic",
                                        align_corners=False).clamp(0, 1)
    return a, torch.roll(a, 5, dims=-1)


class TestParity:
    @pytest.mark.parametrize(("name", "fmt"), [("residual", "onnx"), ("plain", "onnx"), ("preview2", "onnx"),
                                               ("residual", "torchscript")])
    def test_predictor(self, predictor_ckpts, exported, name, fmt):
        _, model = predictor_ckpts[name]
        runner, meta = load_exported(exported[name, fmt], threads=1)
        clip, hist = inputs(model, batch=3)               # traced at batch 1: the batch axis is dynamic
        with torch.no_grad():
            want = model(clip, hist)
        got = runner(clip, hist)
        assert got.shape == want.shape == (3, model.preview, 4, 2) and got.dtype == torch.float32
        assert want.abs().mean() > 0.5                      # outputs of pixels, not a trivial comparison
        assert mean_pairwise_distance(got, want).mean() <= TOL_PX
        assert meta["check_mpd_px"] <= TOL_PX

    @pytest.mark.parametrize("fmt", ["onnx", "torchscript"])
    def test_shipped_estimator(self, exported, fmt):
        from endomotion.estimation.deep import load_estimator

        torch_est = load_estimator(default_estimator_path(), amp=None, refine=1)
        exp_est, meta = load_exported(exported["estimator", fmt], threads=1, refine=1)
        assert exp_est.input_size == torch_est.input_size == (120, 160) and exp_est.refine == 1
        a, b = frame_pairs()
        want, got = torch_est.estimate(a, b), exp_est.estimate(a, b)
        assert got.valid.all() and got.duv.shape == (2, 4, 2)
        assert mean_pairwise_distance(got.duv, want.duv).mean() <= TOL_PX
        x = torch.nn.functional.interpolate(a, size=(96, 128), mode="bilinear", align_corners=True)
        with torch.no_grad():                               # the raw net at another size (ONNX: dynamic H, W)
            raw = mean_pairwise_distance(exp_est.model(x, x.flip(-1)), torch_est.model(x, x.flip(-1)))
        assert raw.mean() <= TOL_PX

    def test_dynamic_batch_axis(self, exported):
        import onnxruntime as ort

        s = ort.InferenceSession(str(exported["residual", "onnx"]), providers=["CPUExecutionProvider"])
        assert [i.name for i in s.get_inputs()] == ["clip", "history"] and s.get_outputs()[0].name == "duv"
        assert s.get_inputs()[0].shape == ["batch", 4, 3, *SIZE] and s.get_inputs()[1].shape == ["batch", 3, 4, 2]
        e = ort.InferenceSession(str(exported["estimator", "onnx"]), providers=["CPUExecutionProvider"])
        assert [i.name for i in e.get_inputs()] == ["img_t", "img_tn"]
        assert e.get_inputs()[0].shape == ["batch", 3, "height", "width"]


class TestMetadata:
    def test_predictor_round_trip(self, predictor_ckpts, exported):
        path, _ = predictor_ckpts["residual"]
        m = read_exported_meta(exported["residual", "onnx"])
        assert m["format"] == "endomotion-export" and m["version"] == 1 and m["kind"] == "predictor"
        assert m["backend"] == "onnx" and m["opset"] == ex.DEFAULT_OPSET
        assert m["inputs"] == ["clip", "history"] and m["outputs"] == ["duv"] and m["input_size"] == list(SIZE)
        assert {k: m[k] for k in ("backbone", "recall", "preview", "history", "residual", "dn", "dc", "fps", "sigma",
                                  "resolution", "convention")} == {
            "backbone": "resnet18", "recall": 4, "preview": 1, "history": True, "residual": 1, "dn": 2, "dc": 2,
            "fps": 25.0, "sigma": 1.25, "resolution": "240x320", "convention": "endomotion-duv-xy-v1"}
        assert m["checkpoint"]["name"] == "residual.pt" and m["checkpoint"]["sha256"] == ex.file_sha256(path)
        assert m["library_version"] and m["torch_version"] == torch.__version__
        ts = read_exported_meta(exported["residual", "torchscript"])
        skip = {"backend", "opset", "exported", "check_mpd_px"}
        assert {k: v for k, v in ts.items() if k not in skip} == {k: v for k, v in m.items() if k not in skip}
        assert read_exported_meta(exported["plain", "onnx"])["inputs"] == ["clip"]

    def test_where_it_is_stored(self, exported):
        import onnx

        props = {p.key: p.value for p in onnx.load(str(exported["estimator", "onnx"])).metadata_props}
        m = json.loads(props["endomotion.meta"])
        assert m["kind"] == "estimator" and m["input_size"] == [120, 160] and m["backbone"] == "resnet18"
        assert m["rho"] == 48.0 and m["inference"]["refine"] == 0 and "resolution" not in m
        assert m["checkpoint"]["sha256"] == ex.file_sha256(default_estimator_path())
        extra = {"meta.json": ""}
        with ex.quiet_tracing():
            torch.jit.load(str(exported["estimator", "torchscript"]), _extra_files=extra)
        assert json.loads(extra["meta.json"])["checkpoint"] == m["checkpoint"]


class TestErrors:
    def test_wrong_kind_and_output(self, predictor_ckpts, tmp_path):
        path, _ = predictor_ckpts["plain"]
        with pytest.raises(CheckpointError, match="is a motion predictor checkpoint, not an estimator checkpoint"):
            export_model(path, tmp_path / "x.onnx", kind="estimator")
        with pytest.raises(UsageError, match="is the checkpoint itself"):
            export_model(path, path)
        with pytest.raises(UsageError, match="unknown export format 'tflite'"):
            export_model(path, tmp_path / "x.tflite", "tflite")
        (tmp_path / "x.onnx").write_bytes(b"old")
        with pytest.raises(UsageError, match="exists"):
            export_model(path, tmp_path / "x.onnx")
        assert (tmp_path / "x.onnx").read_bytes() == b"old"

    def test_a_graph_that_differs_is_not_written(self, predictor_ckpts, tmp_path, monkeypatch):
        monkeypatch.setattr(ex, "CHECK_TOLERANCE_PX", -1.0)
        with pytest.raises(EndomotionError, match="export differs from the torch model"):
            export_model(predictor_ckpts["plain"][0], tmp_path / "x.ts", "torchscript")
        assert list(tmp_path.iterdir()) == []             # no output, no temporary file left


class TestCommand:
    def test_export_default_out_and_overwrite(self, predictor_ckpts, tmp_path, capsys):
        ckpt = shutil.copy(predictor_ckpts["plain"][0], tmp_path / "predictor.pt")
        assert main(["export", str(ckpt)]) == 0
        out = capsys.readouterr().out.strip().splitlines()
        assert len(out) == 1 and str(tmp_path / "predictor.onnx") in out[0] and "MB" in out[0]
        assert read_exported_meta(tmp_path / "predictor.onnx")["kind"] == "predictor"
        assert main(["export", str(ckpt)]) == 2                     # refuses to overwrite
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and err[0].startswith("error: ") and "exists" in err[0] and "--overwrite" in err[0]
        (tmp_path / "p.ts").write_bytes(b"old")
        assert main(["export", str(ckpt), "--format", "torchscript", "--out", str(tmp_path / "p.ts"),
                     "--overwrite"]) == 0
        assert read_exported_meta(tmp_path / "p.ts")["backend"] == "torchscript"

    @pytest.mark.parametrize("what", ["missing", "text", "exported"])
    def test_bad_input_is_one_line(self, exported, tmp_path, capsys, what):
        path = {"missing": tmp_path / "missing.pt", "text": tmp_path / "notes.txt",
                "exported": exported["residual", "torchscript"]}[what]
        if what == "text":
            path.write_text("not a checkpoint\n")
        assert main(["export", str(path), "--out", str(tmp_path / "x.onnx")]) == 1
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and err[0].startswith("error: ") and path.name in err[0], err
        assert not (tmp_path / "x.onnx").exists()
