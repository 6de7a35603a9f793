"""SynthConfig: JSON round trip and validation."""

from __future__ import annotations

import json

import pytest

from endomotion.data.synth import SynthConfig
from endomotion.errors import ConfigError

from .conftest import SMALL


def test_config_round_trip_and_errors():
    cfg = SynthConfig(size=SMALL, n_tools=1, texture=["a.png"])
    d = cfg.to_dict()
    assert json.loads(json.dumps(d)) == d
    assert SynthConfig.from_dict(json.loads(json.dumps(d))) == cfg
    assert SynthConfig.from_dict({"policy": {"recenter_threshold": 0.4}}).policy.recenter_threshold == 0.4
    with pytest.raises(ConfigError):
        SynthConfig.from_dict({"bogus": 1})
    with pytest.raises(ConfigError):
        SynthConfig.from_dict({"policy": {"bogus": 1}})
    with pytest.raises(ConfigError):
        SynthConfig(camera="moving")
    with pytest.raises(ConfigError):
        SynthConfig.from_dict({"step": "five"})
