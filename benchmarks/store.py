"""Frame store and `prepare` benchmark: size per frame, PSNR, random 15-frame read time (one core), and
prepare throughput as a ratio of pure decode throughput of the same video, in one run.

    python benchmarks/store.py [VIDEO ...]     (default: ../shared/data/endo.mp4)
"""

from __future__ import annotations

import os
import sys
import tempfile
import time
from pathlib import Path

import av
import cv2
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import machine_header, md_table

from endomotion.data.prepare import PrepareConfig, prepare
from endomotion.fov.crop import CropBox
from endomotion.io.store import FrameStore
from endomotion.io.video import iter_cropped_frames


def decode_fps(path: Path, repeats: int = 3) -> float:
    best = 0.0
    for _ in range(repeats):
        with av.open(str(path)) as c:
            s = c.streams.video[0]
            s.thread_type = "AUTO"
            t = time.perf_counter()
            n = sum(1 for _ in c.decode(s))
            best = max(best, n / (time.perf_counter() - t))
    return best


def main(paths: list[Path]) -> None:
    print(machine_header())
    rows = []
    for path in paths:
        dec = decode_fps(path)
        best_prep, db_dir = 0.0, None
        tmp = Path(tempfile.mkdtemp())
        for k in range(3):
            out = tmp / f"db{k}"
            t = time.perf_counter()
            rep = prepare([path], out, PrepareConfig())
            best_prep = max(best_prep, rep.frames / (time.perf_counter() - t))
            db_dir = out
        db = FrameStore(db_dir)
        e = db.videos()[0]
        size = db.frame_path(e.id).stat().st_size / e.frames
        box = CropBox.from_dict(e.crop_box)
        ref = np.stack(list(iter_cropped_frames(path, box)))  # the uncompressed crop, same pixel path
        stored = db.read(e.id, range(e.frames))
        mse = ((stored.astype(np.float64) - ref) ** 2).reshape(len(ref), -1).mean(1)
        psnr = 10 * np.log10(255.0**2 / mse)
        cv2.setNumThreads(1)
        cores = os.sched_getaffinity(0)
        os.sched_setaffinity(0, {min(cores)})  # one core
        rng = np.random.default_rng(0)
        times = []
        for _ in range(200):
            s = int(rng.integers(0, max(1, e.frames - 70)))
            t = time.perf_counter()
            db.read(e.id, range(s, s + 70, 5)[:15])
            times.append(time.perf_counter() - t)
        os.sched_setaffinity(0, cores)
        cv2.setNumThreads(-1)
        times = np.array(times) * 1e3
        rows.append([path.name, e.frames, f"{size / 1024:.1f}", f"{psnr.mean():.2f} (min {psnr.min():.2f})",
                     f"{times.mean():.2f} (p95 {np.percentile(times, 95):.2f})", f"{dec:.0f}", f"{best_prep:.0f}",
                     f"{best_prep / dec:.2f}"])
    print(md_table(["video", "frames", "KB/frame", "PSNR dB", "15-frame read ms (1 core)", "decode fps",
                    "prepare fps", "prepare/decode"], rows))
    print("\ntargets: <= 30 KB/frame, PSNR >= 38 dB, read <= 10 ms, prepare/decode >= 0.60")


if __name__ == "__main__":
    default = Path(__file__).resolve().parents[1] / ".." / "shared" / "data" / "endo.mp4"
    main([Path(p) for p in sys.argv[1:]] or [default.resolve()])
