"""The estimators' autocast policy: which dtype the ``amp`` option means on a device."""

from __future__ import annotations

import functools

import torch

from ...utils.machine import cpu_flags

__all__ = ["AMP_CHOICES", "cpu_has_native_bf16", "autocast_dtype"]

AMP_CHOICES = ("auto", "bf16", "fp16", "none")
"""Values of the estimators' ``amp`` option (``None`` = ``"none"``: float32)."""


@functools.cache
def cpu_has_native_bf16() -> bool:
    """Whether this CPU computes bfloat16 natively (AVX512-BF16 or AMX-BF16; Linux ``/proc/cpuinfo`` flags,
    :func:`~endomotion.utils.machine.cpu_flags`).

    Without it, bf16 autocast on a CPU is emulated and slower than float32.
    """
    return bool(cpu_flags() & {"avx512_bf16", "amx_bf16"})


def autocast_dtype(amp: str | None, device: torch.device) -> torch.dtype | None:
    """The autocast dtype of ``amp`` on ``device`` (``None``: float32).

    ``auto``: bf16 on a CUDA device with bf16 and on a CPU with native bf16 (:func:`cpu_has_native_bf16`),
    else float32. ``fp16`` applies on CUDA only (float32 elsewhere).

    Raises:
        ValueError: an ``amp`` outside :data:`AMP_CHOICES` (and their aliases).
    """
    if amp in (None, "", "none", "32", "fp32"):
        return None
    if amp == "auto":
        if device.type == "cuda":
            return torch.bfloat16 if torch.cuda.is_bf16_supported() else torch.float16
        return torch.bfloat16 if device.type == "cpu" and cpu_has_native_bf16() else None
    if amp in ("bf16", "bfloat16"):
        return torch.bfloat16 if device.type in ("cuda", "cpu") else None
    if amp in ("fp16", "16", "float16", "half"):
        return torch.float16 if device.type == "cuda" else None
    raise ValueError(f"amp must be one of {', '.join(AMP_CHOICES)} or None, got {amp!r}")

