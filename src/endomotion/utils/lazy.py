"""Package attributes imported on first use (PEP 562), so that importing a light submodule loads no torch."""

from __future__ import annotations

from collections.abc import Callable
from importlib import import_module
from typing import Any

__all__ = ["lazy_exports"]


def lazy_exports(package: str, names: dict[str, str]) -> tuple[Callable[[str], Any], list[str]]:
    """``(__getattr__, __all__)`` for ``package`` whose attribute ``name`` lives in submodule ``names[name]``.

    Example:
        >>> getattr_, all_ = lazy_exports("endomotion.geometry", {"corner_norm": ".metrics"})
        >>> all_, getattr_("corner_norm").__name__
        (['corner_norm'], 'corner_norm')
    """

    def __getattr__(name: str) -> Any:
        if name in names:
            return getattr(import_module(names[name], package), name)
        raise AttributeError(f"module {package!r} has no attribute {name!r}")

    return __getattr__, sorted(names)
