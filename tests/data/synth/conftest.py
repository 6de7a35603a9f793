"""Shared helpers and renders of the synthetic-video tests (module-scoped fixtures keep the suite fast)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch

from endomotion.data.synth import SIDECAR_KEY, SynthConfig, camera_matrix, synthesize_video
from endomotion.fov.crop import CropBox, apply_crop
from endomotion.geometry import warp_to_reference
from endomotion.io.video import iter_frames

SMALL = (360, 640)


def world_center(cfg: SynthConfig) -> tuple[float, float]:
    h, w = cfg.size
    wh, ww = round(h * cfg.world_scale), round(w * cfg.world_scale)
    return (ww - 1) / 2.0, (wh - 1) / 2.0


def scripted_path(cfg: SynthConfig):
    """Pan right and down, zoom in, roll and a little perspective: motion in every pair."""
    cx, cy = world_center(cfg)
    n = cfg.n_frames

    def path(i: int) -> np.ndarray:
        t = i / n
        return camera_matrix((cx + 180 * t, cy + 70 * np.sin(3 * t)), 1 + 0.3 * t, 0.1 * t, cfg.size,
                             (0.02 * t, -0.01 * t))

    return path


def crops(path: Path, box: CropBox) -> list[torch.Tensor]:
    return [torch.from_numpy(apply_crop(f, box)).permute(2, 0, 1)[None].float() / 255.0 for f in iter_frames(path)]


def warp_errors(frames: list[torch.Tensor], duv: np.ndarray, pairs, step: int, shift=(0.0, 0.0)):
    """Per pair: (mean abs error over the valid warped region, its median, error without warping)."""
    out = []
    for t in pairs:
        a, b = frames[t], frames[t + step]
        d = torch.from_numpy(np.asarray(duv[t], dtype=np.float32))[None].clone()
        d[..., 0] += shift[0]
        d[..., 1] += shift[1]
        wb = warp_to_reference(b, d)
        valid = warp_to_reference(torch.ones_like(b[:, :1]), d) > 0.999
        err = (wb - a).abs().mean(1, keepdim=True)[valid]
        out.append((err.mean().item(), err.median().item(), (b - a).abs().mean().item()))
    return np.array(out)


def sidecar(v) -> dict:
    return json.loads(Path(v.sidecar_path).read_text())[SIDECAR_KEY]


@pytest.fixture(scope="module")
def policy_video(tmp_path_factory):
    cfg = SynthConfig(size=SMALL, seconds=3.0, n_tools=2)
    return synthesize_video(tmp_path_factory.mktemp("policy"), "pol", cfg, seed=7)


@pytest.fixture(scope="module")
def clean_scripted(tmp_path_factory):
    cfg = SynthConfig(size=SMALL, seconds=3.0, n_tools=0, deformation=False, noise=0.0, flicker=0.0)
    v = synthesize_video(tmp_path_factory.mktemp("clean"), "clean", cfg, seed=5, camera_path=scripted_path(cfg))
    return v, crops(v.video_path, CropBox.from_dict(sidecar(v)["crop_box"]))


@pytest.fixture(scope="module")
def busy_scripted(tmp_path_factory):
    cfg = SynthConfig(size=SMALL, seconds=3.0, n_tools=2)
    v = synthesize_video(tmp_path_factory.mktemp("busy"), "busy", cfg, seed=9, camera_path=scripted_path(cfg))
    return v, crops(v.video_path, CropBox.from_dict(sidecar(v)["crop_box"]))
