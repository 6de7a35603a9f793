"""Intrinsics: the field of view, rescaling and the crop <-> source conversion (pixel centres at integers)."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from endomotion.fov.crop import CropBox
from endomotion.geometry import rescale_homography
from endomotion.servo import Intrinsics, crop_affine


def project(k: Intrinsics, X: np.ndarray) -> np.ndarray:
    p = (k.K @ X.T).T
    return p[:, :2] / p[:, 2:]


def test_from_hfov_centre_and_focal():
    k = Intrinsics.from_hfov(60.0, (240, 320))
    assert (k.cx, k.cy) == (159.5, 119.5)
    assert k.fx == k.fy == pytest.approx(160.0 / math.tan(math.radians(30.0)))
    assert k.hfov_deg == pytest.approx(60.0)
    # a ray at half the field of view lands on the left edge of the first pixel column, x = -0.5
    X = np.array([[-math.tan(math.radians(30.0)), 0.0, 1.0]])
    assert project(k, X)[0, 0] == pytest.approx(-0.5)
    assert np.allclose(k.K @ k.K_inv, np.eye(3))


def test_bad_values():
    with pytest.raises(ValueError):
        Intrinsics(0.0, 1.0, 0.0, 0.0)
    with pytest.raises(ValueError):
        Intrinsics.from_hfov(180.0)


def test_crop_affine_is_prepares():
    box = CropBox(123, 7, 901, 676, (240, 320))
    assert np.allclose(crop_affine((123, 7, 901, 676), (240, 320)), box.source_to_crop())


def test_to_crop_projects_like_the_crop():
    src = Intrinsics(1000.0, 990.0, 640.3, 355.1, (720, 1280))
    box = (150, 10, 960, 700)
    crop = src.to_crop(box)
    assert crop.size == (240, 320)
    rng = np.random.default_rng(0)
    X = np.c_[rng.uniform(-0.3, 0.3, (20, 2)), rng.uniform(0.5, 2.0, 20)]
    A = crop_affine(box)
    p_src = np.c_[project(src, X), np.ones(20)]
    assert np.allclose((A @ p_src.T).T[:, :2], project(crop, X))
    back = crop.from_crop(box, (720, 1280))
    assert np.allclose(back.K, src.K) and back.size == (720, 1280)


def test_rescaled_keeps_euclidean_homography():
    k = Intrinsics.from_hfov(70.0)
    k2 = k.rescaled((96, 128))
    assert k2.size == (96, 128)
    assert np.allclose(k2.rescaled((240, 320)).K, k.K)
    G = np.array([[1.01, 0.02, 5.0], [-0.01, 0.99, -3.0], [1e-5, 2e-5, 1.0]])
    G2 = rescale_homography(torch.tensor(G), (240, 320), (96, 128)).numpy()
    assert np.allclose(k.euclidean(G), k2.euclidean(G2))


def test_rescaled_pixel_centres():
    k = Intrinsics.from_hfov(70.0)
    k2 = k.rescaled((120, 160), align_corners=False)
    # the principal point at the image centre stays at the centre; the focal length halves
    assert (k2.cx, k2.cy) == pytest.approx((79.5, 59.5))
    assert k2.fx == pytest.approx(k.fx / 2)
