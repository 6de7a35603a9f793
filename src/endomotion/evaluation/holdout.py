"""Hold-out check of the motion estimators on freshly synthesised videos with exact truth.

Three categories of videos (policy camera, moving instruments, ``seconds`` each, the default 1280x720):

* ``easy``: procedural tissue;
* ``texture``: the world built from ONE real image per video (``SynthConfig.texture`` makes a mosaic of what it is
  given, so each video gets exactly one image);
* ``flap``: a large independently moving tissue flap (``SynthConfig.flap``), alternately on procedural tissue
  and on a real image.

:func:`build_holdout_db` synthesises and prepares them into ``folder/holdout-<hash>/`` (the hash is that of the
options, so a rerun with the same options reuses the videos and the frame store); :func:`run_holdout` runs
:func:`~endomotion.estimation.offline.estimate_db` (what ``endomotion estimate DB --step 5`` runs) once per
estimator, timing that call, scores every motion table against ``truth.parquet`` per video
(:func:`score_table`) and checks one estimator's figures against the criteria (:func:`check_criteria`).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import shutil
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import StoreError, UsageError

__all__ = ["CATEGORIES", "DEFAULT_TEXTURES", "FEATURE_ESTIMATORS", "HoldoutConfig", "build_holdout_db",
           "check_criteria", "format_holdout", "holdout_videos", "run_holdout", "score_table"]

CATEGORIES = ("easy", "texture", "flap")
DEFAULT_TEXTURES = tuple(f"davinci_chole_{k}.jpg" for k in range(45, 53))
FEATURE_ESTIMATORS = ("sift", "magsac", "orb")  # the flap criterion compares with the best of these
BASELINE = "sift"  # wall times are given relative to this one
SHARED_TEXTURES = Path(__file__).resolve().parents[3] / ".." / "shared" / "data" / "textures"

# criteria (px at 240x320; wall time relative to BASELINE)
MAX_MEAN_EASY = 1.0  # mean corner error on every easy and real-texture video
MAX_MEAN_FLAP = 5.0  # mean corner error on every flap video
MAX_WALL_RATIO = 1.5


@dataclass
class HoldoutConfig:
    """The hold-out videos (plain types; the folder's hash is taken over :meth:`to_dict`)."""

    easy: int = 2  # procedural videos
    textures: list[str] = field(default_factory=lambda: [str(SHARED_TEXTURES / t) for t in DEFAULT_TEXTURES[:4]])
    flap_videos: int = 3  # flap videos: even ones procedural, odd ones on one of flap_textures each
    flap_textures: list[str] = field(default_factory=lambda: [str(SHARED_TEXTURES / t) for t in DEFAULT_TEXTURES[4:]])
    flap: float = 0.3  # flap area as a fraction of the crop region
    flap_px: float = 60.0  # peak flap displacement, px at 1280 width
    seconds: float = 8.0
    size: tuple[int, int] = (720, 1280)  # (H, W)
    seed: int = 2025
    step: int = 5

    def to_dict(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        d["size"] = list(self.size)
        d["textures"] = [str(t) for t in self.textures]
        d["flap_textures"] = [str(t) for t in self.flap_textures]
        return d

    def digest(self) -> str:
        """Of the options, with each texture by its file name and content digest (not its absolute path, so the
        same videos are reused wherever the checkout lives)."""
        d = self.to_dict()
        for key in ("textures", "flap_textures"):
            d[key] = [_file_identity(t) for t in d.get(key) or []]
        return hashlib.sha256(json.dumps(d, sort_keys=True).encode()).hexdigest()[:12]


def _file_identity(path: str) -> str:
    p = Path(path)
    if not p.is_file():
        return p.name
    return f"{p.name}:{hashlib.blake2b(p.read_bytes(), digest_size=8).hexdigest()}"


def holdout_videos(cfg: HoldoutConfig) -> list[dict[str, Any]]:
    """The videos: dicts ``{"video", "category", "texture" (path or None), "flap"}``, in synthesis order."""
    out: list[dict[str, Any]] = []
    for k in range(cfg.easy):
        out.append({"video": f"easy_{k:02d}", "category": "easy", "texture": None, "flap": 0.0})
    for k, t in enumerate(cfg.textures):
        out.append({"video": f"texture_{k:02d}", "category": "texture", "texture": str(t), "flap": 0.0})
    for k in range(cfg.flap_videos):
        tex = None
        if k % 2 == 1 and cfg.flap_textures:
            tex = str(cfg.flap_textures[(k // 2) % len(cfg.flap_textures)])
        out.append({"video": f"flap_{k:02d}", "category": "flap", "texture": tex, "flap": float(cfg.flap)})
    return out


def build_holdout_db(folder: str | Path, cfg: HoldoutConfig, progress=None) -> Path:
    """Synthesise and prepare the hold-out videos into ``folder/holdout-<digest>/`` (reused when complete).

    Returns the frame store's path (``.../db``, with ``truth.parquet``).
    """
    from ..data.prepare import PrepareConfig, prepare
    from ..data.synth import SynthConfig, is_complete, synthesize_video, video_seeds
    from ..io.atomic import atomic_write_json
    from ..io.store import FrameStore

    root = Path(folder) / f"holdout-{cfg.digest()}"
    src, db = root / "videos", root / "db"
    specs = holdout_videos(cfg)
    for s in specs:
        if s["texture"] and not Path(s["texture"]).is_file():
            raise UsageError(f"{s['texture']}: no such texture image")
    root.mkdir(parents=True, exist_ok=True)
    atomic_write_json(root / "options.json", {"holdout": cfg.to_dict(), "videos": specs})
    changed = False
    for s, seed in zip(specs, video_seeds(cfg.seed, len(specs))):
        sc = SynthConfig(size=tuple(cfg.size), seconds=cfg.seconds, step=cfg.step, camera="policy",
                         texture=[s["texture"]] if s["texture"] else [], flap=s["flap"], flap_px=cfg.flap_px)
        if not is_complete(src, s["video"], sc, seed):
            synthesize_video(src, s["video"], sc, seed, progress=progress)
            changed = True
    done = (db / "truth.parquet").is_file() and not changed
    if done:
        try:
            store = FrameStore(db)
            done = store.complete and {e.id for e in store.videos()} == {s["video"] for s in specs}
        except StoreError:
            done = False
    if not done:
        if db.exists():
            shutil.rmtree(db)
        prepare([src], db, PrepareConfig(test_fraction=0.0, val_fraction=0.0), progress=progress)
    if not (db / "truth.parquet").is_file():
        raise StoreError(f"{db}: prepare wrote no truth.parquet")
    return db


def _nan_to_none(x: float) -> float | None:
    return None if x is None or not math.isfinite(x) else float(x)


def score_table(table, truth, step: int, categories: dict[str, str] | None = None) -> dict[str, dict[str, Any]]:
    """Per-video scores of a motion table against the truth (both :class:`~endomotion.io.motion_table.MotionTable`).

    Every truth pair ``(video, frame, step)`` counts; one the table lacks counts as invalid. Returns
    ``video -> {"category", "pairs", "invalid", "mean", "p90"}`` with the mean and 90 % quantile of the corner
    error (MPD, px) over the valid pairs (None where there are none).
    """
    import torch

    from ..geometry import mean_pairwise_distance

    est: dict[tuple[str, int], int] = {}
    for r in np.flatnonzero(table.step == step):
        est[(str(table.video[r]), int(table.frame[r]))] = int(r)
    out: dict[str, dict[str, Any]] = {}
    tv = truth.video.astype(str)
    for vid in sorted({str(v) for v in tv[truth.step == step]}):
        rows = np.flatnonzero((tv == vid) & (truth.step == step))
        idx = np.array([est.get((vid, int(truth.frame[r])), -1) for r in rows])
        have = idx >= 0
        ok = np.zeros(len(rows), dtype=bool)
        ok[have] = table.valid[idx[have]]
        err = np.array([])
        if ok.any():
            err = mean_pairwise_distance(torch.from_numpy(np.asarray(table.duv[idx[ok]], np.float64)),
                                         torch.from_numpy(np.asarray(truth.duv[rows[ok]], np.float64))).numpy()
        out[vid] = {"category": (categories or {}).get(vid), "pairs": int(len(rows)), "invalid": int((~ok).sum()),
                    "mean": _nan_to_none(float(err.mean())) if err.size else None,
                    "p90": _nan_to_none(float(np.quantile(err, 0.9))) if err.size else None}
    return out


def _category_rows(scores: dict[str, dict[str, Any]]) -> dict[str, dict[str, Any]]:
    """Per category: videos, pairs, invalid, the worst video mean and the mean of the video means / p90s."""
    out = {}
    for cat in CATEGORIES:
        vs = [v for v in scores.values() if v["category"] == cat]
        if not vs:
            continue
        means = [v["mean"] for v in vs if v["mean"] is not None]
        p90s = [v["p90"] for v in vs if v["p90"] is not None]
        out[cat] = {"videos": len(vs), "pairs": sum(v["pairs"] for v in vs), "invalid": sum(v["invalid"] for v in vs),
                    "mean": float(np.mean(means)) if means else None, "worst_mean": max(means) if means else None,
                    "p90": float(np.mean(p90s)) if p90s else None}
    return out


def check_criteria(results: dict[str, Any], name: str) -> list[dict[str, Any]]:
    """PASS/FAIL of estimator ``name`` (a key of ``results["estimators"]``): ``[{"criterion", "passed", "detail"}]``.

    1. mean <= 1.0 px on every easy and real-texture video; 2. mean <= 5 px on every flap video; 3. p90 below the
    best feature estimator's (sift/magsac/orb present in the run, ``name`` excluded) p90 on every flap video;
    4. no invalid pairs; 5. wall time <= 1.5 x SIFT + RANSAC's.
    """
    ests = results["estimators"]
    if name not in ests:
        raise UsageError(f"--check {name}: not among the estimators run ({', '.join(ests)})")
    me = ests[name]
    vids = me["videos"]
    crit = []

    def add(criterion: str, passed: bool, detail: str) -> None:
        crit.append({"criterion": criterion, "passed": bool(passed), "detail": detail})

    def fmt(x):
        return "n/a" if x is None else f"{x:.2f}"

    for cats, limit in ((("easy", "texture"), MAX_MEAN_EASY), (("flap",), MAX_MEAN_FLAP)):
        sel = {v: s for v, s in vids.items() if s["category"] in cats}
        bad = [f"{v} {fmt(s['mean'])}" for v, s in sel.items() if s["mean"] is None or s["mean"] > limit]
        add(f"mean <= {limit:g} px on every {'/'.join(cats)} video", bool(sel) and not bad,
            f"{len(sel)} videos; worst "
            f"{fmt(max((s['mean'] for s in sel.values() if s['mean'] is not None), default=None))}"
            + (f"; over: {', '.join(bad)}" if bad else ""))
    feats = [f for f in FEATURE_ESTIMATORS if f in ests and f != name]
    flap = {v: s for v, s in vids.items() if s["category"] == "flap"}
    bad, notes = [], []
    for v, s in flap.items():
        best = [ests[f]["videos"][v]["p90"] for f in feats if ests[f]["videos"].get(v, {}).get("p90") is not None]
        ref = min(best) if best else None
        notes.append(f"{v} {fmt(s['p90'])} vs {fmt(ref)}")
        if s["p90"] is None or ref is None or not s["p90"] < ref:
            bad.append(v)
    add("p90 below the best feature estimator's on every flap video", bool(flap) and bool(feats) and not bad,
        "; ".join(notes) if notes else "no flap videos")
    inv = sum(s["invalid"] for s in vids.values())
    add("no invalid pairs", inv == 0, f"{inv} invalid of {sum(s['pairs'] for s in vids.values())}")
    ratio = me.get("wall_ratio")
    add(f"wall time <= {MAX_WALL_RATIO:g} x {BASELINE}", ratio is not None and ratio <= MAX_WALL_RATIO,
        f"{fmt(me['wall_s'])} s, {fmt(ratio)} x" + ("" if ratio is not None else f" ({BASELINE} not run)"))
    return crit


def _md(header: list[str], rows: list[list]) -> str:
    def f(v):
        if v is None:
            return "–"
        return f"{v:.2f}" if isinstance(v, float) else str(v)
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    return "\n".join(lines + ["| " + " | ".join(f(v) for v in r) + " |" for r in rows])


def format_holdout(results: dict[str, Any]) -> str:
    """Markdown: per-video and per-category tables, wall times, and the criteria (if checked)."""
    ests = results["estimators"]
    names = list(ests)
    vids = list(next(iter(ests.values()))["videos"]) if ests else []
    parts = [f"{results.get('machine', '')}", "",
             f"{len(vids)} videos of {results['config']['seconds']:g} s at "
             f"{results['config']['size'][1]}x{results['config']['size'][0]}, "
             f"pairs (t, t+{results['config']['step']}); "
             "corner error (MPD) against the exact truth, px at 240x320", "", "Per video (mean / p90 / invalid):", ""]
    rows = []
    for v in vids:
        cat = ests[names[0]]["videos"][v]["category"]
        row: list = [v, cat, ests[names[0]]["videos"][v]["pairs"]]
        for n in names:
            s = ests[n]["videos"][v]
            m = "–" if s["mean"] is None else f"{s['mean']:.2f}"
            q = "–" if s["p90"] is None else f"{s['p90']:.2f}"
            row.append(f"{m} / {q} / {s['invalid']}")
        rows.append(row)
    parts.append(_md(["video", "category", "pairs", *[ests[n]["label"] for n in names]], rows))
    parts += ["", "Per category (mean of the video means, worst video mean, mean of the video p90s, invalid):", ""]
    rows = []
    for cat in CATEGORIES:
        row = [cat]
        for n in names:
            c = ests[n]["categories"].get(cat)
            row.append("–" if c is None else
                       f"{c['mean']:.2f} / {c['worst_mean']:.2f} / {c['p90']:.2f} / {c['invalid']}"
                       if c["mean"] is not None else f"– / – / – / {c['invalid']}")
        rows.append(row)
    parts.append(_md(["category", *[ests[n]["label"] for n in names]], rows))
    parts += ["", _md(["estimator", "wall s (estimate)", f"x {BASELINE}"],
                      [[ests[n]["label"], ests[n]["wall_s"], ests[n]["wall_ratio"]] for n in names])]
    if results.get("check"):
        parts += ["", f"Check of {results['check']['estimator']}:", ""]
        parts += [f"- {'PASS' if c['passed'] else 'FAIL'}: {c['criterion']} ({c['detail']})"
                  for c in results["check"]["criteria"]]
        parts.append(f"- overall: {'PASS' if results['check']['passed'] else 'FAIL'}")
    return "\n".join(parts) + "\n"


def run_holdout(folder: str | Path, estimators: list[str], cfg: HoldoutConfig | None = None, *,
                out: str | Path | None = None, check: str | None = None, device: str = "cpu",
                progress=None, estimate_progress: bool = False) -> dict[str, Any]:
    """Build (or reuse) the hold-out DB in ``folder``, run and score each estimator, optionally check one.

    ``estimators`` are names of :data:`endomotion.estimation.registry.ESTIMATORS` (read at call time). Each runs
    through :func:`estimate_db` with default settings and step ``cfg.step`` into ``<db>/../motion/``, from
    scratch (old tables and parts are removed so that nothing is resumed), and its wall time is that call's.
    With ``out``, writes ``results.json`` (strict JSON, atomically) and ``table.md`` there.
    """
    from ..estimation import registry
    from ..estimation.offline import EstimateConfig, estimate_db
    from ..io.atomic import atomic_write_json, atomic_write_text
    from ..io.motion_table import read_motion_table
    from ..utils.machine import machine_line

    cfg = cfg or HoldoutConfig()
    unknown = [n for n in estimators if n not in registry.ESTIMATORS]
    if unknown:
        raise UsageError(f"unknown estimator(s) {', '.join(unknown)} (choose from {', '.join(registry.ESTIMATORS)})")
    if check is not None and check not in estimators:
        raise UsageError(f"--check {check}: not among the estimators ({', '.join(estimators)})")
    db = build_holdout_db(folder, cfg, progress=progress)
    truth = read_motion_table(db / "truth.parquet")
    cats = {s["video"]: s["category"] for s in holdout_videos(cfg)}
    mdir = db.parent / "motion"
    mdir.mkdir(exist_ok=True)
    res: dict[str, Any] = {"machine": "machine: " + machine_line(), "config": cfg.to_dict(), "db": str(db),
                           "estimators": {}}
    for name in estimators:
        est = registry.make_estimator(name, device=device)
        path = mdir / f"motion_{name}_step{cfg.step}.parquet"
        path.unlink(missing_ok=True)
        shutil.rmtree(path.with_name(path.name + ".parts"), ignore_errors=True)
        ecfg = EstimateConfig(step=cfg.step, progress=estimate_progress,
                              accelerator="gpu" if device.startswith("cuda") else "cpu")
        t0 = time.perf_counter()
        table = estimate_db(db, est, path, ecfg)
        wall = time.perf_counter() - t0
        scores = score_table(table, truth, cfg.step, cats)
        res["estimators"][name] = {"label": getattr(est, "name", name), "wall_s": wall, "wall_ratio": None,
                                   "videos": scores, "categories": _category_rows(scores)}
        del est
    base = res["estimators"].get(BASELINE)
    for e in res["estimators"].values():
        if base is not None and base["wall_s"] > 0:
            e["wall_ratio"] = e["wall_s"] / base["wall_s"]
    if check is not None:
        crit = check_criteria(res, check)
        res["check"] = {"estimator": check, "criteria": crit, "passed": all(c["passed"] for c in crit)}
    if out is not None:
        o = Path(out)
        o.mkdir(parents=True, exist_ok=True)
        atomic_write_json(o / "results.json", res)
        atomic_write_text(o / "table.md", format_holdout(res))
    return res
