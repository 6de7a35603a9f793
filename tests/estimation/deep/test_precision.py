"""The autocast policy of the estimators' ``amp`` option."""

from __future__ import annotations

import pytest
import torch

from endomotion.estimation.deep import precision


def test_autocast_choice(monkeypatch):
    cpu, cuda = torch.device("cpu"), torch.device("cuda")
    pick = precision.autocast_dtype
    assert pick(None, cpu) is None and pick("none", cpu) is None
    assert pick("bf16", cpu) is torch.bfloat16 and pick("fp16", cpu) is None     # fp16 autocast: CUDA only
    monkeypatch.setattr(precision, "cpu_has_native_bf16", lambda: False)
    assert pick("auto", cpu) is None                             # emulated bf16 would be slower than float32
    monkeypatch.setattr(precision, "cpu_has_native_bf16", lambda: True)
    assert pick("auto", cpu) is torch.bfloat16
    assert pick("fp16", cuda) is torch.float16
    with pytest.raises(ValueError, match="amp"):
        pick("int4", cpu)
    assert isinstance(precision.cpu_has_native_bf16(), bool)


def test_native_bf16_reads_the_cpu_flags(monkeypatch):
    """The flags come from the one /proc/cpuinfo reader (utils.machine.cpu_flags)."""
    precision.cpu_has_native_bf16.cache_clear()
    try:
        monkeypatch.setattr(precision, "cpu_flags", lambda: frozenset({"avx2", "amx_bf16"}))
        assert precision.cpu_has_native_bf16() is True
        precision.cpu_has_native_bf16.cache_clear()
        monkeypatch.setattr(precision, "cpu_flags", lambda: frozenset({"avx2", "avx512f"}))
        assert precision.cpu_has_native_bf16() is False
    finally:
        precision.cpu_has_native_bf16.cache_clear()
