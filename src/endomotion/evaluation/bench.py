"""Estimator benchmark: accuracy against exact ground truth, failure rate, speed and memory, all in one run.

On synthetic sequences (camera-assistant policy with moving instruments, and still-camera clips) the
estimators are compared as in Table 1 of Huber et al. 2022: mean corner error (MPD to the truth) and its
30/50/70/90 % quantiles, failure rate (pairs an estimator declares invalid), time per pair and per 15-frame
sequence (14 consecutive pairs), and peak resident memory (and GPU memory where there is one).

Ours, to expose systematic bias that the error quantiles hide: the **motion gain** on pairs whose true motion
is at least ``GAIN_MIN_NORM`` px (mean corner norm), the least-squares factor between the estimated and the
true corner offsets (1 = unbiased, 0.8 = motions come out 20 % too small; :func:`motion_gain`).
"""

from __future__ import annotations

import gc
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch

from ..errors import StoreError
from ..estimation.base import network_of
from ..geometry import corner_norm, mean_pairwise_distance
from ..io.frames import frames_to_tensor
from ..io.motion_table import read_motion_table
from ..io.store import FrameStore
from ..utils.machine import machine_line

__all__ = ["BenchRow", "bench_estimators", "format_bench", "make_bench_db", "motion_gain", "run_estimator_bench"]

QUANTILES = (0.3, 0.5, 0.7, 0.9)
GAIN_MIN_NORM = 10.0  # px at 240x320: pairs below it are too small for a meaningful gain


def motion_gain(duv: torch.Tensor, truth: torch.Tensor, min_norm: float = GAIN_MIN_NORM) -> tuple[float, int]:
    """Least-squares gain ``g = <duv, truth> / <truth, truth>`` over pairs with ``corner_norm(truth) >= min_norm``.

    Args:
        duv, truth: ``(B, 4, 2)`` estimated and true motions (valid pairs only).
    Returns:
        ``(g, n)``: the gain (NaN if no pair qualifies) and the number of pairs it is computed on.
    """
    big = corner_norm(truth) >= min_norm
    n = int(big.sum())
    if n == 0:
        return float("nan"), 0
    t, d = truth[big].double(), duv[big].double()
    return float((d * t).sum() / (t * t).sum()), n


@dataclass
class BenchRow:
    estimator: str
    subset: str
    n: int
    mean: float
    quantiles: dict[str, float]
    failure_rate: float
    ms_per_pair: float
    ms_per_sequence: float
    peak_rss_mb: float
    peak_gpu_mb: float | None = None
    gain: float = float("nan")        # motion gain on pairs with true motion >= GAIN_MIN_NORM px
    gain_pairs: int = 0
    extra: dict = field(default_factory=dict)


def _rss_reset() -> None:
    try:
        with open("/proc/self/clear_refs", "w") as f:
            f.write("5")  # resets the peak resident set size (VmHWM) on Linux
    except OSError:
        pass


def _rss_peak_mb() -> float:
    try:
        for line in open("/proc/self/status"):
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) / 1024.0
    except OSError:
        pass
    import resource
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def make_bench_db(out: Path, *, videos: int = 8, still_videos: int = 2, seconds: float = 8.0, seed: int = 1234,
                  size: tuple[int, int] = (360, 640), progress=None) -> Path:
    """Synthesize and prepare a benchmark DB (policy videos with instruments + still-camera videos).

    Eight policy videos by default: with two, the 90 % quantile on moving-camera pairs was decided by ~20 pairs
    of a single pan and moved by up to 1.6 px between consecutive training epochs of one network.
    """
    from ..data.prepare import PrepareConfig, prepare
    from ..data.synth import SynthConfig, synthesize

    src = out / "videos"
    synthesize(src, videos=videos, seconds=seconds, seed=seed, config=SynthConfig(size=size, seconds=seconds),
               prefix="policy", progress=progress)
    if still_videos:
        synthesize(src, videos=still_videos, seconds=seconds, seed=seed + 1,
                   config=SynthConfig(size=size, seconds=seconds, camera="still"), prefix="still", progress=progress)
    prepare([src], out / "db", PrepareConfig(test_fraction=0.0, val_fraction=0.0), progress=progress)
    return out / "db"


def _pairs(db: FrameStore, truth, step: int, n: int, rng: np.random.Generator, still: bool) -> np.ndarray:
    """Rows of ``truth`` (step ``step``) from still (``still``) or policy videos, at most ``n``, moving ones first."""
    vids = [e.id for e in db.videos() if (e.extra.get("synth", {}).get("camera") == "still") == still]
    rows = np.flatnonzero(np.isin(truth.video.astype(str), vids) & (truth.step == step))
    if rows.size == 0:
        return rows
    if not still:  # favour pairs where the camera really moves (still pairs are reported separately)
        moving = rows[corner_norm(torch.from_numpy(truth.duv[rows])).numpy() > 0.5]
        rest = np.setdiff1d(rows, moving)
        rows = np.concatenate([rng.permutation(moving), rng.permutation(rest)])
    else:
        rows = rng.permutation(rows)
    return np.sort(rows[:n])


def _load(db: FrameStore, truth, rows: np.ndarray, step: int) -> tuple[torch.Tensor, torch.Tensor]:
    a, b = [], []
    for r in rows:
        f = db.read(str(truth.video[r]), [int(truth.frame[r]), int(truth.frame[r]) + step])
        a.append(f[0])
        b.append(f[1])
    return frames_to_tensor(np.stack(a)), frames_to_tensor(np.stack(b))


def _run(est, img_a: torch.Tensor, img_b: torch.Tensor, batch: int):
    duv, valid = [], []
    for i in range(0, len(img_a), batch):
        out = est.estimate(img_a[i : i + batch], img_b[i : i + batch])
        duv.append(out.duv.float().cpu())
        valid.append(out.valid.cpu())
    return torch.cat(duv), torch.cat(valid)


def bench_estimators(db_root: str | Path, estimators: dict[str, object], *, pairs: int = 200, step: int = 5,
                     seed: int = 0, device: str = "cpu", repeats: int = 1, timing_only: frozenset[str] = frozenset(),
                     timing_pairs: int = 16) -> list[BenchRow]:
    """Benchmark ``estimators`` (name -> Estimator) on a DB with ``truth.parquet``.

    ``timing_only`` names estimators that are timed (and their memory measured) but not scored, on the first
    ``timing_pairs`` pairs of each subset -- e.g. LoFTR with random weights where no weights are available:
    its network's cost does not depend on the weights, its matches are meaningless. Their rows carry NaN
    accuracy and ``extra["timing_only"] = True``.

    Raises:
        StoreError: the DB has no ground truth.
    """
    db = FrameStore(db_root)
    tpath = Path(db_root) / "truth.parquet"
    if not tpath.is_file():
        raise StoreError(f"{db_root}: no truth.parquet (benchmarks need synthetic videos with ground truth)")
    truth = read_motion_table(tpath)
    rng = np.random.default_rng(seed)
    subsets = {"moving tools": _pairs(db, truth, step, pairs, rng, still=False),
               "still camera": _pairs(db, truth, step, max(1, pairs // 4), rng, still=True)}
    # 15-frame sequences: 14 consecutive pairs (t + k*step, t + (k+1)*step)
    seq_v = next((e.id for e in db.videos() if e.frames > 15 * step), None)
    rows: list[BenchRow] = []
    for name, est in estimators.items():
        is_deep = network_of(est) is not None
        batch = 32 if is_deep else 1
        timed = name in timing_only
        for subset, sel in subsets.items():
            if timed:
                sel = sel[:timing_pairs]
            if sel.size == 0:
                continue
            a, b = _load(db, truth, sel, step)
            a, b = a.to(device), b.to(device)
            gt = torch.from_numpy(truth.duv[sel]).float()
            _run(est, a[:2], b[:2], batch)  # warm-up
            gc.collect()
            _rss_reset()
            if torch.cuda.is_available():
                torch.cuda.reset_peak_memory_stats()
                torch.cuda.synchronize()
            t0 = time.perf_counter()
            for _ in range(repeats):
                duv, valid = _run(est, a, b, batch)
            if torch.cuda.is_available():
                torch.cuda.synchronize()
            per_pair = (time.perf_counter() - t0) / (repeats * len(sel)) * 1e3
            err, gain, gain_n = np.array([np.nan]), float("nan"), 0
            if valid.any() and not timed:
                err = mean_pairwise_distance(duv[valid], gt[valid]).numpy()
                gain, gain_n = motion_gain(duv[valid], gt[valid])
            seq_ms = float("nan")
            if seq_v is not None:
                fr = db.read_tensor(seq_v, np.arange(15) * step, device=device)
                t1 = time.perf_counter()
                _run(est, fr[:-1], fr[1:], 32 if is_deep else 1)
                if torch.cuda.is_available():
                    torch.cuda.synchronize()
                seq_ms = (time.perf_counter() - t1) * 1e3
            rows.append(BenchRow(
                name, subset, int(len(sel)), float(np.mean(err)),
                {f"q{int(q * 100)}": float(np.quantile(err, q)) for q in QUANTILES},
                float("nan") if timed else float(1 - valid.float().mean()), per_pair, seq_ms, _rss_peak_mb(),
                torch.cuda.max_memory_allocated() / 2**20 if torch.cuda.is_available() else None,
                gain, gain_n, extra={"timing_only": True} if timed else {}))
    return rows


def format_bench(rows: list[BenchRow]) -> str:
    """Markdown table (one row per estimator and subset), with speed ratios against SIFT+RANSAC."""
    base = {r.subset: r.ms_per_pair for r in rows if r.estimator.startswith("sift_ransac")}
    head = ("| estimator | pairs | subset | mean px | q30 | q50 | q70 | q90 | failed | "
            f"gain (pairs >= {GAIN_MIN_NORM:g} px) | ms/pair | x SIFT time | ms/15-frame seq | "
            "peak RSS MB | peak GPU MB |")
    lines = [f"machine: {machine_line()}", "", head, "|" + "---|" * 15]
    for r in rows:
        ratio = base.get(r.subset)
        if r.extra.get("timing_only"):
            acc = "not scored (timing only) | – | – | – | – | – | –"
        else:
            gain = f"{r.gain:.2f} ({r.gain_pairs})" if r.gain_pairs else "–"
            acc = (f"{r.mean:.2f} | {r.quantiles['q30']:.2f} | {r.quantiles['q50']:.2f} | {r.quantiles['q70']:.2f} | "
                   f"{r.quantiles['q90']:.2f} | {100 * r.failure_rate:.1f} % | {gain}")
        lines.append(
            f"| {r.estimator} | {r.n} | {r.subset} | {acc} | {r.ms_per_pair:.1f} | "
            f"{(r.ms_per_pair / ratio) if ratio else float('nan'):.2f} | {r.ms_per_sequence:.0f} | "
            f"{r.peak_rss_mb:.0f} | "
            f"{'-' if r.peak_gpu_mb is None else f'{r.peak_gpu_mb:.0f}'} |")
    return "\n".join(lines)


def run_estimator_bench(estimators: dict[str, object], *, db: str | Path | None = None, timing_only=frozenset(),
                        pairs: int = 600, seed: int = 0, device: str = "cpu", videos: int = 8, still_videos: int = 2,
                        out: str | Path | None = None, progress=None) -> tuple[list[BenchRow], str]:
    """``bench-estimators``: :func:`bench_estimators` on ``db`` (default: a :func:`make_bench_db` of ``videos``
    policy and ``still_videos`` still-camera videos in a temporary folder, deleted afterwards), and with ``out``
    ``out/estimators.md`` (the table) and ``out/estimators.json`` (the rows).

    Args:
        progress: a factory of the :class:`~endomotion.utils.progress.Progress` shown while the DB is written
            (closed before the timing starts).

    Returns:
        ``(rows, table)``: the rows and their Markdown table (:func:`format_bench`).
    """
    import dataclasses
    import tempfile

    from ..io.atomic import atomic_write_json, atomic_write_text
    from ..utils.progress import Progress

    with tempfile.TemporaryDirectory() as tmp:
        if db is None:
            with (progress or Progress)() as p:
                db = make_bench_db(Path(tmp), videos=videos, still_videos=still_videos, seed=seed, progress=p)
        rows = bench_estimators(db, estimators, pairs=pairs, seed=seed, device=device,
                                timing_only=frozenset(timing_only))
    table = format_bench(rows)
    if out is not None:
        atomic_write_text(Path(out) / "estimators.md", table + "\n")
        atomic_write_json(Path(out) / "estimators.json", [dataclasses.asdict(r) for r in rows])
    return rows, table
