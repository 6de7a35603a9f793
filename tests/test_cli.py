"""The command line through its entry point: help everywhere, one-line errors with the right exit codes."""

import json
import subprocess
import sys

import pytest

from endomotion.cli import build_parser, main

COMMANDS = ["synth", "fov", "prepare", "info", "estimate", "train-estimator", "train", "evaluate", "report", "segments", "stats",
            "bench-estimators", "export", "demo"]


def run(*args):
    """The installed entry point in a subprocess: what a user sees."""
    return subprocess.run([sys.executable, "-m", "endomotion", *map(str, args)], capture_output=True, text=True,
                          timeout=300)


class TestHelp:
    def test_top_level(self):
        r = run("--help")
        assert r.returncode == 0
        for c in COMMANDS:
            assert c in r.stdout

    @pytest.mark.parametrize("cmd", COMMANDS)
    def test_every_subcommand(self, cmd, capsys):
        with pytest.raises(SystemExit) as e:
            main([cmd, "--help"])
        assert e.value.code == 0
        assert "usage: endomotion " + cmd in capsys.readouterr().out

    def test_parser_knows_all(self):
        p = build_parser()
        sub = next(a for a in p._actions if a.dest == "command")
        assert set(COMMANDS) <= set(sub.choices)


def one_line_error(r, code):
    assert r.returncode == code, r.stderr
    lines = [l for l in r.stderr.strip().splitlines() if l]
    assert len(lines) >= 1 and "Traceback" not in r.stderr, r.stderr
    return lines[-1]


class TestErrors:
    def test_usage_error_exit_2(self):
        assert run("prepare").returncode == 2
        assert run("synth", "x", "--size", "huge").returncode == 2
        assert run("synth", "x", "--videos", "0").returncode == 2

    def test_missing_video(self, tmp_path):
        msg = one_line_error(run("fov", tmp_path / "nope.mp4"), 1)
        assert msg.startswith("error:") and "no such file" in msg

    def test_not_a_video(self, tmp_path):
        p = tmp_path / "x.mp4"
        p.write_text("hello")
        assert "error:" in one_line_error(run("fov", p), 1)

    def test_prepare_nothing(self, tmp_path):
        (tmp_path / "in").mkdir()
        msg = one_line_error(run("prepare", tmp_path / "in", "--out", tmp_path / "db"), 1)
        assert "no video files" in msg

    def test_info_no_db(self, tmp_path):
        assert "no such database" in one_line_error(run("info", tmp_path / "db"), 1)

    @pytest.mark.slow
    def test_stats_bad_table(self, tmp_path):
        p = tmp_path / "m.parquet"
        p.write_text("not parquet")
        assert "not a Parquet" in one_line_error(run("stats", p), 1)

    @pytest.mark.slow
    def test_estimate_bad_weights(self, tmp_path):
        w = tmp_path / "w.pt"
        w.write_text("junk")
        (tmp_path / "db").mkdir()
        r = run("estimate", tmp_path / "db", "--weights", w)
        assert r.returncode in (1, 2) and "Traceback" not in r.stderr

    @pytest.mark.slow
    def test_deep_options_only_for_deep(self, tmp_path):
        r = run("estimate", tmp_path, "--estimator", "sift", "--refine", "1")
        assert "--refine apply to the guided and deep estimators only" in one_line_error(r, 2)
        assert run("estimate", tmp_path, "--refine", "-1").returncode == 2
        assert run("estimate", tmp_path, "--amp", "int4").returncode == 2

    def test_amp_choices_match_the_library(self):
        from endomotion.cli._common import AMP_CHOICES
        from endomotion.estimation.deep import AMP_CHOICES as LIB

        assert tuple(AMP_CHOICES) == LIB

    def test_choices_come_from_the_library(self):
        from endomotion.data.datasets import DATASETS
        from endomotion.data.prepare import CROP_MODES, TRUNCATED_MODES
        from endomotion.data.splits import SPLITS
        from endomotion.estimation.registry import ESTIMATORS
        from endomotion.evaluation.evaluate import INPUTS, TARGETS

        sub = next(a for a in build_parser()._actions if a.dest == "command").choices
        choices = lambda cmd, dest: tuple(next(a for a in sub[cmd]._actions if a.dest == dest).choices)
        assert choices("prepare", "dataset") == tuple(DATASETS) and choices("prepare", "crop") == CROP_MODES
        assert choices("prepare", "truncated") == TRUNCATED_MODES == ("keep", "skip")
        assert choices("estimate", "estimator") == ESTIMATORS == choices("bench-estimators", "estimators")
        assert choices("estimate", "split") == SPLITS == choices("evaluate", "split")
        assert choices("evaluate", "target") == TARGETS and choices("evaluate", "inputs") == INPUTS
        assert choices("synth", "camera") == ("policy", "still", "smooth", "human")

    def test_help_does_not_import_torch(self):
        r = subprocess.run([sys.executable, "-c", "import sys; from endomotion.cli import main\n"
                            "try:\n    main(['--help'])\nexcept SystemExit:\n    pass\n"
                            "print('torch' in sys.modules, file=sys.stderr)"], capture_output=True, text=True, timeout=300)
        assert r.stderr.strip().endswith("False"), r.stderr

    @pytest.mark.slow
    def test_loftr_without_weights(self, tmp_path):
        r = run("estimate", tmp_path, "--estimator", "loftr")
        assert "--weights" in one_line_error(r, 1)

    @pytest.mark.slow
    def test_config_errors_name_the_key(self, tmp_path):
        r = run("train", tmp_path, "--motion", tmp_path / "m.parquet", "--set", "geometric.hlip=0")
        assert one_line_error(r, 2).startswith("error: geometric.hlip: unknown option (known: hflip, vflip")
        assert "unknown preset 'demo'" in one_line_error(run("train-estimator", tmp_path, "--preset", "demo"), 2)

    def test_debug_shows_traceback(self, tmp_path):
        r = run("--debug", "fov", tmp_path / "nope.mp4")
        assert r.returncode != 0 and "Traceback" in r.stderr


class TestWork:
    def test_prepare_truncated_keep_or_skip(self, tmp_path, capsys):
        from .videos import encode, texture, zero_bytes

        d = tmp_path / "in"
        d.mkdir()
        zero_bytes(encode(d / "good.mp4", texture(50, 48, 64)), 0.5, 0.7, d / "bad.mp4")
        assert main(["prepare", str(d), "--out", str(tmp_path / "keep"), "--crop", "none"]) == 0
        err = capsys.readouterr().err
        assert "warning: bad: truncated or damaged video (decoded " in err and "of the 50 frames" in err
        assert main(["prepare", str(d), "--out", str(tmp_path / "skip"), "--crop", "none", "--truncated", "skip"]) == 0
        out, err = capsys.readouterr()
        assert "1 prepared, 0 already there, 1 failed" in out
        assert "failed: bad: bad.mp4: truncated or damaged (decoded " in err and "skipped (--truncated skip)" in err
        with pytest.raises(SystemExit) as e:
            main(["prepare", str(d), "--out", str(tmp_path / "x"), "--truncated", "drop"])
        assert e.value.code == 2 and "invalid choice: 'drop'" in capsys.readouterr().err

    @pytest.mark.slow
    def test_synth_prepare_info_fov(self, tmp_path):
        r = run("synth", tmp_path / "v", "--videos", "1", "--seconds", "1", "--size", "320x180")
        assert r.returncode == 0, r.stderr
        r = run("fov", tmp_path / "v" / "synth_000.mp4")
        assert r.returncode == 0, r.stderr
        c = json.loads(r.stdout)
        side = json.loads((tmp_path / "v" / "synth_000.json").read_text())["endomotion_synth"]["circle"]
        assert abs(c["radius"] - side["radius"]) < 3
        r = run("fov", tmp_path / "v" / "synth_000.mp4", "--per-frame")
        lines = [json.loads(l) for l in r.stdout.splitlines()]
        assert len(lines) == 25 and lines[3]["frame"] == 3
        r = run("prepare", tmp_path / "v", "--out", tmp_path / "db")
        assert r.returncode == 0, r.stderr
        assert "1 videos, 25 frames" in r.stdout
        r = run("info", tmp_path / "db")
        assert r.returncode == 0 and "synth_000" in r.stdout
        assert "1 videos, 25 frames" in r.stdout and "train: 1 videos, 25 frames @ 25 fps" in r.stdout
        assert "split seed 0" in r.stdout and "motion tables: truth.parquet" in r.stdout
        assert "AutoLaparo labels: none" in r.stdout
        r = run("info", tmp_path / "db", "--json")
        assert r.returncode == 0
        assert json.loads(r.stdout) == json.loads((tmp_path / "db" / "manifest.json").read_text())

    def test_train_config_from_preset_set_and_out(self, tmp_path, monkeypatch):
        import endomotion.estimation.train as est
        import endomotion.prediction.train as pred

        seen = {}
        monkeypatch.setattr(pred, "train_predictor", lambda db, motion, cfg, **kw: seen.setdefault("p", cfg) and db)
        monkeypatch.setattr(est, "train_estimator", lambda db, segs, cfg, **kw: seen.setdefault("e", cfg) and db)
        assert main(["train", str(tmp_path), "--motion", "m.parquet", "--preset", "demo", "--set", "geometric.hflip=0",
                     "geometric={vflip: 0.25}", "--out", str(tmp_path / "run")]) == 0
        p = seen["p"]
        assert (p.backbone, p.geometric.hflip, p.geometric.vflip, p.geometric.rotate_p) == ("resnet18", 0.0, 0.25, 0.2)
        assert p.out_dir == str(tmp_path / "run")
        assert main(["train-estimator", str(tmp_path), "--preset", "estimator_default_shading", "--set", "seed=9"]) == 0
        assert (seen["e"].camera_shading, seen["e"].rho, seen["e"].seed) == (0.7, 48.0, 9)

    def test_fov_no_circle(self, tmp_path):
        import numpy as np

        from endomotion.io.video import write_video
        write_video(tmp_path / "flat.mp4", [np.full((120, 160, 3), 128, np.uint8)] * 3)
        r = run("fov", tmp_path / "flat.mp4")
        assert r.returncode == 0 and json.loads(r.stdout) == {"circle": None}

    @pytest.mark.slow
    def test_bench_estimators_one_row_set_per_weights_file(self, tmp_path, tiny_db, capsys):
        from endomotion.estimation.deep import homography_net18, save_estimator

        for name in ("a.pt", "b.pt"):
            save_estimator(tmp_path / name, homography_net18(), {"input_size": (60, 80)})
        assert main(["bench-estimators", "--db", str(tiny_db), "--estimators", "deep", "orb", "--pairs", "4",
                     "--weights", str(tmp_path / "a.pt"), str(tmp_path / "b.pt"), "--out", str(tmp_path / "o")]) == 0
        rows = json.loads((tmp_path / "o" / "estimators.json").read_text())
        names = sorted({r["estimator"] for r in rows})
        assert len(names) == 3 and any("a.pt" in n for n in names) and any("b.pt" in n for n in names)
        assert "| orb_ransac |" in capsys.readouterr().out


class TestErrPx:
    """err_px in what ``stats`` and ``estimate`` print (the numbers themselves: tests/evaluation/test_stats.py)."""

    @staticmethod
    def _table(err):
        import numpy as np

        from endomotion.io.motion_table import MotionTable

        n = 10
        duv = np.zeros((n, 4, 2), np.float32)
        duv[:, :, 0] = np.arange(n)[:, None]
        return MotionTable(["v"] * n, np.arange(n), 5, duv, np.ones(n, bool), {"estimator": "guided"}, err)

    def test_stats_prints_and_plots_err_px(self, tmp_path):
        import numpy as np

        from endomotion.io.motion_table import write_motion_table

        p = tmp_path / "m.parquet"
        write_motion_table(p, self._table(np.r_[np.full(8, 0.4), 2.5, 2.5].astype(np.float32)))
        r = run("stats", p, "--plot", tmp_path / "plots" / "s.png", "--json", tmp_path / "s.json")
        assert r.returncode == 0, r.stderr
        assert "err_px median 0.40 px, q90 2.50 px, 20.0 % of 10 pairs above 1 px" in r.stdout
        assert f"plot: {tmp_path / 'plots' / 's_err_px.png'}" in r.stdout
        assert sorted(x.name for x in (tmp_path / "plots").iterdir()) == ["s.png", "s_err_px.png"]
        assert json.loads((tmp_path / "s.json").read_text())["err_px"]["above"] == pytest.approx(0.2)

        q = tmp_path / "plain.parquet"  # no err_px: as before
        write_motion_table(q, self._table(None))
        r = run("stats", q, "--plot", tmp_path / "plain" / "s.png", "--json", tmp_path / "p.json")
        assert r.returncode == 0 and "err_px" not in r.stdout
        assert [x.name for x in (tmp_path / "plain").iterdir()] == ["s.png"]
        assert "err_px" not in json.loads((tmp_path / "p.json").read_text())

    @pytest.mark.parametrize("with_err", [True, False])
    def test_estimate_last_line(self, tmp_path, monkeypatch, capsys, with_err):
        import numpy as np

        import endomotion.estimation.offline as offline
        import endomotion.estimation.registry as registry

        table = self._table(np.r_[np.full(8, 0.4), 2.5, 2.5].astype(np.float32) if with_err else None)

        class Named:
            name = "guided"

        monkeypatch.setattr(registry, "make_estimator", lambda *a, **k: Named())
        monkeypatch.setattr(offline, "estimate_db", lambda db, est, out, cfg: table)
        assert main(["estimate", str(tmp_path), "--device", "cpu", "--out", str(tmp_path / "m.parquet")]) == 0
        line = capsys.readouterr().out.strip().splitlines()[-1]
        assert line.startswith(f"wrote {tmp_path / 'm.parquet'}: 10 pairs of 1 videos, 10 valid (100.0 %), "
                               f"estimator guided")
        if with_err:
            assert line.endswith("estimator guided, err_px median 0.40, q90 2.50 px")
        else:
            assert line.endswith("estimator guided")
