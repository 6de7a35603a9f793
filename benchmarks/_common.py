"""Shared helpers of the benchmark scripts: machine/version header, Markdown tables."""

from __future__ import annotations

import os
import platform
import sys


def machine_header() -> str:
    import cv2
    import numpy as np
    import torch

    try:
        cpu = next(line.split(":", 1)[1].strip() for line in open("/proc/cpuinfo") if line.startswith("model name"))
    except (OSError, StopIteration):
        cpu = platform.processor() or platform.machine()
    gpu = torch.cuda.get_device_name(0) if torch.cuda.is_available() else "none"
    return (f"machine: {cpu}, {os.cpu_count()} cores, GPU: {gpu}; python {sys.version.split()[0]}, "
            f"numpy {np.__version__}, opencv {cv2.__version__}, torch {torch.__version__}")


def md_table(header: list[str], rows: list[list]) -> str:
    def fmt(v):
        return f"{v:.3g}" if isinstance(v, float) else str(v)
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(fmt(v) for v in r) + " |" for r in rows]
    return "\n".join(lines)
