"""Alignment blends: grey where aligned, fringes where not, input checks, side-by-side panels, PNG and video."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from endomotion.geometry import warp_to_target
from endomotion.io.video import probe
from endomotion.viz.blend import blend, prediction_blend, side_by_side, write_blend_png, write_blend_video

from .samples import PNG_MAGIC

H, W = 60, 80


def _grey_texture(seed: int = 0) -> torch.Tensor:
    """A smooth grey texture (R = G = B), (3, H, W) in [0, 1]."""
    g = torch.Generator().manual_seed(seed)
    small = torch.rand(1, 1, H // 6, W // 6, generator=g)
    img = torch.nn.functional.interpolate(small, size=(H, W), mode="bicubic", align_corners=True)[0].clamp(0, 1)
    return img.expand(3, H, W).contiguous()


def _pan(k: float) -> torch.Tensor:
    duv = torch.zeros(4, 2)
    duv[:, 0] = k
    return duv


def test_blend_identical_frames_zero_motion_is_grey():
    img = _grey_texture()
    out = prediction_blend(img, img, torch.zeros(4, 2))
    assert out.shape == (H, W, 3) and out.dtype == np.uint8
    o = out.astype(int)
    assert np.abs(o[..., 0] - o[..., 2]).max() <= 1
    assert np.abs(o[..., 1] - o[..., 2]).max() <= 1
    assert o.mean() > 20  # not black


def test_blend_shift_wrong_motion_shows_fringes_right_motion_aligns():
    f_t = _grey_texture(1)
    true = _pan(6.0)
    mask_t = warp_to_target(torch.ones(1, 1, H, W), true[None])[0, 0] > 0.99
    mask = mask_t.numpy()
    # What the camera sees after panning right by 6 px; new content (grey 0.5) enters at the right edge.
    f_tn = torch.where(mask_t, warp_to_target(f_t[None], true[None])[0], torch.full((3, H, W), 0.5))
    good = prediction_blend(f_t, f_tn, true).astype(int)
    bad = prediction_blend(f_t, f_tn, torch.zeros(4, 2)).astype(int)
    assert mask.sum() > 0.8 * H * W
    assert np.abs(good[..., 0] - good[..., 2])[mask].max() <= 2
    assert np.abs(bad[..., 0] - bad[..., 2]).max() > 40  # yellow/blue fringes
    # Outside the valid area only the current view (blue) shows.
    assert good[..., 0][~mask].max() <= 1 and good[..., 2][~mask].max() > 0


def test_blend_inputs_and_masks():
    img = _grey_texture(2)
    cur = torch.ones(3, H, W) * 0.5
    out = blend(cur, img, None)
    assert out.shape == (H, W, 3) and out.dtype == np.uint8
    mask = torch.zeros(H, W, dtype=torch.bool)
    out = blend(cur, img, mask)
    assert out[..., :2].max() == 0 and abs(int(out[..., 2].mean()) - 128) <= 1
    with pytest.raises(ValueError):
        blend(cur, img[:, :10], None)
    with pytest.raises(ValueError):
        blend(cur, img, torch.ones(H + 1, W))
    # uint8 (H, W, 3) frames and a (1, 4, 2) motion are accepted too.
    u8 = (img.permute(1, 2, 0).numpy() * 255).round().astype(np.uint8)
    out = prediction_blend(u8, u8, np.zeros((1, 4, 2), np.float32))
    assert out.shape == (H, W, 3) and np.abs(out[..., 0].astype(int) - out[..., 2]).max() <= 1
    # A motion given at another resolution is rescaled to the frames'.
    out = prediction_blend(img, img, torch.zeros(4, 2), duv_size=(240, 320))
    assert out.shape == (H, W, 3)


def test_side_by_side_shapes():
    a = np.zeros((H, W, 3), np.uint8)
    b = np.full((H - 10, W + 4, 3), 200, np.uint8)
    out = side_by_side([a, b], ["predicted", "Taylor O(1)"])
    assert out.dtype == np.uint8 and out.shape[1] == 2 * W + 4 and out.shape[0] > H and out.shape[2] == 3
    assert out[:20].max() == 255  # title text drawn
    with pytest.raises(ValueError):
        side_by_side([a], ["x", "y"])


def test_write_png_and_video(tmp_path):
    img = prediction_blend(_grey_texture(), _grey_texture(), torch.zeros(4, 2))
    p = write_blend_png(tmp_path / "figures" / "blend.png", img)
    assert p.read_bytes()[:8] == PNG_MAGIC
    frames = [prediction_blend(_grey_texture(), _grey_texture(), _pan(k)) for k in range(4)]
    v = write_blend_video(tmp_path / "blend.mp4", frames, fps=5)
    info = probe(v, count=True)
    assert (info.height, info.width, info.frame_count) == (H, W, 4)
    odd = write_blend_video(tmp_path / "odd.mp4", [f[:-1, :-1] for f in frames[:2]])
    assert probe(odd, count=True).frame_count == 2
    assert not list(tmp_path.glob(".*.tmp*"))  # atomic: no temporary files left
