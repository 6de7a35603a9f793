"""The one checkpoint format of the library, shared by the estimator and the motion predictor.

A checkpoint is a ``torch.save`` of plain containers and tensors only (no pickled classes), written
atomically and always read with ``torch.load(weights_only=True)``::

    {"format": "endomotion-estimator" | "endomotion-predictor",   # the kind (CHECKPOINT_KINDS)
     "version": 1,                                                 # CHECKPOINT_VERSION
     "state_dict": {name: tensor},                                 # the network's, fp16 floats if half
     "meta": {"convention": "endomotion-duv-xy-v1", "dtype", "library_version", "created", ...}}

:func:`read_checkpoint` also reads the Lightning checkpoints our training writes (``last.ckpt``,
``best.ckpt``): weights under ``state_dict`` prefixed ``model.``, metadata from
``hyper_parameters["config"]``. Every failure is one :class:`~endomotion.errors.CheckpointError` line that
names the file and the field, e.g. ``x.pt: field 'version' is 2, this library reads 1``.
:func:`check_state_dict` is the one check that a state dict fits a network (keys, then shapes).
"""

from __future__ import annotations

import os
import re
import time
import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch
from torch import Tensor, nn

from .. import __version__
from ..errors import CheckpointError, first_line
from ..io.atomic import atomic_path
from ..io.motion_table import CONVENTION

__all__ = [
    "CHECKPOINT_KINDS",
    "CHECKPOINT_VERSION",
    "CONVENTION",
    "CheckpointKind",
    "check_state_dict",
    "checkpoint_kind",
    "is_torchscript_file",
    "load_state_dict_checked",
    "plain",
    "read_checkpoint",
    "save_checkpoint",
]

CHECKPOINT_VERSION = 1
"""The checkpoint version this library writes and reads."""


@dataclass(frozen=True)
class CheckpointKind:
    """What one kind of checkpoint carries besides its weights (as torchvision's weight enums carry theirs).

    Attributes:
        format: the ``format`` tag of our files.
        label: how messages name it (``estimator``, ``motion predictor``).
        option: the command-line option that takes such a file (named in wrong-kind errors).
        config_keys: entries of a Lightning checkpoint's ``hyper_parameters["config"]`` copied to ``meta``.
        marker: a config entry only this kind's training configuration has: tells Lightning checkpoints apart.
    """

    format: str
    label: str
    option: str
    config_keys: tuple[str, ...]
    marker: str

    @property
    def a_label(self) -> str:
        """The label with its article (``an estimator``, ``a motion predictor``)."""
        return ("an " if self.label[0] in "aeiou" else "a ") + self.label


CHECKPOINT_KINDS: dict[str, CheckpointKind] = {
    "estimator": CheckpointKind("endomotion-estimator", "estimator", "--weights",
                                ("backbone", "input_size", "rho"), "rho"),
    "predictor": CheckpointKind("endomotion-predictor", "motion predictor", "--checkpoint",
                                ("backbone", "recall", "preview", "dn", "history", "input_size"), "recall"),
}
"""The kinds :func:`save_checkpoint` writes and :func:`read_checkpoint` reads, by name."""


def _kind(kind: str) -> CheckpointKind:
    if kind not in CHECKPOINT_KINDS:
        raise ValueError(f"unknown checkpoint kind {kind!r} (choose from {', '.join(CHECKPOINT_KINDS)})")
    return CHECKPOINT_KINDS[kind]


# ------------------------------------------------------------------------------------------------ writing
def plain(v: Any) -> Any:
    """``v`` as plain types accepted by ``torch.load(weights_only=True)``: dicts with string keys, lists
    (tuples become lists), numbers, strings, ``None``; paths and unknown objects become strings, one-element
    tensors and numpy scalars numbers."""
    if isinstance(v, dict):
        return {str(k): plain(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [plain(x) for x in v]
    if isinstance(v, Path):
        return str(v)
    if isinstance(v, Tensor):
        return v.item() if v.numel() == 1 else v.tolist()
    if callable(getattr(v, "tolist", None)):  # numpy scalars (np.float64 is a float) and arrays
        return plain(v.tolist())
    if v is None or isinstance(v, (bool, int, float, str)):
        return v
    return str(v)


def save_checkpoint(path: str | os.PathLike, kind: str, state_dict: dict[str, Tensor], meta: dict | None = None, *,
                    half: bool = False) -> Path:
    """Write a checkpoint of ``kind`` (``estimator`` | ``predictor``) atomically.

    Args:
        path: output file (``.pt``); readers see the old file or the complete new one, never half of it.
        kind: a key of :data:`CHECKPOINT_KINDS`.
        state_dict: the network's ``state_dict()`` (copied to the CPU).
        meta: metadata, stored as :func:`plain` types; ``convention`` and ``dtype`` are set, ``library_version``
            and ``created`` default to this library's version and now.
        half: store floating-point tensors in float16 (half the size); readers cast them back.

    Returns:
        ``path``.
    """
    spec = _kind(kind)
    m = dict(meta or {})
    m["convention"] = CONVENTION
    m["dtype"] = "float16" if half else "float32"
    m.setdefault("library_version", __version__)
    m.setdefault("created", time.strftime("%Y-%m-%dT%H:%M:%S%z"))
    sd = {}
    for k, v in state_dict.items():
        v = v.detach().to("cpu")
        if half and v.is_floating_point():
            v = v.to(torch.float16)
        sd[k] = v.contiguous().clone()
    obj = {"format": spec.format, "version": CHECKPOINT_VERSION, "state_dict": sd, "meta": plain(m)}
    path = Path(path)
    with atomic_path(path) as tmp, open(tmp, "wb") as f:  # a file object: a full disk is an OSError (ENOSPC)
        torch.save(obj, f)
    return path


# ------------------------------------------------------------------------------------------------ reading
def is_torchscript_file(path: str | os.PathLike) -> bool:
    """Whether ``path`` is a TorchScript archive (e.g. the authors' estimator) rather than a checkpoint."""
    try:
        with zipfile.ZipFile(path) as z:
            return any(n.endswith("constants.pkl") or "/code/" in n for n in z.namelist())
    except (zipfile.BadZipFile, OSError):
        return False


def _load_plain(p: Path) -> Any:
    """``torch.load(p, weights_only=True)``; one-line errors for foreign files and pickled objects."""
    try:
        return torch.load(p, map_location="cpu", weights_only=True)
    except Exception as e:  # noqa: BLE001 - torch raises many kinds for foreign files
        pickled = re.search(r"Unsupported global: GLOBAL (\S+)", str(e))
        if pickled:
            raise CheckpointError(f"{p}: not a PyTorch checkpoint of plain data: it holds a pickled "
                                  f"{pickled.group(1)} object, which weights_only loading refuses") from None
        raise CheckpointError(f"{p}: not a readable checkpoint (not a PyTorch file; torch.load: "
                              f"{type(e).__name__}: {first_line(e, 60)})") from None


def _type(v: Any) -> str:
    return "missing" if v is None else f"a {type(v).__name__}"


def _read_ours(obj: dict, p: Path, spec: CheckpointKind) -> tuple[dict[str, Tensor], dict]:
    fmt = obj["format"]
    if fmt != spec.format:
        other = next((k for k in CHECKPOINT_KINDS.values() if k.format == fmt), None)
        if other is not None:
            raise CheckpointError(f"{p}: is {other.a_label} checkpoint, not {spec.a_label} checkpoint "
                                  f"(give it to {other.option})")
        raise CheckpointError(f"{p}: field 'format' is {fmt!r}, this library reads {spec.format!r}")
    if obj.get("version") != CHECKPOINT_VERSION:
        raise CheckpointError(f"{p}: field 'version' is {obj.get('version')!r}, "
                              f"this library reads {CHECKPOINT_VERSION}")
    sd, meta = obj.get("state_dict"), obj.get("meta") or {}
    if not isinstance(sd, dict):
        raise CheckpointError(f"{p}: field 'state_dict' is {_type(sd)}, expected a dict of tensors")
    if not isinstance(meta, dict):
        raise CheckpointError(f"{p}: field 'meta' is {_type(meta)}, expected a dict")
    if meta.get("convention", CONVENTION) != CONVENTION:
        raise CheckpointError(f"{p}: field 'meta.convention' is {meta['convention']!r}, "
                              f"this library reads {CONVENTION!r}")
    return sd, dict(meta)


def _read_lightning(obj: dict, p: Path, spec: CheckpointKind) -> tuple[dict[str, Tensor], dict]:
    sd = {k[len("model."):]: v for k, v in obj["state_dict"].items() if str(k).startswith("model.")}
    hp = obj.get("hyper_parameters") if isinstance(obj.get("hyper_parameters"), dict) else {}
    cfg = hp.get("config", hp) if isinstance(hp.get("config", hp), dict) else {}
    for other in CHECKPOINT_KINDS.values():
        if other is not spec and other.marker in cfg and spec.marker not in cfg:
            raise CheckpointError(f"{p}: is a Lightning checkpoint of {other.a_label}, not of {spec.a_label} "
                                  f"(give it to {other.option})")
    meta = {k: cfg[k] for k in spec.config_keys if k in cfg}
    if "config" in hp:  # the other hyper-parameters, e.g. the predictor's sigma
        meta.update({k: v for k, v in hp.items() if k != "config" and k not in meta})
    meta.update(convention=CONVENTION, source="lightning", epoch=obj.get("epoch"), global_step=obj.get("global_step"))
    return sd, meta


def read_checkpoint(path: str | os.PathLike, kind: str) -> tuple[dict[str, Tensor], dict]:
    """``(state_dict, meta)`` of a checkpoint of ``kind`` (``estimator`` | ``predictor``): our format, or a
    Lightning checkpoint of our training (keys prefixed ``model.``, which are stripped; ``meta`` from its
    hyper-parameters, with ``source="lightning"``, ``epoch`` and ``global_step``).

    Reads with ``torch.load(weights_only=True)``, always.

    Raises:
        CheckpointError: one line naming the file and the problem: missing file, a TorchScript archive, not a
            PyTorch file, a pickled object inside, a checkpoint of the other kind, an unknown ``format``, a
            ``version`` or ``meta.convention`` this library does not read, ``state_dict``/``meta`` missing.
    """
    spec = _kind(kind)
    p = Path(path)
    if not p.is_file():
        raise CheckpointError(f"{p}: no such {spec.label} checkpoint")
    if is_torchscript_file(p):
        raise CheckpointError(f"{p}: is a TorchScript file, not an endomotion {spec.label} checkpoint (the authors' "
                              "estimator: give it to --weights, or load it with load_authors_torchscript)")
    obj = _load_plain(p)
    if not isinstance(obj, dict):
        raise CheckpointError(f"{p}: not an endomotion {spec.label} checkpoint ({_type(obj)}, not a dict)")
    if "format" in obj:
        return _read_ours(obj, p, spec)
    if isinstance(obj.get("state_dict"), dict) and any(str(k).startswith("model.") for k in obj["state_dict"]):
        return _read_lightning(obj, p, spec)
    raise CheckpointError(f"{p}: not an endomotion {spec.label} checkpoint (no format key, "
                          "and no Lightning weights prefixed 'model.')")


def checkpoint_kind(path: str | os.PathLike) -> str:
    """The kind (a key of :data:`CHECKPOINT_KINDS`: ``estimator`` | ``predictor``) of one of our checkpoints or a
    Lightning checkpoint of our training (told apart by its configuration's marker), read with
    ``torch.load(weights_only=True)``.

    Raises:
        CheckpointError: missing file, a TorchScript archive, not a PyTorch file, a pickled object inside, an
            unknown ``format``, neither of our formats nor a Lightning checkpoint of our training.
    """
    p = Path(path)
    if not p.is_file():
        raise CheckpointError(f"{p}: no such checkpoint")
    if is_torchscript_file(p):
        raise CheckpointError(f"{p}: is a TorchScript file, not an endomotion checkpoint")
    obj = _load_plain(p)
    if not isinstance(obj, dict):
        raise CheckpointError(f"{p}: not an endomotion checkpoint ({_type(obj)}, not a dict)")
    if "format" in obj:
        for name, spec in CHECKPOINT_KINDS.items():
            if obj["format"] == spec.format:
                return name
        known = ", ".join(repr(k.format) for k in CHECKPOINT_KINDS.values())
        raise CheckpointError(f"{p}: field 'format' is {obj['format']!r}, this library reads {known}")
    if isinstance(obj.get("state_dict"), dict) and any(str(k).startswith("model.") for k in obj["state_dict"]):
        hp = obj.get("hyper_parameters") if isinstance(obj.get("hyper_parameters"), dict) else {}
        cfg = hp.get("config", hp) if isinstance(hp.get("config", hp), dict) else {}
        found = [name for name, spec in CHECKPOINT_KINDS.items() if spec.marker in cfg]
        if len(found) == 1:
            return found[0]
        raise CheckpointError(f"{p}: a Lightning checkpoint whose configuration names no single kind "
                              f"({', '.join(CHECKPOINT_KINDS)})")
    raise CheckpointError(f"{p}: not an endomotion checkpoint (no format key, and no Lightning weights prefixed "
                          "'model.')")


# ------------------------------------------------------------------------------------------------ fitting
def check_state_dict(model: nn.Module, state_dict: dict[str, Any], path: str | os.PathLike,
                     what: str | None = None) -> None:
    """Check that ``state_dict`` fits ``model``: the same keys, then tensors of the same shapes.

    Args:
        model: the network to load into.
        state_dict: the weights read from ``path``.
        path: the file, named in the message.
        what: how the message names the network (default its class name), e.g. ``HomographyNet(resnet18)``.

    Raises:
        CheckpointError: one line naming the file and the first problem (and how many keys differ).
    """
    what = what or type(model).__name__
    own = model.state_dict()
    missing, unexpected = sorted(set(own) - set(state_dict)), sorted(set(state_dict) - set(own))
    if missing or unexpected:
        first = f"missing {missing[0]}" if missing else f"unexpected {unexpected[0]}"
        raise CheckpointError(f"{path}: state dict does not fit {what} "
                              f"({len(missing)} missing, {len(unexpected)} unexpected keys; {first})")
    for k, v in own.items():
        got = state_dict[k]
        if not isinstance(got, Tensor) or tuple(got.shape) != tuple(v.shape):
            shape = tuple(got.shape) if isinstance(got, Tensor) else type(got).__name__
            raise CheckpointError(f"{path}: weights do not fit {what}: wrong shape for {k}: {shape}, "
                                  f"it needs {tuple(v.shape)}")


def load_state_dict_checked(model: nn.Module, state_dict: dict[str, Tensor], path: str | os.PathLike,
                            what: str | None = None) -> nn.Module:
    """Load ``state_dict`` into ``model`` after :func:`check_state_dict`, cast to the model's dtypes (a
    half-precision file loads into a float32 network); returns ``model``."""
    check_state_dict(model, state_dict, path, what)
    own = model.state_dict()
    model.load_state_dict({k: v.to(own[k].dtype) for k, v in state_dict.items()})
    return model
