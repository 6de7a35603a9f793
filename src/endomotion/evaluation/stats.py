"""Motion statistics: the static threshold σ, a motion classifier and the class distribution of a dataset.

The paper (Huber et al., MICCAI 2023) thresholds motions at σ, the standard deviation over the dataset of the
per-pair motion size (:func:`endomotion.geometry.corner_norm`, the mean corner displacement), and reports that
most of the laparoscopic video is static: **Cholec80 76.21 % static, AutoLaparo 71.29 % static, 2.81 % up**.
:func:`motion_distribution` computes the same kind of table for any motion table.

Classes (:data:`MOTION_CLASSES`), defined precisely in :func:`classify_motion` and in the section "Motion
classes" of ``docs/conventions.md``:

``static``, ``up``, ``down``, ``left``, ``right``, ``zoom_in``, ``zoom_out``, ``rotate_left``, ``rotate_right``,
``mixed``.

For tables with an ``err_px`` column (the estimator's expected corner error per pair), :func:`err_px_summary`
gives its median, 90 % quantile and share above 1 px, and :func:`plot_err_px` its histogram;
:func:`motion_distribution` attaches the summary as :attr:`MotionStats.err_px`.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch
from torch import Tensor

from .. import WORK_SIZE
from ..geometry import center_displacement, corner_norm, image_corners
from ..io.atomic import atomic_path
from ..io.motion_table import MotionTable

__all__ = [
    "MOTION_CLASSES",
    "ERR_PX_BINS",
    "ErrPxStats",
    "MotionComponents",
    "MotionStats",
    "classify_motion",
    "err_px_summary",
    "format_distribution",
    "format_err_px",
    "motion_components",
    "motion_distribution",
    "plot_distribution",
    "plot_err_px",
    "err_px_plot_path",
    "sigma_of",
    "write_stats_plots",
]

MOTION_CLASSES: tuple[str, ...] = (
    "static", "up", "down", "left", "right", "zoom_in", "zoom_out", "rotate_left", "rotate_right", "mixed",
)
"""The motion classes; :func:`classify_motion` with ``codes=True`` returns indices into this tuple."""


def _as_duv(duv: np.ndarray | Tensor, name: str = "duv") -> Tensor:
    """``(N, 4, 2)`` float64 tensor, or ``ValueError``."""
    if isinstance(duv, Tensor):
        t = duv.detach().to("cpu", torch.float64)
    else:
        try:
            t = torch.as_tensor(np.asarray(duv, dtype=np.float64))
        except (TypeError, ValueError) as e:
            raise ValueError(f"{name} must be a numeric (N, 4, 2) array: {e}") from None
    if t.ndim != 3 or tuple(t.shape[1:]) != (4, 2):
        raise ValueError(f"{name} must have shape (N, 4, 2), got {tuple(t.shape)}")
    return t


def _as_scale(scale, n: int) -> Tensor:
    """``(sx, sy)`` or ``(n, 2)`` -> float64 ``(1 or n, 1, 2)``, or ``ValueError``."""
    s = torch.as_tensor(np.asarray(scale, dtype=np.float64))
    if s.shape == (2,):
        s = s[None]
    if s.ndim != 2 or s.shape[1] != 2 or s.shape[0] not in (1, n):
        raise ValueError(f"scale must be (sx, sy) or one (sx, sy) per motion ({n}, 2), got shape {tuple(s.shape)}")
    if not bool(torch.isfinite(s).all()) or bool((s <= 0).any()):
        raise ValueError("scale factors must be finite and positive")
    return s[:, None, :]


def sigma_of(duv: np.ndarray | Tensor) -> float:
    """σ of a dataset: the (population) standard deviation of the per-pair motion size.

    The size of a motion is its mean corner norm, :func:`endomotion.geometry.corner_norm` (pixels). Rows with a
    non-finite ``duv`` (failed estimates) are ignored. A pair whose size is below σ is ``static``.

    Args:
        duv: ``(N, 4, 2)`` numpy array or tensor, pixels.

    Returns:
        σ in pixels (``np.std`` with ``ddof=0`` of the sizes).

    Raises:
        ValueError: wrong shape, or no finite row.
    """
    t = _as_duv(duv)
    finite = torch.isfinite(t).all(dim=(1, 2))
    if not bool(finite.any()):
        raise ValueError("sigma_of needs at least one finite motion")
    return float(np.std(corner_norm(t[finite]).numpy()))


@dataclass
class MotionComponents:
    """The decomposition of motions used by :func:`classify_motion` (all ``(N,)`` numpy float64, pixels).

    Attributes:
        size: mean corner norm (:func:`~endomotion.geometry.corner_norm`).
        tx, ty: displacement of the image centre (:func:`~endomotion.geometry.center_displacement`);
            ``tx > 0`` camera pans right, ``ty > 0`` camera moves down.
        zoom: mean inward radial component of the corner displacements after removing ``(tx, ty)``;
            ``> 0`` corners move towards the centre (zoom in).
        rotation: mean tangential component of the corner displacements after removing ``(tx, ty)``, positive
            when the corners turn clockwise about the centre as drawn on screen (x right, y down): the camera
            rolls clockwise (``rotate_right``).

    With a ``scale`` (:func:`motion_components`), ``tx``, ``ty``, ``zoom`` and ``rotation`` are in source-aspect
    units (the motion mapped back through the per-axis resize of the clip); ``size`` stays in pixels at ``size``,
    the units of σ.
    """

    size: np.ndarray
    tx: np.ndarray
    ty: np.ndarray
    zoom: np.ndarray
    rotation: np.ndarray


def motion_components(duv: np.ndarray | Tensor, size: tuple[int, int] = WORK_SIZE, *,
                      scale: tuple[float, float] | np.ndarray | None = None,
                      homography: np.ndarray | Tensor | None = None) -> MotionComponents:
    """Decompose motions into translation, zoom and rotation (see :class:`MotionComponents`).

    Args:
        duv: ``(N, 4, 2)``, finite, pixels at ``size``.
        size: image size ``(H, W)``.
        scale: ``(sx, sy)`` (or ``(N, 2)``, one per motion): source pixels per pixel along x and y, for frames
            resized anisotropically from their source (a 16:9 clip squashed to 4:3). The motion is decomposed
            after mapping the image to source-aspect coordinates ``(sx x, sy y)``: the centre displacement
            scales per axis (``S H S^-1`` moves the mapped centre by ``S (H(c) - c)``), and zoom and rotation
            are measured along the source's own diagonals, so a zoom or a roll of the source camera is one
            here too. ``None`` (or equal factors): the pixels themselves (equal factors only scale every
            component alike). ``size`` (the corner norm) is not scaled.
        homography: ``(N, 3, 3)`` ``duv_to_homography(duv, size)`` when the caller has it (the live loop):
            the centre displacement is read from it instead of solving for it again.

    Raises:
        ValueError: wrong shape or non-finite values, or a non-positive ``scale``.
    """
    t = _as_duv(duv)
    if not bool(torch.isfinite(t).all()):
        raise ValueError("duv has non-finite rows; drop invalid rows before classifying")
    n = t.shape[0]
    s = torch.ones(1, 1, 2, dtype=torch.float64) if scale is None else _as_scale(scale, n)  # (1 or N, 1, 2)
    if n == 0:
        e = np.zeros(0)
        return MotionComponents(e, e.copy(), e.copy(), e.copy(), e.copy())
    h, w = int(size[0]), int(size[1])
    if homography is None:
        trans = center_displacement(t, (h, w))
    else:
        Hm = torch.as_tensor(np.asarray(homography) if not isinstance(homography, Tensor) else homography,
                             dtype=torch.float64).reshape(n, 3, 3)
        c0 = torch.tensor([(w - 1) / 2.0, (h - 1) / 2.0, 1.0], dtype=torch.float64)
        q = Hm @ c0
        trans = q[:, :2] / q[:, 2:3] - c0[:2]
    trans = trans * s[:, 0]                                                   # (N, 2), source-aspect units
    c = torch.tensor([(w - 1) / 2.0, (h - 1) / 2.0], dtype=torch.float64)
    r = (image_corners((h, w), dtype=torch.float64) - c) * s                  # (1 or N, 4, 2) centre -> corner
    e_r = r / torch.linalg.vector_norm(r, dim=-1, keepdim=True)              # outward unit vectors
    e_cw = torch.stack([-e_r[..., 1], e_r[..., 0]], dim=-1)                   # clockwise on screen (y down)
    d = t * s - trans[:, None, :]                                             # corner motion about the centre
    zoom = -(d * e_r).sum(-1).mean(-1)
    rot = (d * e_cw).sum(-1).mean(-1)
    return MotionComponents(size=corner_norm(t).numpy(), tx=trans[:, 0].numpy(), ty=trans[:, 1].numpy(),
                            zoom=zoom.numpy(), rotation=rot.numpy())


def classify_labels(duv: np.ndarray | torch.Tensor, sigma: float, *,
                    scale: tuple[float, float] | np.ndarray | None = None,
                    homography: np.ndarray | Tensor | None = None) -> np.ndarray:
    """``(N, 4, 2)`` motions at 240x320 -> label ids 0..6 (static, up, down, left, right, zoom_in, zoom_out).

    Static when the mean corner norm (pixels at 240x320, the units of ``sigma``) is below ``sigma``; else the
    largest of ``|tx|``, ``|ty|`` (centre displacement) and ``|zoom|`` (mean inward radial corner motion) names
    the label, its sign the direction (:func:`~endomotion.evaluation.stats.motion_components`).

    Args:
        scale: ``(sx, sy)`` or ``(N, 2)``: source pixels per pixel (:func:`source_scale`). The components are
            then measured in source-aspect units, after mapping the frame back through its resize, so an
            anisotropically squashed clip is classified as its camera moved. ``None`` (or equal factors, a
            4:3 crop): in pixels, as before.
        homography: ``(N, 3, 3)`` of ``duv`` at 240x320, when known (:func:`motion_components`).
    """
    c = motion_components(duv, WORK_SIZE, scale=scale, homography=homography)
    mags = np.stack([np.abs(c.tx), np.abs(c.ty), np.abs(c.zoom)], axis=1)
    k = np.argmax(mags, axis=1)
    out = np.where(k == 0, np.where(c.tx > 0, 4, 3),
                   np.where(k == 1, np.where(c.ty > 0, 2, 1), np.where(c.zoom > 0, 5, 6)))
    return np.where(c.size < sigma, 0, out).astype(np.int64)


def classify_motion(duv: np.ndarray | Tensor, sigma: float, *, size: tuple[int, int] = WORK_SIZE,
                    dominance: float = 0.6, codes: bool = False) -> np.ndarray:
    """Classify each motion into one of :data:`MOTION_CLASSES`.

    Rule, per pair (components from :func:`motion_components`, all in pixels):

    1. ``static`` if the motion size (mean corner norm) is below ``sigma``.
    2. Otherwise the four magnitudes ``|tx|`` (horizontal pan), ``|ty|`` (vertical), ``|zoom|`` and
       ``|rotation|`` compete; the largest one names the class if it is at least ``dominance`` times their
       sum, else the class is ``mixed``.
    3. The sign gives the direction: ``tx > 0`` ``right`` (camera pans right), ``tx < 0`` ``left``,
       ``ty > 0`` ``down`` (camera moves down), ``ty < 0`` ``up``, ``zoom > 0`` ``zoom_in`` (corners move
       inwards), ``zoom < 0`` ``zoom_out``, ``rotation > 0`` ``rotate_right`` (the corners of frame ``t+dn``
       turn clockwise about the centre of frame ``t`` as drawn on screen with y down: the camera rolls
       clockwise), ``rotation < 0`` ``rotate_left``.

    Horizontal and vertical translation are separate components, so a pure vertical motion is always ``up`` or
    ``down`` and a diagonal pan at 45° is ``mixed`` (with the default ``dominance`` a pan is named by its axis
    when it lies within about 34° of it).

    Args:
        duv: ``(N, 4, 2)`` finite motions (numpy or torch), pixels at ``size``.
        sigma: the static threshold (:func:`sigma_of`), pixels.
        size: image size ``(H, W)``.
        dominance: share of the summed component magnitudes the winning one needs, in ``(0.25, 1]``.
        codes: return int64 indices into :data:`MOTION_CLASSES` instead of strings.

    Returns:
        ``(N,)`` array of class names (``dtype=object``) or int64 codes.

    Raises:
        ValueError: wrong shape, non-finite ``duv``, negative/non-finite ``sigma`` or ``dominance`` out of range.
    """
    if not np.isfinite(sigma) or sigma < 0:
        raise ValueError(f"sigma must be a finite non-negative number, got {sigma}")
    if not 0.25 < dominance <= 1.0:
        raise ValueError(f"dominance must be in (0.25, 1], got {dominance}")
    comp = motion_components(duv, size)
    mags = np.stack([np.abs(comp.tx), np.abs(comp.ty), np.abs(comp.zoom), np.abs(comp.rotation)], axis=1)
    k = np.argmax(mags, axis=1)
    total = mags.sum(axis=1)
    win = mags[np.arange(len(k)), k] if len(k) else np.zeros(0)
    signed = np.stack([comp.tx, comp.ty, comp.zoom, comp.rotation], axis=1)
    pos = signed[np.arange(len(k)), k] > 0 if len(k) else np.zeros(0, bool)
    idx = {name: i for i, name in enumerate(MOTION_CLASSES)}
    names_pos = np.array([idx["right"], idx["down"], idx["zoom_in"], idx["rotate_right"]])
    names_neg = np.array([idx["left"], idx["up"], idx["zoom_out"], idx["rotate_left"]])
    out = np.where(pos, names_pos[k], names_neg[k]) if len(k) else np.zeros(0, np.int64)
    out = np.where(win >= dominance * total, out, idx["mixed"])
    out = np.where(comp.size < sigma, idx["static"], out).astype(np.int64)
    if codes:
        return out
    return np.array([MOTION_CLASSES[i] for i in out], dtype=object)


ERR_PX_BINS: np.ndarray = np.logspace(-2, 2, 41)
"""Histogram bin edges of ``err_px`` (px): 10 per decade from 0.01 to 100 px; values outside go to the end bins."""


@dataclass
class ErrPxStats:
    """The distribution of a table's ``err_px`` over its valid pairs with a known (finite) value.

    Attributes:
        n: valid pairs with a known err_px. n_unknown: valid pairs whose err_px is NaN.
        median, q90: median and 90 % quantile in px (NaN when ``n == 0``).
        above: share of the ``n`` pairs with err_px above ``threshold`` (0.0 when ``n == 0``).
        threshold: px (1.0).
        counts: per bin of :data:`ERR_PX_BINS` (values clipped into the end bins).
    """

    n: int
    n_unknown: int
    median: float
    q90: float
    above: float
    threshold: float = 1.0
    counts: list[int] = field(default_factory=list)

    def brief(self) -> str:
        """``err_px median 0.42, q90 2.50 px`` (the end of ``endomotion estimate``'s last line)."""
        if self.n == 0:
            return "err_px unknown"
        return f"err_px median {self.median:.2f}, q90 {self.q90:.2f} px"

    def to_dict(self) -> dict:
        """Strict-JSON numbers (``None`` for NaN): n, n_unknown, median, q90, above and threshold."""
        def num(x: float) -> float | None:
            return float(x) if np.isfinite(x) else None
        return {"n": self.n, "n_unknown": self.n_unknown, "median": num(self.median), "q90": num(self.q90),
                "above": self.above, "threshold": self.threshold}


def err_px_summary(table: MotionTable, *, threshold: float = 1.0) -> ErrPxStats | None:
    """Median, 90 % quantile, share above ``threshold`` px and histogram (:data:`ERR_PX_BINS`) of the ``err_px``
    of the valid rows of ``table``; NaN (unknown) values are counted apart. ``None`` when the table has no
    err_px column (the estimator gives none)."""
    if table.err_px is None:
        return None
    valid = np.asarray(table.valid, bool)
    err = np.asarray(table.err_px, np.float64)[valid]
    known = err[np.isfinite(err)]
    n = int(known.size)
    clipped = np.clip(known, ERR_PX_BINS[0], ERR_PX_BINS[-1])
    counts = np.histogram(clipped, bins=ERR_PX_BINS)[0]
    return ErrPxStats(n=n, n_unknown=int(err.size - n),
                      median=float(np.median(known)) if n else float("nan"),
                      q90=float(np.quantile(known, 0.9)) if n else float("nan"),
                      above=float((known > threshold).mean()) if n else 0.0, threshold=float(threshold),
                      counts=[int(c) for c in counts])


def format_err_px(es: ErrPxStats) -> str:
    """One line: ``err_px median 0.42 px, q90 2.50 px, 12.3 % of 900 pairs above 1 px (5 unknown)``."""
    if es.n == 0:
        return f"err_px: no known values ({es.n_unknown} valid pairs unknown)"
    unknown = f" ({es.n_unknown} unknown)" if es.n_unknown else ""
    return (f"err_px median {es.median:.2f} px, q90 {es.q90:.2f} px, {100.0 * es.above:.1f} % of {es.n} pairs "
            f"above {es.threshold:g} px{unknown}")


@dataclass
class MotionStats:
    """Class distribution of the valid motions of a table.

    Attributes:
        sigma: static threshold used (pixels).
        n: number of valid pairs classified.
        n_invalid: rows skipped because ``valid`` is ``False``.
        counts: class -> count, every class of :data:`MOTION_CLASSES` present (0 if none).
        fractions: class -> count / n (all 0.0 when ``n == 0``).
        per_video: video -> class -> count.
        err_px: the table's err_px distribution (:func:`err_px_summary`), or None (no err_px column).
    """

    sigma: float
    n: int
    n_invalid: int
    counts: dict[str, int]
    fractions: dict[str, float]
    per_video: dict[str, dict[str, int]] = field(default_factory=dict)
    err_px: ErrPxStats | None = None

    def to_dict(self) -> dict:
        """``sigma``, ``n``, ``counts`` and ``fractions`` (and ``err_px`` for a table with it): the JSON of
        ``endomotion stats --json``."""
        d = {"sigma": self.sigma, "n": self.n, "counts": self.counts, "fractions": self.fractions}
        if self.err_px is not None:
            d["err_px"] = self.err_px.to_dict()
        return d


def motion_distribution(table: MotionTable, *, sigma: float | None = None, dominance: float = 0.6,
                        size: tuple[int, int] | None = None) -> MotionStats:
    """Classify the valid rows of a motion table and count the classes.

    Args:
        table: a :class:`~endomotion.io.motion_table.MotionTable`; rows with ``valid == False`` are ignored.
        sigma: static threshold; ``None`` computes it from the valid rows (:func:`sigma_of`).
        dominance: see :func:`classify_motion`.
        size: image size of the motions; ``None`` reads the table's resolution.

    Returns:
        :class:`MotionStats`.
    """
    if not isinstance(table, MotionTable):
        raise TypeError(f"table must be a MotionTable, got {type(table).__name__}")
    size = table.resolution if size is None else size
    valid = np.asarray(table.valid, bool) & np.isfinite(table.duv).all(axis=(1, 2))
    duv = table.duv[valid]
    n = int(valid.sum())
    if sigma is None:
        sigma = sigma_of(duv) if n else 0.0
    labels = classify_motion(duv, float(sigma), size=size, dominance=dominance, codes=True)
    counts = {c: int((labels == i).sum()) for i, c in enumerate(MOTION_CLASSES)}
    fractions = {c: (counts[c] / n if n else 0.0) for c in MOTION_CLASSES}
    videos = table.video[valid].astype(str)
    per_video: dict[str, dict[str, int]] = {}
    for v in dict.fromkeys(videos.tolist()):
        lv = labels[videos == v]
        per_video[v] = {c: int((lv == i).sum()) for i, c in enumerate(MOTION_CLASSES)}
    return MotionStats(sigma=float(sigma), n=n, n_invalid=int(len(table) - n), counts=counts, fractions=fractions,
                       per_video=per_video, err_px=err_px_summary(table))


def format_distribution(stats: MotionStats) -> str:
    """The distribution as a Markdown table (class, count, percent), under a line giving σ and the counts."""
    lines = [f"σ = {stats.sigma:.3f} px, {stats.n} valid pairs ({stats.n_invalid} invalid skipped)", "",
             "| class | count | percent |", "|---|---:|---:|"]
    for c in MOTION_CLASSES:
        lines.append(f"| {c} | {stats.counts.get(c, 0)} | {100.0 * stats.fractions.get(c, 0.0):.2f} % |")
    if stats.err_px is not None:
        lines += ["", format_err_px(stats.err_px)]
    return "\n".join(lines) + "\n"


def plot_distribution(stats: MotionStats, path: str | os.PathLike, *, title: str | None = None) -> None:
    """Bar chart of the class percentages, written atomically as a PNG at ``path``."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(8, 4), dpi=100)
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(1, 1, 1)
    pct = [100.0 * stats.fractions.get(c, 0.0) for c in MOTION_CLASSES]
    bars = ax.bar(range(len(MOTION_CLASSES)), pct, color="tab:blue")
    for b, p in zip(bars, pct):
        ax.annotate(f"{p:.1f}", (b.get_x() + b.get_width() / 2, p), ha="center", va="bottom", fontsize=8)
    ax.set_xticks(range(len(MOTION_CLASSES)))
    ax.set_xticklabels(MOTION_CLASSES, rotation=30, ha="right")
    ax.set_ylabel("pairs [%]")
    ax.set_ylim(0, max(max(pct) * 1.15, 1.0))
    ax.set_title(title or f"motion classes (n = {stats.n}, σ = {stats.sigma:.2f} px)")
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png")


def plot_err_px(es: ErrPxStats, path: str | os.PathLike, *, title: str | None = None) -> None:
    """Histogram of err_px (log-x, :data:`ERR_PX_BINS`) with the median, q90 and the 1 px line, written
    atomically as a PNG at ``path``."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(8, 4), dpi=100)
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(1, 1, 1)
    counts = np.asarray(es.counts if es.counts else np.zeros(len(ERR_PX_BINS) - 1), float)
    pct = 100.0 * counts / max(es.n, 1)
    ax.stairs(pct, ERR_PX_BINS, fill=True, color="tab:blue", alpha=0.8)
    ax.set_xscale("log")
    ax.axvline(es.threshold, color="0.3", ls=":", lw=1, label=f"{es.threshold:g} px: {100.0 * es.above:.1f} % above")
    if es.n:
        ax.axvline(es.median, color="tab:green", lw=1.5, label=f"median {es.median:.2f} px")
        ax.axvline(es.q90, color="tab:red", lw=1.5, label=f"q90 {es.q90:.2f} px")
    else:
        ax.text(0.5, 0.5, "no known err_px", transform=ax.transAxes, ha="center", va="center", color="0.4")
    ax.set_xlim(ERR_PX_BINS[0], ERR_PX_BINS[-1])
    ax.set_xlabel("err_px: expected mean corner error [px]")
    ax.set_ylabel("valid pairs [%]")
    ax.legend(loc="upper right", fontsize=8)
    unknown = f", {es.n_unknown} unknown" if es.n_unknown else ""
    ax.set_title(title or f"estimator's expected error per pair (n = {es.n}{unknown})")
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png")


def err_px_plot_path(path: str | os.PathLike) -> Path:
    """Where :func:`write_stats_plots` puts the err_px histogram beside the class chart ``path``:
    ``motion_stats.png`` -> ``motion_stats_err_px.png``."""
    p = Path(path)
    return p.with_name(f"{p.stem}_err_px{p.suffix or '.png'}")


def write_stats_plots(stats: MotionStats, path: str | os.PathLike, *, title: str | None = None) -> list[Path]:
    """The class chart at ``path`` (:func:`plot_distribution`) and, for a table with err_px, its histogram
    beside it (:func:`err_px_plot_path`, :func:`plot_err_px`). Returns the paths written."""
    plot_distribution(stats, path, title=title)
    out = [Path(path)]
    err_path = err_px_plot_path(path)
    if stats.err_px is not None:
        plot_err_px(stats.err_px, err_path, title=f"{title}: err_px" if title else None)
        out.append(err_path)
    return out
