"""Synthetic frames with a known field of view: shape, black border, determinism, text only in the border,
full-frame texture, and the circle kinds."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from endomotion.data.synth.fov import random_circle, render_fov_frame
from endomotion.fov.crop import Circle

SIZE = (720, 1280)


class TestRenderFovFrame:
    def test_shape_dtype_and_border(self):
        rng = np.random.default_rng(0)
        c = Circle(640.0, 360.0, 300.0)
        f = render_fov_frame(rng, SIZE, c)
        assert f.shape == (720, 1280, 3) and f.dtype == np.uint8
        assert f[:, :200].max() <= 15  # black border with a little noise
        assert f[300:420, 560:720].mean() > 60  # tissue inside

    def test_deterministic(self):
        a = render_fov_frame(np.random.default_rng(3), SIZE, None, overlay=True, text=True)
        b = render_fov_frame(np.random.default_rng(3), SIZE, None, overlay=True, text=True)
        assert np.array_equal(a, b)

    def test_text_only_outside(self):
        rng = np.random.default_rng(1)
        c = Circle(640.0, 360.0, 300.0)
        f = render_fov_frame(rng, SIZE, c, text=True)
        yy, xx = np.mgrid[:720, :1280]
        outside = (xx - c.center_x) ** 2 + (yy - c.center_y) ** 2 > (c.radius + 2) ** 2
        assert f[outside].max() > 200  # white text in the border

    def test_full_has_no_border(self):
        f = render_fov_frame(np.random.default_rng(2), SIZE, full=True)
        assert cv2.cvtColor(f, cv2.COLOR_RGB2GRAY)[[0, -1]].mean() > 30

    @pytest.mark.parametrize("kind", ["full", "clipped", "all"])
    def test_random_circle_kinds(self, kind):
        rng = np.random.default_rng(4)
        for _ in range(20):
            c = random_circle(rng, SIZE, kind)
            if kind == "full":
                assert c.center_y - c.radius >= 0 and c.center_y + c.radius <= 719
            else:
                assert c.radius > 360  # cut by the top and bottom edges

    def test_bad_kind(self):
        with pytest.raises(ValueError):
            random_circle(np.random.default_rng(0), SIZE, "oval")
