"""Per-sequence augmentation: identical on every frame of a sequence, exact target conjugation."""

import torch

from endomotion.data.augment import (
    GeometricConfig,
    PhotometricConfig,
    SequenceGeometric,
    build_photometric,
    conjugate_duv,
)
from endomotion.geometry import warp_to_target

SIZE = (48, 64)


def smooth(b=1, seed=0):
    g = torch.Generator().manual_seed(seed)
    x = torch.rand(b, 3, 6, 8, generator=g)
    return torch.nn.functional.interpolate(x, size=SIZE, mode="bilinear", align_corners=True)


class TestGeometric:
    def test_same_on_every_frame(self):
        frame = smooth(2)
        clip = frame[:, None].repeat(1, 5, 1, 1, 1)
        aug = SequenceGeometric(GeometricConfig(hflip=0.5, vflip=0.5, rotate_p=1.0, rotate_deg=90))
        A = aug.sample(2, SIZE, generator=torch.Generator().manual_seed(3))
        out = aug.apply(clip, A)
        assert torch.allclose(out[:, 0], out[:, 4])
        assert not torch.allclose(out[0, 0], clip[0, 0])

    def test_continuous_angles(self):
        aug = SequenceGeometric(GeometricConfig(hflip=0, vflip=0, rotate_p=1.0, rotate_deg=90))
        A = aug.sample(200, SIZE, generator=torch.Generator().manual_seed(0))
        ang = torch.atan2(A[:, 1, 0], A[:, 0, 0]).rad2deg()
        assert ang.abs().max() <= 90 and len(torch.unique(ang.round(decimals=3))) > 150  # a range, not choices

    def test_hflip_negates_pan(self):
        duv = torch.zeros(1, 4, 2)
        duv[..., 0] = 6.0
        F = torch.tensor([[[-1.0, 0, SIZE[1] - 1], [0, 1, 0], [0, 0, 1]]], dtype=torch.float64)
        out = conjugate_duv(duv, F, SIZE)
        torch.testing.assert_close(out[..., 0], torch.full((1, 4), -6.0), atol=1e-4, rtol=0)
        torch.testing.assert_close(out[..., 1], torch.zeros(1, 4), atol=1e-4, rtol=0)

    def test_conjugation_matches_warped_frames(self):
        """Frames moved by duv, then augmented, are related by the conjugated motion."""
        frame_t = smooth(1, seed=1)
        duv = torch.tensor([[[3.0, 2.0], [2.5, -1.0], [-1.5, 1.0], [2.0, 2.0]]])
        frame_tn = warp_to_target(frame_t, duv)
        aug = SequenceGeometric(GeometricConfig(hflip=1.0, vflip=0.0, rotate_p=1.0, rotate_deg=30, padding="zeros"))
        A = aug.sample(1, SIZE, generator=torch.Generator().manual_seed(5))
        clip = aug.apply(torch.stack([frame_t, frame_tn], 1), A)
        duv_aug = conjugate_duv(duv, A, SIZE)
        again = warp_to_target(clip[:, 0], duv_aug)
        inner = (slice(None), slice(None), slice(14, -14), slice(18, -18))
        assert (again[inner] - clip[:, 1][inner]).abs().mean() < 0.02


class TestPhotometric:
    def test_same_on_frame_and_differs_between_sequences(self):
        clip = smooth(1)[:, None].repeat(4, 6, 1, 1, 1)
        ph = build_photometric(PhotometricConfig(p=1.0, noise_p=0.0, fog_p=0.0))
        torch.manual_seed(0)
        out = ph(clip)
        assert out.shape == clip.shape
        assert torch.allclose(out[:, 0], out[:, 5], atol=1e-6)  # every frame of a sequence alike
        assert (out[0] - out[1]).abs().max() > 1e-3               # sequences drawn independently
