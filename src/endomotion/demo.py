"""``endomotion demo``: the whole pipeline on the embedded default (synthetic laparoscopy), or on your videos.

Stages: synthesize -> prepare -> estimate camera motion (shipped deep estimator) -> motion statistics (and the
estimator's error against the synthetic ground truth) -> the real clip prepared and estimated (``real``: the
real-footage check's data, :data:`REAL_CLIP` by default) -> train the ``demo`` predictor preset -> evaluate it
against every baseline on the test videos and on the real clip -> HTML report.

Resuming. ``OUT/demo_state.json`` (:data:`STATE_FILE`, written atomically) records a fingerprint per stage —
``synth`` (absent with ``--video``), ``prepare``, ``estimate``, ``real``, ``train``, ``evaluate`` — and whether
the stage finished. A fingerprint (:func:`fingerprint`, :func:`stage_fingerprints`) is the sha256 of a canonical JSON of
the stage's name, its settings (the :class:`DemoConfig` fields, seed, ``--quick``, the library version, the
options it uses: synthesis, prepare, estimator and its weights' sha256, the training preset, the evaluation
protocol), the fingerprints of the stages it depends on and, for ``--video`` inputs, each video's resolved
path, size and mtime. A stage is skipped when its recorded fingerprint equals this run's and it finished;
otherwise it reruns, and so does every later stage. A stage is marked finished only once its outputs are
complete, so an interrupted run continues with the interrupted stage (which resumes its own partial outputs:
synthesis, prepare, estimate and training can; a stage rerun for any other reason starts from nothing). The
motion statistics and the report are cheap: the statistics are recomputed on every run, the report is part
of the ``evaluate`` stage, which always starts from an empty ``OUT/evaluation``.

``OUT`` holding a state of other settings (seed, ``--quick``, videos, version, ...), or a non-empty ``OUT``
without a state, is refused (:class:`~endomotion.errors.UsageError`) unless ``overwrite=True``, which removes
only the demo's own outputs (:data:`OUTPUTS`) and keeps whatever else the folder holds.

State file (``format`` 1)::

    {"format": 1, "producer": "endomotion 0.1.0",
     "settings": {"version", "seed", "quick", "config", "videos", "estimator"},   # what the message compares
     "stages": {"prepare": {"fingerprint": "<sha256>", "finished": true, "resumed": false, "seconds": 12.3,
                            "info": {...}}, ...}}                                   # in run order

``resumed`` says whether the latest run reused the stage, ``seconds`` how long the run that finished it took on
it; ``info`` holds what a skipped stage still reports (prepare: the failed videos; estimate: the estimator's name
and the motion table). ``OUT/summary.json`` names every output as an absolute path (``db``, ``motion``,
``checkpoint``, ``evaluation``, ``report``, ``run``; ``null`` for a stage that did not run) beside the figures
(``results``, and ``real_footage``: the real-footage check's results.json, or ``null``),
``seed``, the ``fingerprints`` and the ``resumed`` stages; ``timings_s`` holds the stages this run executed.
"""

from __future__ import annotations

import hashlib
import json
import shutil
import sys
import time
from dataclasses import asdict, dataclass
from pathlib import Path

from .errors import UsageError
from .io.atomic import atomic_write_json
from .utils.progress import RichProgress

__all__ = ["DemoConfig", "run_demo", "fingerprint", "stage_fingerprints", "STATE_FILE", "OUTPUTS", "STAGES"]

STATE_FILE = "demo_state.json"
STATE_FORMAT = 1
STAGES = ("synth", "prepare", "estimate", "real", "train", "evaluate")
# everything the demo writes into OUT (all that --overwrite removes)
OUTPUTS = ("videos", "db", "real", "run", "evaluation", "motion_stats.png", "motion_stats_err_px.png",
           "summary.json", STATE_FILE)
REAL_CLIP = Path("../shared/data/endo.mp4")
"""The real clip of the real-footage check, relative to the working directory (``make demo`` runs in the repository
root, beside which ``../shared/data`` holds it); absent: the check is skipped with a note."""
REAL_TITLE = ("Real footage ({clip}): the same predictor, pseudo ground truth = the estimator's motions, sigma over "
              "the clip's own motions (never trained or tuned on)")
STEP = 5  # frame step of the motion table


@dataclass
class DemoConfig:
    """Size of the embedded default dataset (kept small enough for 2 CPU cores)."""

    train_videos: int = 8
    val_videos: int = 1
    test_videos: int = 4
    seconds: float = 16.0
    size: tuple[int, int] = (360, 640)  # synthetic source frames (H, W)
    fps: float = 25.0
    # the synthetic camera (SynthConfig.camera): "human", a hand-held laparoscope calibrated on real footage
    # (docs/real-motion.md); "smooth" reruns the figures of the minimum-jerk assistant before it
    camera: str = "human"

    @classmethod
    def quick(cls) -> DemoConfig:
        return cls(train_videos=2, val_videos=1, test_videos=1, seconds=3.0, size=(240, 426))


def _say(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


# -- fingerprints ---------------------------------------------------------------------------------------

def _plain(obj):
    """``obj`` as plain JSON types (tuples become lists, paths strings), as it reads back from the state."""
    return json.loads(json.dumps(obj, default=str))


def fingerprint(obj) -> str:
    """sha256 (hex) of the canonical JSON of ``obj``: sorted keys, no whitespace, tuples as lists."""
    text = json.dumps(obj, sort_keys=True, separators=(",", ":"), ensure_ascii=True, default=str)
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


def _file_sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def _video_identities(videos: list[Path]) -> list[dict]:
    """Resolved path, size and mtime of every video under ``videos`` (files and folders)."""
    from .data.datasets import discover_videos

    out = []
    for _, path in discover_videos(list(videos)):
        st = path.stat()
        out.append({"path": str(path.resolve()), "size": st.st_size, "mtime_ns": st.st_mtime_ns})
    return out


def _train_options(quick: bool) -> dict:
    from .config import load_preset

    options = load_preset("demo", namespace="predictor")
    if quick:
        options.update(epochs=1, limit_train_batches=2, limit_val_batches=2, recall=4, history_fit_steps=50)
    return options


def _evaluate_options(synthetic: bool) -> dict:
    # every method sees what a deployed system measures (the estimator's recall motions); with a synthetic
    # DB they are scored against the true next motion, and also against the estimator (the paper's protocol)
    return {"split": "test", "target": "truth" if synthetic else "estimator", "inputs": "estimator",
            "checkpoint_names": ["predictor"], "also_vs_estimator": True}


@dataclass
class _Plan:
    settings: dict                 # the run's settings as the state records them
    options: dict[str, dict]       # stage -> the options it uses
    fingerprints: dict[str, str]   # stage -> fingerprint


def _plan(cfg: DemoConfig, *, seed: int, quick: bool, videos: list[Path] | None, version: str,
          estimator: dict | None = None, real: Path | None = None) -> _Plan:
    from .data.prepare import PrepareConfig
    from .data.synth import SynthConfig

    if estimator is None:
        from .estimation.registry import DEFAULT_ESTIMATOR, default_estimator_path

        weights = default_estimator_path()
        estimator = ({"name": DEFAULT_ESTIMATOR, "weights_sha256": _file_sha256(weights)} if weights.is_file()
                     else {"name": "sift", "weights_sha256": None})
    identities = _video_identities(videos) if videos else None
    common = {"version": version, "seed": seed, "quick": quick, "config": asdict(cfg)}
    options: dict[str, dict] = {}
    if not videos:
        synth = SynthConfig(size=cfg.size, fps=cfg.fps, seconds=cfg.seconds, camera=cfg.camera)
        options["synth"] = {"synth": asdict(synth),
                            "videos": [[split, n, seed * 100 + k] for k, (split, n) in enumerate(
                                (("train", cfg.train_videos), ("val", cfg.val_videos), ("test", cfg.test_videos)))]}
    options["prepare"] = {"prepare": asdict(PrepareConfig(split_file=None if videos else "videos/splits.json")),
                          "videos": identities}
    options["estimate"] = {"estimator": estimator, "estimate": {"step": STEP, "devices": 1}}  # EstimateConfig
    options["real"] = {"clip": _video_identities([real])[0] if real else None}
    options["train"] = {"preset": "demo", "options": _train_options(quick)}
    options["evaluate"] = _evaluate_options(not videos)
    fps: dict[str, str] = {}
    for name, opts in options.items():  # each stage depends on all before it
        fps[name] = fingerprint({"stage": name, "settings": common, "options": opts, "depends": dict(fps)})
    settings = _plain({**common, "videos": identities, "estimator": estimator,
                       "real": options["real"]["clip"]})
    return _Plan(settings, options, fps)


def stage_fingerprints(*, seed: int = 0, quick: bool = False, config: DemoConfig | None = None,
                       real: Path | None = None,
                       videos: list[Path] | None = None, version: str | None = None,
                       estimator: dict | None = None) -> dict[str, str]:
    """The fingerprint of each stage of :func:`run_demo` with these settings, in run order.

    ``version`` defaults to ``endomotion.__version__``; ``estimator`` (``{"name", "weights_sha256"}``) to the
    shipped estimator (SIFT when there is none).
    """
    from . import __version__

    cfg = config or (DemoConfig.quick() if quick else DemoConfig())
    return _plan(cfg, seed=seed, quick=quick, videos=[Path(v) for v in videos] if videos else None,
                 version=version or __version__, estimator=estimator, real=real).fingerprints


# -- the folder -----------------------------------------------------------------------------------------

def _remove(path: Path) -> None:
    if path.is_dir() and not path.is_symlink():
        shutil.rmtree(path)
    elif path.exists() or path.is_symlink():
        path.unlink()


def _remove_outputs(out: Path) -> None:
    """Remove the demo's own outputs from ``out`` (and the temporary files of its atomic writes), nothing else."""
    for name in OUTPUTS:
        _remove(out / name)
        for tmp in out.glob(f".{name}.*.tmp*"):
            _remove(tmp)


def _differences(old: dict, new: dict) -> list[str]:
    """What differs between the settings of a recorded state and this run's, in words."""
    diffs = []
    if old.get("seed") != new["seed"]:
        diffs.append(f"seed {old.get('seed')}, not {new['seed']}")
    if old.get("quick") != new["quick"]:
        diffs.append("with --quick, not without" if old.get("quick") else "without --quick, not with")
    elif old.get("config") != new["config"]:
        oc = old.get("config") or {}
        diffs.append("config " + ", ".join(f"{k} {oc.get(k)}, not {v}" for k, v in new["config"].items()
                                           if oc.get(k) != v))
    if old.get("videos") != new["videos"]:
        if old.get("videos") is None:
            diffs.append("synthetic videos, not --video")
        elif new["videos"] is None:
            diffs.append("--video inputs, not synthetic videos")
        else:
            diffs.append("other or changed --video inputs")
    if old.get("version") != new["version"]:
        diffs.append(f"endomotion {old.get('version')}, not {new['version']}")
    if old.get("estimator") != new["estimator"]:
        diffs.append("another estimator or estimator weights")
    if old.get("real") != new.get("real"):
        diffs.append("another or no real clip (--real)")
    return diffs


def _check_folder(out: Path, plan: _Plan, overwrite: bool) -> dict[str, dict]:
    """The stages recorded in ``out`` that this run may reuse; refuse a folder of other settings.

    Raises:
        UsageError: ``out`` is not a directory, or (without ``overwrite``) is non-empty without a state, or
            holds an unreadable state or one whose fingerprints differ from ``plan``'s.
    """
    if out.exists() and not out.is_dir():
        raise UsageError(f"{out}: exists and is not a directory")
    if not out.is_dir() or not any(out.iterdir()):
        return {}
    if overwrite:
        _say(f"--overwrite: removing the demo's outputs in {out} ({', '.join(OUTPUTS)}); other files stay")
        _remove_outputs(out)
        return {}
    path = out / STATE_FILE
    if not path.is_file():
        raise UsageError(f"{out}: not empty and not a demo folder (no {STATE_FILE}); use --overwrite (removes "
                         f"only the demo's outputs) or another --out")
    try:
        state = json.loads(path.read_text())
        stages, settings = state["stages"], state.get("settings") or {}
        if state.get("format") != STATE_FORMAT:
            raise ValueError(f"format {state.get('format')!r}, not {STATE_FORMAT}")
        if not isinstance(stages, dict) or not all(isinstance(e, dict) for e in stages.values()):
            raise ValueError("'stages' is not a mapping of stages")
    except (OSError, ValueError, KeyError, TypeError) as e:
        raise UsageError(f"{path}: unreadable demo state ({e}); use --overwrite or another --out") from None
    differ = [name for name, entry in stages.items() if plan.fingerprints.get(name) != entry.get("fingerprint")]
    if differ:
        what = _differences(settings, plan.settings) or [f"other options of stage {', '.join(differ)}"]
        raise UsageError(f"{out} was made with other settings ({'; '.join(what)}); use --overwrite or another --out")
    return stages


class _State:
    """``OUT/demo_state.json``: which stages finished, with which fingerprint (format: module doc)."""

    def __init__(self, out: Path, plan: _Plan, recorded: dict[str, dict]):
        from . import __version__

        self.path, self.plan, self.recorded = out / STATE_FILE, plan, recorded
        # recorded entries stay until a stage reruns (an interrupted skip-through loses nothing)
        self.state = {"format": STATE_FORMAT, "producer": f"endomotion {__version__}", "settings": plan.settings,
                      "stages": {k: dict(v, resumed=False) for k, v in recorded.items()}}
        self.rerunning = False     # once a stage reruns, every later stage does
        self.resumed: list[str] = []
        self.timings: dict[str, float] = {}
        self._t0 = 0.0
        self.save()

    def save(self) -> None:
        atomic_write_json(self.path, self.state)

    def begin(self, name: str) -> tuple[bool, bool]:
        """``(skip, partial)``: skip a finished stage of the same fingerprint; else rerun it (``partial``: it was
        interrupted with these settings, so it may resume its own outputs) and drop every later stage."""
        rec = self.recorded.get(name)
        same = rec is not None and rec.get("fingerprint") == self.plan.fingerprints[name]
        if not self.rerunning and same and rec.get("finished"):
            self.state["stages"][name]["resumed"] = True
            self.resumed.append(name)
            self.save()
            return True, False
        partial = not self.rerunning and same
        self.rerunning = True
        stages = self.state["stages"]
        later = STAGES[STAGES.index(name):]
        self.state["stages"] = {k: v for k, v in stages.items() if k not in later}
        self.state["stages"][name] = {"fingerprint": self.plan.fingerprints[name], "finished": False,
                                      "resumed": False}
        self.save()
        self._t0 = time.perf_counter()
        return False, partial

    def finish(self, name: str, **info) -> None:
        """Mark ``name`` finished (call once its outputs are completely written)."""
        seconds = time.perf_counter() - self._t0
        self.timings[name] = seconds
        self.state["stages"][name].update(finished=True, seconds=round(seconds, 2), info=_plain(info))
        self.save()

    def info(self, name: str) -> dict:
        return self.state["stages"][name].get("info") or {}

    def drop(self, name: str) -> None:
        if self.state["stages"].pop(name, None) is not None:
            self.save()


# -- the demo -------------------------------------------------------------------------------------------

@dataclass
class _Prepared:
    db: Path
    splits: dict[str, str]
    frames: int
    failed: dict[str, str]


def run_demo(out: str | Path, *, videos: list[Path] | None = None, seed: int = 0, quick: bool = False,
             config: DemoConfig | None = None, overwrite: bool = False, real: str | Path | None = "default") -> int:
    """Run (or resume) the demo into ``out``; returns the exit code (0).

    ``real``: the real clip of the real-footage check (``"default"``: :data:`REAL_CLIP` when it exists, not with
    ``quick``; ``None``: no check). The trained predictor is scored on it as the paper scores real footage (the
    estimator's motions as target and inputs, sigma over the clip's own motions) against every baseline, into
    ``OUT/evaluation/real_footage`` and the report.

    Raises:
        UsageError: ``out`` holds a demo of other settings or other files (without ``overwrite``); bad inputs
            (a ``real`` clip that does not exist).
    """
    from . import __version__

    cfg = config or (DemoConfig.quick() if quick else DemoConfig())
    out = Path(out)
    videos = [Path(v) for v in videos] if videos else None
    if real == "default":
        real = REAL_CLIP if REAL_CLIP.is_file() and not quick else None
        if real is None and not quick:
            _say(f"note: no real clip at {REAL_CLIP} (the repository's ../shared/data): the real-footage check is "
                 "skipped (--real CLIP names one)")
    elif real is not None and not Path(real).is_file():
        raise UsageError(f"--real {real}: no such video file")
    real = Path(real).resolve() if real is not None else None
    plan = _plan(cfg, seed=seed, quick=quick, videos=videos, version=__version__, real=real)
    recorded = _check_folder(out, plan, overwrite)
    out.mkdir(parents=True, exist_ok=True)
    state = _State(out, plan, recorded)
    t0 = time.perf_counter()
    with RichProgress() as progress:
        if videos:
            inputs, split_file = list(videos), None
        else:
            split_file = out / "videos" / "splits.json"
            inputs = [out / "videos"]
            _synth(out, cfg, seed, state, progress)
        rep = _prepare(out, inputs, split_file, state, progress)
    motion, est_name = _estimate(out, plan, state)
    stats_summary = _stats(out, motion)
    run = report = results = real_results = ev_dir = None
    missing = [s for s in ("train", "val", "test") if s not in set(rep.splits.values())]
    if missing:  # a handful of user videos cannot be split by video
        _say(f"note: no {' and no '.join(missing)} videos (give at least 5 videos to split by video); "
             f"stopping after the motion statistics")
        for stage in ("real", "train", "evaluate"):
            state.drop(stage)
    else:
        real_data = _real(out, real, plan, state)
        run = _train(out, motion, plan, state)
        results, real_results, ev_dir, report = _evaluate(out, run, motion, plan, state, real_data)

    def path(p: Path | None) -> str | None:
        return str(Path(p).resolve()) if p is not None else None

    summary = {"db": path(rep.db), "motion": path(motion), "checkpoint": path(run / "predictor.pt" if run else None),
               "evaluation": path(ev_dir), "report": path(report), "run": path(run),
               "videos": len(rep.splits), "frames": rep.frames, "splits": rep.splits, "failed": rep.failed,
               "estimator": est_name, **stats_summary, "results": results, "real_footage": real_results,
               "seed": seed,
               "fingerprints": {k: v["fingerprint"] for k, v in state.state["stages"].items()},
               "resumed": state.resumed,
               "timings_s": {k: round(v, 2) for k, v in state.timings.items()},
               "total_s": round(time.perf_counter() - t0, 2)}
    atomic_write_json(out / "summary.json", summary)
    counts = {s: sum(1 for v in rep.splits.values() if v == s) for s in ("train", "val", "test")}
    print(f"demo: {len(rep.splits)} videos, {rep.frames} frames in {rep.db} "
          f"(train {counts['train']}, val {counts['val']}, test {counts['test']}); "
          f"{summary['total_s']:.0f} s{' (resumed: ' + ', '.join(state.resumed) + ')' if state.resumed else ''}. "
          f"Summary: {out / 'summary.json'}")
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


def _reused(step: str, what: str) -> None:
    _say(f"{step} {what}: finished earlier with these settings, reused")


def _synth(out: Path, cfg: DemoConfig, seed: int, state: _State, progress) -> None:
    from .data.synth import SynthConfig

    n = cfg.train_videos + cfg.val_videos + cfg.test_videos
    what = f"synthesising {n} laparoscopy videos ({cfg.seconds:g} s, {cfg.size[1]}x{cfg.size[0]}) in {out / 'videos'}"
    skip, partial = state.begin("synth")
    if skip:
        return _reused("[1/7]", what)
    _say(f"[1/7] {what}")
    if not partial:  # synthesize resumes complete videos of the same config and seed
        _remove(out / "videos")
    from .data.synth.files import synthesize_splits
    from .utils.machine import usable_cores

    scfg = SynthConfig(size=cfg.size, fps=cfg.fps, seconds=cfg.seconds, camera=cfg.camera)
    groups = [(split, seed * 100 + k, count) for k, (split, count) in
              enumerate((("train", cfg.train_videos), ("val", cfg.val_videos), ("test", cfg.test_videos)))]
    # all splits' videos in one pool of worker processes (one per core)
    synthesize_splits(out / "videos", groups, scfg, workers=usable_cores(), progress=progress)
    state.finish("synth")


def _prepare(out: Path, inputs: list[Path], split_file: Path | None, state: _State, progress) -> _Prepared:
    from .data.prepare import PrepareConfig, prepare
    from .io.store import FrameStore

    db = out / "db"
    skip, partial = state.begin("prepare")
    if skip:
        _reused("[2/7]", f"the frame database {db}")
        entries = FrameStore(db).videos()
        return _Prepared(db, {e.id: e.split for e in entries}, sum(e.frames for e in entries),
                         dict(state.info("prepare").get("failed") or {}))
    _say(f"[2/7] preparing the frame database in {db}")
    if not partial:  # prepare resumes the videos a killed run finished
        _remove(db)
    rep = prepare(inputs, db, PrepareConfig(split_file=str(split_file) if split_file else None), progress=progress)
    state.finish("prepare", failed=rep.failed)
    return _Prepared(rep.db, rep.splits, rep.frames, rep.failed)


def _estimate(out: Path, plan: _Plan, state: _State) -> tuple[Path, str]:
    from .estimation.offline import EstimateConfig, estimate_db
    from .estimation.registry import make_estimator
    from .io.motion_table import motion_table_path

    db = out / "db"
    name = plan.options["estimate"]["estimator"]["name"]
    path = motion_table_path(db, name, STEP)
    skip, partial = state.begin("estimate")
    if skip:
        _reused("[3/7]", f"camera motion {path}")
        return path, state.info("estimate").get("estimator", name)
    if name == "sift":
        _say("note: no shipped estimator checkpoint found; using SIFT + RANSAC")
    est = make_estimator(name)
    _say(f"[3/7] estimating camera motion with {est.name} -> {path}")
    if not partial:  # estimate_db resumes from its parts folder
        _remove(path)
        _remove(path.with_name(path.name + ".parts"))
    estimate_db(db, est, path, EstimateConfig(**plan.options["estimate"]["estimate"]))
    state.finish("estimate", estimator=est.name, motion=path.relative_to(out).as_posix())
    return path, est.name


@dataclass
class _Real:
    clip: Path
    db: Path
    motion: Path
    sigma: float


def _real(out: Path, clip: Path | None, plan: _Plan, state: _State) -> _Real | None:
    """The real clip prepared (its own DB, the clip in the test split) and its motion estimated with the demo's
    estimator, for the real-footage check of the evaluate stage; sigma over the clip's own motions (the population
    std of their mean corner norm, as the paper's real-footage protocol)."""
    from .data.prepare import PrepareConfig, prepare
    from .estimation.offline import EstimateConfig, estimate_db
    from .estimation.registry import make_estimator
    from .evaluation.stats import sigma_of
    from .io.motion_table import motion_table_path, read_motion_table

    skip, _ = state.begin("real")
    if clip is None:
        if not skip:
            state.finish("real")
        return None
    db = out / "real" / "db"
    name = plan.options["estimate"]["estimator"]["name"]
    path = motion_table_path(db, name, STEP)
    if skip:
        _reused("[4/7] real footage:", f"{clip.name} prepared and estimated")
    else:
        _say(f"[4/7] real footage: preparing and estimating {clip} -> {db}")
        _remove(out / "real")
        split = out / "real" / "splits.json"
        split.parent.mkdir(parents=True, exist_ok=True)
        from .data.datasets import discover_videos

        atomic_write_json(split, {"test": [vid for vid, _ in discover_videos([clip])]})
        prepare([clip], db, PrepareConfig(split_file=str(split)))
        estimate_db(db, make_estimator(name), path, EstimateConfig(**plan.options["estimate"]["estimate"]))
        state.finish("real")
    t = read_motion_table(path)
    ok = (t.step == STEP) & t.valid
    return _Real(clip, db, path, float(sigma_of(t.duv[ok])))


def _train(out: Path, motion: Path, plan: _Plan, state: _State) -> Path:
    from .prediction.train import train_predictor

    run = out / "run"
    what = f"the demo predictor (preset demo) -> {run}"
    skip, partial = state.begin("train")
    if skip:
        _reused("[5/7] training", what)
        return run
    _say(f"[5/7] training {what}")
    if not partial:  # training resumes from run/checkpoints/last.ckpt
        _remove(run)
    options = dict(plan.options["train"]["options"], out_dir=str(run), progress_bar=True)
    train_predictor(out / "db", motion, options, command="endomotion demo")
    state.finish("train")
    return run


def _evaluate(out: Path, run: Path, motion: Path, plan: _Plan, state: _State,
              real: _Real | None) -> tuple[dict, dict | None, Path, Path]:
    from .evaluation.evaluate import EvaluateConfig, evaluate
    from .evaluation.results_table import format_results
    from .evaluation.run import format_run, run_evaluation

    ev_dir = out / "evaluation"
    opts = plan.options["evaluate"]
    target = opts["target"] if (out / "db" / "truth.parquet").is_file() else "estimator"
    skip, _ = state.begin("evaluate")
    if skip:
        _reused("[6/7]", f"the evaluation and [7/7] report in {ev_dir}")
        results = json.loads((ev_dir / "results.json").read_text())
        print(format_results(results))
        real_path = ev_dir / "real_footage" / "results.json"
        real_results = json.loads(real_path.read_text()) if real is not None and real_path.is_file() else None
        if real_results is not None:
            print(format_results(real_results))
        return results, real_results, ev_dir, ev_dir / "report.html"
    _say(f"[6/7] evaluating on the test videos against the {target} -> {ev_dir}")
    further = {}
    if real is not None:
        _say(f"[6/7] real footage: {real.clip.name} against the estimator's motions (sigma {real.sigma:.2f} px over "
             f"the clip's motions) -> {ev_dir / 'real_footage'}")
        ev = evaluate(real.db, [run / "predictor.pt"], motion=real.motion,
                      fitted=_training_baselines(out, run, motion),
                      config=EvaluateConfig(split="test", target="estimator", inputs="estimator", sigma=real.sigma,
                                            checkpoint_names=list(opts["checkpoint_names"])))
        ev.results.update(title=REAL_TITLE.format(clip=real.clip.name), clip=real.clip.name)
        further["real_footage"] = ev
    _say(f"[7/7] report -> {ev_dir / 'report.html'}")  # written by the same call, after the figures
    _remove(ev_dir)  # the demo owns it: the report shows this run's files only
    done = run_evaluation(out / "db", [run / "predictor.pt"], motion=motion, out=ev_dir,
                          config=EvaluateConfig(split=opts["split"], target=target, inputs=opts["inputs"],
                                                checkpoint_names=list(opts["checkpoint_names"])),
                          also_vs_estimator=opts["also_vs_estimator"],
                          training_logs=sorted((run / "logs").glob("version_*/metrics.csv")),
                          extra_figures=[out / "motion_stats.png", out / "motion_stats_err_px.png"],
                          report_title="endomotion demo", further=further)
    print(format_run(done))
    state.finish("evaluate")
    return done.evaluation.results, further["real_footage"].results if further else None, ev_dir, done.report


def _training_baselines(out: Path, run: Path, motion: Path):
    """The Kalman filter and the AR baseline fitted on the predictor's training videos (the demo DB's training split
    of the estimator's motions, as evaluate fits them): a real clip has no training split of its own, and a
    deployed baseline is fitted where the predictor learned."""
    from .data.sequences import SequenceSpec
    from .evaluation.evaluate import FittedBaselines, fit_baselines
    from .io.motion_table import read_motion_table
    from .io.store import FrameStore
    from .prediction.checkpoint import read_predictor

    meta = read_predictor(run / "predictor.pt")[1]
    dn = int(meta.get("dn") or STEP)
    spec = SequenceSpec(int(meta["recall"]), int(meta["preview"]), dn, dn)
    kf, kinfo, ar, ainfo = fit_baselines(FrameStore(out / "db"), spec, read_motion_table(motion), motion.name)
    where = f"the predictor's training videos (train split of the demo DB's {motion.name})"
    return FittedBaselines(kf, {**kinfo, "fitted_on": where}, ar, {**ainfo, "fitted_on": where})


def _stats(out: Path, motion: Path) -> dict:
    import numpy as np
    import torch

    from .evaluation.stats import err_px_plot_path, format_distribution, motion_distribution, write_stats_plots
    from .geometry import mean_pairwise_distance
    from .io.motion_table import read_motion_table

    _say("[4/7] motion statistics")
    table = read_motion_table(motion)
    stats = motion_distribution(table)
    _remove(err_px_plot_path(out / "motion_stats.png"))  # an earlier table's, if this one has no err_px
    write_stats_plots(stats, out / "motion_stats.png", title="camera motion (estimated)")
    print(format_distribution(stats))
    res = {"sigma": stats.sigma, "static_fraction": stats.fractions.get("static", 0.0)}
    if stats.err_px is not None:
        res["err_px"] = stats.err_px.to_dict()
    truth_path = motion.parent / "truth.parquet"
    if truth_path.is_file():
        truth = read_motion_table(truth_path)
        idx = np.concatenate([truth.lookup(v, table.frame[table.video == v], 5) for v in table.videos()])
        ok = (idx >= 0) & table.valid
        err = mean_pairwise_distance(torch.from_numpy(table.duv[ok]), torch.from_numpy(truth.duv[idx[ok]])).numpy()
        res["estimator_vs_truth"] = {"n": int(ok.sum()), "mean": float(err.mean()), "q90": float(np.quantile(err, 0.9))}
    return res
