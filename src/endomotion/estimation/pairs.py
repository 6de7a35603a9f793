"""Synthetic homography training pairs from still-camera clips (Huber et al. 2022, after DeTone et al. 2016).

Two frames of a clip in which the camera does not move (so only tools and tissue differ) are turned into a
training pair with a known camera motion:

1. both frames are flipped alike (optional), then resized to a canvas a little larger than the output
   (``canvas_scale``; the paper crops 240x320 windows from 306x408 images);
2. a random window of the output size is chosen in the canvas and its four corners are perturbed uniformly by
   up to ``rho`` pixels (``rho`` is given at 240x320 and scaled with the output size); the draw is rejected and
   redrawn unless the perturbed quadrilateral is convex and lies inside the canvas;
3. ``img_a`` is the window of frame 1, ``img_b`` is frame 2 sampled on the perturbed quadrilateral, so the
   corners of ``img_b`` lie at the perturbed corners in ``img_a``'s pixel coordinates: the target
   ``duv = perturbed - window corners`` is exactly the motion from ``img_a`` to ``img_b`` in the convention of
   ``docs/conventions.md`` (``warp_to_reference(img_b, duv)`` equals ``img_a`` where only the camera moved);
4. optionally (``camera_shading``, ours) both are multiplied by the same smooth shading field: a vignette with
   a random centre, radius, strength and fall-off times a linear illumination gradient. It is fixed to the
   camera, as the scope's light fall-off and lens vignetting are in real videos, so the network learns that
   shading which does not move is no evidence against camera motion (without it, a static vignette made the
   network underestimate pans by 15-25 %, docs/estimator.md);
5. the same photometric change (brightness, contrast, saturation, hue; the shared kornia augmentation of
   :mod:`endomotion.data.augment`) is applied to both, then Gaussian noise independent in each frame
   (:func:`apply_pair_photometric`).

Photometric draws come last, from a seed drawn from the generator after every geometric draw, so the geometry
of a pair (windows, perturbations, flips, shading) does not depend on them.

Generation is batched on the tensors' device (:func:`make_batch`); random numbers come from a caller-owned
``torch.Generator``, so a run is reproducible. The uint8 frame pairs come from still-camera segments
(:mod:`.segments`) through :class:`~endomotion.estimation.pair_dataset.StillPairDataset` in the data-loader
workers; the homographies are made in the training step.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field, replace

import kornia.augmentation as K
import torch
import torch.nn.functional as F
from kornia.geometry.transform import get_perspective_transform
from torch import Tensor

from .. import WORK_SIZE
from ..data.augment import PhotometricConfig, build_photometric
from ..geometry import Size, image_corners

__all__ = [
    "PairPhotometricConfig",
    "PairSynthesisConfig",
    "sample_quads",
    "apply_pair_photometric",
    "ShadingConfig",
    "sample_shading",
    "make_batch",
]


# ------------------------------------------------------------------------------------------------ configs
@dataclass
class PairPhotometricConfig(PhotometricConfig):
    """The shared photometric augmentation (:class:`~endomotion.data.augment.PhotometricConfig`, kornia) with the
    defaults of pair synthesis: colour jitter on every pair, noise on every frame, no gamma, colour temperature,
    blur or fog. Only the defaults differ (a YAML mapping overrides them field by field).

    The former hand-written augmentation of this module, field by field (its default -> this default):

    * brightness, an additive shift in ``[-b, b]`` (0.1) -> ``brightness`` 0.2, kornia ``ColorJitter``'s
      multiplicative factor in ``[1 - 0.2, 1 + 0.2]``: the same change at mid-grey (0.5);
    * contrast, a factor about the image's mean luma in ``[1 - c, 1 + c]`` (0.2) -> ``contrast`` 0.2 (kornia
      blends with the grayscale mean: the same);
    * saturation, a blend with the luma ``0.299 R + 0.587 G + 0.114 B`` in ``[1 - s, 1 + s]`` (0.2) ->
      ``saturation`` 0.2 (the same weights);
    * hue, a shift in turns in ``[-h, h]`` (0.02) -> ``hue`` 0.02: kornia's hue is in turns as well (it rotates
      by ``hue * 2 pi`` radians, in HSV rather than YIQ), so the number is unchanged;
    * noise, sigma uniform in ``[0, n]`` per pair (0.02), independent in each frame -> ``noise_std`` =
      ``n / sqrt(3)`` (0.0115) on every pair (``noise_p`` 1), independent in each frame: the same mean noise
      power ``E[sigma^2] = n^2 / 3``.

    The order of brightness, contrast, saturation and hue is kornia's (random per call); it was fixed before.
    """

    p: float = 1.0                         # colour jitter on every pair
    brightness: float = 0.2                # multiplicative factor in [1-b, 1+b] (ColorJitter)
    contrast: float = 0.2                  # blend with the grayscale mean, factor in [1-c, 1+c]
    saturation: float = 0.2                # blend with the grayscale, factor in [1-s, 1+s]
    hue: float = 0.02                      # hue shift in turns, uniform in [-h, h]
    gamma_p: float = 0.0
    temperature_p: float = 0.0
    noise_std: float = 0.02 / math.sqrt(3)  # Gaussian noise sigma, independent in each frame (p = noise_p per pair)
    noise_p: float = 1.0
    blur_p: float = 0.0
    fog_p: float = 0.0


@dataclass
class ShadingConfig:
    """Ranges of the camera-fixed shading field (one draw per pair, the same field multiplies both frames).

    The field is ``vignette(x, y) * gradient(x, y)`` on the output grid, with
    ``vignette = 1 - s * clip(r / R, 0, 1) ** p``, ``r`` the distance to a centre shifted from the image centre
    by up to ``centre`` of the image size, ``R`` the half-diagonal times a factor in ``radius``, and
    ``gradient = 1 + gx * x' + gy * y'`` with ``x', y'`` in [-1, 1] across the image and ``|gx|, |gy| <= gradient``.
    """

    strength: tuple[float, float] = (0.1, 0.6)   # s: darkening at r = R
    power: tuple[float, float] = (1.5, 3.5)      # p: fall-off exponent
    radius: tuple[float, float] = (0.8, 1.3)     # R / half-diagonal
    centre: float = 0.1                          # centre shift, fraction of W (x) and H (y)
    gradient: float = 0.2                        # linear gradient amplitude per axis


@dataclass
class PairSynthesisConfig:
    """How :func:`make_batch` turns frame pairs into training pairs."""

    out_size: tuple[int, int] = WORK_SIZE  # (H, W) of the pairs (the network's input size)
    rho: float = 48.0                      # max corner perturbation in px at 240x320, scaled with out_size
    canvas_scale: float = 408 / 320        # canvas = out_size * canvas_scale (paper: 306x408 for 240x320)
    hflip: float = 0.5                     # probability of a horizontal flip (both frames)
    vflip: float = 0.5                     # probability of a vertical flip (both frames)
    photometric: PhotometricConfig | None = field(default_factory=PairPhotometricConfig)  # None: no augmentation
    max_rounds: int = 100                  # rejection-sampling rounds before giving up
    camera_prior: float = 0.0              # fraction of pairs drawn from the camera-motion prior (0: the paper's)
    prior_zoom: float = 0.1                # prior: relative scale change, uniform in [-z, z]
    prior_rotate_deg: float = 5.0          # prior: roll, uniform in [-r, r] degrees
    prior_jitter: float = 8.0              # prior: independent corner jitter in px at 240x320 (scaled like rho)
    camera_shading: float = 0.0            # fraction of pairs given a camera-fixed shading field (ours; 0: off)
    shading: ShadingConfig = field(default_factory=ShadingConfig)

    def _at_out_size(self, px: float) -> tuple[float, float]:
        """A length in px at 240x320, in x and y at ``out_size``."""
        h, w = self.out_size
        return float(px) * w / WORK_SIZE[1], float(px) * h / WORK_SIZE[0]

    def rho_xy(self) -> tuple[float, float]:
        """``rho`` in x and y at ``out_size``."""
        return self._at_out_size(self.rho)

    def prior(self) -> dict:
        """Keyword arguments of :func:`sample_quads` for the camera-motion prior (empty when it is off)."""
        if not self.camera_prior:
            return {}
        return {"camera_prior": float(self.camera_prior), "zoom": float(self.prior_zoom),
                "rotate": math.radians(float(self.prior_rotate_deg)), "jitter_xy": self._at_out_size(self.prior_jitter)}

    def canvas_size(self) -> Size:
        h, w = self.out_size
        return int(round(h * self.canvas_scale)), int(round(w * self.canvas_scale))


# ------------------------------------------------------------------------------------------------ sampling
def _uniform(shape, gen: torch.Generator, device, lo=0.0, hi=1.0, dtype=torch.float64) -> Tensor:
    u = torch.rand(shape, generator=gen, device=gen.device, dtype=dtype)
    return (lo + (hi - lo) * u).to(device)


def _convex(quad: Tensor) -> Tensor:
    """``(..., 4, 2)`` -> bool: the quadrilateral TL, TR, BR, BL is strictly convex with clockwise-on-screen order."""
    e = quad.roll(-1, dims=-2) - quad
    f = e.roll(-1, dims=-2)
    cross = e[..., 0] * f[..., 1] - e[..., 1] * f[..., 0]
    return (cross > 0).all(dim=-1)


def sample_quads(n: int, canvas_size: Size, out_size: Size, rho_xy: tuple[float, float], gen: torch.Generator,
                 *, device: torch.device | str | None = None, max_rounds: int = 100,
                 candidates: int = 8, camera_prior: float = 0.0, zoom: float = 0.0, rotate: float = 0.0,
                 jitter_xy: tuple[float, float] = (0.0, 0.0)) -> tuple[Tensor, Tensor]:
    """Random windows and corner perturbations whose quadrilaterals lie inside the canvas.

    The window's top-left ``tl`` is uniform over the positions where the window fits the canvas, each corner
    offset ``delta`` is uniform in ``[-rho_x, rho_x] x [-rho_y, rho_y]`` (the paper's, after DeTone et al.);
    a draw is accepted if the perturbed corners ``tl + corners + delta`` are a strictly convex quadrilateral
    inside ``[0, Wc-1] x [0, Hc-1]`` (vectorised rejection sampling: ``candidates`` draws per pending pair per
    round, the first valid one kept), so ``(tl, delta)`` is uniform over the feasible set.

    Camera-motion prior (ours; ``camera_prior`` > 0): that fraction of the draws is instead a camera-like motion,
    ``delta_i = t + zoom_s * r_i + (R(theta) - I) r_i + j_i`` with ``r_i`` the corner relative to the window
    centre, one translation ``t`` uniform in ``[-rho_x, rho_x] x [-rho_y, rho_y]``, ``zoom_s`` uniform in
    ``[-zoom, zoom]``, ``theta`` uniform in ``[-rotate, rotate]`` (radians) and independent jitter ``j_i``
    uniform in ``[-jitter_x, jitter_x] x [-jitter_y, jitter_y]``, subject to the same acceptance test.
    Independent corner offsets almost never move all four corners the same way (their mean has a standard
    deviation of ``rho / (2 sqrt 3)``), while a laparoscope's motion between frames is mostly such a coherent
    pan or zoom; the prior covers it up to ``rho``. Independent offsets are rejected more often, so more than
    ``camera_prior`` of the accepted draws are camera-like (about 2/3 for 0.5 at ``rho`` = 48 in a 306x408
    canvas). With ``camera_prior = 0`` no extra random numbers are drawn.

    Returns:
        ``tl`` ``(n, 2)`` and ``delta`` ``(n, 4, 2)`` (float64, ``(x, y)`` pixels).

    Raises:
        ValueError: the canvas is smaller than the window or no feasible draw was found.
    """
    device = torch.device(device) if device is not None else gen.device
    hc, wc = int(canvas_size[0]), int(canvas_size[1])
    h, w = int(out_size[0]), int(out_size[1])
    if hc < h or wc < w:
        raise ValueError(f"canvas {hc}x{wc} is smaller than the window {h}x{w}")
    corners = image_corners((h, w), dtype=torch.float64, device=device)
    rx, ry = float(rho_xy[0]), float(rho_xy[1])
    rel = corners - corners.mean(dim=0)                                   # corners about the window centre
    tl = torch.zeros(n, 2, dtype=torch.float64, device=device)
    delta = torch.zeros(n, 4, 2, dtype=torch.float64, device=device)
    pending = torch.arange(n, device=device)
    for _ in range(max_rounds):
        if pending.numel() == 0:
            break
        m = pending.numel()
        c_tl = torch.stack([_uniform((m, candidates), gen, device, 0.0, wc - w),
                            _uniform((m, candidates), gen, device, 0.0, hc - h)], dim=-1)
        c_d = torch.stack([_uniform((m, candidates, 4), gen, device, -rx, rx),
                           _uniform((m, candidates, 4), gen, device, -ry, ry)], dim=-1)
        if camera_prior > 0:
            c_d = torch.where((_uniform((m, candidates), gen, device) < camera_prior)[..., None, None],
                              _camera_like(m, candidates, rel, (rx, ry), zoom, rotate, jitter_xy, gen, device), c_d)
        quad = c_tl[:, :, None, :] + corners + c_d
        ok = ((quad[..., 0] >= 0) & (quad[..., 0] <= wc - 1) & (quad[..., 1] >= 0) & (quad[..., 1] <= hc - 1)).all(-1)
        ok &= _convex(quad)
        any_ok = ok.any(dim=1)
        first = ok.to(torch.int8).argmax(dim=1)
        got = pending[any_ok]
        sel = first[any_ok]
        rows = torch.nonzero(any_ok).squeeze(1)
        tl[got] = c_tl[rows, sel]
        delta[got] = c_d[rows, sel]
        pending = pending[~any_ok]
    if pending.numel():
        raise ValueError(f"no feasible perturbation found for {pending.numel()} pair(s) in {max_rounds} rounds "
                         f"(rho {rho_xy} too large for a {h}x{w} window in a {hc}x{wc} canvas?)")
    return tl, delta


def _camera_like(m: int, c: int, rel: Tensor, rho_xy: tuple[float, float], zoom: float, rotate: float,
                 jitter_xy: tuple[float, float], gen: torch.Generator, device) -> Tensor:
    """``(m, c, 4, 2)`` corner offsets of camera-like motions (see :func:`sample_quads`)."""
    t = torch.stack([_uniform((m, c), gen, device, -rho_xy[0], rho_xy[0]),
                     _uniform((m, c), gen, device, -rho_xy[1], rho_xy[1])], dim=-1)[:, :, None, :]
    s = _uniform((m, c), gen, device, -zoom, zoom)[..., None, None]
    th = _uniform((m, c), gen, device, -rotate, rotate)
    cos, sin = th.cos()[..., None], th.sin()[..., None]
    x, y = rel[:, 0], rel[:, 1]
    rot = torch.stack([cos * x - sin * y - x, sin * x + cos * y - y], dim=-1)
    jit = torch.stack([_uniform((m, c, 4), gen, device, -jitter_xy[0], jitter_xy[0]),
                       _uniform((m, c, 4), gen, device, -jitter_xy[1], jitter_xy[1])], dim=-1)
    return t + s * rel + rot + jit


@contextmanager
def _global_rng_seeded(seed: int, device: torch.device) -> Iterator[None]:
    """Run a block with torch's global RNG (CPU and ``device``'s) seeded with ``seed``, and restore it after."""
    cuda = [device.index if device.index is not None else torch.cuda.current_device()] if device.type == "cuda" else []
    with torch.random.fork_rng(devices=cuda):
        torch.random.default_generator.manual_seed(seed)
        for i in cuda:
            torch.cuda.default_generators[i].manual_seed(seed)
        yield


def apply_pair_photometric(img_a: Tensor, img_b: Tensor, config: PhotometricConfig,
                           generator: torch.Generator) -> tuple[Tensor, Tensor]:
    """The shared photometric augmentation on pairs: one draw per pair, the same change on both frames.

    Colour (and gamma, colour temperature, blur, fog where ``config`` enables them) is
    :func:`~endomotion.data.augment.build_photometric`, kornia's ``VideoSequential(same_on_frame=True)``, on the
    ``(B, 2, 3, H, W)`` clip of the pairs. Gaussian noise (``noise_std``; applied with ``noise_p`` per pair) is
    drawn independently for the two frames, as sensor noise is: inside the clip kornia would add one noise image
    to both frames, a pattern that stays with the camera and so looks like no motion. kornia draws from torch's
    global RNG; it is seeded with one number drawn from ``generator`` and restored afterwards, so a run stays
    reproducible and the global RNG is left as it was.

    Args:
        img_a, img_b: ``(B, 3, H, W)`` float in [0, 1].
        config: :class:`~endomotion.data.augment.PhotometricConfig` (:class:`PairPhotometricConfig` for the
            defaults of pair synthesis).
        generator: ``torch.Generator``; one number is drawn from it.

    Returns:
        ``(img_a, img_b)``, ``(B, 3, H, W)`` float in [0, 1].
    """
    seed = int(torch.randint(0, 2**62, (1,), generator=generator, device=generator.device))
    clip = torch.stack([img_a, img_b], dim=1)
    b, t, c, h, w = clip.shape
    with _global_rng_seeded(seed, clip.device):
        clip = build_photometric(replace(config, noise_p=0.0))(clip)
        if config.noise_p > 0 and config.noise_std > 0:   # frames as channels: one gate per pair, noise per frame
            noise = K.RandomGaussianNoise(mean=0.0, std=config.noise_std, p=config.noise_p)
            clip = noise(clip.reshape(b, t * c, h, w)).reshape(b, t, c, h, w)
    clip = clip.clamp(0, 1)
    return clip[:, 0], clip[:, 1]


def sample_shading(n: int, out_size: Size, cfg: ShadingConfig, gen: torch.Generator, *,
                   device: torch.device | str | None = None) -> Tensor:
    """``n`` camera-fixed shading fields ``(n, 1, H, W)`` float32 in (0, 1.2] (see :class:`ShadingConfig`)."""
    device = torch.device(device) if device is not None else gen.device
    h, w = int(out_size[0]), int(out_size[1])

    def u(lo, hi):
        return _uniform((n, 1, 1), gen, device, lo, hi, dtype=torch.float32)

    s, p, rad = u(*cfg.strength), u(*cfg.power), u(*cfg.radius)
    cx = (w - 1) / 2 + u(-cfg.centre, cfg.centre) * w
    cy = (h - 1) / 2 + u(-cfg.centre, cfg.centre) * h
    gx, gy = u(-cfg.gradient, cfg.gradient), u(-cfg.gradient, cfg.gradient)
    ys = torch.arange(h, device=device, dtype=torch.float32).view(1, h, 1)
    xs = torch.arange(w, device=device, dtype=torch.float32).view(1, 1, w)
    half_diag = 0.5 * math.hypot(h, w)
    r = torch.sqrt((xs - cx) ** 2 + (ys - cy) ** 2) / (rad * half_diag)
    vig = 1.0 - s * r.clamp(0, 1) ** p
    grad = 1.0 + gx * (xs * (2.0 / max(w - 1, 1)) - 1.0) + gy * (ys * (2.0 / max(h - 1, 1)) - 1.0)
    return (vig * grad).unsqueeze(1)


def _to_float(frames: Tensor) -> Tensor:
    if frames.ndim != 4 or frames.shape[1] != 3:
        raise ValueError(f"frames must be (B, 3, H, W), got {tuple(frames.shape)}")
    if frames.dtype == torch.uint8:
        return frames.float() / 255.0
    if not torch.is_floating_point(frames):
        raise ValueError(f"frames must be uint8 or float in [0, 1], got {frames.dtype}")
    return frames.float()


def _sample_on(canvas: Tensor, H: Tensor, out_size: Size) -> Tensor:
    """``out(q) = canvas(H q)`` for ``q`` on the ``out_size`` pixel grid (bilinear, pixel centres at integers).

    The sampling positions are computed in float64 and then normalised for ``grid_sample(align_corners=True)``.
    """
    b, _, hc, wc = canvas.shape
    h, w = int(out_size[0]), int(out_size[1])
    H = H.to(torch.float64).view(b, 3, 3, 1, 1)
    xs = torch.arange(w, device=canvas.device, dtype=torch.float64).view(1, 1, w)
    ys = torch.arange(h, device=canvas.device, dtype=torch.float64).view(1, h, 1)
    den = H[:, 2, 0] * xs + H[:, 2, 1] * ys + H[:, 2, 2]
    px = (H[:, 0, 0] * xs + H[:, 0, 1] * ys + H[:, 0, 2]) / den
    py = (H[:, 1, 0] * xs + H[:, 1, 1] * ys + H[:, 1, 2]) / den
    g = torch.stack([px * (2.0 / (wc - 1)) - 1.0, py * (2.0 / (hc - 1)) - 1.0], dim=-1).to(canvas.dtype)
    return F.grid_sample(canvas, g, mode="bilinear", padding_mode="zeros", align_corners=True)


def make_batch(frames_a: Tensor, frames_b: Tensor, generator: torch.Generator,
               config: PairSynthesisConfig | None = None, *, return_params: bool = False):
    """Synthesise a batch of training pairs with known camera motion.

    Args:
        frames_a, frames_b: ``(B, 3, H, W)`` uint8 or float in [0, 1], two frames of a still-camera clip
            (any size; resized to the canvas). All work happens on their device.
        generator: ``torch.Generator`` (on any device) for every random draw.
        config: :class:`PairSynthesisConfig` (default: 240x320, rho 48, flips, photometric augmentation).
        return_params: also return a dict of what was drawn (``tl``, ``delta``, ``hflip``, ``vflip``,
            ``photometric``: the config applied or None, ``shading``: the ``(B, 1, h, w)`` fields or None).

    Returns:
        ``(img_a, img_b, duv)``: ``(B, 3, h, w)`` float in [0, 1] at ``config.out_size`` and ``duv``
        ``(B, 4, 2)`` float32, the motion from ``img_a`` to ``img_b`` (``endomotion-duv-xy-v1``);
        ``(img_a, img_b, duv, params)`` with ``return_params``.
    """
    cfg = config or PairSynthesisConfig()
    a, b = _to_float(frames_a), _to_float(frames_b)
    if a.shape != b.shape:
        raise ValueError(f"frames_a {tuple(a.shape)} and frames_b {tuple(b.shape)} differ in shape")
    n, device = a.shape[0], a.device
    out_size = (int(cfg.out_size[0]), int(cfg.out_size[1]))

    # 1. flips (the same for both frames of a pair), then the canvas
    hf = _uniform((n,), generator, device, dtype=torch.float32) < cfg.hflip
    vf = _uniform((n,), generator, device, dtype=torch.float32) < cfg.vflip
    ab = torch.cat([a, b])
    hf2, vf2 = torch.cat([hf, hf]).view(-1, 1, 1, 1), torch.cat([vf, vf]).view(-1, 1, 1, 1)
    if hf.any():
        ab = torch.where(hf2, ab.flip(-1), ab)
    if vf.any():
        ab = torch.where(vf2, ab.flip(-2), ab)
    canvas_size = cfg.canvas_size()
    if tuple(ab.shape[-2:]) != canvas_size:
        shrink = ab.shape[-2] > canvas_size[0] or ab.shape[-1] > canvas_size[1]
        ab = F.interpolate(ab, size=canvas_size, mode="bilinear", align_corners=False, antialias=shrink)

    # 2. windows and perturbations
    tl, delta = sample_quads(n, canvas_size, out_size, cfg.rho_xy(), generator, device=device,
                             max_rounds=cfg.max_rounds, **cfg.prior())
    corners = image_corners(out_size, dtype=torch.float64, device=device).expand(n, 4, 2)
    T = torch.eye(3, dtype=torch.float64, device=device).repeat(n, 1, 1)
    T[:, :2, 2] = tl                                                   # window pixel -> canvas pixel
    Hb = get_perspective_transform(corners, tl[:, None, :] + corners + delta)  # img_b pixel -> canvas pixel

    # 3. sample both (img_a on the window, img_b on the perturbed quadrilateral)
    both = _sample_on(ab, torch.cat([T, Hb]), out_size)
    img_a, img_b = both[:n], both[n:]

    # 4. camera-fixed shading (the same field on both frames), on a fraction of the pairs
    params = {"tl": tl, "delta": delta, "hflip": hf, "vflip": vf, "photometric": None, "shading": None}
    if cfg.camera_shading > 0:
        on = _uniform((n,), generator, device, dtype=torch.float32) < cfg.camera_shading
        field_ = sample_shading(n, out_size, cfg.shading, generator, device=device).to(img_a)
        field_ = torch.where(on.view(n, 1, 1, 1), field_, torch.ones_like(field_))
        img_a, img_b = (img_a * field_).clamp(0, 1), (img_b * field_).clamp(0, 1)
        params["shading"] = field_

    # 5. photometric augmentation, one draw per pair, last (the geometry above does not depend on it)
    if cfg.photometric is not None:
        img_a, img_b = apply_pair_photometric(img_a, img_b, cfg.photometric, generator)
        params["photometric"] = cfg.photometric
    duv = delta.to(torch.float32)
    if return_params:
        return img_a, img_b, duv, params
    return img_a, img_b, duv
