"""Estimator checkpoints: round trip (full and half), Lightning checkpoints, inference recommendations,
fine-tuning init, one-line errors, and the shipped weights."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from endomotion.errors import EndomotionError
from endomotion.estimation.deep import (
    CONVENTION,
    homography_net,
    homography_net18,
    load_estimator,
    load_weights_into,
    read_checkpoint,
    save_estimator,
)


@pytest.mark.slow
def test_checkpoint_recommends_inference_settings(tmp_path):
    net = homography_net18()
    p = save_estimator(tmp_path / "e.pt", net, {"input_size": (60, 80), "inference": {"amp": "bf16", "refine": 1}})
    e = load_estimator(p)
    assert e.refine == 1 and e.amp == "bf16" and e.amp_dtype is torch.bfloat16
    e = load_estimator(p, amp=None, refine=0)                    # the caller overrides
    assert e.refine == 0 and e.amp_dtype is None
    plain = load_estimator(save_estimator(tmp_path / "plain.pt", net, {"input_size": (60, 80)}))
    assert plain.refine == 0 and plain.amp_dtype is None          # no recommendation: float32, one pass
    bad = save_estimator(tmp_path / "bad.pt", net, {"inference": {"refine": -1}})
    with pytest.raises(EndomotionError, match="refine"):
        load_estimator(bad)


def test_load_weights_into_checks_the_backbone(tmp_path):
    torch.manual_seed(0)
    src = homography_net18()
    p = save_estimator(tmp_path / "r18.pt", src, {"rho": 32.0})
    dst = homography_net18()
    assert load_weights_into(dst, p)["rho"] == 32.0
    assert all(torch.equal(v, dst.state_dict()[k]) for k, v in src.state_dict().items())
    with pytest.raises(EndomotionError, match="resnet18 estimator.*resnet34"):
        load_weights_into(homography_net("resnet34"), p)



@pytest.mark.slow
def test_save_load_round_trip_full_and_half(tmp_path):
    torch.manual_seed(0)
    net = homography_net18().eval()
    with torch.no_grad():                                         # make the output non-trivial
        net.backbone.fc.weight.normal_(std=0.05)
        net.backbone.fc.bias.uniform_(-3, 3)
    x, y = torch.rand(2, 3, 120, 160), torch.rand(2, 3, 120, 160)
    with torch.no_grad():
        ref = net(x, y)
    meta = {"input_size": (120, 160), "rho": 48.0, "trained_on": "test", "command": "pytest", "metrics": {"val_mpd": 1.5}}
    full = save_estimator(tmp_path / "full.pt", net, meta)
    half = save_estimator(tmp_path / "half.pt", net, meta, half=True)
    raw = torch.load(half, weights_only=True)
    assert raw["format"] == "endomotion-estimator" and raw["version"] == 1
    assert raw["meta"]["convention"] == CONVENTION == "endomotion-duv-xy-v1"
    assert raw["meta"]["backbone"] == "resnet18" and raw["meta"]["input_size"] == [120, 160]
    assert raw["state_dict"]["backbone.fc.weight"].dtype == torch.float16
    assert half.stat().st_size <= 25e6 < full.stat().st_size
    assert not list(tmp_path.glob(".*tmp*"))                      # atomic write left nothing behind

    e_full, e_half = load_estimator(full), load_estimator(half)
    assert e_full.input_size == (120, 160) and e_full.meta["metrics"]["val_mpd"] == 1.5
    assert torch.allclose(e_full.estimate(x, y).duv, ref, atol=1e-4)
    assert torch.allclose(e_half.estimate(x, y).duv, ref, atol=0.05, rtol=0.02)
    assert next(e_half.model.parameters()).dtype == torch.float32
    assert load_estimator(full, input_size=(60, 80)).input_size == (60, 80)

    # a Lightning-style checkpoint (keys prefixed "model.")
    lt = {"state_dict": {f"model.{k}": v for k, v in net.state_dict().items()},
          "hyper_parameters": {"config": {"backbone": "resnet18", "input_size": [120, 160]}}, "epoch": 3}
    torch.save(lt, tmp_path / "lightning.ckpt")
    e_lt = load_estimator(tmp_path / "lightning.ckpt")
    assert e_lt.input_size == (120, 160) and torch.allclose(e_lt.estimate(x, y).duv, ref, atol=1e-4)


def test_bad_checkpoints_raise_one_line_errors(tmp_path):
    net = homography_net18()
    sd = net.state_dict()
    cases = {}
    cases["missing.pt"] = None
    (tmp_path / "text.pt").write_text("this is not a checkpoint\n")
    cases["text.pt"] = "not a PyTorch"
    torch.save({"format": "something-else", "version": 1, "state_dict": {}, "meta": {}}, tmp_path / "format.pt")
    cases["format.pt"] = "format"
    torch.save({"format": "endomotion-estimator", "version": 99, "state_dict": {}, "meta": {}}, tmp_path / "version.pt")
    cases["version.pt"] = "version"
    torch.save({"weights": sd}, tmp_path / "nokey.pt")
    cases["nokey.pt"] = "format key"
    wrong = dict(sd)
    wrong["backbone.fc.weight"] = torch.zeros(6, 512)
    torch.save({"format": "endomotion-estimator", "version": 1, "state_dict": wrong,
                "meta": {"backbone": "resnet18"}}, tmp_path / "shape.pt")
    cases["shape.pt"] = "wrong shape"
    fewer = {k: v for k, v in sd.items() if not k.startswith("backbone.layer4")}
    torch.save({"format": "endomotion-estimator", "version": 1, "state_dict": fewer,
                "meta": {"backbone": "resnet18"}}, tmp_path / "keys.pt")
    cases["keys.pt"] = "missing"
    torch.save({"format": "endomotion-estimator", "version": 1, "state_dict": sd,
                "meta": {"backbone": "resnet34"}}, tmp_path / "backbone.pt")
    cases["backbone.pt"] = "does not fit"
    torch.save({"format": "endomotion-estimator", "version": 1, "state_dict": sd, "meta": {"backbone": "resnet18"},
                "extra": Path("x")}, tmp_path / "pickled.pt")             # a pickled object: refused by weights_only
    cases["pickled.pt"] = "not a PyTorch"
    for name, needle in cases.items():
        with pytest.raises(EndomotionError) as e:
            load_estimator(tmp_path / name)
        msg = str(e.value)
        assert "\n" not in msg and name in msg
        if needle:
            assert needle in msg, msg



def test_shipped_estimator_measures_pans_under_a_camera_fixed_vignette():
    """The shipped weights on procedural tissue: pans of 20 px keep (nearly) their size under a static vignette
    (the synthetic camera's, darkening 35 % at the rim). Before camera-fixed shading augmentation the vignette cut
    them by another 11 % (docs/estimator.md)."""
    from endomotion.data.synth.texture import _procedural_world
    from endomotion.estimation.registry import make_estimator
    from endomotion.evaluation.bench import motion_gain

    worlds = np.stack([_procedural_world((300, 400), np.random.default_rng(s), 1.0) for s in range(4)])
    big = torch.from_numpy(worlds).permute(0, 3, 1, 2).float() / 255
    yy, xx = torch.meshgrid(torch.arange(240.0) - 119.5, torch.arange(320.0) - 159.5, indexing="ij")
    vignette = 1 - 0.35 * ((yy**2 + xx**2).sqrt() / 200.0).clamp(0, 1) ** 2.5
    est = make_estimator("deep")
    gains = []
    for shade in (torch.ones(240, 320), vignette):
        duv, truth = [], []
        for du, dv in [(20, 0), (-20, 0), (0, 20), (0, -20), (14, 14)]:
            a = big[:, :, 30:270, 40:360] * shade
            b = big[:, :, 30 + dv:270 + dv, 40 + du:360 + du] * shade   # b's window: a's shifted by (du, dv)
            duv.append(est.estimate(a, b).duv)
            truth.append(torch.tensor([du, dv], dtype=torch.float32).expand(len(a), 4, 2))
        gain, n = motion_gain(torch.cat(duv), torch.cat(truth))
        assert n == 20
        gains.append(gain)
    plain, shaded = gains
    # measured: 0.92 and 0.88 (stage 2, before the augmentation: 0.90 and 0.80)
    assert 0.85 < plain < 1.1 and shaded > 0.84 and shaded / plain > 0.93, gains


def test_shipped_checkpoint_loads_as_before():
    """The shipped file (format endomotion-estimator, version 1) reads as it did before models/checkpoint.py:
    same metadata, same recommendation, same weights (hash computed on the code before the refactor)."""
    import hashlib

    from endomotion.estimation.registry import default_estimator_path

    p = default_estimator_path()
    raw = torch.load(p, weights_only=True)
    assert raw["format"] == "endomotion-estimator" and raw["version"] == 1
    sd, meta = read_checkpoint(p)
    assert meta["backbone"] == "resnet18" and meta["input_size"] == [120, 160] and meta["convention"] == CONVENTION
    est = load_estimator(p)
    assert est.input_size == (120, 160) and (est.amp, est.refine) == ("auto", 0) and est.name == "deep-resnet18"
    h = hashlib.sha256()
    for k, v in sorted(est.model.state_dict().items()):
        h.update(k.encode())
        h.update(v.contiguous().numpy().tobytes())
    assert h.hexdigest()[:16] == "973a6298d99f14c1"
