"""Estimator benchmark on real video without labels: agreement, self-consistency and photometric fit.

Real surgical video has no ground-truth motion, so :func:`bench_real` (``bench-estimators --real VIDEO...``)
scores each estimator by what can be checked without one, on pairs ``(t, t+s)`` of each video (cropped to
240x320 by :func:`~endomotion.data.prepare.prepare`, the frames every other command sees):

* **feature consensus agreement**: the consensus of a pair is the mean motion of the feature estimators
  (SIFT, MAGSAC, ORB) where all of them are valid and agree pairwise within ``agree_px`` MPD; an estimator's
  MPD to it (mean, q90, pairs) and its least-squares motion gain against it on consensus pairs of at least
  ``gain_min_px`` (:func:`~endomotion.evaluation.bench.motion_gain`; 1 = unbiased). A feature estimator is
  scored against the **leave-one-out** consensus of the others (at least two), never against itself.
* **forward-backward**: ``H(t -> t+s) H(t+s -> t)`` against the identity, as the mean corner displacement (px);
* **three-frame cycle**: ``H(t -> t+2s)`` against ``H(t -> t+s) H(t+s -> t+2s)``, MPD (px);
* **photometric residual**: frame ``t+s`` warped onto ``t`` with the estimate, mean absolute gray-level
  difference (0..255) over the pixels the warp covers, divided by that of no motion on the same pixels
  (ratio of the means over pairs; < 1: the estimate explains part of the image change).

Agreement says nothing where the features all fail (blur, smoke, specularities), and consistency is not
accuracy (an estimator that always returns zero is perfectly consistent): read the columns together.
"""

from __future__ import annotations

import math
import tempfile
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import torch

from ..estimation.base import network_of
from ..geometry import compose_duv, corner_norm, mean_pairwise_distance, warp_to_reference
from ..io.atomic import finite_json as strict_json  # the package's one NaN guard; the old name stays importable
from ..io.frames import evenly_spaced, frames_to_tensor
from .bench import motion_gain

__all__ = ["RealRow", "RealVideo", "bench_real", "consensus_labels", "format_real", "load_real_video",
           "photometric_residual", "plot_real", "run_real_bench", "strict_json"]

AGREE_PX = 1.0      # feature estimators agree on a pair when their pairwise MPD is within this
GAIN_MIN_PX = 5.0   # consensus motion (mean corner norm) at least this for the gain
MIN_MEMBERS = 2     # a consensus needs at least this many feature estimators
_GRAY = (0.299, 0.587, 0.114)


@dataclass
class RealVideo:
    """The 240x320 frames of one video needed for its pairs (as ``prepare`` stores them)."""

    name: str
    frames: np.ndarray          # (K, H, W, 3) uint8, the frames at ``indices``
    indices: np.ndarray         # (K,) frame numbers in the video
    anchors: np.ndarray         # (N,) t of the pairs (t, t+s) and (t+s, t+2s)
    step: int
    total_frames: int

    def rows_of(self, frames: np.ndarray) -> np.ndarray:
        return np.searchsorted(self.indices, frames)


@dataclass
class RealRow:
    estimator: str
    video: str
    pairs: int                   # anchors t (4 estimates each: t->t+s, t+s->t, t+s->t+2s, t->t+2s)
    valid_share: float           # of all estimates
    ms_per_pair: float           # wall time per estimate
    agreement: dict              # mean, q90, n (pairs with a consensus and a valid estimate), members, leave_one_out
    gain: float | None
    gain_pairs: int
    fb: dict                     # mean, q90, n
    cycle: dict                  # mean, q90, n
    photometric: dict            # residual, identity, ratio, n
    samples: dict = field(default_factory=dict)  # per-pair agreement / fb / cycle / ratio (the plot)


def load_real_video(path: str | Path, *, step: int = 5, pairs: int | None = None, workdir: str | Path) -> RealVideo:
    """Prepare ``path`` into a frame store under ``workdir`` (field of view and 4:3 crop exactly as
    ``endomotion prepare``) and read the frames of ``pairs`` anchors ``t`` (evenly spaced; all by default)
    with ``t + 2 step`` inside the video.

    Raises:
        EndomotionError: the video cannot be prepared, or is too short for one anchor.
    """
    from ..data.prepare import PrepareConfig, prepare
    from ..errors import EndomotionError
    from ..io.store import FrameStore

    path = Path(path)
    db_dir = Path(workdir) / "db"
    report = prepare([path], db_dir, PrepareConfig(test_fraction=0.0, val_fraction=0.0))
    if report.failed:
        raise EndomotionError(f"{path}: {next(iter(report.failed.values()))}")
    db = FrameStore(db_dir)
    entry = db.videos()[0]
    last = entry.frames - 2 * step  # anchors 0 .. last - 1
    if last < 1:
        raise EndomotionError(f"{path}: {entry.frames} frames, too few for pairs 2 x {step} apart")
    anchors = np.arange(last) if pairs is None else evenly_spaced(last, pairs)
    idx = np.unique(np.concatenate([anchors, anchors + step, anchors + 2 * step]))
    frames = db.read(entry.id, idx)
    db.close()
    return RealVideo(path.name, frames, idx, anchors, step, entry.frames)


def consensus_labels(estimators: dict[str, object]) -> list[str]:
    """The labels of the feature estimators (SIFT, MAGSAC, ORB) among ``estimators``: the consensus."""
    from ..estimation.features import FeatureEstimator

    return [k for k, e in estimators.items() if isinstance(e, FeatureEstimator)]


def _estimate(est, video: RealVideo, a: np.ndarray, b: np.ndarray, device: str) -> tuple[torch.Tensor, torch.Tensor]:
    """Motions of the pairs (frame ``a[i]``, frame ``b[i]``), batched like the synthetic bench."""
    batch = 32 if network_of(est) is not None else 1
    ra, rb = video.rows_of(a), video.rows_of(b)
    duv, valid = [], []
    for i in range(0, len(a), batch):
        out = est.estimate(frames_to_tensor(video.frames[ra[i : i + batch]], device=device),
                           frames_to_tensor(video.frames[rb[i : i + batch]], device=device))
        duv.append(out.duv.float().cpu())
        valid.append(out.valid.cpu().bool())
    return torch.cat(duv), torch.cat(valid)


def photometric_residual(img_t: torch.Tensor, img_tn: torch.Tensor, duv: torch.Tensor) -> tuple[torch.Tensor,
                                                                                                   torch.Tensor]:
    """Mean absolute gray-level difference (0..255) between ``img_t`` and ``img_tn`` warped onto it with
    ``duv``, and that of no motion, both over the pixels the warp covers (``(B,)`` each; NaN where none)."""
    w = img_t.new_tensor(_GRAY).view(1, 3, 1, 1)
    g_t, g_tn = (img_t * w).sum(1, keepdim=True), (img_tn * w).sum(1, keepdim=True)
    warped = warp_to_reference(g_tn, duv.to(img_t.dtype))
    mask = (warp_to_reference(torch.ones_like(g_tn), duv.to(img_t.dtype)) > 0.999).to(img_t.dtype)
    area = mask.sum(dim=(1, 2, 3))
    res = ((g_t - warped).abs() * mask).sum(dim=(1, 2, 3)) / area * 255.0
    ident = ((g_t - g_tn).abs() * mask).sum(dim=(1, 2, 3)) / area * 255.0
    return res, ident


def _photometric(video: RealVideo, duv: torch.Tensor, valid: torch.Tensor, batch: int = 32) -> tuple[np.ndarray,
                                                                                                       np.ndarray]:
    t = video.anchors
    res = np.full(len(t), np.nan)
    ident = np.full(len(t), np.nan)
    sel = np.flatnonzero(valid.numpy())
    for i in range(0, len(sel), batch):
        s = sel[i : i + batch]
        a = frames_to_tensor(video.frames[video.rows_of(t[s])])
        b = frames_to_tensor(video.frames[video.rows_of(t[s] + video.step)])
        r, d = photometric_residual(a, b, duv[s])
        res[s], ident[s] = r.double().numpy(), d.double().numpy()
    return res, ident


def _consensus(duvs: dict[str, torch.Tensor], valids: dict[str, torch.Tensor], members: list[str],
               agree_px: float) -> tuple[torch.Tensor, torch.Tensor]:
    """Mean motion of ``members`` and where it exists (all valid, pairwise MPD <= ``agree_px``)."""
    ok = torch.stack([valids[m] for m in members]).all(0)
    for i, a in enumerate(members):
        for b in members[i + 1:]:
            ok &= torch.nan_to_num(mean_pairwise_distance(duvs[a], duvs[b]), nan=math.inf) <= agree_px
    return torch.stack([duvs[m] for m in members]).mean(0), ok


def _summary(x: np.ndarray) -> dict:
    x = x[np.isfinite(x)]
    if x.size == 0:
        return {"mean": None, "q90": None, "n": 0}
    return {"mean": float(x.mean()), "q90": float(np.quantile(x, 0.9)), "n": int(x.size)}


def bench_real(videos: list[RealVideo], estimators: dict[str, object], *, device: str = "cpu",
               consensus: list[str] | None = None, agree_px: float = AGREE_PX,
               gain_min_px: float = GAIN_MIN_PX) -> tuple[list[RealRow], dict]:
    """Score ``estimators`` (label -> Estimator) on ``videos`` (see the module docstring).

    Args:
        consensus: labels of the estimators whose agreement forms the consensus (default
            :func:`consensus_labels`); each of them is scored against the others only.

    Returns:
        ``(rows, info)``: one row per estimator and video; ``info`` per video: the consensus members and how
        many pairs have a (full) consensus.
    """
    members = consensus_labels(estimators) if consensus is None else list(consensus)
    rows: list[RealRow] = []
    info: dict = {"consensus": members, "agree_px": agree_px, "gain_min_px": gain_min_px, "videos": {}}
    for video in videos:
        t, s = video.anchors, video.step
        # forward, backward, second, long: (t, t+s), (t+s, t), (t+s, t+2s), (t, t+2s)
        a = np.concatenate([t, t + s, t + s, t])
        b = np.concatenate([t + s, t, t + 2 * s, t + 2 * s])
        n = len(t)
        duvs, valids, ms = {}, {}, {}
        for label, est in estimators.items():
            _estimate(est, video, a[:1], b[:1], device)  # warm-up
            if torch.cuda.is_available():
                torch.cuda.synchronize()
            t0 = time.perf_counter()
            duvs[label], valids[label] = _estimate(est, video, a, b, device)
            if torch.cuda.is_available():
                torch.cuda.synchronize()
            ms[label] = (time.perf_counter() - t0) / len(a) * 1e3
        fwd = {k: v[:n] for k, v in duvs.items()}
        fwd_ok = {k: v[:n] for k, v in valids.items()}
        full_ok = (_consensus(fwd, fwd_ok, members, agree_px)[1] if len(members) >= MIN_MEMBERS
                   else torch.zeros(n, dtype=torch.bool))
        info["videos"][video.name] = {"frames": video.total_frames, "pairs": n, "step": s,
                                      "consensus_pairs": int(full_ok.sum())}
        for label in estimators:
            duv, valid = duvs[label], valids[label]
            f, bwd, sec, lng = (duv[k * n : (k + 1) * n] for k in range(4))
            vf, vb, vs, vl = (valid[k * n : (k + 1) * n] for k in range(4))
            own = [m for m in members if m != label]
            agree = np.full(n, np.nan)
            gain, gain_n = float("nan"), 0
            if len(own) >= MIN_MEMBERS:
                cons, ok = _consensus(fwd, fwd_ok, own, agree_px)
                ok &= vf
                if ok.any():
                    agree[ok.numpy()] = mean_pairwise_distance(f[ok], cons[ok]).double().numpy()
                    gain, gain_n = motion_gain(f[ok], cons[ok], min_norm=gain_min_px)
            size = tuple(video.frames.shape[1:3])
            fb = np.full(n, np.nan)
            m = vf & vb
            if m.any():
                fb[m.numpy()] = corner_norm(compose_duv(f[m], bwd[m], size)).double().numpy()
            cyc = np.full(n, np.nan)
            m = vf & vs & vl
            if m.any():
                cyc[m.numpy()] = mean_pairwise_distance(lng[m], compose_duv(f[m], sec[m], size)).double().numpy()
            res, ident = _photometric(video, f, vf)
            fin = np.isfinite(res) & np.isfinite(ident)
            photo = {"residual": None, "identity": None, "ratio": None, "n": int(fin.sum())}
            if fin.any() and ident[fin].sum() > 0:
                photo.update(residual=float(res[fin].mean()), identity=float(ident[fin].mean()),
                             ratio=float(res[fin].sum() / ident[fin].sum()))
            agreement = {**_summary(agree), "members": own, "leave_one_out": label in members}
            with np.errstate(divide="ignore", invalid="ignore"):
                ratio = res / ident
            rows.append(RealRow(
                label, video.name, n, float(valid.float().mean()), ms[label], agreement,
                None if gain_n == 0 else gain, gain_n, _summary(fb), _summary(cyc), photo,
                samples={"agreement": agree.tolist(), "fb": fb.tolist(), "cycle": cyc.tolist(),
                         "photometric_ratio": ratio.tolist()}))
    return rows, info


def _f(v, digits: int = 2) -> str:
    return "–" if v is None or (isinstance(v, float) and not math.isfinite(v)) else f"{v:.{digits}f}"


def format_real(rows: list[RealRow], info: dict) -> str:
    """Markdown table, one row per estimator and video, with a line on the consensus of each video."""
    from ..utils.machine import machine_line

    lines = [f"machine: {machine_line()}", ""]
    for name, v in info["videos"].items():
        lines.append(f"{name}: {v['frames']} frames, {v['pairs']} pairs (t, t+{v['step']}); consensus of "
                     f"{', '.join(info['consensus']) or 'none'} (pairwise MPD <= {info['agree_px']:g} px) on "
                     f"{v['consensus_pairs']} pairs")
    lines += ["", "Agreement and gain of a consensus member are against the others only (leave-one-out, marked *). "
              f"Gain on consensus pairs >= {info['gain_min_px']:g} px. fb: forward-backward, cycle: 3-frame "
              "cycle (mean corner px). photo: photometric residual / that of no motion.", ""]
    lines.append("| estimator | video | pairs | valid | agree px | agree q90 | agree n | gain (n) | fb px | fb q90 | "
                 "cycle px | cycle q90 | photo ratio | ms/pair |")
    lines.append("|" + "---|" * 14)
    for r in rows:
        a = r.agreement
        star = " *" if a["leave_one_out"] else ""
        gain = f"{r.gain:.2f} ({r.gain_pairs})" if r.gain is not None else "–"
        lines.append(f"| {r.estimator}{star} | {r.video} | {r.pairs} | {100 * r.valid_share:.0f} % | {_f(a['mean'])} | "
                     f"{_f(a['q90'])} | {a['n']} | {gain} | {_f(r.fb['mean'])} | {_f(r.fb['q90'])} | "
                     f"{_f(r.cycle['mean'])} | {_f(r.cycle['q90'])} | {_f(r.photometric['ratio'], 3)} | "
                     f"{r.ms_per_pair:.1f} |")
    return "\n".join(lines)


def plot_real(rows: list[RealRow], path: str | Path) -> None:
    """Box plots of agreement, forward-backward and cycle errors per estimator (and video), PNG at ``path``."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    from ..io.atomic import atomic_path

    many = len({r.video for r in rows}) > 1
    labels = [f"{r.estimator}\n{r.video}" if many else r.estimator for r in rows]
    fig = Figure(figsize=(max(8, 1.3 * len(rows) * 3), 4.5), dpi=100)
    FigureCanvasAgg(fig)
    for k, (key, title) in enumerate((("agreement", "MPD to the feature consensus"),
                                      ("fb", "forward-backward error"), ("cycle", "3-frame cycle error"))):
        ax = fig.add_subplot(1, 3, k + 1)
        data = [np.asarray(r.samples[key], dtype=float) for r in rows]
        data = [d[np.isfinite(d)] for d in data]
        pos = [i for i, d in enumerate(data) if d.size]
        if pos:
            ax.boxplot([data[i] for i in pos], positions=pos, showfliers=True, widths=0.6)
        ax.set_xticks(range(len(rows)))
        ax.set_xticklabels(labels, rotation=35, ha="right", fontsize=7)
        ax.set_xlim(-0.6, len(rows) - 0.4)
        ax.set_yscale("symlog", linthresh=1.0)
        ax.set_ylabel("px (240x320)")
        ax.set_title(title, fontsize=10)
        ax.grid(axis="y", alpha=0.3)
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png")


def run_real_bench(paths: list[str | Path], estimators: dict[str, object], *, step: int = 5,
                   pairs: int | None = None, device: str = "cpu", agree_px: float = AGREE_PX,
                   gain_min_px: float = GAIN_MIN_PX, out: str | Path | None = None,
                   consensus: list[str] | None = None) -> tuple[list[RealRow], str]:
    """``bench-estimators --real``: :func:`bench_real` on ``paths`` (each prepared into a temporary store,
    deleted afterwards), and with ``out`` ``out/results.json``, ``out/table.md`` and ``out/real_bench.png``.

    Returns:
        ``(rows, table)``.
    """
    from ..io.atomic import atomic_write_json, atomic_write_text

    videos = []
    with tempfile.TemporaryDirectory() as tmp:
        for k, p in enumerate(paths):
            v = load_real_video(p, step=step, pairs=pairs, workdir=Path(tmp) / str(k))
            if v.name in {w.name for w in videos}:
                v.name = f"{v.name} ({k + 1})"
            videos.append(v)
    rows, info = bench_real(videos, estimators, device=device, consensus=consensus, agree_px=agree_px,
                            gain_min_px=gain_min_px)
    table = format_real(rows, info)
    if out is not None:
        out = Path(out)
        atomic_write_json(out / "results.json", {"info": info, "rows": [asdict(r) for r in rows]}, indent=1)
        atomic_write_text(out / "table.md", table + "\n")
        plot_real(rows, out / "real_bench.png")
    return rows, table
