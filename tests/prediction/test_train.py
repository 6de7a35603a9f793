"""Training: smoke run, exact resume, DDP with 2 CPU processes, bad input."""

import numpy as np
import pytest
import torch

from endomotion.errors import ConfigError, MotionTableError, UsageError
from endomotion.io.motion_table import MotionTable
from endomotion.prediction.checkpoint import load_predictor
from endomotion.prediction.train import train_predictor

from ..conftest import TINY

pytestmark = pytest.mark.slow  # training end to end: left out of `make test-fast`


def cfg(tmp_path, **kw):
    return {**TINY, "out_dir": str(tmp_path / "run"), **kw}


class TestTrain:
    def test_smoke_writes_everything(self, pred_db, tmp_path):
        run = train_predictor(pred_db, pred_db / "truth.parquet", cfg(tmp_path, limit_train_batches=2))
        assert (run / "checkpoints" / "last.ckpt").is_file() and (run / "config.yaml").is_file()
        model, meta = load_predictor(run / "predictor.pt")
        assert meta["recall"] == 4 and meta["dn"] == 2 and meta["sigma"] > 0
        import csv
        rows = list(csv.DictReader(open(run / "logs" / "version_0" / "metrics.csv")))
        keys = set().union(*rows)
        assert {"val/mpd", "val/taylor_o1", "val/taylor_o2"} <= keys

    def test_weight_average_is_what_is_saved(self, pred_db, tmp_path):
        """``ema_decay``: the checkpoints and predictor.pt hold the weights' moving average, not the last step's."""
        run = train_predictor(pred_db, pred_db / "truth.parquet",
                              cfg(tmp_path, limit_train_batches=3, limit_val_batches=1, ema_decay=0.5))
        last = torch.load(run / "checkpoints" / "last.ckpt", map_location="cpu", weights_only=False)
        avg, current = last["state_dict"], last["current_model_state"]
        key = next(k for k in avg if k.endswith("net.conv1.weight"))
        assert not torch.equal(avg[key], current[key])
        model, _ = load_predictor(run / "predictor.pt")
        assert torch.equal(model.net.conv1.weight, avg[key])
        with pytest.raises(ConfigError, match="ema_decay"):
            train_predictor(pred_db, pred_db / "truth.parquet", cfg(tmp_path / "x", ema_decay=1.0))

    @pytest.mark.parametrize("augment", [False, True], ids=["plain", "augmented"])
    def test_resume_gives_same_result(self, pred_db, tmp_path, augment):
        """Killed after an epoch and rerun: the same weights as one run (augmentation drawn per step, both kinds)."""
        base = dict(augment=augment, limit_train_batches=3, limit_val_batches=1, random_offset=False)
        straight = train_predictor(pred_db, pred_db / "truth.parquet", cfg(tmp_path / "a", epochs=2, **base))
        train_predictor(pred_db, pred_db / "truth.parquet", cfg(tmp_path / "b", epochs=1, **base))
        resumed = train_predictor(pred_db, pred_db / "truth.parquet", cfg(tmp_path / "b", epochs=2, **base))
        a = torch.load(straight / "checkpoints" / "last.ckpt", weights_only=True)   # plain data
        b = torch.load(resumed / "checkpoints" / "last.ckpt", weights_only=True)
        assert a["epoch"] == b["epoch"] == 1
        for k, v in a["state_dict"].items():
            torch.testing.assert_close(v, b["state_dict"][k], atol=1e-5, rtol=1e-4)

    def test_checkpoint_every_saves_the_end_and_resumes_from_it(self, pred_db, tmp_path):
        """``checkpoint_every=2``: a 1-epoch run still leaves last.ckpt (its end), and extended to 3 epochs from it,
        the same weights as 3 epochs in one go."""
        base = dict(augment=False, limit_train_batches=2, limit_val_batches=1, random_offset=False, checkpoint_every=2)
        straight = train_predictor(pred_db, pred_db / "truth.parquet", cfg(tmp_path / "a", epochs=3, **base))
        short = train_predictor(pred_db, pred_db / "truth.parquet", cfg(tmp_path / "b", epochs=1, **base))
        assert (short / "checkpoints" / "last.ckpt").is_file() and (short / "predictor.pt").is_file()
        resumed = train_predictor(pred_db, pred_db / "truth.parquet", cfg(tmp_path / "b", epochs=3, **base))
        a = torch.load(straight / "checkpoints" / "last.ckpt", weights_only=True)
        b = torch.load(resumed / "checkpoints" / "last.ckpt", weights_only=True)
        for k, v in a["state_dict"].items():
            torch.testing.assert_close(v, b["state_dict"][k], atol=1e-5, rtol=1e-4)
        with pytest.raises(ConfigError, match="checkpoint_every"):
            train_predictor(pred_db, pred_db / "truth.parquet", cfg(tmp_path / "c", checkpoint_every=0))

    def test_ddp_two_cpu_processes(self, pred_db, tmp_path):
        run = train_predictor(pred_db, pred_db / "truth.parquet",
                              cfg(tmp_path, devices=2, strategy="ddp_spawn", limit_train_batches=2, limit_val_batches=1))
        assert (run / "predictor.pt").is_file()

    def test_table_targets_and_multistep(self, pred_db, tmp_path):
        run = train_predictor(pred_db, pred_db / "truth.parquet",
                              cfg(tmp_path, targets="table", preview=2, limit_train_batches=2))
        model, meta = load_predictor(run / "predictor.pt")
        assert meta["preview"] == 2 and model.net.fc.out_features == 16

    def test_history_with_online_targets(self, pred_db, tmp_path):
        from endomotion.estimation.features import FeatureEstimator
        run = train_predictor(pred_db, pred_db / "truth.parquet",
                              cfg(tmp_path, targets="online", history=True, limit_train_batches=2, limit_val_batches=1),
                              estimator=FeatureEstimator("orb"))
        model, meta = load_predictor(run / "predictor.pt")
        assert model.history and meta["history"] is True


class TestResumeOnlyWhatMatches:
    def test_other_settings_are_refused_and_restart_starts_over(self, pred_db, tmp_path, capsys):
        from endomotion.cli import main

        quick = dict(limit_train_batches=2, limit_val_batches=1)
        run = train_predictor(pred_db, pred_db / "truth.parquet", cfg(tmp_path, **quick))
        (run / "notes.txt").write_text("not the run's")
        with pytest.raises(UsageError) as e:  # refused before any data is read or anything removed
            train_predictor(pred_db, pred_db / "missing.parquet", cfg(tmp_path, lr=2e-4, batch_size=4, **quick))
        assert str(e.value) == (f"{run} was trained with other settings (batch_size 8 -> 4, lr 0.001 -> 0.0002); "
                                "use --restart to start over or another --out")
        assert main(["train", str(pred_db), "--motion", str(pred_db / "truth.parquet"), "--out", str(run)]) == 2
        err = capsys.readouterr().err
        assert err.startswith(f"error: {run} was trained with other settings (") and err.count("\n") == 1
        assert err.rstrip().endswith("use --restart to start over or another --out")
        first = (run / "predictor.pt").stat().st_mtime_ns
        train_predictor(pred_db, pred_db / "truth.parquet", cfg(tmp_path, lr=2e-4, **quick), restart=True)
        assert (run / "predictor.pt").stat().st_mtime_ns != first and (run / "notes.txt").is_file()
        assert [p.name for p in (run / "logs").iterdir()] == ["version_0"]  # the old run's logs went with it
        assert torch.load(run / "checkpoints" / "last.ckpt", weights_only=True)["hyper_parameters"]["config"]["lr"] \
            == 2e-4


class TestBadInput:
    def test_table_for_another_db(self, pred_db, tmp_path):
        other = MotionTable(["elsewhere"] * 3, [0, 1, 2], 2, np.zeros((3, 4, 2)), None)
        with pytest.raises(MotionTableError, match="does not match"):
            train_predictor(pred_db, other, cfg(tmp_path))

    def test_truth_with_another_step(self, pred_db, tmp_path):
        with pytest.raises(MotionTableError, match="step 3"):
            train_predictor(pred_db, pred_db / "truth.parquet", cfg(tmp_path, dn=3, dc=3))

    def test_sequences_longer_than_videos(self, pred_db, tmp_path):
        with pytest.raises(UsageError, match="no sequences"):
            train_predictor(pred_db, pred_db / "truth.parquet", cfg(tmp_path, recall=60, dn=5))

    def test_bad_config(self, pred_db, tmp_path):
        with pytest.raises(ConfigError):
            train_predictor(pred_db, pred_db / "truth.parquet", cfg(tmp_path, targets="oracle"))
        with pytest.raises(ConfigError, match="unknown option"):
            train_predictor(pred_db, pred_db / "truth.parquet", cfg(tmp_path, epochz=3))


def _real_looking(db, out):
    """A copy of ``db`` whose manifest entries carry no ``synth`` metadata: real video, as far as train can tell."""
    import json
    import shutil

    shutil.copytree(db, out)
    m = json.loads((out / "manifest.json").read_text())
    for v in m["videos"]:
        v["extra"].pop("synth", None)
    (out / "manifest.json").write_text(json.dumps(m))
    return out


def _shipped_table(db, out):
    """``db``'s truth relabelled as if `estimate` had made it with the shipped network (its weights digest)."""
    from endomotion.estimation.registry import shipped_weights_hash
    from endomotion.io.motion_table import read_motion_table, write_motion_table

    t = read_motion_table(db / "truth.parquet")
    t.metadata.update(estimator="guided", weights=shipped_weights_hash())
    write_motion_table(out, t)
    return out


class TestShippedEstimatorWarning:
    WARNING = ("warning: the motion table's motions come from the shipped estimator network, trained on synthetic "
               "video and a few real stills only; train one on this dataset's still segments "
               "(docs/recipe-cholec80.md)\n")

    def test_real_video_warns_once_synthetic_is_silent(self, pred_db, tmp_path, capsys):
        table = _shipped_table(pred_db, tmp_path / "motion.parquet")
        real = _real_looking(pred_db, tmp_path / "real")
        quick = dict(targets="table", limit_train_batches=1, limit_val_batches=1)
        train_predictor(real, table, cfg(tmp_path / "a", **quick))
        err = capsys.readouterr().err
        assert err.count("warning:") == 1 and self.WARNING in err
        train_predictor(pred_db, table, cfg(tmp_path / "b", **quick))
        assert "shipped estimator" not in capsys.readouterr().err

    def test_what_counts(self, pred_db, tmp_path):
        from endomotion.estimation.features import FeatureEstimator
        from endomotion.estimation.registry import make_estimator
        from endomotion.prediction.train import shipped_estimator_warning

        real = _real_looking(pred_db, tmp_path / "real")
        shipped = make_estimator("guided")  # the online estimator with the shipped network
        assert shipped_estimator_warning(real, {}, shipped).startswith("the online targets come from the shipped")
        assert shipped_estimator_warning(pred_db, {}, shipped) is None  # synthetic DB
        assert shipped_estimator_warning(real, {}, FeatureEstimator("orb")) is None  # no network
        assert shipped_estimator_warning(real, {"estimator": "guided", "weights": "0" * 32}) is None  # own weights
        assert shipped_estimator_warning(real, {"estimator": "guided"}) is None  # not recorded: unknown
