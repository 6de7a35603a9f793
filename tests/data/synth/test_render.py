"""Rendering: the overlay lies only in the black border outside the field of view."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from endomotion.data.synth import SynthConfig, simulate
from endomotion.data.synth.render import _Renderer

from .conftest import SMALL


@pytest.mark.slow
def test_overlay_only_outside_the_circle():
    cfg = SynthConfig(size=SMALL, seconds=0.2, noise=0.0, n_tools=1, circle_radius=(0.46, 0.5))
    tr = simulate(cfg, 3)
    c = tr.circle
    yy, xx = np.mgrid[: SMALL[0], : SMALL[1]]
    outside = np.hypot(xx - c.center_x, yy - c.center_y) > c.radius + 3
    with_overlay = _Renderer(cfg, tr, 3).render(0)
    plain = _Renderer(dataclasses.replace(cfg, overlay=False), tr, 3).render(0)
    assert plain[outside].max() <= 12  # black border: values ~0-10
    assert with_overlay[outside].max() > 100  # text and grey box are in the border
    inside = ~outside
    assert np.array_equal(with_overlay[inside], plain[inside])  # ... and nowhere else
