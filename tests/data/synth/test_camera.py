"""Camera geometry and ground truth: the written ground truth aligns decoded frames (also with tools and
deformation), is off when shifted by a pixel, has the documented signs, and is exactly zero without motion."""

from __future__ import annotations

import numpy as np
import pytest

from endomotion.data.synth import SynthConfig, camera_matrix, ground_truth_duv, simulate
from endomotion.fov.crop import CropBox
from endomotion.io.motion_table import read_motion_table

from .conftest import SMALL, warp_errors, world_center


@pytest.mark.slow
def test_ground_truth_aligns_decoded_frames(clean_scripted):
    v, frames = clean_scripted
    table = read_motion_table(v.motion_path)
    step = v.config.step
    pairs = range(0, len(table), 9)
    assert np.all(np.abs(table.duv[list(pairs)]).max(axis=(1, 2)) > 2.0)  # the camera moves in every pair
    e = warp_errors(frames, table.duv, pairs, step)
    assert e[:, 0].max() < 0.03, e
    assert np.all(e[:, 0] < 0.3 * e[:, 2]), e
    # the exact ground truth beats a ground truth that is off by one pixel
    for shift in ((1.0, 0.0), (0.0, 1.0), (-1.0, 0.0)):
        off = warp_errors(frames, table.duv, pairs, step, shift)
        assert e[:, 0].mean() < off[:, 0].mean(), shift


@pytest.mark.slow
def test_ground_truth_with_tools_and_deformation(busy_scripted):
    v, frames = busy_scripted
    table = read_motion_table(v.motion_path)
    e = warp_errors(frames, table.duv, range(0, len(table), 9), v.config.step)
    assert np.median(e[:, 1]) < 0.03, e
    assert np.median(e[:, 0]) < 0.5 * np.median(e[:, 2]), e


def test_sign_conventions():
    cfg = SynthConfig(size=SMALL, seconds=1.0, n_tools=1)
    cx, cy = world_center(cfg)
    box = simulate(cfg, 0).crop_box

    def gt(path):
        tr = simulate(cfg, 0, camera_path=path)
        return ground_truth_duv(tr.camera, cfg.step, box)

    pan_right = gt(lambda i: camera_matrix((cx + 3.0 * i, cy), 1.0, 0.0, cfg.size))
    assert np.all(pan_right[..., 0] > 0) and np.allclose(pan_right[..., 1], 0, atol=1e-6)
    down = gt(lambda i: camera_matrix((cx, cy + 2.0 * i), 1.0, 0.0, cfg.size))
    assert np.all(down[..., 1] > 0) and np.allclose(down[..., 0], 0, atol=1e-6)
    zoom_in = gt(lambda i: camera_matrix((cx, cy), 1.0 + 0.01 * i, 0.0, cfg.size))
    corners = np.array([[0, 0], [319, 0], [319, 239], [0, 239]], dtype=np.float64)
    # crop centre ~ image centre: corners move towards the crop's centre
    centre = corners.mean(axis=0)
    inward = np.sum(zoom_in * (centre - corners), axis=-1)
    assert np.all(inward > 0)
    zoom_out = gt(lambda i: camera_matrix((cx, cy), 1.0 - 0.005 * i, 0.0, cfg.size))
    assert np.all(np.sum(zoom_out * (centre - corners), axis=-1) < 0)


def test_ground_truth_duv_edge_cases():
    T = np.repeat(np.eye(3)[None], 6, axis=0)
    T[3:, 0, 2] = 5.0  # a jump between frames 2 and 3
    box = CropBox(0, 0, 640, 480)
    d = ground_truth_duv(T, 2, box)
    assert d.shape == (4, 4, 2)
    assert np.all(d[0] == 0) and np.all(d[3] == 0)  # exactly zero where the camera did not move
    assert np.allclose(d[1][:, 0], 5.0 * 320 / 640) and np.allclose(d[1][:, 1], 0)
    assert ground_truth_duv(T, 6, box).shape == (0, 4, 2)
    with pytest.raises(ValueError):
        ground_truth_duv(T, 0, box)
