"""AutoLaparo motion labels (Task 2): does the predicted camera motion at t = 5 s match the clip's label?

Each 10 s clip carries one label (0 static, 1 up, 2 down, 3 left, 4 right, 5 zoom-in, 6 zoom-out) for the
laparoscope motion around t = 5 s. Per clip we take the sequence whose first preview frame lies at
``at_seconds`` and compare

* the image-centre displacement ``H(c) - c`` under the predicted motion, normalised by the half width and
  half height (the paper's Fig. 4, as box plots per label), for the predictor(s), Taylor O(1) and the
  estimator's own motion of that pair, and
* a classification into the label set (beyond the paper): static below sigma, else the largest of the
  horizontal pan, vertical pan and zoom components names the label; accuracy and confusion matrices.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import torch

from .. import WORK_SIZE
from ..data.datasets import AUTOLAPARO_LABELS
from ..data.sequences import SequenceSpec, resize_frames
from ..errors import EndomotionError, StoreError
from ..geometry import center_displacement
from ..io.atomic import atomic_path
from ..io.frames import frames_to_tensor
from ..io.motion_table import MotionTable, read_motion_table
from ..io.store import FrameStore
from ..prediction.checkpoint import load_predictor
from ..prediction.data import PairMotions
from ..prediction.model import predict
from ..prediction.taylor import taylor
from .stats import motion_components, sigma_of

__all__ = ["LABELS", "classify_labels", "evaluate_autolaparo", "format_autolaparo", "plot_displacements"]

LABELS = tuple(AUTOLAPARO_LABELS[i] for i in range(7))


def classify_labels(duv: np.ndarray | torch.Tensor, sigma: float) -> np.ndarray:
    """``(N, 4, 2)`` motions -> label ids 0..6 (static, up, down, left, right, zoom_in, zoom_out)."""
    c = motion_components(duv, WORK_SIZE)
    mags = np.stack([np.abs(c.tx), np.abs(c.ty), np.abs(c.zoom)], axis=1)
    k = np.argmax(mags, axis=1)
    out = np.where(k == 0, np.where(c.tx > 0, 4, 3),
                   np.where(k == 1, np.where(c.ty > 0, 2, 1), np.where(c.zoom > 0, 5, 6)))
    return np.where(c.size < sigma, 0, out).astype(np.int64)


def _confusion(true: np.ndarray, pred: np.ndarray) -> list[list[int]]:
    m = np.zeros((7, 7), dtype=np.int64)
    np.add.at(m, (true, pred), 1)
    return m.tolist()


def evaluate_autolaparo(db_root: str | Path, checkpoints: list[str | Path], *, motion: str | Path | MotionTable,
                        at_seconds: float = 5.0, sigma: float | None = None, device: str = "cpu",
                        names: list[str] | None = None) -> dict:
    """Per-clip centre displacements and label classification.

    Returns:
        ``{"clips": {...arrays...}, "summary": {method: {"accuracy", "confusion"}}, "sigma", "labels"}``.

    Raises:
        StoreError: the DB has no ``labels.parquet``. EndomotionError: labels that match no clip, clips too
        short for a sequence ending at ``at_seconds``.
    """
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
    if sigma is None:
        sigma = next((float(m["sigma"]) for _, m in models if m.get("sigma")), None)
    if sigma is None:
        sigma = sigma_of(table.duv[table.valid])
    motions = PairMotions(table, spec.dn)
    rows = {"video": [], "label": [], "frame": []}
    hist, est = [], []
    for v, l in clips:
        e = db.entry(v)
        preview = int(round(at_seconds * e.fps))
        start = preview - spec.recall * spec.dn
        if start < 0 or preview >= e.frames:
            raise EndomotionError(f"clip {v}: {e.frames} frames are too few for {spec.recall} recall frames "
                                  f"{spec.dn} apart before t = {at_seconds:g} s")
        frames = start + spec.offsets()
        duv, valid = motions(v, frames)
        rows["video"].append(v)
        rows["label"].append(int(l))
        rows["frame"].append(int(frames[spec.recall - 1]))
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
    res = {"clips": {**rows}, "summary": {}, "sigma": sigma, "labels": list(LABELS), "at_seconds": at_seconds}
    for name, duv in preds.items():
        d = center_displacement(duv, WORK_SIZE, normalize=True).numpy()
        res["clips"][f"{name}_dx"], res["clips"][f"{name}_dy"] = d[:, 0], d[:, 1]
        cls = classify_labels(duv, sigma)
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
    """Markdown: label accuracy per method and the clip count."""
    n = len(result["clips"]["video"])
    lines = [f"AutoLaparo labels at t = {result['at_seconds']:g} s ({n} clips, sigma {result['sigma']:.2f} px)", "",
             "| method | label accuracy |", "|---|---|"]
    lines += [f"| {m} | {100 * s['accuracy']:.1f} % |" for m, s in result["summary"].items()]
    return "\n".join(lines)
