"""The overlay video of ``endomotion live --overlay``: the predicted view in yellow over the live view (as Fig. 5
of the paper), with the label and the servo's state."""

from __future__ import annotations

import cv2
import numpy as np

from .. import WORK_SIZE
from ..geometry import image_corners

__all__ = ["draw_prediction", "YELLOW"]

YELLOW = (255, 215, 0)


def draw_prediction(crop: np.ndarray, duv: np.ndarray | None, label: str | None = None, *, servo: str | None = None,
                    scale: int = 2, stale: bool = False) -> np.ndarray:
    """The live 240x320 ``crop`` (uint8 RGB ``(240, 320, 3)``) upscaled ``scale`` times, with the predicted view
    ``duv`` ``(4, 2)`` (px at 240x320, ``docs/conventions.md``: where the predicted view's corners lie in this
    frame) as a yellow quadrilateral over a light yellow tint, and the label; ``stale``: drawn thinner (the
    prediction is from an earlier frame). ``duv`` None: the live view alone. Returns uint8 RGB
    ``(240 * scale, 320 * scale, 3)``."""
    img = cv2.resize(crop, (crop.shape[1] * scale, crop.shape[0] * scale), interpolation=cv2.INTER_LINEAR)
    if duv is not None and np.isfinite(duv).all():
        corners = image_corners(WORK_SIZE).numpy()
        quad = ((corners + np.asarray(duv, dtype=np.float64).reshape(4, 2)) * scale).round().astype(np.int32)
        tint = img.copy()
        cv2.fillPoly(tint, [quad], YELLOW)
        img = cv2.addWeighted(tint, 0.18, img, 0.82, 0.0)
        cv2.polylines(img, [quad], True, YELLOW, 1 if stale else 2, cv2.LINE_AA)
    text = " ".join(t for t in (label, f"({servo})" if servo and servo != "ok" else None) if t)
    if text:
        cv2.putText(img, text, (8, 22), cv2.FONT_HERSHEY_SIMPLEX, 0.6, (0, 0, 0), 3, cv2.LINE_AA)
        cv2.putText(img, text, (8, 22), cv2.FONT_HERSHEY_SIMPLEX, 0.6, YELLOW, 1, cv2.LINE_AA)
    return img
