"""Typed configuration: dataclasses filled from YAML presets (shipped in ``endomotion/configs``) or files.

The dataclasses are the schema (names, types, defaults, checks in ``__post_init__``). :func:`load_config`
builds one as OmegaConf's structured configs do, in our own small equivalent of them (OmegaConf is not a
dependency, and its structured configs reject the ``int | str`` unions these dataclasses use):

    defaults of the dataclass  <-  preset chain (``_base_``)  <-  overrides (``--set a.b=value``)

merged with :func:`deep_merge` (nested mappings key by key; lists and scalars replace), then checked against
the schema (an unknown dotted key names itself and the known options at its level) and built with
:func:`from_dict`. Shipped presets live in one folder per namespace, ``configs/predictor/`` (``endomotion
train``) and ``configs/estimator/`` (``endomotion train-estimator``); a preset may name its base with a
top-level ``_base_: NAME`` (a preset of the same namespace, or a YAML file relative to the preset's own
file; a list merges in order), as mmengine configs do, so that it lists only what differs.
"""

from __future__ import annotations

import copy
import dataclasses
import re
import types
import typing
from collections.abc import Mapping, Sequence
from importlib import resources
from pathlib import Path
from typing import Any, TypeVar

import yaml

from .errors import ConfigError

T = TypeVar("T")

__all__ = ["load_yaml", "preset_names", "load_preset", "deep_merge", "parse_overrides", "load_config", "from_dict",
           "to_dict", "PRESET_ALIASES", "NAMESPACES", "BASE_KEY"]

BASE_KEY = "_base_"
# names before the presets had namespaces (the shipped checkpoint's metadata and older docs use them)
PRESET_ALIASES = {"estimator_default": "estimator/default", "estimator_default_finetune": "estimator/finetune",
                  "estimator_default_shading": "estimator/shading", "estimator_paper": "estimator/paper"}
# the schema of each namespace's presets (by name: the config modules import this one)
NAMESPACES = {"endomotion.prediction.config.PredictorTrainConfig": "predictor",
              "endomotion.estimation.train.EstimatorTrainConfig": "estimator"}
_SHIPPED = "endomotion.configs"
_DOTTED = re.compile(r"[A-Za-z_][A-Za-z0-9_]*(\.[A-Za-z_][A-Za-z0-9_]*)*")


def _parse_yaml(text: str, label: str) -> dict:
    try:
        d = yaml.safe_load(text) or {}
    except yaml.YAMLError as e:
        raise ConfigError(f"{label}: invalid YAML ({str(e).splitlines()[0]})") from None
    if not isinstance(d, dict):
        raise ConfigError(f"{label}: expected a mapping at the top level")
    return d


def load_yaml(path: str | Path) -> dict:
    p = Path(path)
    if not p.is_file():
        raise ConfigError(f"{p}: no such configuration file")
    return _parse_yaml(p.read_text(), str(p))


def _namespaces() -> list[str]:
    return sorted(f.name for f in resources.files(_SHIPPED).iterdir() if f.is_dir() and not f.name.startswith("_"))


def preset_names(namespace: str | None = None) -> list[str]:
    """Shipped presets: the names in ``namespace``, or ``namespace/name`` of all of them."""
    if namespace is None:
        return [f"{ns}/{n}" for ns in _namespaces() for n in preset_names(ns)]
    folder = resources.files(_SHIPPED) / namespace
    return sorted(f.name[:-5] for f in folder.iterdir() if f.name.endswith(".yaml")) if folder.is_dir() else []


def _locate(ref: str, namespace: str | None, here: Path | None) -> tuple[str, str, dict, str | None, Path | None]:
    """A preset reference -> (identity, label, its own mapping, its namespace, folder for relative ``_base_``)."""
    ref = PRESET_ALIASES.get(ref, ref)
    ns, _, name = ref.rpartition("/")
    is_file = ref.endswith((".yaml", ".yml")) or (ns != "" and ns not in _namespaces())
    if is_file:
        p = Path(ref) if here is None or Path(ref).is_absolute() else here / ref
        return str(p.resolve()), str(p), load_yaml(p), namespace, p.parent
    if ns and namespace and ns != namespace:
        raise ConfigError(f"{ref}: not a {namespace} preset (choose from {', '.join(preset_names(namespace))})")
    found = [n for n in ([ns] if ns else [namespace] if namespace else _namespaces()) if name in preset_names(n)]
    if len(found) != 1:
        known = preset_names(namespace) if namespace else preset_names()
        raise ConfigError(f"unknown preset {ref!r} (choose from {', '.join(known)} or give a YAML file)")
    ns = found[0]
    label = f"{ns}/{name}"
    text = (resources.files(_SHIPPED) / ns / f"{name}.yaml").read_text()
    return label, label, _parse_yaml(text, label), ns, None


def _resolve(ref: str, namespace: str | None, here: Path | None, chain: tuple[tuple[str, str], ...]) -> dict:
    key, label, own, ns, folder = _locate(ref, namespace, here)
    if any(key == k for k, _ in chain):
        raise ConfigError(f"preset cycle: {' -> '.join([*(l for _, l in chain), label])}")
    own = dict(own)
    base = own.pop(BASE_KEY, None)
    bases = [] if base is None else [base] if isinstance(base, str) else base
    if not isinstance(bases, list) or not all(isinstance(b, str) for b in bases):
        raise ConfigError(f"{label}: {BASE_KEY} must name a preset or a YAML file (or list them), got {base!r}")
    merged: dict = {}
    for b in bases:
        merged = deep_merge(merged, _resolve(b, ns, folder, (*chain, (key, label))))
    return deep_merge(merged, own)


def load_preset(name_or_path: str, *, namespace: str | None = None) -> dict:
    """A preset with its ``_base_`` chain merged in (not yet the dataclass defaults).

    ``name_or_path``: a shipped preset's name in ``namespace`` (``demo``, ``cholec80``; ``finetune``), a
    ``namespace/name`` (``estimator/finetune``), an old name of :data:`PRESET_ALIASES`, or a YAML file path.
    Without ``namespace`` a bare name must be unique across the namespaces.
    """
    return _resolve(name_or_path, namespace, None, ())


def deep_merge(base: Mapping, override: Mapping) -> dict:
    """``base`` updated by ``override``: mappings in both merge key by key, anything else (lists too) is replaced.

    Neither input is modified.
    """
    out = dict(base)
    for k, v in override.items():
        out[k] = deep_merge(out[k], v) if isinstance(v, Mapping) and isinstance(out.get(k), Mapping) else v
    return out


def _split(item: str) -> tuple[str, Any]:
    key, eq, value = item.partition("=")
    key = key.strip()
    if not eq:
        raise ConfigError(f"{item!r}: expected name=value, e.g. epochs=5 or geometric.hflip=0")
    try:
        return key, yaml.safe_load(value)
    except yaml.YAMLError:
        raise ConfigError(f"{key}: cannot parse value {value!r}") from None


def parse_overrides(items: Sequence[str] | Mapping) -> dict:
    """``["a.b=1", "milestones=[5, 9]"]`` (values parsed as YAML) or ``{"a.b": 1}`` -> nested ``{"a": {"b": 1}}``.

    Later items win; a mapping given for the same key merges (:func:`deep_merge`).
    """
    pairs = items.items() if isinstance(items, Mapping) else map(_split, items)
    out: dict = {}
    for key, value in pairs:
        if not isinstance(key, str) or not _DOTTED.fullmatch(key):
            raise ConfigError(f"{key!r}: not an option name such as epochs or geometric.hflip")
        *parents, leaf = key.split(".")
        value, node = copy.deepcopy(value), out
        for i, part in enumerate(parents):
            node = node.setdefault(part, {})
            if not isinstance(node, dict):
                raise ConfigError(f"{key}: {'.'.join(parents[:i + 1])} is set to {node!r}, not a group of options")
        node[leaf] = deep_merge(node[leaf], value) if isinstance(value, Mapping) and isinstance(node.get(leaf), dict) \
            else value
    return out


def _nested_dataclass(tp: Any) -> type | None:
    if dataclasses.is_dataclass(tp):
        return tp
    if typing.get_origin(tp) in (typing.Union, types.UnionType):
        return next((a for a in typing.get_args(tp) if dataclasses.is_dataclass(a)), None)
    return None


def _check_keys(cls: type, d: Mapping, prefix: str = "") -> None:
    """Every (dotted) key of ``d`` is an option of ``cls``; nested mappings only where the option is a group."""
    hints = typing.get_type_hints(cls)
    names = [f.name for f in dataclasses.fields(cls)]
    for k, v in d.items():
        key = f"{prefix}{k}"
        if k not in names:
            raise ConfigError(f"{key}: unknown option (known: {', '.join(names)})")
        if isinstance(v, Mapping):
            sub = _nested_dataclass(hints[k])
            if sub is not None:
                _check_keys(sub, v, f"{key}.")
            elif not (hints[k] is dict or typing.get_origin(hints[k]) is dict):
                inner = f"{key}.{next(iter(v))}" if v else key
                raise ConfigError(f"{inner}: {key} is a single value, not a group of options")


def load_config(cls: type[T], preset: str | None = None, overrides: Sequence[str] | Mapping | None = None, *,
                namespace: str | None = None, where: str | None = None) -> T:
    """The dataclass ``cls`` from its defaults <- ``preset`` (with its ``_base_`` chain) <- ``overrides``.

    ``overrides``: ``name=value`` strings (``--set``; dotted names reach into groups such as ``geometric``)
    or a mapping (dotted keys allowed). ``namespace``: where preset names are looked up (default: the one of
    ``cls`` in :data:`NAMESPACES`). ``where``: the name a wrong value's message starts with (default: the class
    name, as in :func:`from_dict`). Raises :class:`ConfigError` naming the offending (dotted) key.
    """
    namespace = namespace or NAMESPACES.get(f"{cls.__module__}.{cls.__qualname__}")
    user = load_preset(preset, namespace=namespace) if preset else {}
    user = deep_merge(user, parse_overrides(overrides or []))
    _check_keys(cls, user)
    return from_dict(cls, deep_merge(to_dict(cls()), user), where=where)


def _coerce(tp: Any, value: Any, where: str) -> Any:
    origin = typing.get_origin(tp)
    if dataclasses.is_dataclass(tp) and isinstance(value, dict):
        return from_dict(tp, value, where=where)
    if origin in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(tp) if a is not type(None)]
        if value is None:
            return None
        for a in args:  # an exact type match first: 1.0 stays a float in `int | float`
            if isinstance(a, type) and type(value) is a:
                return value
        for a in args:
            try:
                return _coerce(a, value, where)
            except ConfigError:
                continue
        raise ConfigError(f"{where}: {value!r} does not fit {tp}")
    if origin is tuple:
        if not isinstance(value, (list, tuple)):
            raise ConfigError(f"{where}: expected a list, got {value!r}")
        args = typing.get_args(tp)
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_coerce(args[0], v, where) for v in value)
        if len(args) != len(value):
            raise ConfigError(f"{where}: expected {len(args)} values, got {len(value)}")
        return tuple(_coerce(a, v, where) for a, v in zip(args, value))
    if origin is list:
        if not isinstance(value, (list, tuple)):
            raise ConfigError(f"{where}: expected a list, got {value!r}")
        (a,) = typing.get_args(tp) or (Any,)
        return [_coerce(a, v, where) for v in value]
    if origin is dict or tp is dict:
        if not isinstance(value, dict):
            raise ConfigError(f"{where}: expected a mapping, got {value!r}")
        return dict(value)
    if tp is float and isinstance(value, (int, float)) and not isinstance(value, bool):
        return float(value)
    if tp is float and isinstance(value, str):  # YAML 1.1 reads 3e-4 (no dot) as a string
        try:
            return float(value)
        except ValueError:
            pass
    if tp is int and isinstance(value, (int, float)) and not isinstance(value, bool) and float(value).is_integer():
        return int(value)
    if tp is bool and isinstance(value, bool):
        return value
    if tp is str and isinstance(value, str):
        return value
    if tp is Any:
        return value
    raise ConfigError(f"{where}: expected {getattr(tp, '__name__', tp)}, got {value!r}")


def from_dict(cls: type[T], d: dict, *, where: str | None = None) -> T:
    """Build dataclass ``cls`` from a mapping; unknown keys and wrong types raise :class:`ConfigError`."""
    where = where or cls.__name__
    if not isinstance(d, dict):
        raise ConfigError(f"{where}: expected a mapping, got {d!r}")
    hints = typing.get_type_hints(cls)
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = sorted(set(d) - names)
    if unknown:
        raise ConfigError(f"{where}: unknown option(s) {', '.join(unknown)} (known: {', '.join(sorted(names))})")
    kw = {k: _coerce(hints[k], v, f"{where}.{k}") for k, v in d.items()}
    try:
        return cls(**kw)
    except (TypeError, ValueError) as e:
        raise ConfigError(f"{where}: {e}") from None


def to_dict(obj) -> dict:
    """A dataclass as plain YAML/JSON types (tuples become lists)."""
    def conv(v):
        if dataclasses.is_dataclass(v):
            return {f.name: conv(getattr(v, f.name)) for f in dataclasses.fields(v)}
        if isinstance(v, (list, tuple)):
            return [conv(x) for x in v]
        if isinstance(v, dict):
            return {k: conv(x) for k, x in v.items()}
        if hasattr(v, "item") and getattr(v, "ndim", None) == 0:  # numpy scalars
            return v.item()
        return v
    return conv(obj)
