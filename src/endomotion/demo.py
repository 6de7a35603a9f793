"""``endomotion demo``: the whole pipeline on the embedded default (synthetic laparoscopy), or on your videos.

Stages: synthesize -> prepare -> estimate camera motion (shipped deep estimator) -> motion statistics (and the
estimator's error against the synthetic ground truth) -> train the ``demo`` predictor preset -> evaluate it
against Taylor O(1)/O(2) on the test videos -> HTML report. Each stage is resumable: rerunning the demo
reuses what a previous run finished.
"""

from __future__ import annotations

import sys
import time
from dataclasses import dataclass
from pathlib import Path

from .io.atomic import atomic_write_json
from .utils.progress import RichProgress

__all__ = ["DemoConfig", "run_demo"]


@dataclass
class DemoConfig:
    """Size of the embedded default dataset (kept small enough for 2 CPU cores)."""

    train_videos: int = 4
    val_videos: int = 1
    test_videos: int = 2
    seconds: float = 16.0
    size: tuple[int, int] = (360, 640)  # synthetic source frames (H, W)
    fps: float = 25.0

    @classmethod
    def quick(cls) -> DemoConfig:
        return cls(train_videos=2, val_videos=1, test_videos=1, seconds=3.0, size=(240, 426))


def _say(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


def run_demo(out: str | Path, *, videos: list[Path] | None = None, seed: int = 0, quick: bool = False,
             config: DemoConfig | None = None) -> int:
    from .data.prepare import PrepareConfig, prepare
    from .data.synth import SynthConfig, synthesize

    cfg = config or (DemoConfig.quick() if quick else DemoConfig())
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    timings: dict[str, float] = {}
    with RichProgress() as progress:
        if videos:
            inputs = [Path(v) for v in videos]
            split_file = None
        else:
            _say(f"[1/7] synthesising {cfg.train_videos + cfg.val_videos + cfg.test_videos} laparoscopy videos "
                 f"({cfg.seconds:g} s, {cfg.size[1]}x{cfg.size[0]}) in {out / 'videos'}")
            scfg = SynthConfig(size=cfg.size, fps=cfg.fps, seconds=cfg.seconds)
            splits: dict[str, str] = {}
            for k, (split, n) in enumerate((("train", cfg.train_videos), ("val", cfg.val_videos),
                                            ("test", cfg.test_videos))):
                vids = synthesize(out / "videos", videos=n, seconds=cfg.seconds, seed=seed * 100 + k, config=scfg,
                                  prefix=f"{split}", progress=progress)
                splits.update({v.video_id: split for v in vids})
            split_file = out / "videos" / "splits.json"
            atomic_write_json(split_file, splits)
            inputs = [out / "videos"]
            timings["synth"] = time.perf_counter() - t0
        t1 = time.perf_counter()
        _say(f"[2/7] preparing the frame database in {out / 'db'}")
        rep = prepare(inputs, out / "db", PrepareConfig(split_file=str(split_file) if split_file else None),
                      progress=progress)
        timings["prepare"] = time.perf_counter() - t1
    t2 = time.perf_counter()
    motion, est_name = _estimate(out / "db")
    timings["estimate"] = time.perf_counter() - t2
    stats_summary = _stats(out, motion)
    run = report = results = None
    missing = [s for s in ("train", "val", "test") if s not in set(rep.splits.values())]
    if missing:  # a handful of user videos cannot be split by video
        _say(f"note: no {' and no '.join(missing)} videos (give at least 5 videos to split by video); "
             f"stopping after the motion statistics")
    else:
        t3 = time.perf_counter()
        run = _train(out, motion, quick)
        timings["train"] = time.perf_counter() - t3
        t4 = time.perf_counter()
        results, report = _evaluate(out, run, motion, videos is None)
        timings["evaluate"] = time.perf_counter() - t4
    summary = {"db": str(rep.db), "videos": len(rep.splits), "frames": rep.frames, "splits": rep.splits,
               "failed": rep.failed, "estimator": est_name, "motion": str(motion), **stats_summary,
               "run": str(run) if run else None, "report": str(report) if report else None, "results": results,
               "timings_s": {k: round(v, 2) for k, v in timings.items()},
               "total_s": round(time.perf_counter() - t0, 2)}
    atomic_write_json(out / "summary.json", summary)
    counts = {s: sum(1 for v in rep.splits.values() if v == s) for s in ("train", "val", "test")}
    print(f"demo: {len(rep.splits)} videos, {rep.frames} frames in {rep.db} "
          f"(train {counts['train']}, val {counts['val']}, test {counts['test']}); "
          f"{summary['total_s']:.0f} s. Summary: {out / 'summary.json'}")
    if "estimator_vs_truth" in summary:
        e = summary["estimator_vs_truth"]
        print(f"estimator {est_name} vs ground truth: MPD mean {e['mean']:.2f} px, 90 % quantile {e['q90']:.2f} px "
              f"over {e['n']} pairs")
    print(f"motion: {100 * summary['static_fraction']:.1f} % static (sigma {summary['sigma']:.2f} px); "
          f"chart {out / 'motion_stats.png'}")
    if report is not None:
        print(f"report: {report}")
    for vid, why in rep.failed.items():
        print(f"failed: {vid}: {why}", file=sys.stderr)
    return 0


def _estimate(db: Path) -> tuple[Path, str]:
    from .estimation.offline import EstimateConfig, estimate_db
    from .estimation.registry import default_estimator_path, make_estimator
    from .io.motion_table import motion_table_path

    name = "deep" if default_estimator_path().is_file() else "sift"
    if name == "sift":
        _say("note: no shipped estimator checkpoint found; using SIFT + RANSAC")
    est = make_estimator(name)
    out = motion_table_path(db, name, 5)
    _say(f"[3/7] estimating camera motion with {est.name} -> {out}")
    if not out.is_file():
        estimate_db(db, est, out, EstimateConfig(step=5, devices=1))
    return out, est.name


def _train(out: Path, motion: Path, quick: bool) -> Path:
    from .config import load_preset
    from .prediction.train import train_predictor

    run = out / "run"
    _say(f"[5/7] training the demo predictor (preset demo) -> {run}")
    if (run / "predictor.pt").is_file():
        return run
    options = load_preset("demo", namespace="predictor")
    options.update(out_dir=str(run), progress_bar=True)
    if quick:
        options.update(epochs=1, limit_train_batches=2, limit_val_batches=2, recall=4)
    train_predictor(out / "db", motion, options, command="endomotion demo")
    return run


def _evaluate(out: Path, run: Path, motion: Path, synthetic: bool) -> tuple[dict, Path]:
    from .evaluation.evaluate import EvaluateConfig
    from .evaluation.run import format_run, run_evaluation

    ev_dir = out / "evaluation"
    target = "truth" if synthetic and (out / "db" / "truth.parquet").is_file() else "estimator"
    # every method sees what a deployed system measures (the estimator's recall motions); with a synthetic
    # DB they are scored against the true next motion, and also against the estimator (the paper's protocol)
    _say(f"[6/7] evaluating on the test videos against the {target} -> {ev_dir}")
    _say(f"[7/7] report -> {ev_dir / 'report.html'}")  # written by the same call, after the figures
    done = run_evaluation(out / "db", [run / "predictor.pt"], motion=motion, out=ev_dir,
                          config=EvaluateConfig(split="test", target=target, inputs="estimator",
                                                checkpoint_names=["predictor"]),
                          also_vs_estimator=True, training_logs=sorted((run / "logs").glob("version_*/metrics.csv")),
                          extra_figures=[out / "motion_stats.png"], report_title="endomotion demo")
    print(format_run(done))
    return done.evaluation.results, done.report


def _stats(out: Path, motion: Path) -> dict:
    import numpy as np
    import torch

    from .evaluation.stats import format_distribution, motion_distribution, plot_distribution
    from .geometry import mean_pairwise_distance
    from .io.motion_table import read_motion_table

    _say("[4/7] motion statistics")
    table = read_motion_table(motion)
    stats = motion_distribution(table)
    plot_distribution(stats, out / "motion_stats.png", title="camera motion (estimated)")
    print(format_distribution(stats))
    res = {"sigma": stats.sigma, "static_fraction": stats.fractions.get("static", 0.0)}
    truth_path = motion.parent / "truth.parquet"
    if truth_path.is_file():
        truth = read_motion_table(truth_path)
        idx = np.concatenate([truth.lookup(v, table.frame[table.video == v], 5) for v in table.videos()])
        ok = (idx >= 0) & table.valid
        err = mean_pairwise_distance(torch.from_numpy(table.duv[ok]), torch.from_numpy(truth.duv[idx[ok]])).numpy()
        res["estimator_vs_truth"] = {"n": int(ok.sum()), "mean": float(err.mean()), "q90": float(np.quantile(err, 0.9))}
    return res
