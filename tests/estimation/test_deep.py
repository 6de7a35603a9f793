"""Deep estimator: network, estimator wrapper, checkpoints, the authors' TorchScript adapter, loss, training."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest
import torch
import torch.nn.functional as F
from torch import nn

from endomotion.errors import ConfigError, EndomotionError
from endomotion.estimation.base import Estimator
from endomotion.estimation import deep as deep_mod
from endomotion.estimation.deep import (
    CONVENTION,
    DeepEstimator,
    HomographyNet,
    authors_duv_to_duv,
    duv_to_authors_duv,
    homography_net,
    homography_net18,
    load_authors_torchscript,
    load_estimator,
    load_weights_into,
    resize_for_net,
    save_estimator,
)
from endomotion.estimation.pairs import PairSynthesisConfig, make_batch
from endomotion.estimation.train import EstimatorModule, EstimatorTrainConfig, estimator_loss, train_estimator
from endomotion.geometry import homography_to_duv, invert_duv, rescale_duv
from endomotion.io.store import FrameStore, FrameWriter, VideoEntry

SHARED_DATA = Path(__file__).resolve().parents[2] / ".." / "shared" / "data"


def scene_frames(n: int = 20) -> np.ndarray:
    p = SHARED_DATA / "endo_crops_240x320.npy"
    if p.is_file():
        return np.load(p)[:n]
    g = torch.Generator().manual_seed(0)
    img = F.interpolate(torch.rand(n, 3, 6, 8, generator=g), size=(240, 320), mode="bicubic", align_corners=False)
    return (img.clamp(0, 1) * 255).round().to(torch.uint8).permute(0, 2, 3, 1).numpy().copy()


def to_tensor(frames: np.ndarray) -> torch.Tensor:
    return torch.from_numpy(frames).permute(0, 3, 1, 2).contiguous()


class ConstNet(nn.Module):
    """Stands in for a HomographyNet: a fixed duv at whatever size it sees; records the sizes."""

    backbone_name = "fake"

    def __init__(self, duv: torch.Tensor):
        super().__init__()
        self.register_buffer("duv", duv.view(1, 4, 2))
        self.seen: list[tuple[int, ...]] = []

    def forward(self, a, b):
        self.seen.append(tuple(a.shape))
        return self.duv.expand(a.shape[0], 4, 2).clone()


# ------------------------------------------------------------------------------------------------ network
@pytest.mark.parametrize("backbone", ["resnet18", "resnet34", "resnet50"])
def test_model_shapes(backbone):
    torch.manual_seed(0)
    net = homography_net(backbone).eval()
    assert net.backbone.conv1.in_channels == 6 and net.backbone.fc.out_features == 8
    x = torch.rand(2, 3, 64, 80)
    with torch.no_grad():
        out = net(x, x.flip(-1))
    assert out.shape == (2, 4, 2) and out.dtype == torch.float32
    with torch.no_grad():
        start = net.train()(x, x.flip(-1))                        # as training starts (batch statistics)
    assert start.abs().max() < 0.5                                # last layer starts near zero: ~identity
    assert not any(k in net.state_dict() for k in ("mean", "std"))  # normalisation constants are not state
    with pytest.raises(ValueError):
        HomographyNet("vgg16")


def test_deep_estimator_rescales_to_the_callers_resolution():
    duv = torch.zeros(4, 2)
    duv[:, 0] = 5.0                                              # a pan right by 5 px at the net's size
    duv[2, 1] = -2.0
    net = ConstNet(duv)
    est = DeepEstimator(net, input_size=(120, 160), batch_size=2, channels_last=False)
    assert isinstance(est, Estimator)
    a = torch.rand(5, 3, 240, 320)
    out = est.estimate(a, a)
    assert all(s[-2:] == (120, 160) for s in net.seen) and [s[0] for s in net.seen] == [2, 2, 1]
    assert out.duv.shape == (5, 4, 2) and out.valid.all()
    assert torch.allclose(out.duv[:, :, 0], torch.full((5, 4), 5.0 * 319 / 159))
    assert torch.allclose(out.duv[:, 2, 1], torch.full((5,), -2.0 * 239 / 119))
    assert torch.allclose(out.duv, rescale_duv(duv.expand(5, 4, 2), (120, 160), (240, 320)))
    net.seen.clear()
    out = est.estimate(a[:, :, :120, :160], a[:, :, :120, :160])   # at the net's size: no resize, no scaling
    assert torch.allclose(out.duv, duv.expand(5, 4, 2))
    nan = ConstNet(torch.full((4, 2), float("nan")))
    bad = DeepEstimator(nan, input_size=(60, 80), channels_last=False).estimate(a[:2], a[:2])
    assert not bad.valid.any() and torch.isnan(bad.duv).all()


class HalfShiftNet(nn.Module):
    """Measures the translation of a bright blob (intensity centroids) and reports half of it: a deliberately
    weak estimator whose refinement has a known answer (1 - 0.5 ** (refine + 1) of the true shift)."""

    backbone_name = "fake"

    def forward(self, a, b):
        def centroid(img):
            w = img.sum(1)                                       # (n, h, w)
            ys, xs = torch.meshgrid(torch.arange(w.shape[1], dtype=w.dtype), torch.arange(w.shape[2], dtype=w.dtype),
                                    indexing="ij")
            m = w.sum((1, 2))
            return torch.stack([(w * xs).sum((1, 2)) / m, (w * ys).sum((1, 2)) / m], dim=-1)

        shift = 0.5 * (centroid(a) - centroid(b))               # duv of a translation: c_a - c_b
        return shift[:, None, :].expand(-1, 4, 2).contiguous()


def blob_pair(shift_xy, size=(60, 80), sigma=4.0):
    """Frame t with a Gaussian blob at the centre; frame t+dn after the camera moved by shift (scene moves -shift)."""
    h, w = size
    ys, xs = torch.meshgrid(torch.arange(h, dtype=torch.float32), torch.arange(w, dtype=torch.float32), indexing="ij")
    def img(cx, cy):
        g = torch.exp(-((xs - cx) ** 2 + (ys - cy) ** 2) / (2 * sigma**2))
        return g.expand(1, 3, h, w).clone()
    cx, cy = (w - 1) / 2, (h - 1) / 2
    return img(cx, cy), img(cx - shift_xy[0], cy - shift_xy[1])


@pytest.mark.parametrize("refine", [0, 1, 2, 3])
def test_refinement_composes_residuals_known_answer(refine):
    shift = (8.0, -4.0)
    a, b = blob_pair(shift)
    est = DeepEstimator(HalfShiftNet(), input_size=(60, 80), channels_last=False, refine=refine)
    out = est.estimate(a, b)
    expect = torch.tensor(shift) * (1 - 0.5 ** (refine + 1))
    assert out.valid.all()
    assert torch.allclose(out.duv[0], expect.expand(4, 2), atol=0.05), (out.duv[0], expect)


def test_refinement_keeps_invalid_pairs_invalid_and_rejects_negative_passes():
    nan = ConstNet(torch.full((4, 2), float("nan")))
    a = torch.rand(2, 3, 60, 80)
    out = DeepEstimator(nan, input_size=(60, 80), channels_last=False, refine=2).estimate(a, a)
    assert not out.valid.any() and torch.isnan(out.duv).all()
    assert len(nan.seen) == 3                                    # every pass ran, none produced a number
    with pytest.raises(ValueError, match="refine"):
        DeepEstimator(nan, input_size=(60, 80), refine=-1)


def test_forward_is_torchvisions_and_the_head_stays_float32_under_autocast():
    torch.manual_seed(0)
    net = homography_net18().eval()
    with torch.no_grad():
        net.backbone.fc.weight.normal_(std=0.05)
        net.backbone.fc.bias.uniform_(-30, 30)                   # outputs of tens of pixels
    a, b = torch.rand(2, 3, 64, 80), torch.rand(2, 3, 64, 80)
    with torch.no_grad():
        x = (torch.cat([a, b], 1) - net.mean) / net.std
        assert torch.allclose(net(a, b), net.backbone(x).view(-1, 4, 2), atol=1e-5)
        ref = net(a, b)
        with torch.autocast("cpu", dtype=torch.bfloat16):
            low = net(a, b)
    assert low.dtype == torch.float32
    assert (low - ref).abs().max() < 0.5 and not torch.equal(low, ref)   # bf16 body, float32 head


def test_autocast_choice(monkeypatch):
    cpu, cuda = torch.device("cpu"), torch.device("cuda")
    pick = deep_mod._autocast_dtype
    assert pick(None, cpu) is None and pick("none", cpu) is None
    assert pick("bf16", cpu) is torch.bfloat16 and pick("fp16", cpu) is None     # fp16 autocast: CUDA only
    monkeypatch.setattr(deep_mod, "cpu_has_native_bf16", lambda: False)
    assert pick("auto", cpu) is None                             # emulated bf16 would be slower than float32
    monkeypatch.setattr(deep_mod, "cpu_has_native_bf16", lambda: True)
    assert pick("auto", cpu) is torch.bfloat16
    assert pick("fp16", cuda) is torch.float16
    with pytest.raises(ValueError, match="amp"):
        pick("int4", cpu)
    assert isinstance(deep_mod.cpu_has_native_bf16(), bool)


def test_inference_recommendation_is_validated():
    with pytest.raises(ConfigError, match="inference_amp"):
        EstimatorTrainConfig(inference_amp="int8")
    with pytest.raises(ConfigError, match="inference_refine"):
        EstimatorTrainConfig(inference_refine=-1)
    with pytest.raises(ConfigError, match="camera_shading"):
        EstimatorTrainConfig(camera_shading=1.5)
    assert EstimatorTrainConfig(camera_shading=0.7).synthesis().camera_shading == 0.7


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


def test_resize_for_net_maps_corner_pixels_to_corner_pixels():
    ramp = torch.arange(320.0).view(1, 1, 1, 320).expand(1, 1, 240, 320).contiguous()
    small = resize_for_net(ramp, (120, 160))
    i = torch.arange(10, 150)
    assert torch.allclose(small[0, 0, 60, i], i * 319 / 159, atol=1e-3)   # x' = x (W'-1)/(W-1) inside


# ------------------------------------------------------------------------------------------------ checkpoints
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


# ------------------------------------------------------------------------------------------------ authors' model
class FakeAuthorsNet(nn.Module):
    """A traced stand-in for h_est_48_resnet_34: ``forward(img, wrp)`` -> a fixed (row, col) duv times
    ``mean(wrp) - mean(img)`` (so swapping the arguments flips the sign)."""

    def __init__(self, duv_rc: torch.Tensor):
        super().__init__()
        self.register_buffer("d", duv_rc.view(1, 4, 2).float())

    def forward(self, img, wrp):
        s = (wrp.mean(dim=(1, 2, 3)) - img.mean(dim=(1, 2, 3))).view(-1, 1, 1)
        return self.d * s


def _trace(module, path):
    ex = (torch.zeros(1, 3, 240, 320), torch.ones(1, 3, 240, 320))
    torch.jit.trace(module.eval(), ex).save(str(path))
    return path


@pytest.mark.filterwarnings("ignore::FutureWarning")  # torch.jit.trace/load are deprecated in torch 2.x
def test_authors_torchscript_adapter_converts_to_our_convention(tmp_path):
    zeros, ones = torch.zeros(2, 3, 240, 320), torch.ones(2, 3, 240, 320)
    # pan right by 7 px: their duv is (row, col) = (0, 7) at every corner; ours is (x, y) = (7, 0)
    pan = torch.tensor([[0.0, 7.0]] * 4)
    est = load_authors_torchscript(_trace(FakeAuthorsNet(pan), tmp_path / "pan.pt"))
    assert isinstance(est, Estimator)
    out = est.estimate(zeros, ones)                              # img_t first, img_tn second
    expect = torch.tensor([[7.0, 0.0]] * 4).expand(2, 4, 2)
    assert out.valid.all() and torch.allclose(out.duv, expect, atol=1e-4)
    assert torch.allclose(est.estimate(ones, zeros).duv, -expect, atol=1e-4)   # argument order matters
    big = est.estimate(torch.zeros(1, 3, 480, 640), torch.ones(1, 3, 480, 640)).duv
    assert torch.allclose(big[..., 0], torch.full((1, 4), 7.0 * 639 / 319), atol=1e-3)   # rescaled

    # a zoom with rotation: their W/H corners differ from ours, the motion must not
    c, s, k = math.cos(0.05), math.sin(0.05), 1.1
    cx, cy = 159.5, 119.5
    A = torch.tensor([[k * c, -k * s, 0.0], [k * s, k * c, 0.0], [0.0, 0.0, 1.0]], dtype=torch.float64)
    T = torch.tensor([[1, 0, cx], [0, 1, cy], [0, 0, 1]], dtype=torch.float64)
    H = T @ A @ torch.linalg.inv(T)
    H[0, 2] += 3.0
    ours = homography_to_duv(H[None], (240, 320)).float()
    theirs = duv_to_authors_duv(ours)
    assert not torch.allclose(theirs.flip(-1), ours, atol=0.05)   # naive flipping would be wrong
    assert torch.allclose(authors_duv_to_duv(theirs), ours, atol=1e-3)
    est = load_authors_torchscript(_trace(FakeAuthorsNet(theirs[0]), tmp_path / "zoom.pt"))
    assert torch.allclose(est.estimate(zeros, ones).duv, ours.expand(2, 4, 2), atol=1e-3)

    with pytest.raises(EndomotionError):
        load_authors_torchscript(tmp_path / "nope.pt")
    (tmp_path / "text.pt").write_text("nope")
    with pytest.raises(EndomotionError):
        load_authors_torchscript(tmp_path / "text.pt")
    with pytest.raises(EndomotionError, match="TorchScript"):
        load_estimator(tmp_path / "pan.pt")


# ------------------------------------------------------------------------------------------------ loss
def _motions(n=6, seed=0):
    g = torch.Generator().manual_seed(seed)
    return (torch.rand(n, 4, 2, generator=g) * 2 - 1) * 30


def test_loss_is_zero_for_a_perfect_prediction():
    duv = _motions()
    size = (240, 320)
    out = estimator_loss(duv, invert_duv(duv, size), duv, size, w_consistency=1.0)
    assert set(out) == {"loss", "mpd", "mpd_backward", "consistency"}
    for v in out.values():
        assert float(v) < 1e-3


def test_consistency_uses_the_exact_inverse():
    duv = _motions()
    size = (240, 320)
    naive = estimator_loss(duv, -duv, duv, size, w_forward=0, w_backward=0, w_consistency=1.0)
    assert float(naive["consistency"]) > 0.5                      # -duv is not the inverse of a homography
    assert float(naive["mpd_backward"]) > 0.5                     # ... nor the backward target
    exact = torch.linalg.vector_norm(-duv - invert_duv(duv, size), dim=-1).mean()
    assert float(naive["mpd_backward"]) == pytest.approx(float(exact), rel=1e-4)
    pf = duv.clone().requires_grad_(True)
    pb = (invert_duv(duv, size) + 1.0).requires_grad_(True)
    out = estimator_loss(pf, pb, duv, size, w_consistency=1.0)
    out["loss"].backward()
    assert torch.isfinite(pf.grad).all() and pf.grad.abs().sum() > 0   # consistency reaches both predictions
    assert torch.isfinite(pb.grad).all() and pb.grad.abs().sum() > 0


def test_overfit_one_batch():
    torch.manual_seed(0)
    frames = to_tensor(scene_frames(8))
    size = (40, 56)
    a, b, duv = make_batch(frames[:4], frames[4:], torch.Generator().manual_seed(0), PairSynthesisConfig(out_size=size))
    net = homography_net18()
    opt = torch.optim.AdamW(net.parameters(), lr=1e-3)
    losses = []
    for _ in range(25):
        pred = net(torch.cat([a, b]), torch.cat([b, a]))
        out = estimator_loss(pred[:4], pred[4:], duv, size)
        opt.zero_grad()
        out["loss"].backward()
        opt.step()
        losses.append(float(out["loss"].detach()))
    assert losses[-1] < 0.4 * losses[0], losses


# ------------------------------------------------------------------------------------------------ training
@pytest.mark.filterwarnings("ignore::DeprecationWarning")
def test_train_estimator_tiny_run(tmp_path):
    frames = scene_frames(20)
    db = tmp_path / "db"
    with FrameWriter(db / "frames" / "still_000.jpgs") as w:
        for f in frames:
            w.append(f)
    FrameStore.write_manifest(db, [VideoEntry("still_000", "", 25.0, len(frames), extra={"synth": {"camera": "still"}})])
    cfg = EstimatorTrainConfig(backbone="resnet18", input_size=(60, 80), epochs=2, steps_per_epoch=3, batch_size=4,
                               val_steps=1, num_workers=0, accelerator="cpu", devices=1, precision="32",
                               progress_bar=False, out_dir=str(tmp_path / "run"), half_export=True)
    path = train_estimator(db, None, cfg, command="pytest tiny")
    assert path == tmp_path / "run" / "estimator.pt" and path.is_file()
    est = load_estimator(path)
    meta = est.meta
    assert meta["backbone"] == "resnet18" and meta["input_size"] == [60, 80] and meta["rho"] == 48.0
    assert meta["convention"] == CONVENTION and meta["command"] == "pytest tiny"
    assert meta["trained_on"]["videos"] == 1 and meta["trained_on"]["frames"] == 20
    assert meta["metrics"]["val_mpd"] is not None and meta["metrics"]["global_step"] == 6
    x = to_tensor(frames[:2]).float() / 255
    out = est.estimate(x, x.flip(0))
    assert out.duv.shape == (2, 4, 2) and out.valid.all()
    last = tmp_path / "run" / "checkpoints" / "last.ckpt"
    assert torch.load(last, weights_only=True, map_location="cpu")["global_step"] == 6   # resumable, plain data
    assert load_estimator(last).input_size == (60, 80)           # Lightning checkpoints load too
    assert (tmp_path / "run" / "logs").is_dir()
    assert torch.are_deterministic_algorithms_enabled() is False  # global state restored
    assert not Path(meta["trained_on"]["db"]).is_absolute()      # no absolute paths in shipped metadata

    # fine-tuning: a second run starts from the first one's weights
    assert meta["inference"] == {"amp": None, "refine": 0} and est.refine == 0
    ft = dataclasses.replace(cfg, out_dir=str(tmp_path / "ft"), init_weights=str(path), epochs=1, rho=24.0,
                             inference_amp="bf16", inference_refine=1)
    module = EstimatorModule(ft)
    assert all(torch.allclose(v, module.model.state_dict()[k]) for k, v in est.model.state_dict().items())
    ft_path = train_estimator(db, None, ft, command="pytest ft")
    ft_est = load_estimator(ft_path)
    ft_meta = ft_est.meta
    assert ft_meta["inference"] == {"amp": "bf16", "refine": 1} and ft_est.refine == 1   # the recommendation applies
    assert ft_meta["init_weights"] == "estimator.pt"            # outside the working directory: its name only
    assert ft_meta["rho"] == 24.0 and ft_meta["metrics"]["global_step"] == 3
    with pytest.raises(EndomotionError, match="resnet18 estimator"):
        EstimatorModule(dataclasses.replace(ft, backbone="resnet34"))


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
