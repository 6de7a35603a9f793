"""The shape of a camera's motion: how it moves over time, beyond its class distribution (issue 25).

:func:`motion_shape` reads any motion table (synthetic ``truth.parquet``, an estimated real video's table) at one
frame step ``dn`` and reports, per table, a :class:`MotionShape`:

* ``sigma``: the static threshold (given, or :func:`~endomotion.data.sequences.sigma_from_table` over the
  training videos, all videos by default) and the share of *static* pairs (mean corner norm ``<= sigma``, the
  paper's 71-76 %);
* the sequences of the learning stage (:class:`~endomotion.data.sequences.SequenceSpec`: N recall frames ``dn``
  apart, starts every ``dc`` frames, the next motion as target): the *anchor* share (target norm ``> sigma``) and
  the *still* share (target norm ``< still_px``, a camera that does not visibly move: 0.5 px by default);
* the step-to-step correlation ``r = sum d_t . d_{t+1} / sqrt(sum |d_t|^2 sum |d_{t+1}|^2)`` of one video's
  consecutive disjoint steps (``d_t`` the motion ``(t, t+dn)``, ``d_{t+1}`` the one ``(t+dn, t+2dn)``, all 8 corner
  coordinates flattened; every phase ``t mod dn`` pooled), per video and its median;
* the same (uncentred, normalised) autocorrelation at lags of ``0 .. max_lag_s`` in the table's frame spacing,
  pooled over the videos (its value at lag ``dn`` is the pooled step-to-step correlation);
* on anchors, the mean corner error (:func:`~endomotion.geometry.mean_pairwise_distance`) of the baselines of
  :mod:`~endomotion.evaluation.baselines` that use the past motion alone: ``zero`` (no motion), ``taylor_o0``
  (repeat the last motion), ``taylor_o1`` (``2 d_K - d_{K-1}``) and ``taylor_o2``
  (:func:`~endomotion.prediction.taylor.taylor`), and the ratios ``o1_over_zero`` and ``o2_over_o1`` (the paper's
  Table 2 has O(2)/O(1) 1.33-1.34 with these definitions);
* moves: runs of consecutive moving steps (norm ``> sigma``) along the disjoint chains, their durations in
  seconds, and the norms of the moving steps.

:func:`format_shape` writes the results as a Markdown table, :func:`plot_shape` overlays the tables in one figure
(autocorrelation, step-norm histogram, move durations).
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, field

import numpy as np
import torch

from ..data.sequences import SequenceSpec, sigma_from_table
from ..geometry import corner_norm, mean_pairwise_distance
from ..io.atomic import atomic_path
from ..io.motion_table import MotionTable
from ..prediction.taylor import taylor

__all__ = ["SHAPE_BASELINES", "STILL_PX", "NORM_BINS", "MotionShape", "motion_shape", "shape_of", "step_correlation",
           "autocorrelation", "format_shape", "plot_shape"]

SHAPE_BASELINES: tuple[str, ...] = ("zero", "taylor_o0", "taylor_o1", "taylor_o2")
"""The baselines scored on anchors (names as in :data:`~endomotion.evaluation.baselines.BASELINES`)."""
STILL_PX = 0.5
"""Default still threshold: a target whose mean corner norm (px at 240x320) is below this did not visibly move."""
NORM_BINS: np.ndarray = np.logspace(-2, 2, 41)
"""Histogram bin edges of the step norms (px): 10 per decade from 0.01 to 100 px, values outside go to the ends."""
DURATION_BINS_S: np.ndarray = np.arange(0.0, 4.01, 0.2)
"""Histogram bin edges of the move durations (s); longer moves go to the last bin."""


@dataclass
class MotionShape:
    """The shape of one motion table's motion (:func:`motion_shape`). Norms and errors in px at 240x320.

    Attributes:
        name: the table's name. videos: videos with pairs at ``step``. pairs: their valid pairs.
        step: ``dn``; fps: frames per second (durations). sigma: the static threshold, sigma_source: its origin.
        static_share: valid pairs with norm ``<= sigma``.
        still_px: the still threshold. sequences: scored sequences (target and last 3 recall motions valid).
        anchor_share, still_share: sequences whose target norm is ``> sigma`` / ``< still_px``.
        correlation: per video, the step-to-step correlation (NaN for a video without motion).
        correlation_median: their median (over the finite ones).
        lags_s, autocorrelation: lags (s) and the pooled normalised autocorrelation at each.
        anchors: scored anchor sequences. errors: mean error on anchors per :data:`SHAPE_BASELINES`.
        o1_over_zero, o0_over_zero, o2_over_o1: ratios of those errors.
        move_durations_s: every run of consecutive moving steps, its length x dn / fps (all phases pooled).
        move_norms: the norms of the moving steps; norm_counts: histogram of all valid step norms (:data:`NORM_BINS`).
    """

    name: str
    videos: int
    pairs: int
    step: int
    fps: float
    sigma: float
    sigma_source: str
    static_share: float
    still_px: float
    sequences: int
    anchor_share: float
    still_share: float
    correlation: dict[str, float]
    correlation_median: float
    lags_s: list[float]
    autocorrelation: list[float]
    anchors: int
    errors: dict[str, float]
    o0_over_zero: float
    o1_over_zero: float
    o2_over_o1: float
    move_durations_s: list[float] = field(default_factory=list)
    move_norms: list[float] = field(default_factory=list)
    norm_counts: list[int] = field(default_factory=list)

    @property
    def move_duration_median_s(self) -> float:
        return float(np.median(self.move_durations_s)) if self.move_durations_s else float("nan")

    @property
    def move_norm_median(self) -> float:
        return float(np.median(self.move_norms)) if self.move_norms else float("nan")

    def to_dict(self) -> dict:
        """Plain JSON types; NaN becomes ``None``. The per-step lists are kept (durations, norms rounded)."""
        def num(x):
            if isinstance(x, float):
                return x if math.isfinite(x) else None
            if isinstance(x, dict):
                return {k: num(v) for k, v in x.items()}
            if isinstance(x, list):
                return [num(v) for v in x]
            return x
        d = num(asdict(self))
        d["move_durations_s"] = [round(v, 4) for v in self.move_durations_s]
        d["move_norms"] = [round(v, 4) for v in self.move_norms]
        d["move_duration_median_s"] = num(self.move_duration_median_s)
        d["move_norm_median"] = num(self.move_norm_median)
        return d


def _corr(a: np.ndarray, b: np.ndarray) -> float:
    """``sum a.b / sqrt(sum |a|^2 sum |b|^2)`` over rows of ``(n, 8)``; NaN without energy."""
    den = math.sqrt(float((a * a).sum()) * float((b * b).sum()))
    return float((a * b).sum() / den) if den > 0 else float("nan")


def _dense(table: MotionTable, video: str, step: int) -> tuple[int, np.ndarray, np.ndarray]:
    """One video's motions at ``step`` on a dense frame grid: first frame, ``(F, 8)`` duv (0 where missing or
    invalid) and ``(F,)`` validity."""
    m = (table.video.astype(str) == video) & (table.step == step)
    fr = table.frame[m]
    if fr.size == 0:
        return 0, np.zeros((0, 8)), np.zeros(0, bool)
    f0 = int(fr.min())
    n = int(fr.max()) - f0 + 1
    d = np.zeros((n, 8), np.float64)
    ok = np.zeros(n, bool)
    v = table.valid[m]
    d[fr[v] - f0] = np.nan_to_num(table.duv[m][v].reshape(-1, 8).astype(np.float64))
    ok[fr[v] - f0] = True
    return f0, d, ok


def _present(table: MotionTable, video: str, step: int, f0: int, n: int) -> np.ndarray:
    m = (table.video.astype(str) == video) & (table.step == step)
    out = np.zeros(n, bool)
    out[table.frame[m] - f0] = True
    return out


def _lagged(d: np.ndarray, ok: np.ndarray, lag: int) -> tuple[np.ndarray, np.ndarray]:
    """Rows ``(d_f, d_{f+lag})`` where both are valid."""
    if lag >= len(d):
        return np.zeros((0, 8)), np.zeros((0, 8))
    both = ok[: len(d) - lag] & ok[lag:]
    return d[: len(d) - lag][both], d[lag:][both]


def step_correlation(duv: np.ndarray, *, lag: int = 1) -> float:
    """The normalised (uncentred) correlation of a motion series with itself ``lag`` rows later.

    Args:
        duv: ``(T, 4, 2)`` (or ``(T, 8)``) consecutive motions of one video (rows one step apart: the disjoint
            steps, ``lag=1``; or a dense table's rows one frame apart, ``lag=dn``).

    Returns:
        ``sum d_t . d_{t+lag} / sqrt(sum |d_t|^2 sum |d_{t+lag}|^2)`` in ``[-1, 1]``; NaN without motion.
        Alternating motions give -1, constant motion +1.
    """
    d = np.asarray(duv, np.float64).reshape(len(duv), -1)
    ok = np.isfinite(d).all(axis=1)
    a, b = _lagged(np.nan_to_num(d), ok, int(lag))
    return _corr(a, b)


def autocorrelation(duv: np.ndarray, lags: Sequence[int]) -> np.ndarray:
    """:func:`step_correlation` at each of ``lags`` (rows), ``(len(lags),)``."""
    return np.array([step_correlation(duv, lag=int(k)) for k in lags])


def _runs(moving: np.ndarray) -> list[int]:
    """Lengths of the runs of ``True`` in a bool sequence."""
    x = np.concatenate([[False], moving.astype(bool), [False]]).astype(np.int8)
    dx = np.diff(x)
    return (np.flatnonzero(dx == -1) - np.flatnonzero(dx == 1)).tolist()


def shape_of(table: MotionTable, *, name: str = "table", sigma: float | None = None,
             train_videos: Sequence[str] | None = None, step: int = 5, fps: float = 25.0,
             spec: SequenceSpec | None = None, still_px: float = STILL_PX, max_lag_s: float = 2.0) -> MotionShape:
    """The :class:`MotionShape` of one table (see the module docstring).

    Args:
        table: motions; only the rows at ``step`` count.
        sigma: the static threshold, px; ``None``: :func:`sigma_from_table` over ``train_videos`` (default: all
            the table's videos).
        step: ``dn`` of the pairs (and of the sequences unless ``spec`` says otherwise).
        fps: the source frame rate (lags and durations in seconds).
        spec: the sequences (default: the paper's N=14, dn=``step``, dc=5).
        still_px: the still threshold, px.
        max_lag_s: the longest autocorrelation lag, seconds.
    """
    step = int(step)
    spec = spec or SequenceSpec(dn=step)
    videos = [v for v in table.videos() if bool(((table.video.astype(str) == v) & (table.step == step)).any())]
    if sigma is None:
        sigma = sigma_from_table(table, list(train_videos) if train_videos is not None else videos, step=step)
        source = "train videos" if train_videos is not None else "all videos"
    else:
        source = "given"
    sigma = float(sigma)
    dense = {v: _dense(table, v, step) for v in videos}
    spacing = 1
    for v in videos:
        fr = np.unique(table.frame[(table.video.astype(str) == v) & (table.step == step)])
        if len(fr) > 1:
            spacing = int(np.gcd.reduce(np.diff(fr)))
            break
    chain = max(1, step // spacing)  # rows between disjoint steps
    lags = list(range(0, int(round(max_lag_s * fps / spacing)) + 1))

    corr, pooled, durations, norms_all = {}, [[np.zeros((0, 8)), np.zeros((0, 8))] for _ in lags], [], []
    recall, target, keep_v = [], [], []
    for v in videos:
        f0, d, ok = dense[v]
        d, ok = d[::spacing], ok[::spacing]
        corr[v] = _corr(*_lagged(d, ok, chain))
        for j, k in enumerate(lags):
            a, b = _lagged(d, ok, k)
            pooled[j][0] = np.concatenate([pooled[j][0], a])
            pooled[j][1] = np.concatenate([pooled[j][1], b])
        nrm = corner_norm(torch.from_numpy(d.reshape(-1, 4, 2))).numpy()
        norms_all.append(nrm[ok])
        for ph in range(chain):
            mv = (nrm[ph::chain] > sigma) & ok[ph::chain]
            durations += [r * step / fps for r in _runs(mv)]
        # sequences: rows at s + k dn (k = 0 .. N-1) present; target (k = N-1) and the last 3 recall valid
        pres = _present(table, v, step, f0, len(dense[v][1]))[::spacing]
        n_rows = spec.recall
        starts = np.arange(0, len(d) - (n_rows - 1) * chain, max(1, spec.dc // spacing))
        if len(starts) == 0:
            continue
        idx = starts[:, None] + np.arange(n_rows)[None] * chain                     # (S, N) rows
        good = pres[idx].all(axis=1) & ok[idx[:, -4:]].all(axis=1)
        idx = idx[good]
        recall.append(d[idx[:, :-1]])
        target.append(d[idx[:, -1]])
        keep_v += [v] * len(idx)

    norms = np.concatenate(norms_all) if norms_all else np.zeros(0)
    auto = [_corr(a, b) for a, b in pooled]
    if recall:
        rec = torch.from_numpy(np.concatenate(recall).reshape(-1, spec.recall - 1, 4, 2))
        tgt = torch.from_numpy(np.concatenate(target).reshape(-1, 4, 2))
    else:
        rec, tgt = torch.zeros(0, spec.recall - 1, 4, 2, dtype=torch.float64), torch.zeros(0, 4, 2, dtype=torch.float64)
    tn = corner_norm(tgt).numpy()
    anchor = tn > sigma
    errors = {}
    a_rec, a_tgt = rec[torch.from_numpy(anchor)], tgt[torch.from_numpy(anchor)]
    for b in SHAPE_BASELINES:
        if not len(a_tgt):
            errors[b] = float("nan")
            continue
        pred = torch.zeros_like(a_tgt) if b == "zero" else taylor(a_rec[:, -(int(b[-1]) + 1):], int(b[-1]))[:, 0]
        errors[b] = float(mean_pairwise_distance(pred, a_tgt).mean())

    def ratio(x: str, y: str) -> float:
        return errors[x] / errors[y] if errors[y] and math.isfinite(errors[y]) else float("nan")

    finite = [c for c in corr.values() if math.isfinite(c)]
    s = len(tn)
    return MotionShape(
        name=name, videos=len(videos), pairs=int(norms.size), step=step, fps=float(fps), sigma=sigma,
        sigma_source=source, static_share=float((norms <= sigma).mean()) if norms.size else float("nan"),
        still_px=float(still_px), sequences=s, anchor_share=float(anchor.mean()) if s else float("nan"),
        still_share=float((tn < still_px).mean()) if s else float("nan"), correlation=corr,
        correlation_median=float(np.median(finite)) if finite else float("nan"),
        lags_s=[k * spacing / fps for k in lags], autocorrelation=auto, anchors=int(anchor.sum()), errors=errors,
        o0_over_zero=ratio("taylor_o0", "zero"), o1_over_zero=ratio("taylor_o1", "zero"),
        o2_over_o1=ratio("taylor_o2", "taylor_o1"), move_durations_s=[float(x) for x in durations],
        move_norms=[float(x) for x in norms[norms > sigma]],
        norm_counts=[int(c) for c in np.histogram(np.clip(norms, NORM_BINS[0], NORM_BINS[-1]), NORM_BINS)[0]],
    )


def motion_shape(tables: Mapping[str, MotionTable], *, sigma: float | Mapping[str, float] | None = None,
                 train_videos: Mapping[str, Sequence[str]] | None = None, step: int = 5, fps: float = 25.0,
                 spec: SequenceSpec | None = None, still_px: float = STILL_PX,
                 max_lag_s: float = 2.0) -> dict[str, MotionShape]:
    """:func:`shape_of` for each of ``tables`` (name -> table), in order.

    Args:
        sigma: one threshold for all, one per name (a missing name computes its own), or ``None``.
        train_videos: per name, the videos σ is computed from (default: all the table's videos).
        step, fps, spec, still_px, max_lag_s: as :func:`shape_of`.
    """
    out = {}
    for name, table in tables.items():
        sg = sigma.get(name) if isinstance(sigma, Mapping) else sigma
        tv = train_videos.get(name) if train_videos is not None else None
        out[name] = shape_of(table, name=name, sigma=sg, train_videos=tv, step=step, fps=fps, spec=spec,
                             still_px=still_px, max_lag_s=max_lag_s)
    return out


def _f(x: float, fmt: str = ".2f") -> str:
    return format(x, fmt) if math.isfinite(x) else "-"


def format_shape(shapes: Mapping[str, MotionShape] | Sequence[MotionShape]) -> str:
    """A Markdown table, one row per table, with the definitions under it."""
    rows = list(shapes.values()) if isinstance(shapes, Mapping) else list(shapes)
    head = ("| table | videos | σ px | static | anchors | still | step corr (median) | O(0)/zero | O(1)/zero "
            "| O(2)/O(1) | zero px | O(1) px | O(2) px | move s (median) | move px (median) |")
    lines = [head, "|---|" + "---:|" * (head.count("|") - 2)]
    for s in rows:
        lines.append(
            f"| {s.name} | {s.videos} | {_f(s.sigma, '.3f')} | {_f(100 * s.static_share, '.1f')} % "
            f"| {_f(100 * s.anchor_share, '.1f')} % ({s.anchors}/{s.sequences}) | {_f(100 * s.still_share, '.1f')} % "
            f"| {_f(s.correlation_median)} | {_f(s.o0_over_zero)} | {_f(s.o1_over_zero)} | {_f(s.o2_over_o1)} "
            f"| {_f(s.errors['zero'])} | {_f(s.errors['taylor_o1'])} | {_f(s.errors['taylor_o2'])} "
            f"| {_f(s.move_duration_median_s)} | {_f(s.move_norm_median)} |")
    still = rows[0].still_px if rows else STILL_PX
    lines += ["", f"static: pairs with mean corner norm <= σ; anchors / still: sequences whose next motion's norm is "
                  f"> σ / < {still:g} px; step corr: per-video normalised correlation of consecutive disjoint "
                  f"steps; errors on anchors: O(0) repeats the last motion, O(1) = 2 d_t - d_(t-1), O(2) adds "
                  f"half the second difference; moves: runs of consecutive steps with norm > σ."]
    return "\n".join(lines) + "\n"


def plot_shape(shapes: Mapping[str, MotionShape] | Sequence[MotionShape], path: str | os.PathLike, *,
               title: str | None = None) -> None:
    """One PNG overlaying the tables: autocorrelation over the lag, histogram of the step norms (in σ, log x) and
    of the move durations."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    rows = list(shapes.values()) if isinstance(shapes, Mapping) else list(shapes)
    fig = Figure(figsize=(15, 4.2))
    FigureCanvasAgg(fig)
    ax1, ax2, ax3 = (fig.add_subplot(1, 3, k) for k in (1, 2, 3))
    for k, s in enumerate(rows):
        c = f"C{k}"
        ax1.plot(s.lags_s, s.autocorrelation, color=c, label=f"{s.name} (step corr {_f(s.correlation_median)})")
        n = max(1, sum(s.norm_counts))
        ax2.stairs(100.0 * np.asarray(s.norm_counts) / n, NORM_BINS, color=c, lw=1.5, label=s.name)
        ax2.axvline(s.sigma, color=c, ls=":", lw=1)
        dur = np.clip(np.asarray(s.move_durations_s), 0, DURATION_BINS_S[-1] - 1e-9)
        cnt = np.histogram(dur, DURATION_BINS_S)[0]
        ax3.stairs(100.0 * cnt / max(1, cnt.sum()), DURATION_BINS_S, color=c, lw=1.5, label=s.name)
    ax1.axhline(0, color="0.6", lw=0.8)
    ax1.set_xlabel("lag [s]")
    ax1.set_ylabel("normalised autocorrelation of duv")
    ax1.legend(fontsize=8)
    ax2.set_xscale("log")
    ax2.set_xlabel("step norm: mean corner norm [px at 240x320] (dotted: σ)")
    ax2.set_ylabel("valid steps [%]")
    ax2.legend(fontsize=8)
    ax3.set_xlabel("move duration [s] (consecutive steps > σ)")
    ax3.set_ylabel("moves [%]")
    ax3.legend(fontsize=8)
    fig.suptitle(title or "camera motion shape")
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png")
