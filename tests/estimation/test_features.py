"""Feature baselines (SIFT / ORB + RANSAC / MAGSAC) and the LoFTR wrapper: known motions, failures, errors."""

from __future__ import annotations

import math
from pathlib import Path

import cv2
import numpy as np
import pytest
import torch

from endomotion.errors import EndomotionError
from endomotion.estimation.base import Estimator
from endomotion.estimation.features import (
    FeatureEstimator,
    LoFTREstimator,
    _homography_duv,
    content_mask,
    make_feature_estimator,
)
from endomotion.geometry import homography_to_duv, mean_pairwise_distance, warp_to_target
from endomotion.io.frames import gray_uint8

SIZE = (240, 320)
CROPS = (Path(__file__).resolve().parents[2] / ".." / "shared" / "data" / "endo_crops_240x320.npy").resolve()


def textured_image(seed: int = 0, size=SIZE) -> torch.Tensor:
    """(3, H, W) float in [0, 1]: smooth noise plus random rectangles, discs and lines (strong corners)."""
    rng = np.random.default_rng(seed)
    h, w = size
    base = cv2.GaussianBlur(rng.random((h, w, 3)).astype(np.float32), (0, 0), 6)
    base = (base - base.min()) / (base.max() - base.min()) * 120 + 60
    img = base.astype(np.uint8).copy()
    for _ in range(60):
        c = tuple(int(v) for v in rng.integers(20, 255, 3))
        kind = rng.integers(3)
        x, y = int(rng.integers(0, w)), int(rng.integers(0, h))
        if kind == 0:
            cv2.rectangle(img, (x, y), (x + int(rng.integers(5, 40)), y + int(rng.integers(5, 40))), c, -1)
        elif kind == 1:
            cv2.circle(img, (x, y), int(rng.integers(3, 15)), c, -1)
        else:
            cv2.line(img, (x, y), (int(rng.integers(0, w)), int(rng.integers(0, h))), c, 2)
    return torch.from_numpy(img).permute(2, 0, 1).float() / 255.0


def random_duv(b: int, rho: float, seed: int) -> torch.Tensor:
    g = torch.Generator().manual_seed(seed)
    return (torch.rand(b, 4, 2, generator=g) * 2 - 1) * rho


@pytest.fixture(scope="module")
def synthetic_pairs():
    img_t = torch.stack([textured_image(s) for s in range(3)])
    duv = random_duv(3, 10.0, seed=1)
    duv[0] = torch.tensor([8.0, 0.0])  # pure pan right
    return img_t, warp_to_target(img_t, duv), duv


@pytest.fixture(scope="module")
def real_pairs():
    if not CROPS.is_file():
        pytest.skip(f"test crops not found at {CROPS} (expected ../shared/data/endo_crops_240x320.npy)")
    crops = np.load(CROPS)
    img_t = torch.from_numpy(crops[[0, 7, 14]]).permute(0, 3, 1, 2).float() / 255.0
    duv = random_duv(3, 12.0, seed=2)
    return img_t, warp_to_target(img_t, duv), duv


@pytest.mark.parametrize("name, tol", [("sift", 1.5), ("magsac", 1.5), ("orb", 3.0)])
@pytest.mark.parametrize("pairs", ["synthetic_pairs", "real_pairs"])
def test_recovers_known_motion(name, tol, pairs, request):
    img_t, img_tn, duv = request.getfixturevalue(pairs)
    est = make_feature_estimator(name)
    out = est.estimate(img_t, img_tn)
    assert out.duv.shape == (3, 4, 2) and out.duv.dtype == torch.float32
    assert out.valid.shape == (3,) and out.valid.dtype == torch.bool
    assert out.valid.all()
    mpd = mean_pairwise_distance(out.duv, duv)
    assert (mpd < tol).all(), f"{name} on {pairs}: MPD {mpd.tolist()}"


def test_pan_right_gives_positive_x(synthetic_pairs):
    img_t, img_tn, _ = synthetic_pairs
    out = make_feature_estimator("sift").estimate(img_t[:1], img_tn[:1])
    assert out.valid[0]
    assert (out.duv[0, :, 0] > 7.0).all() and (out.duv[0, :, 1].abs() < 1.0).all()


def test_camera_moves_down_gives_positive_y():
    img_t = textured_image(5)[None]
    duv = torch.zeros(1, 4, 2)
    duv[..., 1] = 6.0
    out = make_feature_estimator("magsac").estimate(img_t, warp_to_target(img_t, duv))
    assert out.valid[0] and (out.duv[0, :, 1] > 5.0).all()


@pytest.mark.parametrize("fill", [0.5, 0.0])
@pytest.mark.parametrize("name", ["sift", "magsac", "orb"])
def test_featureless_input_is_invalid(name, fill):
    img = torch.full((2, 3, *SIZE), fill)
    out = make_feature_estimator(name).estimate(img, img.clone())
    assert not out.valid.any()
    assert torch.isnan(out.duv).all()


def test_invalid_rows_do_not_spoil_valid_ones(synthetic_pairs):
    img_t, img_tn, duv = synthetic_pairs
    flat = torch.full((1, 3, *SIZE), 0.5)
    out = make_feature_estimator("sift").estimate(torch.cat([img_t[:1], flat]), torch.cat([img_tn[:1], flat]))
    assert out.valid.tolist() == [True, False]
    assert torch.isfinite(out.duv[0]).all() and torch.isnan(out.duv[1]).all()


@pytest.mark.parametrize("a, b", [
    (torch.rand(1, 1, 240, 320), torch.rand(1, 1, 240, 320)),       # gray, not RGB
    (torch.rand(3, 240, 320), torch.rand(3, 240, 320)),             # no batch
    (torch.rand(1, 3, 240, 320), torch.rand(1, 3, 120, 160)),       # shapes differ
    (torch.zeros(1, 3, 240, 320, dtype=torch.uint8),) * 2,          # not float
])
def test_bad_shapes(a, b):
    with pytest.raises(ValueError):
        make_feature_estimator("sift").estimate(a, b)


def test_bad_arguments():
    with pytest.raises(ValueError):
        make_feature_estimator("surf")
    with pytest.raises(ValueError):
        FeatureEstimator("sift", "lmeds")
    with pytest.raises(ValueError):
        FeatureEstimator("akaze")
    with pytest.raises(ValueError):
        FeatureEstimator("sift", mask="yes")
    est = FeatureEstimator("sift", mask=np.ones((120, 160), bool))
    with pytest.raises(ValueError):
        est.estimate(torch.rand(1, 3, *SIZE), torch.rand(1, 3, *SIZE))


def test_names_and_protocol():
    assert make_feature_estimator("sift").name == "sift_ransac"
    assert make_feature_estimator("magsac").name == "sift_magsac"
    assert make_feature_estimator("orb").name == "orb_ransac"
    assert FeatureEstimator("orb", "magsac").name == "orb_magsac"
    assert isinstance(make_feature_estimator("sift"), Estimator)


def test_explicit_mask_restricts_keypoints(synthetic_pairs):
    img_t, img_tn, duv = synthetic_pairs
    m = np.zeros(SIZE, bool)
    m[40:200, 40:280] = True
    out = FeatureEstimator("sift", mask=m).estimate(img_t[:1], img_tn[:1])
    assert out.valid[0] and mean_pairwise_distance(out.duv, duv[:1]).item() < 1.5
    nothing = FeatureEstimator("sift", mask=np.zeros(SIZE, bool)).estimate(img_t[:1], img_tn[:1])
    assert not nothing.valid[0]


def test_content_mask_excludes_black_and_margin():
    g = np.full(SIZE, 128, np.uint8)
    g[:, :100] = 0
    m = content_mask(g, margin=8, erode=5)
    assert not m[:, :105].any() and m[120, 105]  # black plus the 5-pixel erosion
    assert not m[:8].any() and not m[-8:].any() and not m[:, -8:].any()
    assert m[100, 200]
    ones = gray_uint8(torch.ones(3, 4, 5), opencv=True)
    assert ones.dtype == np.uint8 and ones.max() == 255


def test_the_baselines_see_opencvs_gray_of_the_rounded_image(monkeypatch):
    """SIFT / ORB take OpenCV's gray of the image rounded to uint8 (the bytes of their figures), not the guided
    estimator's float-plane gray (which differs by 1 on some pixels: tests/io/test_frames.py)."""
    a, b = textured_image(1)[None], textured_image(2)[None]
    seen = []
    est = FeatureEstimator("orb")
    monkeypatch.setattr(est, "estimate_gray", lambda ga, gb: (seen.append((ga, gb)), (torch.zeros(4, 2), True))[1])
    est.estimate(a, b)
    for img, got in zip((a[0], b[0]), seen[0]):
        rgb = (img.permute(1, 2, 0) * 255).round().to(torch.uint8).numpy()
        assert np.array_equal(got, cv2.cvtColor(np.ascontiguousarray(rgb), cv2.COLOR_RGB2GRAY))


def test_degenerate_homographies_are_rejected():
    flip = np.diag([-1.0, 1.0, 1.0])
    assert _homography_duv(flip, SIZE, max_scale=4.0) is None
    assert _homography_duv(np.full((3, 3), np.nan), SIZE, max_scale=4.0) is None
    assert _homography_duv(np.diag([20.0, 20.0, 1.0]), SIZE, max_scale=4.0) is None
    assert _homography_duv(None, SIZE, max_scale=4.0) is None
    persp = np.eye(3)
    persp[2, 0] = -0.01  # corner x = 319 maps beyond the horizon
    assert _homography_duv(persp, SIZE, max_scale=4.0) is None
    ok = np.array([[1.0, 0, 3], [0, 1, -2], [0, 0, 1]])
    d = _homography_duv(ok, SIZE, max_scale=4.0)
    assert torch.allclose(d, homography_to_duv(torch.from_numpy(ok), SIZE).float())


# ---------------------------------------------------------------------------------------------- LoFTR
@pytest.fixture(scope="module")
def random_loftr():
    torch.manual_seed(0)
    return LoFTREstimator(None, pretrained=None, allow_random=True)


class TestLoFTR:
    def test_missing_weights_names_the_flag(self):
        with pytest.raises(EndomotionError, match="--weights"):
            LoFTREstimator(None)

    def test_missing_file_names_the_path(self, tmp_path):
        p = tmp_path / "loftr_outdoor.ckpt"
        with pytest.raises(EndomotionError, match="loftr_outdoor.ckpt") as e:
            LoFTREstimator(p)
        assert str(p) in str(e.value) and "\n" not in str(e.value)

    def test_pretrained_only_reads_local_cache(self, tmp_path, monkeypatch):
        monkeypatch.setattr(torch.hub, "get_dir", lambda: str(tmp_path))
        with pytest.raises(EndomotionError, match="--weights") as e:
            LoFTREstimator(None, pretrained="outdoor")
        assert str(tmp_path) in str(e.value)

    def test_text_file_is_rejected(self, tmp_path):
        p = tmp_path / "weights.ckpt"
        p.write_text("these are not weights\n")
        with pytest.raises(EndomotionError) as e:
            LoFTREstimator(p)
        assert "\n" not in str(e.value) and str(p) in str(e.value)

    def test_wrong_state_dict_is_rejected(self, tmp_path):
        p = tmp_path / "other.ckpt"
        torch.save({"state_dict": {"conv.weight": torch.zeros(3, 3)}}, p)
        with pytest.raises(EndomotionError, match="missing key") as e:
            LoFTREstimator(p)
        assert "\n" not in str(e.value)
        torch.save([1, 2, 3], p)
        with pytest.raises(EndomotionError):
            LoFTREstimator(p)

    def test_bad_arguments(self):
        with pytest.raises(ValueError):
            LoFTREstimator(None, pretrained="underwater")

    def test_random_model_runs_on_tiny_input(self, random_loftr):
        g = torch.Generator().manual_seed(0)
        a, b = torch.rand(2, 3, 120, 160, generator=g), torch.rand(2, 3, 120, 160, generator=g)
        out = random_loftr.estimate(a, b)
        assert random_loftr.name == "loftr_ransac"
        assert out.duv.shape == (2, 4, 2) and out.duv.dtype == torch.float32
        assert out.valid.shape == (2,) and out.valid.dtype == torch.bool
        assert torch.isnan(out.duv[~out.valid]).all()
        assert torch.isfinite(out.duv[out.valid]).all()
        with pytest.raises(ValueError):
            random_loftr.estimate(a, b[:, :1])

    def test_checkpoint_round_trip(self, random_loftr, tmp_path):
        # kornia's checkpoints are {"state_dict": ...} with keys possibly prefixed by "matcher."
        p = tmp_path / "loftr_outdoor.ckpt"
        state = {f"matcher.{k}": v for k, v in random_loftr.model.state_dict().items()}
        torch.save({"state_dict": state}, p)
        est = LoFTREstimator(p, resize=(96, 128))
        k = "backbone.conv1.weight"
        assert torch.equal(est.model.state_dict()[k], random_loftr.model.state_dict()[k])
        assert not est.model.training
        out = est.estimate(torch.rand(1, 3, 120, 160), torch.rand(1, 3, 120, 160))
        assert out.duv.shape == (1, 4, 2) and out.valid.shape == (1,)
        assert math.isnan(out.duv[0, 0, 0]) or out.valid[0]
