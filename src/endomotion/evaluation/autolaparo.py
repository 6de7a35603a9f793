"""AutoLaparo motion labels (Task 2): does the predicted camera motion at the labelled onset match the clip's label?

The dataset (Wang et al., "AutoLaparo: A New Dataset of Integrated Multi-tasks for Image-guided Surgical
Automation in Laparoscopic Hysterectomy", MICCAI 2022, https://arxiv.org/abs/2208.02049,
https://autolaparo.github.io): 300 clips of 10 s at 25 fps, 1920x1080, selected from phases 2-4 of the 21
hysterectomy videos, each labelled with one laparoscope motion (0 static, 1 up, 2 down, 3 left, 4 right,
5 zoom-in, 6 zoom-out). That much is the dataset's description as quoted in
https://github.com/luiscarlosgph/list-of-surgical-tool-datasets ("300 clips are carefully selected from Phase 2-4
of the 21 videos and each clip lasts for 10 seconds", seven motion modes). **When in a clip the labelled motion
happens we found stated in no primary text** (the paper's and the website's own wording were not available to
us). What the sources show:

* the dataset's own Task-2 code, https://github.com/ziyiwangx/AutoLaparo/blob/main/t2_datapre.py, gives the
  benchmark models frames 1..125 of each clip only (the first 5 s, sampled at 3 fps): the motion to predict
  comes after them;
* Huber et al.'s evaluation (https://github.com/RViMLab/MICCAI2023-Camera-Motion-Prediction,
  ``notebooks/23_02_21_miccai_eval/23_02_21_autolaparo.ipynb``) keeps frames 55..194 of each clip, sequences of
  15 frames 5 apart around frame 125, and pools their predictions per clip;
* a third-party validation (https://github.com/GIND123/Surgical-World-Model,
  ``scripts/eval/validate_camera_autolaparo.py``) describes the label as the motion that begins at T = 5 s and
  lasts under a second, the benchmark predicting it from the frames before T.

So we read the label as the motion that **starts at t = 5 s** (``onset_seconds``, configurable) and evaluate, per
clip, the one step that starts there: the last recall frame is the onset frame ``round(onset_seconds * fps)``
(frame 125 at 25 fps, 0-based) and the predicted step is onset -> onset + Δn (5.0 s -> 5.2 s for Δn = 5); the
recall frames and the history motions all lie before the onset (the frames a benchmark model may see). One
step per clip, not the authors' pooled window. Per clip we compare

* the image-centre displacement ``H(c) - c`` under the predicted motion, normalised by the half width and
  half height (the paper's Fig. 4, as box plots per label; aspect-free), for the predictor(s), Taylor O(1) and
  the estimator's own motion of that step, and
* a classification into the label set (beyond the paper, :func:`classify_labels`): static below σ, else the
  largest of the horizontal pan, vertical pan and zoom components names the label; accuracy and confusion
  matrices. The components are compared in **source-aspect units**: AutoLaparo clips are stored uncropped,
  1920x1080 squashed to 240x320 (x by 1/6, y by 1/4.5), where a pixel of ``ty`` is 0.75 of a pixel of ``tx`` in
  the scene and up/down would win too often; each clip's motion is mapped back through its own resize
  (:func:`source_scale`) before it is decomposed.

σ (:func:`evaluate_autolaparo`): given, or the population std of the mean corner norm over the valid pairs at
step Δn of the DB's train-split videos (:func:`~endomotion.data.sequences.sigma_from_table`); never from a
checkpoint.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import torch

from .. import WORK_SIZE
from ..data.datasets import AUTOLAPARO_LABELS
from ..data.sequences import SequenceSpec, resize_frames
from ..errors import EndomotionError, StoreError, UsageError
from ..geometry import center_displacement
from ..io.atomic import atomic_path
from ..io.frames import frames_to_tensor
from ..io.motion_table import MotionTable, read_motion_table
from ..io.store import FrameStore, VideoEntry
from ..prediction.checkpoint import load_predictor
from ..prediction.data import PairMotions
from ..prediction.model import predict
from ..prediction.taylor import taylor
from .stats import classify_labels, motion_components  # noqa: F401  (classify_labels: re-exported)
from .summary import sigma_for, table_name

__all__ = ["LABELS", "ONSET_SECONDS", "classify_labels", "evaluate_autolaparo", "format_autolaparo",
           "plot_displacements", "source_scale"]

LABELS = tuple(AUTOLAPARO_LABELS[i] for i in range(7))
ONSET_SECONDS = 5.0
"""When the labelled motion starts in an AutoLaparo clip (s): the default of ``evaluate_autolaparo``."""


def source_scale(entry: VideoEntry, size: tuple[int, int] = WORK_SIZE) -> tuple[float, float]:
    """Source pixels per stored pixel, ``(sx, sy)``, of a prepared video: the inverse of its per-axis resize.

    From the crop box (``w / out_w``, ``h / out_h``); without one, the whole ``source_size`` resized to ``size``;
    without either, ``(1.0, 1.0)``. A 4:3 crop gives (nearly) equal factors, an uncropped 1920x1080 AutoLaparo
    clip ``(6.0, 4.5)``.
    """
    box = entry.crop_box
    if box and box.get("w") and box.get("h"):
        out_h, out_w = box.get("out_h", size[0]), box.get("out_w", size[1])
        return float(box["w"]) / float(out_w), float(box["h"]) / float(out_h)
    if entry.source_size:
        h, w = entry.source_size
        return float(w) / size[1], float(h) / size[0]
    return 1.0, 1.0


def _confusion(true: np.ndarray, pred: np.ndarray) -> list[list[int]]:
    m = np.zeros((7, 7), dtype=np.int64)
    np.add.at(m, (true, pred), 1)
    return m.tolist()


def evaluate_autolaparo(db_root: str | Path, checkpoints: list[str | Path], *, motion: str | Path | MotionTable,
                        onset_seconds: float | None = None, sigma: float | None = None, device: str = "cpu",
                        names: list[str] | None = None, at_seconds: float | None = None) -> dict:
    """Per-clip centre displacements and label classification of the step that starts at the motion onset.

    Args:
        db_root: an AutoLaparo DB (``labels.parquet`` beside the manifest).
        checkpoints: predictors to evaluate (their N and Δn set the sequence; none: N = 14, Δn = 5).
        motion: the offline motion table (path or table) at step Δn: the estimator's motion of the step, the
            recall motions of Taylor O(1) and history predictors, and σ.
        onset_seconds: when the labelled motion starts in each clip (default :data:`ONSET_SECONDS`, 5 s, see
            the module docstring). The last recall frame is placed there (frame ``round(onset_seconds * fps)``)
            and the evaluated step runs from it to the frame Δn later.
        sigma: the static threshold in pixels at 240x320. ``None``: the population std of the mean corner norm
            over the valid pairs at step Δn of the DB's train-split videos. Checkpoints' σ is not used.
        device, names: torch device; display names of the checkpoints (default: their backbones).
        at_seconds: the former name of ``onset_seconds`` (same meaning now: the onset, where the last recall
            frame lies; it used to place the first preview frame there).

    Returns:
        ``{"clips": {...arrays...}, "summary": {method: {"accuracy", "confusion"}}, "sigma", "sigma_source",
        "labels", "onset_seconds", "dn", "recall"}``; ``clips`` holds per clip ``video``, ``label``, ``frame``
        (the onset = last recall frame), ``preview_frame``, ``scale_x``/``scale_y`` (:func:`source_scale`) and
        per method ``<m>_dx``, ``<m>_dy`` (normalised centre displacement) and ``<m>_class``.

    Raises:
        StoreError: the DB has no ``labels.parquet``. UsageError: no ``sigma`` and no train-split videos, or
        ``at_seconds`` and ``onset_seconds`` that disagree. MotionTableError: the table has no pairs at step Δn
        (of the train videos). EndomotionError: labels that match no clip, clips too short for the sequence.
    """
    if at_seconds is not None and onset_seconds is not None and float(at_seconds) != float(onset_seconds):
        raise UsageError(f"at_seconds ({at_seconds:g}) is the old name of onset_seconds ({onset_seconds:g}); give one")
    onset_seconds = float(next((t for t in (onset_seconds, at_seconds) if t is not None), ONSET_SECONDS))
    db = FrameStore(db_root)
    lp = Path(db_root) / "labels.parquet"
    if not lp.is_file():
        raise StoreError(f"{db_root}: no labels.parquet; prepare AutoLaparo clips with --dataset autolaparo "
                         f"(the label CSV beside the clips, or --labels FILE)")
    lab = pq.read_table(lp).to_pydict()
    clips = [(v, l) for v, l in zip(lab["video"], lab["label"]) if v in db]
    if not clips:
        raise EndomotionError(f"{lp}: none of its clips is in the database: labels do not match the clips")
    table = motion if isinstance(motion, MotionTable) else read_motion_table(motion)
    models = [load_predictor(c, device) for c in checkpoints]
    meta0 = models[0][1] if models else {"recall": 14, "preview": 1, "dn": 5}
    spec = SequenceSpec(int(meta0["recall"]), 1, int(meta0.get("dn") or 5), 1)
    motions = PairMotions(table, spec.dn)
    sigma, sigma_source = sigma_for(db, table, spec.dn, name=table_name(motion), given=sigma)
    rows = {"video": [], "label": [], "frame": [], "preview_frame": [], "scale_x": [], "scale_y": []}
    hist, est = [], []
    for v, l in clips:
        e = db.entry(v)
        onset = int(round(onset_seconds * e.fps))
        start = onset - (spec.recall - 1) * spec.dn
        if start < 0 or onset + spec.dn >= e.frames:
            raise EndomotionError(f"clip {v}: {e.frames} frames are too few for {spec.recall} recall frames "
                                  f"{spec.dn} apart up to the onset t = {onset_seconds:g} s (frame {onset}) "
                                  f"and the step after it")
        frames = start + spec.offsets()  # recall frames start .. onset, then the preview frame onset + dn
        duv, _ = motions(v, frames)
        sx, sy = source_scale(e, db.size)
        rows["video"].append(v)
        rows["label"].append(int(l))
        rows["frame"].append(int(frames[spec.recall - 1]))
        rows["preview_frame"].append(int(frames[spec.recall]))
        rows["scale_x"].append(sx)
        rows["scale_y"].append(sy)
        hist.append(duv[: spec.recall - 1])
        est.append(duv[spec.recall - 1])
    hist_t = torch.from_numpy(np.nan_to_num(np.stack(hist)))  # (clips, N - 1, 4, 2)
    preds = {"estimator": torch.from_numpy(np.nan_to_num(np.stack(est))),
             "taylor_o1": taylor(hist_t[:, -3:], 1)[:, 0]}
    model_names = [(names or [])[j] if j < len(names or []) else meta["backbone"] for j, (_, meta) in enumerate(models)]
    outs: list[list[torch.Tensor]] = [[] for _ in models]
    with torch.inference_mode():
        for c, (v, f) in enumerate(zip(rows["video"], rows["frame"]) if models else ()):  # each clip read once
            s = f - (spec.recall - 1) * spec.dn
            raw = db.read(v, s + np.arange(spec.recall) * spec.dn)
            for j, (model, meta) in enumerate(models):
                size = tuple(meta.get("input_size", WORK_SIZE))
                x = frames_to_tensor(resize_frames(raw, size), device=device)[None]
                outs[j].append(predict(model, x, hist_t[c : c + 1], size)[0, 0].float().cpu())
    for name, out in zip(model_names, outs):
        preds[name] = torch.stack(out)
    true = np.array(rows["label"])
    scale = np.stack([rows["scale_x"], rows["scale_y"]], axis=1)
    res = {"clips": {**rows}, "summary": {}, "sigma": sigma, "sigma_source": sigma_source, "labels": list(LABELS),
           "onset_seconds": onset_seconds, "dn": spec.dn, "recall": spec.recall}
    for name, duv in preds.items():
        d = center_displacement(duv, WORK_SIZE, normalize=True).numpy()
        res["clips"][f"{name}_dx"], res["clips"][f"{name}_dy"] = d[:, 0], d[:, 1]
        cls = classify_labels(duv, sigma, scale=scale)
        res["clips"][f"{name}_class"] = cls
        res["summary"][name] = {"accuracy": float((cls == true).mean()), "confusion": _confusion(true, cls)}
    return res


def plot_displacements(result: dict, path: str | Path, methods: list[str] | None = None) -> None:
    """Box plots of the normalised centre displacement (x and y) per label, one column per method."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    clips = result["clips"]
    methods = methods or [k[:-3] for k in clips if k.endswith("_dx")]
    labels = np.array(clips["label"])
    fig, axes = plt.subplots(2, len(methods), figsize=(4 * len(methods), 6), squeeze=False, sharey=True)
    for j, m in enumerate(methods):
        for i, axis in enumerate(("dx", "dy")):
            ax = axes[i, j]
            data = [np.asarray(clips[f"{m}_{axis}"])[labels == k] for k in range(7)]
            ax.boxplot([d if len(d) else [np.nan] for d in data], tick_labels=LABELS, showfliers=False)
            ax.axhline(0, color="grey", lw=0.5)
            ax.set_title(f"{m}: centre {axis[1]} (half {'width' if axis == 'dx' else 'height'})", fontsize=9)
            ax.tick_params(axis="x", rotation=45, labelsize=7)
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=110)
    plt.close(fig)


def format_autolaparo(result: dict) -> str:
    """Markdown: label accuracy per method, the evaluated step, the clip count and where σ came from."""
    n = len(result["clips"]["video"])
    t0 = result.get("onset_seconds", result.get("at_seconds"))
    dn = result.get("dn")
    step = f"the step from the onset t = {t0:g} s" + (f" to {dn} frames later" if dn else "")
    src = result.get("sigma_source")
    lines = [f"AutoLaparo labels: {step} ({n} clips, sigma {result['sigma']:.2f} px"
             + (f", {src}" if src else "") + "; pans and zoom compared in source-aspect units)", "",
             "| method | label accuracy |", "|---|---|"]
    lines += [f"| {m} | {100 * s['accuracy']:.1f} % |" for m, s in result["summary"].items()]
    return "\n".join(lines)
