"""World texture: procedural tissue is seeded; a mosaic of the shared endoscopy crops keeps their colours; a
missing texture file is a ConfigError."""

from __future__ import annotations

import numpy as np
import pytest

from endomotion.data.synth import SynthConfig, simulate
from endomotion.data.synth.render import _Renderer
from endomotion.data.synth.texture import _procedural_world
from endomotion.errors import ConfigError

from ...conftest import SHARED_DATA


@pytest.mark.skipif(not (SHARED_DATA / "endo_crops_240x320.npy").is_file(), reason="shared test data absent")
def test_texture_from_npy():
    cfg = SynthConfig(size=(180, 320), seconds=0.2, texture=[str(SHARED_DATA / "endo_crops_240x320.npy")],
                      overlay=False, n_tools=0)
    tr = simulate(cfg, 2)
    r = _Renderer(cfg, tr, 2)
    src = np.load(SHARED_DATA / "endo_crops_240x320.npy")
    assert r.world.shape == (*tr.world_size, 3)
    np.testing.assert_allclose(r.world.reshape(-1, 3).mean(0), src.reshape(-1, 3).mean(0), atol=25)
    assert r.render(0).shape == (180, 320, 3)
    with pytest.raises(ConfigError):
        _Renderer(SynthConfig(size=(180, 320), texture=["/nonexistent.png"]), tr, 2)


def test_procedural_world_is_seeded_tissue():
    a = _procedural_world((96, 128), np.random.default_rng(1), 0.1)
    b = _procedural_world((96, 128), np.random.default_rng(1), 0.1)
    c = _procedural_world((96, 128), np.random.default_rng(2), 0.1)
    assert a.shape == (96, 128, 3) and a.dtype == np.uint8
    assert np.array_equal(a, b) and not np.array_equal(a, c)
    r, g, bl = a.reshape(-1, 3).mean(0)
    assert r > g and r > bl  # reddish tissue
