"""Field-of-view circle detection benchmark: accuracy, detection / false-positive rate and time per frame
on synthetic 1280x720 frames with known circles, on one CPU core (OpenCV with one thread, no torch).

    python benchmarks/fov.py [--n 50] [--seed 0] [--size 720x1280]

Cases (``endomotion.data.synth.fov``): full circle; circle clipped by the top and bottom frame edges;
clipped with status boxes and burnt-in white text in the border and a black status box over the image;
dark (tissue x 0.3) clipped; dark full circle with overlays and text; circle larger than the frame
(only the corners are black); no circle (texture fills the frame, with and without overlays/text).
Frames are rendered before timing; each frame is timed once (``time.perf_counter``), as in a decode loop.
"""

from __future__ import annotations

import os

for _v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_v, "1")

import argparse  # noqa: E402
import math  # noqa: E402
import platform  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import cv2  # noqa: E402
import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import md_table  # noqa: E402

from endomotion.data.synth.fov import random_circle, render_fov_frame  # noqa: E402
from endomotion.fov.detect import FovConfig, detect_circle  # noqa: E402
from endomotion.utils.machine import cpu_name  # noqa: E402

# name -> (circle kind or None for no circle, render options)
CASES: dict[str, tuple[str | None, dict]] = {
    "full": ("full", {}),
    "clipped": ("clipped", {}),
    "overlay": ("clipped", {"overlay": True, "text": True}),
    "dark": ("clipped", {"dark": True}),
    "dark+overlay": ("full", {"dark": True, "overlay": True, "text": True}),
    "corners": ("all", {}),
    "none": (None, {}),
    "none+overlay": (None, {"overlay": True, "text": True}),
}


def header() -> str:
    cpu = cpu_name()
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    return (f"machine: {cpu} ({platform.processor() or platform.machine()}), {os.cpu_count()} logical CPUs, "
            f"timed on 1 core, load average {load:.2f}; python {sys.version.split()[0]}, numpy {np.__version__}, "
            f"opencv {cv2.__version__}")


def pin_one_core() -> str:
    cv2.setNumThreads(1)
    if hasattr(os, "sched_setaffinity"):
        cpu = min(os.sched_getaffinity(0))
        os.sched_setaffinity(0, {cpu})
        return f"pinned to CPU {cpu}"
    return "not pinned (no sched_setaffinity)"


def run_case(kind: str | None, opts: dict, n: int, seed: int, size: tuple[int, int], cfg: FovConfig) -> list:
    rng = np.random.default_rng(seed)
    frames, truths = [], []
    for _ in range(n):
        if kind is None:
            frames.append(render_fov_frame(rng, size, full=True, **opts))
            truths.append(None)
        else:
            c = random_circle(rng, size, kind)
            frames.append(render_fov_frame(rng, size, c, **opts))
            truths.append(c)
    detect_circle(frames[0], config=cfg)  # warm-up (imports, allocations)
    times, ce, re, hits = [], [], [], 0
    for f, truth in zip(frames, truths):
        t = time.perf_counter()
        found = detect_circle(f, config=cfg)
        times.append(1000.0 * (time.perf_counter() - t))
        if found is None:
            continue
        hits += 1
        if truth is not None:
            ce.append(math.hypot(found.center_x - truth.center_x, found.center_y - truth.center_y))
            re.append(abs(found.radius - truth.radius))
    ms = np.array(times)
    if kind is None:
        rate = f"FP {hits / n:.0%}"
        acc = ["-", "-", "-"]
    else:
        rate = f"{hits / n:.0%}"
        acc = [float(np.mean(ce)), float(np.mean(re)), float(max(max(ce), max(re)))] if hits else ["-"] * 3
    return [n, *acc, rate, float(ms.mean()), float(np.percentile(ms, 95))]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=50, help="frames per case")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--size", default="720x1280", help="frame HxW")
    args = ap.parse_args()
    size = tuple(int(v) for v in args.size.lower().split("x"))
    pinned = pin_one_core()
    cfg = FovConfig()
    print(header() + f"; {pinned}")
    print(f"frames {size[0]}x{size[1]}, {args.n} per case, seed {args.seed}, working size {cfg.working_size}\n")
    rows = []
    for k, (name, (kind, opts)) in enumerate(CASES.items()):
        rows.append([name, *run_case(kind, opts, args.n, args.seed + 1000 * k, size, cfg)])
    print(md_table(["case", "n", "mean centre err px", "mean radius err px", "max err px",
                    "detection rate", "ms/frame mean", "ms/frame p95"], rows))


if __name__ == "__main__":
    main()
