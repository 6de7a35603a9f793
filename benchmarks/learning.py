"""The learning benchmark of docs/prediction.md, as deployed: a synthetic DB of 8 train / 2 val / 3 test videos of
30 s, the default estimator's motions (inputs and training targets), scored against the ground truth.

Per world (``plain``: the synthetic assistant's default; ``cue``: ``policy.cue = 1``, a ring drawn around the
followed tip while the assistant's reaction clock runs, so the images carry the cue of the next move) it trains

* ``history``: the demo preset (ResNet-18 at 48x64 with the recall motions, correcting Taylor O(1), after its
  history warm start) for ``--history-epochs`` x 320 sequences;
* ``images``: the paper's images-only model started from the estimator (preset ``images_estimator``: ResNet-18
  at 120x160, lr 1e-4) for ``--images-epochs`` x 320 sequences;

and evaluates both with ``endomotion evaluate``'s protocol (all baselines fed the estimator's recall motions,
moving-block bootstrap intervals, ``vs_best_baseline``). Every stage resumes: rerun the same command after an
interruption. Prints a Markdown table and writes ``OUT/WORLD/learning.json`` and ``OUT/WORLD/learning.md``.

    python benchmarks/learning.py --out runs/learning --world plain cue
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import machine_header, md_table

SPLITS = (("train", 8, 100), ("val", 2, 200), ("test", 3, 300))  # (split, videos, seed)
WORLDS = {"plain": {}, "cue": {"cue": 1.0}}
SUBSETS = ("anchor", "onset", "all")


def _log(msg: str) -> None:
    print(f"[{time.strftime('%H:%M:%S')}] {msg}", file=sys.stderr, flush=True)


def build_db(root: Path, world: str, seconds: float) -> tuple[Path, Path]:
    """Synthesise, prepare and estimate (each resumable); returns (db, motion table)."""
    from endomotion.data.prepare import PrepareConfig, prepare
    from endomotion.data.synth import SynthConfig
    from endomotion.data.synth.config import CameraPolicy
    from endomotion.data.synth.files import synthesize_splits
    from endomotion.estimation.offline import EstimateConfig, estimate_db
    from endomotion.estimation.registry import DEFAULT_ESTIMATOR, make_estimator
    from endomotion.io.motion_table import motion_table_path
    from endomotion.utils.machine import usable_cores

    videos, db = root / "videos", root / "db"
    scfg = SynthConfig(size=(360, 640), seconds=seconds, policy=CameraPolicy(**WORLDS[world]))
    if not (videos / "splits.json").is_file():
        _log(f"{world}: synthesising {sum(n for _, n, _ in SPLITS)} videos of {seconds:g} s")
        synthesize_splits(videos, [(s, seed, n) for s, n, seed in SPLITS], scfg, workers=usable_cores())
    if not (db / "manifest.json").is_file():
        _log(f"{world}: preparing {db}")
        prepare([videos], db, PrepareConfig(split_file=str(videos / "splits.json")))
    motion = motion_table_path(db, DEFAULT_ESTIMATOR, 5)
    if not motion.is_file():
        _log(f"{world}: estimating the camera motion with {DEFAULT_ESTIMATOR}")
        estimate_db(db, make_estimator(DEFAULT_ESTIMATOR), motion, EstimateConfig(step=5, devices=1, progress=False))
    return db, motion


def models(history_epochs: int, images_epochs: int) -> dict[str, dict]:
    """The trained configurations: name -> (preset, overrides)."""
    def sched(epochs: int) -> dict:
        return {"epochs": epochs, "samples_per_epoch": 320, "milestones": [round(0.8 * epochs)],
                "val_every": max(1, epochs // 6)}
    return {"history": {"preset": "demo", **sched(history_epochs)},
            "images": {"preset": "images_estimator", **sched(images_epochs)}}


def _trained_otherwise(run: Path, opts: dict) -> str:
    """The options (``key old -> new``) whose values in ``run/config.yaml`` differ from ``opts``, those a resumed
    training may change left out (the comparison ``train`` makes to resume); ``""`` when they match or nothing was
    trained there."""
    import yaml

    from endomotion.config import deep_merge, from_dict, to_dict
    from endomotion.prediction.config import PredictorTrainConfig
    from endomotion.prediction.train import RESUME_IGNORED
    from endomotion.utils.resume import differences, format_differences

    path = run / "config.yaml"
    if not (run / "predictor.pt").is_file() or not path.is_file():
        return ""
    # an option the recorded run predates had its default then
    old = deep_merge(to_dict(PredictorTrainConfig()), yaml.safe_load(path.read_text()))
    diffs = differences(old, to_dict(from_dict(PredictorTrainConfig, dict(opts))), RESUME_IGNORED)
    return format_differences(diffs) if diffs else ""


def train_and_evaluate(root: Path, db: Path, motion: Path, configs: dict[str, dict], seed: int) -> dict:
    from endomotion.config import load_preset
    from endomotion.evaluation.evaluate import EvaluateConfig
    from endomotion.evaluation.run import run_evaluation
    from endomotion.io.atomic import atomic_write_json
    from endomotion.prediction.train import train_predictor

    ckpts, minutes = [], {}
    for name, c in configs.items():
        run = root / f"run_{name}"
        opts = {**load_preset(c["preset"], namespace="predictor"), **{k: v for k, v in c.items() if k != "preset"},
                "seed": seed, "out_dir": str(run), "progress_bar": False}
        timing = run / "train_minutes.json"  # the wall minutes of the run that trained it (a rerun reuses it)
        stale = _trained_otherwise(run, opts)  # a model of other settings (the preset changed): train it again
        if stale:
            _log(f"{run} was trained with other settings ({stale}): training {name} again")
        if stale or not (run / "predictor.pt").is_file():
            _log(f"training {name} ({c['preset']}, {c['epochs']} x {c['samples_per_epoch']}) -> {run}")
            t0 = time.perf_counter()
            train_predictor(db, motion, opts, command="benchmarks/learning.py", restart=bool(stale))
            atomic_write_json(timing, {"minutes": (time.perf_counter() - t0) / 60})
        minutes[name] = json.loads(timing.read_text())["minutes"] if timing.is_file() else None
        ckpts.append(run / "predictor.pt")
    ev = root / "evaluation"
    _log(f"evaluating -> {ev}")
    done = run_evaluation(db, ckpts, motion=motion, out=ev, overwrite=True, report=False,
                          config=EvaluateConfig(split="test", target="truth", inputs="estimator",
                                                checkpoint_names=list(configs)))
    return {"results": done.evaluation.results, "train_minutes": minutes}


def _pct(x) -> str:
    return "—" if x is None else f"{100 * x:+.1f} %"


def _ci(r: dict) -> str:
    ci = r.get("ci95")
    return _pct(r["rel"]) + (f" [{100 * ci[0]:+.1f}, {100 * ci[1]:+.1f}]" if ci else "")


def summarise(world: str, out: dict) -> str:
    res = out["results"]
    rows = []
    for m in res["models"]:
        for s in SUBSETS:
            sub = res["subsets"].get(s)
            if not sub or m not in sub["methods"]:
                continue
            r = sub["methods"][m]
            rows.append([world, m, s, sub["n"], f"{r['mean']:.2f}", f"{sub['methods']['taylor_o1']['mean']:.2f}",
                         _pct(r["vs_taylor_o1"]["rel"]), sub["best_baseline"], _ci(r["vs_best_baseline"]),
                         "?" if out["train_minutes"].get(m) is None else f"{out['train_minutes'][m]:.1f}"])
    return md_table(["world", "model", "subset", "n", "MPD px", "O(1) px", "vs O(1)", "best baseline",
                     "vs best [95 %]", "train min"], rows)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--out", type=Path, default=Path("runs/learning"))
    p.add_argument("--world", nargs="+", choices=sorted(WORLDS), default=["plain"])
    p.add_argument("--seconds", type=float, default=30.0, help="length of each synthetic video")
    p.add_argument("--history-epochs", type=int, default=60)
    p.add_argument("--images-epochs", type=int, default=10)
    p.add_argument("--seed", type=int, default=0, help="training seed")
    a = p.parse_args(argv)
    from endomotion.io.atomic import atomic_write_json, atomic_write_text

    print(machine_header())
    t0 = time.perf_counter()
    tables = []
    for world in a.world:
        root = a.out / world
        db, motion = build_db(root, world, a.seconds)
        out = train_and_evaluate(root, db, motion, models(a.history_epochs, a.images_epochs), a.seed)
        md = summarise(world, out)
        atomic_write_json(root / "learning.json", {"world": world, "train_minutes": out["train_minutes"],
                                                   "subsets": out["results"]["subsets"]})
        atomic_write_text(root / "learning.md", md + "\n")
        tables.append(md)
        _log(f"{world} done after {(time.perf_counter() - t0) / 60:.1f} min")
    print("\n\n".join(tables))
    print(f"\ntotal {(time.perf_counter() - t0) / 60:.1f} min")
    return 0


if __name__ == "__main__":
    sys.exit(main())
