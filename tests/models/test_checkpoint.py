"""The shared checkpoint format: round trip, version/format/kind/convention checks naming the field, Lightning
checkpoints of both kinds, weights_only refusal of pickled objects, and the one state-dict check."""

from __future__ import annotations

from collections import OrderedDict
from pathlib import Path

import numpy as np
import pytest
import torch
from torch import nn

from endomotion.errors import CheckpointError, EndomotionError
from endomotion.models.checkpoint import (
    CHECKPOINT_KINDS,
    CHECKPOINT_VERSION,
    CONVENTION,
    check_state_dict,
    checkpoint_kind,
    load_state_dict_checked,
    plain,
    read_checkpoint,
    save_checkpoint,
)


def tiny() -> nn.Module:
    torch.manual_seed(0)
    return nn.Sequential(nn.Linear(4, 3), nn.ReLU(), nn.Linear(3, 2))


def one_line_error(path: Path, kind: str = "estimator") -> str:
    with pytest.raises(CheckpointError) as e:
        read_checkpoint(path, kind)
    msg = str(e.value)
    assert isinstance(e.value, EndomotionError) and "\n" not in msg and path.name in msg, msg
    return msg


def lightning(sd: dict, config: dict, **hp) -> dict:
    """What Lightning writes for our modules: weights prefixed ``model.``, plain hyper-parameters, loop state."""
    return {"epoch": 4, "global_step": 40, "pytorch-lightning_version": "2.5",
            "state_dict": {f"model.{k}": v for k, v in sd.items()}, "hyper_parameters": {"config": config, **hp}, "optimizer_states": [], "lr_schedulers": []}


class TestRoundTrip:
    @pytest.mark.parametrize("kind", list(CHECKPOINT_KINDS))
    def test_both_kinds(self, tmp_path, kind):
        net = tiny()
        meta = {"input_size": (48, 64), "path": tmp_path, "score": np.float64(1.5), "t": torch.tensor(2.0)}
        p = save_checkpoint(tmp_path / f"{kind}.pt", kind, net.state_dict(), meta)
        raw = torch.load(p, weights_only=True)
        assert raw["format"] == CHECKPOINT_KINDS[kind].format and raw["version"] == CHECKPOINT_VERSION == 1
        sd, m = read_checkpoint(p, kind)
        assert all(torch.equal(v, net.state_dict()[k]) for k, v in sd.items()) and set(sd) == set(net.state_dict())
        assert m["convention"] == CONVENTION == "endomotion-duv-xy-v1" and m["dtype"] == "float32"
        assert m["input_size"] == [48, 64] and m["path"] == str(tmp_path) and m["score"] == 1.5 and m["t"] == 2.0
        assert "library_version" in m and "created" in m
        assert not list(tmp_path.glob(".*tmp*"))                  # atomic write left nothing behind

    def test_half_loads_into_float32(self, tmp_path):
        net = tiny()
        p = save_checkpoint(tmp_path / "h.pt", "estimator", net.state_dict(), {}, half=True)
        sd, meta = read_checkpoint(p, "estimator")
        assert meta["dtype"] == "float16" and sd["0.weight"].dtype == torch.float16
        other = load_state_dict_checked(tiny(), sd, p)
        assert other[0].weight.dtype == torch.float32
        torch.testing.assert_close(other[0].weight, net[0].weight, atol=1e-3, rtol=1e-3)

    def test_plain(self):
        assert plain({1: (Path("a"), np.int64(3), torch.tensor([1, 2]), None, object)}) == \
            {"1": ["a", 3, [1, 2], None, str(object)]}

    def test_unknown_kind(self, tmp_path):
        with pytest.raises(ValueError, match="kind"):
            save_checkpoint(tmp_path / "x.pt", "classifier", {}, {})
        with pytest.raises(ValueError, match="kind"):
            read_checkpoint(tmp_path / "x.pt", "classifier")


class TestErrors:
    def test_version_names_the_field(self, tmp_path):
        torch.save({"format": "endomotion-predictor", "version": 2, "state_dict": {}, "meta": {}}, tmp_path / "x.pt")
        msg = one_line_error(tmp_path / "x.pt", "predictor")
        assert "field 'version' is 2, this library reads 1" in msg, msg

    def test_unknown_format_names_the_field(self, tmp_path):
        torch.save({"format": "something-else", "version": 1, "state_dict": {}}, tmp_path / "f.pt")
        msg = one_line_error(tmp_path / "f.pt")
        assert "field 'format' is 'something-else', this library reads 'endomotion-estimator'" in msg, msg

    def test_wrong_kind_says_where_it_goes(self, tmp_path):
        save_checkpoint(tmp_path / "p.pt", "predictor", tiny().state_dict(), {})
        msg = one_line_error(tmp_path / "p.pt", "estimator")
        assert "is a motion predictor checkpoint, not an estimator checkpoint (give it to --checkpoint)" in msg, msg
        save_checkpoint(tmp_path / "e.pt", "estimator", tiny().state_dict(), {})
        msg = one_line_error(tmp_path / "e.pt", "predictor")
        assert "is an estimator checkpoint, not a motion predictor checkpoint (give it to --weights)" in msg, msg

    def test_convention_and_fields(self, tmp_path):
        torch.save({"format": "endomotion-estimator", "version": 1, "state_dict": {}, "meta": {"convention": "rc"}},
                   tmp_path / "c.pt")
        assert "field 'meta.convention' is 'rc'" in one_line_error(tmp_path / "c.pt")
        torch.save({"format": "endomotion-estimator", "version": 1, "meta": {}}, tmp_path / "s.pt")
        assert "field 'state_dict' is missing" in one_line_error(tmp_path / "s.pt")
        torch.save({"format": "endomotion-estimator", "version": 1, "state_dict": {}, "meta": [1]}, tmp_path / "m.pt")
        assert "field 'meta' is a list" in one_line_error(tmp_path / "m.pt")

    def test_pickled_object_is_refused(self, tmp_path):
        """weights_only=True always: a checkpoint holding a pickled object is not unpickled."""
        torch.save({"format": "endomotion-estimator", "version": 1, "state_dict": {}, "meta": {"p": Path("x")}},
                   tmp_path / "pickled.pt")
        msg = one_line_error(tmp_path / "pickled.pt")
        assert "pickled" in msg and "Path" in msg and "weights_only" in msg, msg
        lt = lightning(tiny().state_dict(), {"backbone": "resnet18"})
        lt["hyper_parameters"]["config"] = OrderedDict(lt["hyper_parameters"]["config"])   # allowed: plain
        lt["callbacks"] = {"ModelCheckpoint": {"dirpath": Path("runs")}}                  # not allowed
        torch.save(lt, tmp_path / "lt.ckpt")
        assert "pickled" in one_line_error(tmp_path / "lt.ckpt", "predictor")

    def test_foreign_files(self, tmp_path):
        assert "no such estimator checkpoint" in one_line_error(tmp_path / "none.pt")
        (tmp_path / "text.pt").write_text("not a checkpoint\n")
        msg = one_line_error(tmp_path / "text.pt", "predictor")
        assert "not a readable checkpoint" in msg and "not a PyTorch" in msg
        torch.save([1, 2], tmp_path / "list.pt")
        assert "a list, not a dict" in one_line_error(tmp_path / "list.pt")
        torch.save({"weights": {}}, tmp_path / "nokey.pt")
        assert "no format key" in one_line_error(tmp_path / "nokey.pt")


class TestLightning:
    def test_estimator(self, tmp_path):
        net = tiny()
        cfg = {"backbone": "resnet18", "input_size": [60, 80], "rho": 24.0, "lr": 1e-3}
        torch.save(lightning(net.state_dict(), cfg), tmp_path / "e.ckpt")
        sd, meta = read_checkpoint(tmp_path / "e.ckpt", "estimator")
        assert set(sd) == set(net.state_dict())
        assert meta == {"backbone": "resnet18", "input_size": [60, 80], "rho": 24.0, "convention": CONVENTION,
                        "source": "lightning", "epoch": 4, "global_step": 40}

    def test_predictor(self, tmp_path):
        net = tiny()
        cfg = {"backbone": "resnet18", "input_size": [48, 64], "recall": 4, "preview": 2, "dn": 2, "history": True,
               "lr": 1e-3}
        torch.save(lightning(net.state_dict(), cfg, sigma=3.5), tmp_path / "p.ckpt")
        sd, meta = read_checkpoint(tmp_path / "p.ckpt", "predictor")
        assert all(torch.equal(v, net.state_dict()[k]) for k, v in sd.items())
        assert meta["recall"] == 4 and meta["preview"] == 2 and meta["dn"] == 2 and meta["history"] is True
        assert meta["sigma"] == 3.5 and meta["epoch"] == 4 and meta["source"] == "lightning" and "lr" not in meta

    def test_wrong_kind(self, tmp_path):
        torch.save(lightning(tiny().state_dict(), {"backbone": "resnet18", "recall": 4}), tmp_path / "p.ckpt")
        msg = one_line_error(tmp_path / "p.ckpt", "estimator")
        assert "Lightning checkpoint of a motion predictor, not of an estimator (give it to --checkpoint)" in msg, msg
        torch.save(lightning(tiny().state_dict(), {"backbone": "resnet18", "rho": 48.0}), tmp_path / "e.ckpt")
        assert "(give it to --weights)" in one_line_error(tmp_path / "e.ckpt", "predictor")


class TestCheckpointKind:
    def test_ours_and_lightning(self, tmp_path):
        for kind in CHECKPOINT_KINDS:
            assert checkpoint_kind(save_checkpoint(tmp_path / f"{kind}.pt", kind, tiny().state_dict())) == kind
        torch.save(lightning(tiny().state_dict(), {"backbone": "resnet18", "recall": 4}), tmp_path / "p.ckpt")
        torch.save(lightning(tiny().state_dict(), {"backbone": "resnet18", "rho": 48.0}), tmp_path / "e.ckpt")
        assert checkpoint_kind(tmp_path / "p.ckpt") == "predictor" and checkpoint_kind(tmp_path / "e.ckpt") == "estimator"

    def test_errors_are_one_line(self, tmp_path):
        (tmp_path / "notes.txt").write_text("not a checkpoint")
        torch.save({"format": "endomotion-other", "version": 1}, tmp_path / "other.pt")
        torch.save(lightning(tiny().state_dict(), {"backbone": "resnet18"}), tmp_path / "none.ckpt")
        for name, want in [("missing.pt", "no such checkpoint"), ("notes.txt", "not a readable checkpoint"),
                           ("other.pt", "field 'format' is 'endomotion-other'"), ("none.ckpt", "names no single kind")]:
            with pytest.raises(CheckpointError) as e:
                checkpoint_kind(tmp_path / name)
            assert want in str(e.value) and name in str(e.value) and "\n" not in str(e.value), str(e.value)


class TestCheckStateDict:
    def errors(self, sd: dict, what: str | None = None) -> str:
        with pytest.raises(CheckpointError) as e:
            check_state_dict(tiny(), sd, "w.pt", what)
        msg = str(e.value)
        assert "\n" not in msg and msg.startswith("w.pt: ")
        return msg

    def test_fits(self):
        check_state_dict(tiny(), tiny().state_dict(), "w.pt")

    def test_missing_and_unexpected_keys(self):
        sd = tiny().state_dict()
        fewer = {k: v for k, v in sd.items() if not k.startswith("2.")}
        msg = self.errors(fewer, "Tiny()")
        assert "state dict does not fit Tiny() (2 missing, 0 unexpected keys; missing 2.bias)" in msg, msg
        msg = self.errors({**sd, "3.weight": torch.zeros(1)})
        assert "does not fit Sequential (0 missing, 1 unexpected keys; unexpected 3.weight)" in msg, msg

    def test_shapes_and_types(self):
        sd = tiny().state_dict()
        msg = self.errors({**sd, "2.weight": torch.zeros(3, 3)})
        assert "weights do not fit Sequential: wrong shape for 2.weight: (3, 3), it needs (2, 3)" in msg, msg
        assert "wrong shape for 0.bias: list" in self.errors({**sd, "0.bias": [0.0, 0.0, 0.0]})

    def test_load_checked_refuses_before_loading(self):
        net, before = tiny(), tiny().state_dict()
        with pytest.raises(CheckpointError):
            load_state_dict_checked(net, {k: v + 1 for k, v in before.items() if k != "0.bias"}, "w.pt")
        assert all(torch.equal(v, before[k]) for k, v in net.state_dict().items())   # nothing was loaded
