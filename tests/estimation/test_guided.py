"""The guided estimator (default): known motions on real and textured frames, the network only where the tracks
are ambiguous, the choice between a background and a moving flap, the prior as fallback, err_px."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest
import torch

from endomotion.errors import EndomotionError
from endomotion.estimation.base import Estimator, EstimatorOutput
from endomotion.estimation.guided import GuidedEstimator, corner_error, gray_uint8, translation_prior
from endomotion.estimation.registry import DEFAULT_ESTIMATOR, make_estimator
from endomotion.geometry import mean_pairwise_distance, warp_to_target

from .test_features import random_duv, textured_image

SIZE = (240, 320)


class FixedPrior:
    """A stand-in for the network: answers ``duv`` (4, 2) for every pair and counts its calls."""

    name = "fixed"

    def __init__(self, duv: torch.Tensor | None = None):
        self.duv = torch.zeros(4, 2) if duv is None else duv
        self.calls = 0
        self.pairs = 0

    def estimate(self, a, b):
        self.calls += 1
        self.pairs += a.shape[0]
        d = self.duv.expand(a.shape[0], 4, 2).clone()
        return EstimatorOutput(duv=d, valid=torch.isfinite(d).flatten(1).all(1))


class TruthPlusPrior(FixedPrior):
    """A network that errs by ``offset`` px on each corner from the given truths (in call order)."""

    def __init__(self, truth: torch.Tensor, offset: float):
        super().__init__()
        self.truth, self.offset = truth, offset

    def estimate(self, a, b):
        self.calls += 1
        d = self.truth[: a.shape[0]] + self.offset
        return EstimatorOutput(duv=d, valid=torch.ones(a.shape[0], dtype=torch.bool))


@pytest.fixture(scope="module")
def real_pairs(endo_crops):
    img_t = torch.from_numpy(endo_crops[[0, 7, 14, 19]]).permute(0, 3, 1, 2).float() / 255.0
    duv = random_duv(4, 10.0, seed=3)
    duv[0] = torch.tensor([12.0, -5.0])  # a pan
    duv[1] = torch.tensor([[-9.0, -7.0], [9.0, -7.0], [9.0, 7.0], [-9.0, 7.0]])  # a zoom out
    return img_t, warp_to_target(img_t, duv, padding_mode="border"), duv


def test_is_the_default_and_an_estimator():
    assert DEFAULT_ESTIMATOR == "guided"
    e = GuidedEstimator(FixedPrior())
    assert isinstance(e, Estimator) and e.name == "guided"


def test_recovers_known_motion_on_real_frames_to_subpixel(real_pairs):
    a, b, duv = real_pairs
    prior = FixedPrior()
    e = GuidedEstimator(prior)
    out = e.estimate(a, b)
    err = mean_pairwise_distance(out.duv, duv)
    assert out.valid.all()
    assert float(err.max()) < 0.3, err
    assert out.err_px is not None and out.err_px.shape == (4,) and bool((out.err_px > 0).all())
    assert prior.pairs == 0  # unambiguous pairs never need the network
    assert e.last_source == ["tracks"] * 4 and not any(e.last_network)


def test_always_runs_the_network_and_agrees(real_pairs):
    a, b, duv = real_pairs
    prior = TruthPlusPrior(duv, 1.5)
    out = GuidedEstimator(prior, network="always").estimate(a, b)
    assert prior.calls == 1
    assert float(mean_pairwise_distance(out.duv, duv).max()) < 0.3


def test_large_pan_beyond_the_phase_correlation_is_still_found():
    a = torch.stack([textured_image(s) for s in range(2)])
    duv = torch.zeros(2, 4, 2)
    duv[0] = torch.tensor([30.0, 18.0])
    duv[1] = torch.tensor([[-20.0, 0.0], [20.0, -15.0], [10.0, 20.0], [-5.0, 5.0]])
    b = warp_to_target(a, duv, padding_mode="border")
    out = GuidedEstimator(FixedPrior()).estimate(a, b)
    assert float(mean_pairwise_distance(out.duv, duv).max()) < 0.5


def test_featureless_pairs_get_the_network_answer_and_its_error():
    a = torch.full((2, 3, *SIZE), 0.5)
    prior = FixedPrior(torch.full((4, 2), 3.0))
    e = GuidedEstimator(prior, prior_err_px=2.5)
    out = e.estimate(a, a.clone())
    assert out.valid.all() and torch.allclose(out.duv, torch.full((2, 4, 2), 3.0))
    assert torch.allclose(out.err_px, torch.full((2,), 2.5))
    assert e.last_source == ["prior", "prior"] and all(e.last_network)


def test_never_runs_the_network(real_pairs):
    """network="never" (guided_fast): the same sub-pixel answers on real frames, a featureless pair gets the phase
    correlation's translation (no motion here), and the prior is never called."""
    a, b, duv = real_pairs
    prior = FixedPrior(torch.full((4, 2), 3.0))
    e = GuidedEstimator(prior, network="never", max_corners=150, window=15)
    assert float(mean_pairwise_distance(e.estimate(a, b).duv, duv).max()) < 0.3
    flat = torch.full((2, 3, *SIZE), 0.5)
    out = e.estimate(flat, flat.clone())
    assert out.valid.all() and float(out.duv.abs().max()) < 1e-6 and torch.allclose(out.err_px, torch.full((2,), 2.5))
    assert prior.calls == 0 and e.last_source == ["prior", "prior"] and not any(e.last_network)
    fast = make_estimator("guided_fast")
    assert fast.name == "guided_fast" and fast.network == "never" and fast.max_corners == 100
    # its network is loaded when something asks for it (a fingerprint), not to estimate
    assert fast.prior._est is None
    fast.estimate(a, b)
    assert fast.prior._est is None
    assert type(fast.model).__name__ == type(make_estimator("deep").model).__name__
    with pytest.raises(EndomotionError, match="no such estimator weights"):
        make_estimator("guided_fast", weights="/nonexistent/w.pt")


def test_a_network_failure_stays_invalid():
    a = torch.full((1, 3, *SIZE), 0.5)
    out = GuidedEstimator(FixedPrior(torch.full((4, 2), float("nan")))).estimate(a, a.clone())
    assert not out.valid.any() and torch.isnan(out.duv).all() and torch.isnan(out.err_px).all()


def _flap_pair(seed: int, cam: tuple[float, float], flap: tuple[float, float], frac: float = 0.45):
    """Frame t and t+dn: the whole view pans by ``cam`` px while a disc covering ``frac`` of it moves by ``flap``
    (its own texture), as an independently moving tissue flap."""
    bg = textured_image(seed)[None]
    fl = textured_image(seed + 100)[None]
    duv_cam = torch.tensor(cam, dtype=torch.float32).expand(1, 4, 2).clone()
    duv_flap = torch.tensor(flap, dtype=torch.float32).expand(1, 4, 2).clone()
    h, w = SIZE
    r = math.sqrt(frac * h * w / math.pi)
    yy, xx = np.mgrid[:h, :w]
    disc = torch.from_numpy(((xx - w / 2) ** 2 + (yy - h / 2) ** 2 <= r * r).astype(np.float32))
    moved_disc = warp_to_target(disc[None, None], duv_flap)[0, 0]
    a = bg * (1 - disc) + fl * disc
    b = warp_to_target(bg, duv_cam, padding_mode="border") * (1 - moved_disc) + \
        warp_to_target(fl, duv_flap, padding_mode="border") * moved_disc
    return a, b, duv_cam


@pytest.mark.parametrize("net_offset", [2.0, -14.0])
def test_a_large_moving_flap_is_ignored(net_offset):
    """A textured disc over 45 % of the view moves against the camera; the camera's motion is found, also when the
    network runs and points near it (+2 px) or is pulled towards the flap (-14 px on each coordinate)."""
    a, b, cam = _flap_pair(0, (6.0, 2.0), (-12.0, 9.0))
    prior = TruthPlusPrior(cam, net_offset)
    e = GuidedEstimator(prior)
    out = e.estimate(a, b)
    assert float(mean_pairwise_distance(out.duv, cam).max()) < 0.5, out.duv
    assert prior.calls == 0, "the background's inliers span the view: the tracks decide without the network"
    assert GuidedEstimator(prior, network="always").estimate(a, b).duv.sub(cam).norm(dim=-1).mean() < 0.5


def test_choose_prefers_the_widest_inliers():
    e = GuidedEstimator(FixedPrior(), area_tie=0.02)
    wide = {"duv": np.full((4, 2), 1.0), "inliers": 60, "area": 0.8}
    flap = {"duv": np.full((4, 2), 11.0), "inliers": 200, "area": 0.35}
    assert e.choose([flap, wide]) is wide  # the background surrounds a flap, however many corners it has
    tied = {"duv": np.full((4, 2), 5.0), "inliers": 90, "area": 0.79}
    assert e.choose([tied, wide], np.zeros((4, 2))) is wide  # a tie: the one nearer the network
    assert e.choose([tied, wide]) is tied  # a tie without the network: more inliers
    assert e.choose([{"duv": np.zeros((4, 2)), "inliers": 5, "area": 0.9}]) is None  # too few inliers


def test_corner_error_falls_with_points_and_spread():
    rng = np.random.default_rng(0)
    spread = rng.uniform([0, 0], [320, 240], (400, 2))
    bunched = rng.uniform([140, 100], [180, 140], (400, 2))
    few = spread[:20]
    e_spread, e_bunched, e_few = (corner_error(p, 1.0, SIZE) for p in (spread, bunched, few))
    assert e_spread < e_few < e_bunched
    assert e_spread == pytest.approx(corner_error(spread, 2.0, SIZE) / 2)
    assert corner_error(spread[:3], 1.0, SIZE) == math.inf
    # Monte Carlo: noisy points, least-squares affine fit, mean corner error
    pts = spread[:100]
    corners = np.array([[0, 0], [319, 0], [319, 239], [0, 239]], float)
    X = np.c_[pts, np.ones(len(pts))]
    errs = []
    for _ in range(400):
        noisy = pts + rng.normal(0, 1.0, pts.shape)
        A, *_ = np.linalg.lstsq(X, noisy, rcond=None)
        errs.append(np.linalg.norm(np.c_[corners, np.ones(4)] @ A - corners, axis=1).mean())
    assert corner_error(pts, 1.0, SIZE) == pytest.approx(float(np.mean(errs)), rel=0.15)


def test_translation_prior_sign():
    a = textured_image(4)[None]
    duv = torch.tensor([7.0, -3.0]).expand(1, 4, 2).clone()  # the camera pans: content moves by -duv
    b = warp_to_target(a, duv, padding_mode="border")
    ga, gb = gray_uint8(a)[0], gray_uint8(b)[0]
    H = translation_prior(ga, gb)
    assert H[0, 2] == pytest.approx(7.0, abs=0.7) and H[1, 2] == pytest.approx(-3.0, abs=0.7)


def test_gray_matches_opencv():
    a = textured_image(5)[None]
    rgb = (a[0].permute(1, 2, 0) * 255).round().to(torch.uint8).numpy()
    ref = cv2.cvtColor(np.ascontiguousarray(rgb), cv2.COLOR_RGB2GRAY).astype(int)
    assert np.abs(gray_uint8(a)[0].astype(int) - ref).max() <= 1


def test_the_gray_is_the_one_conversion():
    """guided's gray is io.frames' float-plane rounding (the live loop's gray_of imports it from here)."""
    from endomotion.io import frames

    a = textured_image(6)[None]
    assert gray_uint8 is frames.gray_uint8 and np.array_equal(gray_uint8(a), frames.gray_uint8(a, opencv=False))


def test_bad_arguments():
    with pytest.raises(ValueError, match="prior"):
        GuidedEstimator(None)
    with pytest.raises(ValueError, match="network"):
        GuidedEstimator(FixedPrior(), network="sometimes")
    with pytest.raises(ValueError):
        GuidedEstimator(FixedPrior(), window=1)


def test_registry_builds_it_on_the_shipped_network():
    e = make_estimator("guided")
    assert isinstance(e, GuidedEstimator) and e.model is not None
    assert e.prior_settings["name"].startswith("deep")
