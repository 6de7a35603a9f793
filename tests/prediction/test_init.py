"""How the predictor's ResNet starts (``init``): scratch unchanged, ImageNet weights from a file or torchvision's cache
(one-line error when not cached, no download), the estimator's network answering the last recall pair's motion."""

from __future__ import annotations

import hashlib

import pytest
import torch
import torchvision

from endomotion.errors import CheckpointError, ConfigError
from endomotion.estimation.deep import HomographyNet, load_weights_into, save_estimator
from endomotion.prediction.config import PredictorTrainConfig
from endomotion.prediction.initialise import imagenet_cache_path, initialise
from endomotion.prediction.model import MotionPredictor

from ..conftest import TINY

N = 4


@pytest.fixture(scope="module")
def resnet18_file(tmp_path_factory):
    """A torchvision ResNet-18 state dict (random weights, BN statistics made non-trivial) in a file."""
    torch.manual_seed(1)
    net = torchvision.models.resnet18(weights=None)
    with torch.no_grad():
        for m in net.modules():
            if isinstance(m, torch.nn.BatchNorm2d):
                m.running_mean.uniform_(-0.1, 0.1)
                m.running_var.uniform_(0.5, 1.5)
    p = tmp_path_factory.mktemp("imagenet") / "resnet18.pth"
    torch.save(net.state_dict(), p)
    return p


@pytest.fixture(scope="module")
def estimator_file(tmp_path_factory):
    """A ResNet-18 HomographyNet estimator checkpoint at 48x64 whose answers are a few px (not ~0)."""
    torch.manual_seed(2)
    net = HomographyNet("resnet18", fc_init_std=0.05)
    with torch.no_grad():
        net.backbone.fc.bias.uniform_(-2.0, 2.0)
        for m in net.modules():
            if isinstance(m, torch.nn.BatchNorm2d):
                m.running_mean.uniform_(-0.1, 0.1)
                m.running_var.uniform_(0.5, 1.5)
    p = tmp_path_factory.mktemp("estimator") / "est.pt"
    save_estimator(p, net, {"input_size": [48, 64]})
    return p


def one_line(e: pytest.ExceptionInfo) -> str:
    msg = str(e.value)
    assert msg and "\n" not in msg and "Traceback" not in msg
    return msg


class TestScratch:
    def test_default_is_unchanged(self):
        torch.manual_seed(0)
        a = MotionPredictor("resnet18", N, 2).state_dict()
        torch.manual_seed(0)
        m = MotionPredictor("resnet18", N, 2, init="scratch")
        assert m.init_source == {"init": "scratch", "init_weights": None, "init_sha256": None}
        b = m.state_dict()
        assert all(torch.equal(a[k], b[k]) for k in a)

    def test_config_validation(self):
        with pytest.raises(ConfigError, match="init must be one of scratch, imagenet, estimator, got 'vgg'"):
            PredictorTrainConfig(init="vgg")
        with pytest.raises(ConfigError, match="init_weights is set but init is scratch"):
            PredictorTrainConfig(init_weights="x.pt")
        with pytest.raises(ValueError, match="init must be one of"):
            MotionPredictor("resnet18", N, init="vgg")


class TestImagenet:
    @pytest.mark.parametrize("history", [False, True], ids=["images", "history"])
    def test_from_a_file(self, resnet18_file, history):
        sd = torch.load(resnet18_file, weights_only=True)
        m = MotionPredictor("resnet18", N, 1, history=history, init="imagenet", init_weights=resnet18_file)
        own = m.net.state_dict()
        for k in ("layer1.0.conv1.weight", "layer4.1.bn2.running_var", "bn1.bias", "layer3.0.downsample.0.weight"):
            assert torch.equal(own[k], sd[k])
        conv1 = own["conv1.weight"]
        assert conv1.shape == (64, 3 * N, 7, 7)
        for f in range(N):  # the ImageNet kernel on every frame, divided by N
            torch.testing.assert_close(conv1[:, 3 * f : 3 * f + 3], sd["conv1.weight"] / N, rtol=0, atol=0)
        last = m.head[-1] if history else m.net.fc
        assert torch.count_nonzero(last.bias) == 0 and last.weight.std() < 2e-3  # the regression init
        with torch.no_grad():  # N equal frames: ImageNet's first-layer response to that frame
            x = torch.rand(1, 3, 32, 32)
            torch.testing.assert_close(m.net.conv1(x.repeat(1, N, 1, 1)), torch.nn.functional.conv2d(
                x, sd["conv1.weight"], stride=2, padding=3), atol=1e-5, rtol=1e-5)
        assert m.init_source == {"init": "imagenet", "init_weights": "resnet18.pth",
                                 "init_sha256": hashlib.sha256(resnet18_file.read_bytes()).hexdigest()}

    def test_from_torchvision_cache(self, resnet18_file, tmp_path, monkeypatch):
        monkeypatch.setattr(torch.hub, "get_dir", lambda: str(tmp_path / "hub"))
        cached = imagenet_cache_path("resnet18")
        assert cached == tmp_path / "hub" / "checkpoints" / "resnet18-f37072fd.pth"
        cached.parent.mkdir(parents=True)
        cached.write_bytes(resnet18_file.read_bytes())
        m = MotionPredictor("resnet18", N, init="imagenet")
        sd = torch.load(resnet18_file, weights_only=True)
        assert torch.equal(m.net.layer2[0].conv2.weight, sd["layer2.0.conv2.weight"])
        assert m.init_source["init_weights"] == "resnet18-f37072fd.pth"

    def test_not_cached_is_one_line_and_never_downloads(self, tmp_path, monkeypatch):
        monkeypatch.setattr(torch.hub, "get_dir", lambda: str(tmp_path / "empty"))

        def no_network(*a, **k):
            raise AssertionError("tried to download")

        monkeypatch.setattr(torch.hub, "load_state_dict_from_url", no_network)
        monkeypatch.setattr(torch.hub, "download_url_to_file", no_network)
        with pytest.raises(CheckpointError) as e:
            MotionPredictor("resnet34", N, init="imagenet")
        msg = one_line(e)
        assert str(tmp_path / "empty" / "checkpoints" / "resnet34-b627a593.pth") in msg and "init_weights: PATH" in msg

    def test_wrong_architecture_is_one_line(self, resnet18_file, tmp_path):
        with pytest.raises(CheckpointError) as e:  # a ResNet-18 file for a ResNet-34
            MotionPredictor("resnet34", N, init="imagenet", init_weights=resnet18_file)
        assert one_line(e).startswith(f"{resnet18_file}: is not a torchvision resnet34 state dict (")
        bad = tmp_path / "bad.pth"
        torch.save({"conv1.weight": torch.zeros(3)}, bad)
        with pytest.raises(CheckpointError) as e:
            MotionPredictor("resnet18", N, init="imagenet", init_weights=bad)
        one_line(e)
        with pytest.raises(CheckpointError) as e:
            MotionPredictor("resnet18", N, init="imagenet", init_weights=tmp_path / "gone.pth")
        assert "no such file" in one_line(e)


class TestEstimator:
    def clip(self, size=(48, 64)):
        torch.manual_seed(3)
        c = torch.rand(2, N, 3, *size)
        c[:, -1] = torch.roll(c[:, -2], shifts=(2, 3), dims=(-2, -1))
        return c

    def test_starts_at_the_estimators_motion_of_the_last_pair(self, estimator_file):
        net = HomographyNet("resnet18")
        load_weights_into(net, estimator_file)
        m = MotionPredictor("resnet18", N, 1, init="estimator", init_weights=estimator_file).eval()
        clip = self.clip()
        with torch.no_grad():
            want = net.eval()(clip[:, -2], clip[:, -1])
            got = m(clip)
            other = clip.clone()
            other[:, : N - 2] = torch.rand_like(other[:, : N - 2])  # the earlier frames do not matter
            got_other = m(other)
        assert want.abs().max() > 0.5  # a real answer, not ~0
        torch.testing.assert_close(got[:, 0], want, atol=1e-4, rtol=0)
        torch.testing.assert_close(got_other[:, 0], want, atol=1e-4, rtol=0)
        conv1 = m.net.conv1.weight
        assert torch.count_nonzero(conv1[:, : 3 * (N - 2)]) == 0
        assert m.init_source["init"] == "estimator" and m.init_source["init_weights"] == "est.pt"

    def test_preview_and_history(self, estimator_file):
        net = HomographyNet("resnet18")
        load_weights_into(net, estimator_file)
        clip = self.clip()
        m2 = MotionPredictor("resnet18", N, 2, init="estimator", init_weights=estimator_file).eval()
        mh = MotionPredictor("resnet18", N, 1, history=True, init="estimator", init_weights=estimator_file).eval()
        with torch.no_grad():
            want = net.eval()(clip[:, -2], clip[:, -1])
            got = m2(clip)
            net.backbone.fc = torch.nn.Identity()
            feats = net(clip[:, -2], clip[:, -1]).view(2, -1)
            x = (clip.flatten(1, 2) - mh.mean) / mh.std
            torch.testing.assert_close(mh.net(x), feats, atol=1e-5, rtol=1e-5)  # the estimator's features
        torch.testing.assert_close(got[:, 0], want, atol=1e-4, rtol=0)   # M = 2: one step, then twice it
        torch.testing.assert_close(got[:, 1], 2 * want, atol=2e-4, rtol=0)
        assert torch.count_nonzero(mh.head[-1].bias) == 0  # the history head keeps its own init

    def test_shipped_estimator(self):
        from endomotion.estimation.deep import load_estimator
        from endomotion.estimation.registry import default_estimator_path

        est = load_estimator(default_estimator_path())
        assert est.model.backbone_name == "resnet18" and est.input_size == (120, 160)
        m = MotionPredictor("resnet18", N, 1, init="estimator").eval()
        clip = self.clip((120, 160))
        with torch.no_grad():
            torch.testing.assert_close(m(clip)[:, 0], est.model.eval()(clip[:, -2], clip[:, -1]), atol=1e-4, rtol=0)
        assert m.init_source["init_weights"] == default_estimator_path().name
        with pytest.raises(ConfigError) as e:  # the shipped estimator is a ResNet-18
            MotionPredictor("resnet34", N, init="estimator")
        assert "is a resnet18 estimator, the predictor's backbone is resnet34" in one_line(e)

    def test_not_an_estimator_is_one_line(self, resnet18_file, tmp_path):
        with pytest.raises(CheckpointError) as e:
            MotionPredictor("resnet18", N, init="estimator", init_weights=resnet18_file)
        one_line(e)
        with pytest.raises(CheckpointError):
            initialise(MotionPredictor("resnet18", N), "estimator", tmp_path / "gone.pt")


@pytest.mark.slow  # training end to end
def test_train_one_epoch_from_an_estimator(pred_db, estimator_file, tmp_path):
    from endomotion.prediction.checkpoint import load_predictor
    from endomotion.prediction.train import train_predictor

    cfg = {**TINY, "out_dir": str(tmp_path / "run"), "init": "estimator", "init_weights": str(estimator_file),
           "limit_train_batches": 2, "limit_val_batches": 1}
    run = train_predictor(pred_db, pred_db / "truth.parquet", cfg)
    model, meta = load_predictor(run / "predictor.pt")
    assert meta["init"] == "estimator" and meta["init_weights"] == "est.pt"
    assert meta["init_sha256"] == hashlib.sha256(estimator_file.read_bytes()).hexdigest()
    assert model.init_source["init"] == "scratch"  # loading reads the trained weights, not the source again
