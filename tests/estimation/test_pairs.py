"""Synthetic homography pairs: exactness of the target motion, rejection sampling, augmentation."""

from __future__ import annotations

import kornia
import numpy as np
import pytest
import torch
import torch.nn.functional as F

from endomotion.estimation.pairs import (
    PairPhotometricConfig,
    PairSynthesisConfig,
    ShadingConfig,
    apply_pair_photometric,
    make_batch,
    sample_quads,
    sample_shading,
)
from endomotion.geometry import duv_to_homography, image_corners, invert_duv, warp_to_reference

from .scenes import scene_frames, smooth_frames, to_tensor


def ramp_canvas(n: int, canvas: tuple[int, int]) -> torch.Tensor:
    """Frames whose channels are x/(Wc-1), y/(Hc-1), 0.5: bilinear sampling of them is exact."""
    hc, wc = canvas
    ys, xs = torch.meshgrid(torch.arange(hc, dtype=torch.float32), torch.arange(wc, dtype=torch.float32), indexing="ij")
    img = torch.stack([xs / (wc - 1), ys / (hc - 1), torch.full_like(xs, 0.5)])
    return img.expand(n, 3, hc, wc).contiguous()


# ------------------------------------------------------------------------------------------------ exactness
def test_target_is_exact_motion_on_coordinate_images():
    cfg = PairSynthesisConfig(out_size=(60, 80), rho=48, hflip=0, vflip=0, photometric=None)
    hc, wc = cfg.canvas_size()
    frames = ramp_canvas(16, (hc, wc))
    a, b, duv, p = make_batch(frames, frames, torch.Generator().manual_seed(1), cfg, return_params=True)
    assert a.shape == b.shape == (16, 3, 60, 80) and duv.shape == (16, 4, 2) and duv.dtype == torch.float32
    scale = torch.tensor([wc - 1, hc - 1]).view(1, 2, 1, 1)
    pos_a = a[:, :2] * scale                                  # canvas coordinates seen by img_a
    pos_b = b[:, :2] * scale                                  # canvas coordinates seen by img_b
    tl = p["tl"].float().view(16, 2, 1, 1)
    # img_a is the window at tl
    ys, xs = torch.meshgrid(torch.arange(60.0), torch.arange(80.0), indexing="ij")
    q = torch.stack([xs, ys])
    assert torch.allclose(pos_a - tl, q.expand_as(pos_a), atol=2e-3)
    # img_b's pixel q shows what img_a shows at H_a_from_b(q), H = duv_to_homography(duv): our convention
    H = duv_to_homography(duv.double(), (60, 80))
    qh = torch.cat([q, torch.ones(1, 60, 80)]).double().reshape(3, -1)
    m = H @ qh
    expect = (m[:, :2] / m[:, 2:]).reshape(16, 2, 60, 80).float()
    assert torch.allclose(pos_b - tl, expect, atol=5e-3)
    # the corners of img_b lie at corners + duv in img_a
    c = image_corners((60, 80)).long()
    for i, (x, y) in enumerate(c.tolist()):
        assert torch.allclose((pos_b - tl)[:, :, y, x], c[i].float() + duv[:, i], atol=5e-3)


@pytest.mark.parametrize("flip", [0.0, 1.0])
def test_warp_to_reference_recovers_img_a_when_only_the_camera_moved(flip):
    frames = to_tensor(scene_frames(4))
    cfg = PairSynthesisConfig(out_size=(120, 160), hflip=flip, vflip=flip, photometric=None)
    a, b, duv = make_batch(frames, frames, torch.Generator().manual_seed(3), cfg)
    assert duv.abs().amax() > 5  # a real motion
    valid = warp_to_reference(torch.ones_like(b), duv) > 0.999
    valid &= F.max_pool2d((~valid).float(), 5, 1, 2) == 0   # away from the border of the warped frame
    assert valid.float().mean() > 0.5
    err = (warp_to_reference(b, duv) - a).abs()[valid].mean()
    wrong = (warp_to_reference(b, -duv) - a).abs()[valid].mean()
    assert err < 0.01, err
    assert wrong > 5 * err
    # the reverse motion (exact inverse) brings img_a onto img_b
    valid_b = warp_to_reference(torch.ones_like(a), invert_duv(duv, (120, 160))) > 0.999
    valid_b &= F.max_pool2d((~valid_b).float(), 5, 1, 2) == 0
    err_b = (warp_to_reference(a, invert_duv(duv, (120, 160))) - b).abs()[valid_b].mean()
    assert err_b < 0.01, err_b


def test_make_batch_is_seeded_and_keeps_range():
    frames = to_tensor(scene_frames(3))
    cfg = PairSynthesisConfig(out_size=(60, 80))
    r1 = make_batch(frames, frames.flip(0), torch.Generator().manual_seed(5), cfg)
    r2 = make_batch(frames, frames.flip(0), torch.Generator().manual_seed(5), cfg)
    r3 = make_batch(frames, frames.flip(0), torch.Generator().manual_seed(6), cfg)
    for x, y in zip(r1, r2):
        assert torch.equal(x, y)
    assert not torch.equal(r1[2], r3[2])
    assert r1[0].min() >= 0 and r1[0].max() <= 1 and r1[1].min() >= 0 and r1[1].max() <= 1
    rx, ry = cfg.rho_xy()
    assert rx == pytest.approx(12.0) and ry == pytest.approx(12.0)
    assert (r1[2][..., 0].abs() <= rx).all() and (r1[2][..., 1].abs() <= ry).all()


# ------------------------------------------------------------------------------------------------ rejection
def test_rejection_sampling_keeps_quadrilaterals_inside_the_canvas():
    canvas, out = (306, 408), (240, 320)
    g = torch.Generator().manual_seed(0)
    tl, delta = sample_quads(3000, canvas, out, (48.0, 48.0), g)
    quad = tl[:, None, :] + image_corners(out, dtype=torch.float64) + delta
    assert (quad[..., 0] >= 0).all() and (quad[..., 0] <= canvas[1] - 1).all()
    assert (quad[..., 1] >= 0).all() and (quad[..., 1] <= canvas[0] - 1).all()
    assert (delta.abs() <= 48).all()
    assert delta.abs().amax() > 45                      # the whole range is used
    assert (tl[:, 0] >= 0).all() and (tl[:, 0] <= canvas[1] - out[1]).all()
    e = quad.roll(-1, dims=1) - quad                    # strictly convex, clockwise on screen
    f = e.roll(-1, dims=1)
    assert ((e[..., 0] * f[..., 1] - e[..., 1] * f[..., 0]) > 0).all()
    # a tight canvas needs many rejections and still succeeds
    tl2, d2 = sample_quads(200, (250, 330), out, (48.0, 48.0), g)
    q2 = tl2[:, None, :] + image_corners(out, dtype=torch.float64) + d2
    assert (q2 >= 0).all() and (q2[..., 0] <= 329).all() and (q2[..., 1] <= 249).all()
    with pytest.raises(ValueError):
        sample_quads(4, out, out, (48.0, 48.0), g, max_rounds=3)   # no room to move at all
    with pytest.raises(ValueError):
        sample_quads(1, (100, 100), out, (1.0, 1.0), g)


def test_camera_prior_known_answers():
    canvas, out = (306, 408), (240, 320)
    corners = image_corners(out, dtype=torch.float64)
    rel = corners - corners.mean(0)
    # prior off: exactly the paper's draws (no extra random numbers consumed)
    a = sample_quads(50, canvas, out, (48.0, 48.0), torch.Generator().manual_seed(3))
    b = sample_quads(50, canvas, out, (48.0, 48.0), torch.Generator().manual_seed(3), camera_prior=0.0, zoom=0.1)
    assert all(torch.equal(x, y) for x, y in zip(a, b))
    # translations only: the four corners move alike, up to rho, and inside the canvas
    tl, d = sample_quads(500, canvas, out, (48.0, 48.0), torch.Generator().manual_seed(0), camera_prior=1.0)
    assert torch.allclose(d, d[:, :1].expand_as(d)) and (d.abs() <= 48).all()
    assert d[:, 0].norm(dim=-1).max() > 40                # coherent pans as large as rho
    quad = tl[:, None, :] + corners + d
    assert (quad >= 0).all() and (quad[..., 0] <= 407).all() and (quad[..., 1] <= 305).all()
    # zoom only: offsets proportional to the corner's position about the centre, one factor per draw
    _, d = sample_quads(200, canvas, out, (0.0, 0.0), torch.Generator().manual_seed(1), camera_prior=1.0, zoom=0.1)
    s = d / rel
    assert torch.allclose(s, s[:, :1, :1].expand_as(s)) and (s.abs() <= 0.1).all() and s.abs().max() > 0.05
    # roll only: corners rotate rigidly about the centre
    _, d = sample_quads(200, canvas, out, (0.0, 0.0), torch.Generator().manual_seed(2), camera_prior=1.0,
                        rotate=0.05)
    moved = rel + d
    assert torch.allclose(moved.norm(dim=-1), rel.norm(dim=-1).expand(200, 4), atol=1e-9)
    ang = torch.atan2(moved[..., 1], moved[..., 0]) - torch.atan2(rel[:, 1], rel[:, 0])
    ang = torch.remainder(ang + torch.pi, 2 * torch.pi) - torch.pi
    assert torch.allclose(ang, ang[:, :1].expand_as(ang), atol=1e-9) and (ang.abs() <= 0.05 + 1e-12).all()
    # a mixture: half the candidates are coherent; corner-independent ones are rejected more often, so more than
    # half of the accepted draws are (about 2/3 at rho = 48 in a 306x408 canvas)
    cfg = PairSynthesisConfig(out_size=out, camera_prior=0.5, prior_zoom=0.0, prior_rotate_deg=0.0, prior_jitter=0.0)
    _, d = sample_quads(2000, canvas, out, cfg.rho_xy(), torch.Generator().manual_seed(4), **cfg.prior())
    coherent = (d - d[:, :1]).abs().amax(dim=(1, 2)) < 1e-9
    assert 0.5 < coherent.float().mean() < 0.8
    assert PairSynthesisConfig().prior() == {}


# ------------------------------------------------------------------------------------------------ augmentation
def test_shading_field_known_answers():
    h, w = 60, 80
    half_diag = 0.5 * np.hypot(h, w)
    fixed = ShadingConfig(strength=(0.5, 0.5), power=(2.0, 2.0), radius=(1.0, 1.0), centre=0.0, gradient=0.0)
    f = sample_shading(3, (h, w), fixed, torch.Generator().manual_seed(0))
    assert f.shape == (3, 1, h, w) and f.dtype == torch.float32
    ys, xs = np.mgrid[0:h, 0:w]
    r = np.hypot(xs - (w - 1) / 2, ys - (h - 1) / 2) / half_diag
    expect = torch.from_numpy(1.0 - 0.5 * np.clip(r, 0, 1) ** 2).float()
    assert torch.allclose(f, expect.expand(3, 1, h, w), atol=1e-6)
    # a pure gradient: 1 + gx x' + gy y', with x', y' from -1 (left/top) to +1 (right/bottom)
    flat = ShadingConfig(strength=(0.0, 0.0), centre=0.0, gradient=0.2)
    g = sample_shading(200, (h, w), flat, torch.Generator().manual_seed(1))
    gx = (g[:, 0, 0, -1] - g[:, 0, 0, 0]) / 2
    gy = (g[:, 0, -1, 0] - g[:, 0, 0, 0]) / 2
    assert torch.allclose(g[:, 0, 0, 0], 1 - gx - gy, atol=1e-5)
    assert gx.abs().max() <= 0.2 + 1e-6 and gx.abs().max() > 0.15 and gy.abs().max() > 0.15
    # the default ranges: positive, darker at the rim than at the centre
    d = sample_shading(100, (h, w), ShadingConfig(gradient=0.0), torch.Generator().manual_seed(2))
    assert (d > 0).all() and (d <= 1).all()
    assert (d[:, 0, h // 2, w // 2] > d[:, 0, 0, 0]).all()


def test_camera_shading_multiplies_both_frames_by_one_field():
    frames = to_tensor(scene_frames(6))
    base = PairSynthesisConfig(out_size=(60, 80), photometric=None)
    a0, b0, d0, p0 = make_batch(frames, frames.flip(0), torch.Generator().manual_seed(5), base, return_params=True)
    assert p0["shading"] is None
    # off: the generator is not touched, so the draws are the paper's
    a1, b1, _ = make_batch(frames, frames.flip(0), torch.Generator().manual_seed(5),
                           PairSynthesisConfig(out_size=(60, 80), photometric=None, camera_shading=0.0))
    assert torch.equal(a0, a1) and torch.equal(b0, b1)
    # on: the same motion, and both frames are the unshaded ones times the same field (camera-fixed)
    on = PairSynthesisConfig(out_size=(60, 80), photometric=None, camera_shading=1.0)
    a2, b2, d2, p2 = make_batch(frames, frames.flip(0), torch.Generator().manual_seed(5), on, return_params=True)
    f = p2["shading"]
    assert torch.equal(d2, d0) and f.shape == (6, 1, 60, 80) and (f < 0.99).any()
    assert torch.allclose(a2, (a0 * f).clamp(0, 1), atol=1e-6) and torch.allclose(b2, (b0 * f).clamp(0, 1), atol=1e-6)
    # a fraction of the pairs
    many = to_tensor(smooth_frames(2, size=(48, 64))).repeat(200, 1, 1, 1)
    cfg = PairSynthesisConfig(out_size=(24, 32), rho=4.0, photometric=None, camera_shading=0.3)
    _, _, _, p = make_batch(many, many, torch.Generator().manual_seed(6), cfg, return_params=True)
    shaded = (p["shading"] != 1).flatten(1).any(dim=1).float().mean()
    assert 0.2 < shaded < 0.4


def test_photometric_change_is_shared_by_both_frames_of_a_pair():
    frames = to_tensor(scene_frames(4))
    photo = PairPhotometricConfig(brightness=0.2, contrast=0.3, saturation=0.3, hue=0.05, noise_p=0.0)
    cfg = PairSynthesisConfig(out_size=(60, 80), rho=0.0, photometric=photo)   # no motion: same window
    a, b, duv, p = make_batch(frames, frames, torch.Generator().manual_seed(2), cfg, return_params=True)
    assert torch.equal(duv, torch.zeros_like(duv)) and p["photometric"] is photo
    assert torch.allclose(a, b, atol=1e-6)                        # identical change on both frames
    plain = make_batch(frames, frames, torch.Generator().manual_seed(2),
                       PairSynthesisConfig(out_size=(60, 80), rho=0.0, photometric=None))[0]
    assert (a - plain).abs().mean() > 0.01                       # and the change did happen
    # one draw per pair: the same frame in every pair changes differently from pair to pair
    same = frames[:1].expand(4, -1, -1, -1)
    cfg0 = PairSynthesisConfig(out_size=(60, 80), rho=0.0, hflip=0, vflip=0, photometric=photo)
    x = make_batch(same, same, torch.Generator().manual_seed(3), cfg0)[0]
    assert min((x[i] - x[j]).abs().mean() for i in range(4) for j in range(i)) > 1e-3
    # noise: same sigma, independent realisations
    noisy = PairSynthesisConfig(out_size=(60, 80), rho=0.0,
                                photometric=PairPhotometricConfig(p=0.0, noise_std=0.05, noise_p=1.0))
    a2, b2, _ = make_batch(frames, frames, torch.Generator().manual_seed(2), noisy)
    d = (a2 - b2).abs().mean()
    assert 0.001 < d < 0.1
    inner = (slice(None), slice(None), slice(5, -5), slice(5, -5))   # away from clamping at 0/1 ...
    assert 0.04 < (a2 - plain)[inner].std() < 0.06                    # ... sigma as asked


def test_pair_photometric_identity_and_ranges():
    x = to_tensor(scene_frames(2)).float() / 255
    g = torch.Generator().manual_seed(0)
    off = PairPhotometricConfig(brightness=0.0, contrast=0.0, saturation=0.0, hue=0.0, noise_p=0.0)
    a, b = apply_pair_photometric(x, x.flip(0), off, g)
    assert torch.allclose(a, x, atol=1e-5) and torch.allclose(b, x.flip(0), atol=1e-5)
    # brightness is kornia ColorJitter's factor in [1 - b, 1 + b] (on a flat grey: 0.5 * factor)
    grey = torch.full((400, 3, 4, 4), 0.5)
    bright = PairPhotometricConfig(brightness=0.2, contrast=0.0, saturation=0.0, hue=0.0, noise_p=0.0)
    y = apply_pair_photometric(grey, grey, bright, g)[0][:, 0, 0, 0]
    assert (y >= 0.4 - 1e-6).all() and (y <= 0.6 + 1e-6).all() and y.min() < 0.42 and y.max() > 0.58
    # hue in turns: a shift of at most h turns (h * 2 pi in HSV), and the whole range used
    red = torch.tensor([0.9, 0.2, 0.1]).view(1, 3, 1, 1).expand(400, 3, 4, 4).contiguous()
    hue = PairPhotometricConfig(brightness=0.0, contrast=0.0, saturation=0.0, hue=0.05, noise_p=0.0)
    z = apply_pair_photometric(red, red, hue, g)[0]
    shift = kornia.color.rgb_to_hsv(z)[:, 0, 0, 0] - kornia.color.rgb_to_hsv(red)[:, 0, 0, 0]
    turns = (torch.remainder(shift + torch.pi, 2 * torch.pi) - torch.pi) / (2 * torch.pi)
    assert turns.abs().max() <= 0.05 + 1e-4 and turns.abs().max() > 0.045
    assert PairPhotometricConfig().noise_std == pytest.approx(0.02 / np.sqrt(3))


def test_photometric_draws_are_seeded_by_the_generator_and_leave_the_global_rng_alone():
    frames = to_tensor(scene_frames(3))
    cfg = PairSynthesisConfig(out_size=(60, 80))
    torch.manual_seed(0)
    r1 = make_batch(frames, frames.flip(0), torch.Generator().manual_seed(5), cfg)
    state = torch.get_rng_state()
    torch.manual_seed(1)                                              # the global RNG does not matter ...
    r2 = make_batch(frames, frames.flip(0), torch.Generator().manual_seed(5), cfg)
    assert all(torch.equal(x, y) for x, y in zip(r1, r2))
    torch.manual_seed(0)
    make_batch(frames, frames.flip(0), torch.Generator().manual_seed(5), cfg)
    assert torch.equal(torch.get_rng_state(), state)                 # ... and is not advanced
    r3 = make_batch(frames, frames.flip(0), torch.Generator().manual_seed(6), cfg)
    assert not torch.equal(r1[0], r3[0])


def test_geometry_does_not_depend_on_the_photometric_draws():
    frames = (torch.rand(6, 3, 90, 120, generator=torch.Generator().manual_seed(123)) * 255).to(torch.uint8)
    geo = dict(out_size=(60, 80), camera_prior=0.5, camera_shading=0.7)
    runs = [make_batch(frames, frames, torch.Generator().manual_seed(7), PairSynthesisConfig(**geo, photometric=ph),
                       return_params=True)[2:] for ph in (PairPhotometricConfig(), None)]
    (d1, p1), (d2, p2) = runs
    assert torch.equal(d1, d2)
    assert all(torch.equal(p1[k], p2[k]) for k in ("tl", "delta", "hflip", "vflip", "shading"))
    # known answers: the geometric draws of the hand-written photometric augmentation's time, bit for bit
    assert p1["hflip"].tolist() == [False, True, False, False, True, True]
    assert p1["vflip"].tolist() == [True, False, True, False, False, False]
    want = torch.tensor([[8.557326316833496, -3.6169800758361816], [-8.24696159362793, 5.394174575805664],
                         [-9.934415817260742, -9.8467435836792], [4.358405113220215, -10.03520679473877]])
    assert torch.equal(d1[0], want)
    assert p1["tl"][0].tolist() == [3.6836932395605118, 12.786106028921985]


def test_flips_apply_to_both_frames():
    cfg = PairSynthesisConfig(out_size=(60, 80), rho=0.0, hflip=0.5, vflip=0.5, photometric=None)
    frames = ramp_canvas(32, cfg.canvas_size())
    a, b, _, p = make_batch(frames, frames, torch.Generator().manual_seed(4), cfg, return_params=True)
    assert torch.allclose(a, b, atol=1e-5)
    assert 0 < p["hflip"].sum() < 32 and 0 < p["vflip"].sum() < 32
    gx = (a[:, 0, :, -1] - a[:, 0, :, 0]).mean(dim=1)              # x ramp decreases where flipped
    gy = (a[:, 1, -1, :] - a[:, 1, 0, :]).mean(dim=1)
    assert torch.equal(gx < 0, p["hflip"]) and torch.equal(gy < 0, p["vflip"])


def test_training_config_takes_the_shared_photometric_config():
    from endomotion.config import from_dict, to_dict
    from endomotion.data.augment import PhotometricConfig
    from endomotion.estimation.train import EstimatorTrainConfig

    cfg = EstimatorTrainConfig()
    assert isinstance(cfg.synthesis().photometric, PhotometricConfig) and cfg.photometric == PairPhotometricConfig()
    assert from_dict(EstimatorTrainConfig, {"photometric": None}).synthesis().photometric is None
    hue = from_dict(EstimatorTrainConfig, {"photometric": {"hue": 0.05}}).photometric
    assert hue == PairPhotometricConfig(hue=0.05)                      # other fields keep the pair defaults
    assert from_dict(EstimatorTrainConfig, to_dict(cfg)) == cfg         # checkpoint hyper-parameters round trip
