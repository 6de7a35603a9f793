"""Known answers, round trips and OpenCV agreement for the motion convention."""

import cv2
import numpy as np
import pytest
import torch

from endomotion.geometry.homography import (
    compose_duv,
    compose_sequence,
    duv_to_homography,
    homography_to_duv,
    image_corners,
    invert_duv,
    rescale_duv,
    rescale_homography,
    warp_to_reference,
    warp_to_target,
)

SIZE = (240, 320)


def random_duv(b, rho=30.0, seed=0, dtype=torch.float64):
    g = torch.Generator().manual_seed(seed)
    return (torch.rand(b, 4, 2, generator=g, dtype=dtype) * 2 - 1) * rho


def camera_translation(dx, dy):
    """Homography of a camera that moved by (dx, dy) pixels (scene content shifts by -dx, -dy)."""
    return torch.tensor([[1.0, 0, dx], [0, 1.0, dy], [0, 0, 1.0]], dtype=torch.float64)


class TestCorners:
    def test_order_and_values(self):
        c = image_corners(SIZE)
        assert c.tolist() == [[0, 0], [319, 0], [319, 239], [0, 239]]

    def test_bad_size(self):
        with pytest.raises(ValueError):
            image_corners((1, 320))


class TestDuvToHomography:
    def test_pan_right_known_answer(self):
        duv = torch.zeros(1, 4, 2)
        duv[..., 0] = 12.0
        H = duv_to_homography(duv, SIZE)
        assert torch.allclose(H[0], camera_translation(12, 0).float(), atol=1e-5)

    def test_camera_pan_right_gives_positive_x(self):
        # frame t+dn pixel (0,0) shows what frame t had at (k, 0): the camera moved right by k
        H = camera_translation(7, 0)
        duv = homography_to_duv(H, SIZE)
        assert torch.allclose(duv[..., 0], torch.full((4,), 7.0, dtype=torch.float64))
        assert torch.allclose(duv[..., 1], torch.zeros(4, dtype=torch.float64))

    def test_camera_down_gives_positive_y(self):
        duv = homography_to_duv(camera_translation(0, 5), SIZE)
        assert (duv[..., 1] > 0).all() and torch.allclose(duv[..., 0], torch.zeros(4, dtype=torch.float64))

    def test_zoom_in_moves_corners_inwards(self):
        s = 0.8  # new view covers 80 % of the old: zoom in
        c = torch.tensor([(SIZE[1] - 1) / 2, (SIZE[0] - 1) / 2], dtype=torch.float64)
        H = torch.eye(3, dtype=torch.float64)
        H[0, 0] = H[1, 1] = s
        H[:2, 2] = c * (1 - s)
        duv = homography_to_duv(H, SIZE)
        inward = (c - image_corners(SIZE, dtype=torch.float64))
        assert ((duv * inward).sum(-1) > 0).all()

    def test_matches_opencv(self):
        duv = random_duv(5, seed=1)
        H = duv_to_homography(duv, SIZE)
        src = image_corners(SIZE, dtype=torch.float64).numpy().astype(np.float32)
        for i in range(5):
            dst = (src + duv[i].numpy()).astype(np.float32)
            Hcv = cv2.getPerspectiveTransform(src, dst)
            np.testing.assert_allclose(H[i].numpy(), Hcv / Hcv[2, 2], rtol=1e-4, atol=1e-6)

    def test_round_trip(self):
        duv = random_duv(16, seed=2)
        back = homography_to_duv(duv_to_homography(duv, SIZE), SIZE)
        torch.testing.assert_close(back, duv, atol=1e-8, rtol=0)

    def test_round_trip_float32_and_leading_dims(self):
        duv = random_duv(6, seed=3, dtype=torch.float32).reshape(2, 3, 4, 2)
        H = duv_to_homography(duv, SIZE)
        assert H.shape == (2, 3, 3, 3) and H.dtype == torch.float32
        torch.testing.assert_close(homography_to_duv(H, SIZE), duv, atol=1e-3, rtol=0)

    def test_shape_errors(self):
        with pytest.raises(ValueError):
            duv_to_homography(torch.zeros(3, 2), SIZE)
        with pytest.raises(ValueError):
            homography_to_duv(torch.zeros(2, 4), SIZE)
        with pytest.raises(TypeError):
            duv_to_homography(np.zeros((1, 4, 2)), SIZE)

    def test_gradcheck(self):
        duv = random_duv(2, seed=4).requires_grad_(True)
        assert torch.autograd.gradcheck(lambda d: duv_to_homography(d, SIZE), (duv,))


class TestRescale:
    def test_duv_matches_homography_rescale(self):
        duv = random_duv(4, seed=5)
        to = (480, 640)
        a = rescale_duv(duv, SIZE, to)
        b = homography_to_duv(rescale_homography(duv_to_homography(duv, SIZE), SIZE, to), to)
        torch.testing.assert_close(a, b, atol=1e-7, rtol=0)

    def test_round_trip(self):
        duv = random_duv(4, seed=6)
        torch.testing.assert_close(rescale_duv(rescale_duv(duv, SIZE, (120, 160)), (120, 160), SIZE), duv)

    def test_pan_scales_with_width(self):
        duv = torch.zeros(1, 4, 2, dtype=torch.float64)
        duv[..., 0] = 319.0
        assert torch.allclose(rescale_duv(duv, SIZE, (480, 640))[..., 0], torch.tensor(639.0, dtype=torch.float64))


class TestInverseAndCompose:
    def test_inverse_is_exact_not_negation(self):
        duv = random_duv(8, seed=7)
        inv = invert_duv(duv, SIZE)
        ident = compose_duv(duv, inv, SIZE)
        torch.testing.assert_close(ident, torch.zeros_like(duv), atol=1e-8, rtol=0)
        # for a non-translation, -duv is not the inverse
        assert (inv + duv).abs().max() > 1e-3

    def test_compose_translations_add(self):
        a = torch.zeros(1, 4, 2, dtype=torch.float64); a[..., 0] = 3
        b = torch.zeros(1, 4, 2, dtype=torch.float64); b[..., 1] = -4
        torch.testing.assert_close(compose_duv(a, b, SIZE), a + b)

    def test_compose_sequence(self):
        d = random_duv(3, seed=8, rho=10).unsqueeze(0)  # (1, 3, 4, 2)
        cum = compose_sequence(d, SIZE)
        assert cum.shape == (1, 3, 4, 2)
        torch.testing.assert_close(cum[0, 0], d[0, 0])
        torch.testing.assert_close(cum[0, 2], compose_duv(compose_duv(d[:, 0], d[:, 1], SIZE), d[:, 2], SIZE)[0])


class TestWarp:
    def _scene(self):
        g = torch.Generator().manual_seed(0)
        img = torch.nn.functional.interpolate(torch.rand(1, 3, 30, 40, generator=g), size=SIZE, mode="bilinear",
                                              align_corners=True)
        return img

    def test_pan_warp_known_answer(self):
        scene = self._scene()
        k = 8
        frame_t = scene[..., :, : 320 - k]
        frame_tn = scene[..., :, k:]  # camera moved right by k
        duv = torch.zeros(1, 4, 2); duv[..., 0] = k
        out = warp_to_reference(frame_tn, duv)
        assert out.shape == frame_tn.shape
        # frame t+dn brought back into frame t: equal where both frames see the scene (x >= k)
        torch.testing.assert_close(out[..., :, k:], frame_t[..., :, k:], atol=1e-5, rtol=0)
        assert out[..., :, : k - 1].abs().max() == 0  # outside frame t+dn: padding

    def test_warp_to_target_inverts_warp_to_reference(self):
        scene = self._scene()
        duv = torch.tensor([[[5.0, 3.0], [-4.0, 2.0], [-3.0, -5.0], [4.0, -2.0]]])
        there = warp_to_target(scene, duv)
        back = warp_to_reference(there, duv)
        inner = (slice(None), slice(None), slice(20, -20), slice(20, -20))
        assert (back[inner] - scene[inner]).abs().mean() < 0.01

    def test_shape_error(self):
        with pytest.raises(ValueError):
            warp_to_reference(torch.zeros(3, 240, 320), torch.zeros(1, 4, 2))
        with pytest.raises(ValueError):
            warp_to_reference(torch.zeros(2, 3, 240, 320), torch.zeros(1, 4, 2))
