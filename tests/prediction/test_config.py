"""PredictorTrainConfig: the paper's defaults, and each invalid option refused with a ConfigError naming it."""

import pytest

from endomotion.errors import ConfigError, UsageError
from endomotion.prediction.config import TARGETS, PredictorTrainConfig


def test_defaults_are_valid_and_the_papers():
    c = PredictorTrainConfig()
    assert (c.recall, c.preview, c.dn, c.dc) == (14, 1, 5, 5)
    assert (c.lam, c.lam_sign, c.targets) == (0.1, -1.0, "online")
    assert TARGETS == ("online", "table", "truth")
    for t in TARGETS:
        assert PredictorTrainConfig(targets=t).targets == t


@pytest.mark.parametrize("kw, needle", [
    ({"targets": "oracle"}, "targets must be one of online, table, truth"),
    ({"sampler": "random"}, "sampler must be"),
    ({"recall": 3}, "recall N must be >= 4"),
    ({"preview": 0}, "preview, dn and dc must be >= 1"),
    ({"dn": 0}, "preview, dn and dc must be >= 1"),
    ({"dc": 0}, "preview, dn and dc must be >= 1"),
    ({"optimizer": "sgd"}, "optimizer must be adam or adamw"),
    ({"lam_sign": 0.5}, r"lam_sign must be -1 or \+1"),
    ({"max_target_err_px": 0.0}, "max_target_err_px must be a positive number of px or null"),
    ({"max_target_err_px": -1.0}, "max_target_err_px must be a positive number"),
    ({"max_target_err_px": float("nan")}, "max_target_err_px must be a positive number"),
    ({"max_target_err_px": float("inf")}, "max_target_err_px must be a positive number"),
])
def test_invalid_options_raise_config_error(kw, needle):
    with pytest.raises(ConfigError, match=needle) as e:
        PredictorTrainConfig(**kw)
    assert isinstance(e.value, UsageError) and e.value.exit_code == 2  # the CLI exits 2 on it


def test_smallest_valid_sequence():
    c = PredictorTrainConfig(recall=4, preview=1, dn=1, dc=1, lam_sign=1.0, optimizer="adamw", sampler="uniform")
    assert c.recall == 4 and c.lam_sign == 1.0


def test_max_target_err_px_is_off_by_default_and_settable_from_a_preset_override():
    from endomotion.config import load_config

    assert PredictorTrainConfig().max_target_err_px is None
    assert load_config(PredictorTrainConfig, None, ["max_target_err_px=1.5"]).max_target_err_px == 1.5
    assert load_config(PredictorTrainConfig, None, ["max_target_err_px=null"]).max_target_err_px is None


@pytest.mark.parametrize("kw", [dict(residual=1), dict(residual=3, history=True), dict(residual=True, history=True)])
def test_residual_needs_history_and_an_order(kw):
    with pytest.raises(ConfigError, match="residual"):
        PredictorTrainConfig(**kw)
    assert PredictorTrainConfig(history=True, residual=2).residual == 2
