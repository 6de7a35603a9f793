"""One line describing the machine and the library versions, for benchmark tables and reports."""

from __future__ import annotations

import os
import platform
import sys


def cpu_name() -> str:
    try:
        with open("/proc/cpuinfo") as f:
            return next(line.split(":", 1)[1].strip() for line in f if line.startswith("model name"))
    except (OSError, StopIteration):
        return platform.processor() or platform.machine()


def machine_line() -> str:
    """``CPU, cores, GPU; python, numpy, opencv, torch (threads), endomotion`` versions."""
    import cv2
    import numpy as np
    import torch

    from .. import __version__

    gpu = torch.cuda.get_device_name(0) if torch.cuda.is_available() else "no GPU"
    return (f"{cpu_name()}, {os.cpu_count()} cores, {gpu}; python {sys.version.split()[0]}, numpy {np.__version__}, "
            f"opencv {cv2.__version__}, torch {torch.__version__} ({torch.get_num_threads()} threads), "
            f"endomotion {__version__}")
