"""Presets, deep merge and dotted overrides (``endomotion.config``); the namespaced presets resolve exactly as
the flat presets they replaced."""

import json
from pathlib import Path

import pytest

from endomotion.config import (
    BASE_KEY,
    NAMESPACES,
    PRESET_ALIASES,
    deep_merge,
    from_dict,
    load_config,
    load_preset,
    parse_overrides,
    preset_names,
    to_dict,
)
from endomotion.errors import ConfigError
from endomotion.estimation.train import EstimatorTrainConfig
from endomotion.prediction.config import PredictorTrainConfig

# the presets as they were before namespaces and _base_ (src/endomotion/configs/*.yaml at 2d51289), verbatim
FLAT = json.loads((Path(__file__).parent / "fixtures" / "flat_presets.json").read_text())
NAMESPACE = {PredictorTrainConfig: "predictor", EstimatorTrainConfig: "estimator"}
# deliberate changes since the flat presets, each with its reason: the default estimator became `guided`
# (session 7, docs/estimator.md); the demo's predictor corrects the best simple baseline of its training motions and
# draws its sequences uniformly (the human world, docs/real-motion.md)
CHANGED = {"cholec80": {"estimator": "guided"},
           "demo": {"residual": "auto", "sampler": "uniform", "photometric": {"hue": 0.0, "fog_p": 0.0}, "input_size": [48, 64], "epochs": 12,
                    "milestones": [], "val_every": 4, "checkpoint_every": 4, "lr": 1.0e-4, "gamma": 0.5,
                    "history_fit_steps": 2000}}
# presets that did not exist then: fine-tuning on real textures; the images-only predictor started from the estimator
NEW_PRESETS = {"estimator/real", "predictor/images_estimator"}


def test_namespaces_name_their_schemas():
    assert NAMESPACES == {f"{c.__module__}.{c.__qualname__}": n for c, n in NAMESPACE.items()}
    assert load_config(EstimatorTrainConfig, "paper").batch_size == 64  # the namespace follows from the class


def schema(old_name: str) -> type:
    return EstimatorTrainConfig if old_name.startswith("estimator") else PredictorTrainConfig


def resolved(cls, preset=None, overrides=None) -> dict:
    return to_dict(load_config(cls, preset, overrides, namespace=NAMESPACE[cls]))


def same(a: dict, b: dict) -> bool:
    """Equal with the same types (JSON tells 1 from 1.0 and a list from null)."""
    return json.dumps(a, sort_keys=True) == json.dumps(b, sort_keys=True)


class TestBehaviourUnchanged:
    @pytest.mark.parametrize("old", sorted(FLAT))
    def test_every_old_preset_resolves_as_before(self, old):
        cls = schema(old)
        before = to_dict(from_dict(cls, {**FLAT[old], **CHANGED.get(old, {})}))
        new = PRESET_ALIASES.get(old, f"predictor/{old}")
        assert same(resolved(cls, new), before)
        assert same(resolved(cls, old), before)  # the old name (an alias, or unchanged for the predictor)

    def test_every_shipped_preset_is_covered(self):
        covered = {PRESET_ALIASES.get(n, f"predictor/{n}") for n in FLAT} | NEW_PRESETS
        assert set(preset_names()) == covered

    @pytest.mark.parametrize("name", preset_names())
    def test_presets_list_only_what_differs(self, name):
        """No key restates what the preset's base (or the dataclass defaults) already gives."""
        ns, _, short = name.partition("/")
        cls = next(c for c, n in NAMESPACE.items() if n == ns)
        from importlib import resources

        import yaml
        own = yaml.safe_load((resources.files("endomotion.configs") / ns / f"{short}.yaml").read_text())
        base = own.pop(BASE_KEY, None)
        below = resolved(cls, base) if base else to_dict(cls())
        full = to_dict(from_dict(cls, own))
        restated = [k for k in own if same({k: full[k]}, {k: below[k]})]
        assert restated == []


class TestDeepMerge:
    def test_mappings_merge_lists_and_scalars_replace(self):
        base = {"a": 1, "g": {"x": 1, "y": 2, "h": {"p": 1}}, "l": [1, 2]}
        out = deep_merge(base, {"g": {"y": 3, "h": {"q": 2}}, "l": [5], "b": None})
        assert out == {"a": 1, "g": {"x": 1, "y": 3, "h": {"p": 1, "q": 2}}, "l": [5], "b": None}
        assert base == {"a": 1, "g": {"x": 1, "y": 2, "h": {"p": 1}}, "l": [1, 2]}  # inputs untouched

    def test_a_value_replaces_a_mapping_and_back(self):
        assert deep_merge({"g": {"x": 1}}, {"g": None}) == {"g": None}
        assert deep_merge({"g": 1}, {"g": {"x": 1}}) == {"g": {"x": 1}}


class TestParseOverrides:
    def test_dotted_keys_nest_and_values_are_yaml(self):
        out = parse_overrides(["a.b=1", "geometric.hflip=0", "milestones=[5, 9]", "a.c=x", " lr = 1.0e-3"])
        assert out == {"a": {"b": 1, "c": "x"}, "geometric": {"hflip": 0}, "milestones": [5, 9], "lr": 1e-3}

    def test_a_mapping_value_merges_with_dotted_ones(self):
        assert parse_overrides(["g={x: 1}", "g.y=2"]) == {"g": {"x": 1, "y": 2}}
        assert parse_overrides(["g.y=2", "g={x: 1}"]) == {"g": {"x": 1, "y": 2}}
        assert parse_overrides({"g.y": 2, "out_dir": "runs/x"}) == {"g": {"y": 2}, "out_dir": "runs/x"}

    @pytest.mark.parametrize("item, named", [("epochs", "'epochs'"), ("a..b=1", "'a..b'"), ("=3", "''"),
                                             ("lr=[1", "lr")])
    def test_malformed_is_one_line_error_naming_it(self, item, named):
        with pytest.raises(ConfigError) as e:
            parse_overrides([item])
        assert str(e.value).startswith(named) and "\n" not in str(e.value)

    def test_dotted_path_into_a_value(self):
        with pytest.raises(ConfigError, match=r"^epochs\.x: epochs is set to 5, not a group"):
            parse_overrides(["epochs=5", "epochs.x=1"])


class TestLoadConfig:
    def test_dotted_set_changes_only_that_field(self):
        before = resolved(PredictorTrainConfig, "demo")
        after = resolved(PredictorTrainConfig, "demo", ["geometric.hflip=0"])
        assert after["geometric"]["hflip"] == 0.0 and isinstance(after["geometric"]["hflip"], float)
        after["geometric"]["hflip"] = before["geometric"]["hflip"]
        assert same(after, before)

    def test_a_group_given_whole_merges(self):
        cfg = load_config(PredictorTrainConfig, "cholec80", ["geometric={vflip: 0, scale: [1.0, 1.2]}"],
                          namespace="predictor")
        assert cfg.geometric.vflip == 0.0 and cfg.geometric.scale == (1.0, 1.2)
        assert cfg.geometric.hflip == 0.5 and cfg.geometric.rotate_p == 0.2  # kept, not reset
        assert cfg.num_workers == 8  # from the preset

    def test_overrides_win_and_no_preset_gives_the_defaults(self):
        assert load_config(EstimatorTrainConfig, "shading", {"seed": 7}, namespace="estimator").seed == 7
        assert same(resolved(EstimatorTrainConfig), to_dict(EstimatorTrainConfig()))

    @pytest.mark.parametrize("override, message", [
        ("geometric.hlip=0",
         "geometric.hlip: unknown option (known: hflip, vflip, rotate_p, rotate_deg, scale, padding)"),
        ("epoch=3", "epoch: unknown option (known: backbone, input_size,"),
        ("photometric.gama.x=1", "photometric.gama: unknown option (known: p, brightness,"),
        ("epochs.x=1", "epochs.x: epochs is a single value, not a group of options"),
    ])
    def test_unknown_dotted_key_names_it(self, override, message):
        with pytest.raises(ConfigError) as e:
            load_config(PredictorTrainConfig, None, [override], namespace="predictor")
        assert str(e.value).startswith(message)

    def test_wrong_type_still_caught(self):
        with pytest.raises(ConfigError, match="geometric.hflip"):
            load_config(PredictorTrainConfig, None, ["geometric.hflip=often"], namespace="predictor")


def write(path: Path, text: str) -> Path:
    path.write_text(text)
    return path


class TestPresets:
    def test_base_chain(self):
        assert load_preset("autolaparo", namespace="predictor") == load_preset("heichole", namespace="predictor")
        assert load_preset("heichole", namespace="predictor")["num_workers"] == 8  # from cholec80
        sh = load_preset("estimator/shading")
        assert BASE_KEY not in sh and sh["camera_prior"] == 0.5 and sh["rho"] == 48.0  # from finetune
        assert sh["lr_step"] == 3 and sh["db_split"] is None  # from default, under finetune

    def test_aliases_and_namespaced_names(self):
        for old, new in PRESET_ALIASES.items():
            assert load_preset(old, namespace="estimator") == load_preset(new) == \
                load_preset(new.split("/")[1], namespace="estimator")
        assert load_preset("demo") == load_preset("predictor/demo")  # a bare name unique across namespaces

    def test_wrong_namespace_and_unknown(self):
        with pytest.raises(ConfigError, match="not a predictor preset"):
            load_config(PredictorTrainConfig, "estimator_default", namespace="predictor")
        with pytest.raises(ConfigError, match=r"unknown preset 'cholec81' \(choose from autolaparo, cholec80"):
            load_preset("cholec81", namespace="predictor")
        with pytest.raises(ConfigError, match="unknown preset 'demo'"):
            load_preset("demo", namespace="estimator")

    def test_file_with_base(self, tmp_path):
        base = write(tmp_path / "mine.yaml", "_base_: demo\nepochs: 3\ngeometric: {hflip: 0.0}\n")
        (tmp_path / "sub").mkdir()
        child = write(tmp_path / "sub" / "child.yml", "_base_: ../mine.yaml\nlr: 0.01\n")
        cfg = load_config(PredictorTrainConfig, str(child), ["geometric.vflip=0"], namespace="predictor")
        demo = load_config(PredictorTrainConfig, "demo", namespace="predictor")
        assert (cfg.epochs, cfg.lr, cfg.backbone, cfg.history) == (3, 0.01, demo.backbone, True)
        assert (cfg.geometric.hflip, cfg.geometric.vflip, cfg.geometric.rotate_p) == (0.0, 0.0, 0.2)
        assert load_preset(str(base), namespace="predictor")["samples_per_epoch"] == 160

    def test_list_of_bases_merges_in_order(self, tmp_path):
        write(tmp_path / "a.yaml", "epochs: 1\nlr: 0.1\n")
        write(tmp_path / "b.yaml", "epochs: 2\n")
        c = write(tmp_path / "c.yaml", "_base_: [a.yaml, b.yaml]\nseed: 3\n")
        assert load_preset(str(c)) == {"epochs": 2, "lr": 0.1, "seed": 3}

    def test_cycle_is_an_error(self, tmp_path):
        write(tmp_path / "a.yaml", "_base_: b.yaml\nepochs: 1\n")
        write(tmp_path / "b.yaml", "_base_: a.yaml\n")
        with pytest.raises(ConfigError, match=r"preset cycle: .*a\.yaml -> .*b\.yaml -> .*a\.yaml"):
            load_preset(str(tmp_path / "a.yaml"))
        self_ref = write(tmp_path / "s.yaml", "_base_: s.yaml\n")
        with pytest.raises(ConfigError, match="preset cycle"):
            load_preset(str(self_ref))

    def test_bad_base_and_missing_file(self, tmp_path):
        with pytest.raises(ConfigError, match="_base_ must name a preset"):
            load_preset(str(write(tmp_path / "x.yaml", "_base_: 3\n")))
        with pytest.raises(ConfigError, match="no such configuration file"):
            load_preset(str(write(tmp_path / "y.yaml", "_base_: gone.yaml\n")))
