"""The machine line of benchmark tables and the CPU fields read from /proc/cpuinfo (one reader, cached)."""

import os
import platform
import sys

from endomotion import __version__
from endomotion.utils import machine


def test_cpu_name_and_flags_from_cpuinfo(monkeypatch):
    monkeypatch.setattr(machine, "_cpuinfo", lambda: {"model name": "Test CPU 9000", "flags": "fpu avx2  amx_bf16"})
    assert machine.cpu_name() == "Test CPU 9000"
    assert machine.cpu_flags() == frozenset({"fpu", "avx2", "amx_bf16"})
    monkeypatch.setattr(machine, "_cpuinfo", lambda: {})  # no /proc/cpuinfo
    assert machine.cpu_name() == (platform.processor() or platform.machine())
    assert machine.cpu_flags() == frozenset()


def test_cpuinfo_is_read_once():
    a = machine._cpuinfo()
    assert machine._cpuinfo() is a
    if "model name" in a:  # Linux
        assert machine.cpu_name() == a["model name"] and isinstance(machine.cpu_flags(), frozenset)


def test_machine_line(monkeypatch):
    monkeypatch.setattr(machine, "cpu_name", lambda: "Test CPU 9000")
    line = machine.machine_line()
    assert line.startswith(f"Test CPU 9000, {os.cpu_count()} cores, ")
    assert f"python {sys.version.split()[0]}, numpy " in line and "threads)" in line
    assert line.endswith(f"endomotion {__version__}") and "\n" not in line
