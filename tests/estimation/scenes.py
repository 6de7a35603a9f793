"""Frames and frame stores for the estimator's data tests: smooth random frames, the endoscopic crops, a DB."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F

from endomotion.io.store import FrameStore, FrameWriter, VideoEntry

SHARED_DATA = Path(__file__).resolve().parents[2] / ".." / "shared" / "data"


def smooth_frames(n: int, size=(240, 320), seed: int = 0) -> np.ndarray:
    """Random smooth uint8 RGB frames (T, H, W, 3)."""
    g = torch.Generator().manual_seed(seed)
    low = torch.rand(n, 3, 6, 8, generator=g)
    img = F.interpolate(low, size=size, mode="bicubic", align_corners=False).clamp(0, 1)
    return (img * 255).round().to(torch.uint8).permute(0, 2, 3, 1).numpy().copy()


def scene_frames(n: int = 20) -> np.ndarray:
    p = SHARED_DATA / "endo_crops_240x320.npy"
    if p.is_file():
        return np.load(p)[:n]
    return smooth_frames(n)


def make_db(root: Path, videos: dict[str, tuple[np.ndarray, dict]]) -> Path:
    """A frame store with ``{id: (frames, extra)}``."""
    entries = []
    for vid, (frames, extra) in videos.items():
        with FrameWriter(root / "frames" / f"{vid}.jpgs") as w:
            for f in frames:
                w.append(f)
        entries.append(VideoEntry(vid, "", 25.0, len(frames), extra=extra))
    FrameStore.write_manifest(root, entries)
    return root


def to_tensor(frames: np.ndarray) -> torch.Tensor:
    return torch.from_numpy(frames).permute(0, 3, 1, 2).contiguous()
