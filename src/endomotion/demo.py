"""``endomotion demo``: the whole pipeline on the embedded default (synthetic laparoscopy), or on your videos.

Stages that exist so far: synthesize -> prepare -> summary. Each stage is resumable: rerunning the demo
reuses what a previous run finished.
"""

from __future__ import annotations

import json
import sys
import time
from dataclasses import dataclass
from pathlib import Path

from .io.atomic import atomic_write_json
from .utils.progress import RichProgress

__all__ = ["DemoConfig", "run_demo"]


@dataclass
class DemoConfig:
    """Size of the embedded default dataset (kept small enough for 2 CPU cores)."""

    train_videos: int = 4
    val_videos: int = 1
    test_videos: int = 2
    seconds: float = 16.0
    size: tuple[int, int] = (360, 640)  # synthetic source frames (H, W)
    fps: float = 25.0

    @classmethod
    def quick(cls) -> "DemoConfig":
        return cls(train_videos=2, val_videos=1, test_videos=1, seconds=3.0, size=(240, 426))


def _say(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


def run_demo(out: str | Path, *, videos: list[Path] | None = None, seed: int = 0, quick: bool = False,
             config: DemoConfig | None = None) -> int:
    from .data.prepare import PrepareConfig, prepare
    from .data.synth import SynthConfig, synthesize

    cfg = config or (DemoConfig.quick() if quick else DemoConfig())
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    timings: dict[str, float] = {}
    with RichProgress() as progress:
        if videos:
            inputs = [Path(v) for v in videos]
            split_file = None
        else:
            _say(f"[1/2] synthesising {cfg.train_videos + cfg.val_videos + cfg.test_videos} laparoscopy videos "
                 f"({cfg.seconds:g} s, {cfg.size[1]}x{cfg.size[0]}) in {out / 'videos'}")
            scfg = SynthConfig(size=cfg.size, fps=cfg.fps, seconds=cfg.seconds)
            splits: dict[str, str] = {}
            for k, (split, n) in enumerate((("train", cfg.train_videos), ("val", cfg.val_videos), ("test", cfg.test_videos))):
                vids = synthesize(out / "videos", videos=n, seconds=cfg.seconds, seed=seed * 100 + k, config=scfg,
                                  prefix=f"{split}", progress=progress)
                splits.update({v.video_id: split for v in vids})
            split_file = out / "videos" / "splits.json"
            atomic_write_json(split_file, splits)
            inputs = [out / "videos"]
            timings["synth"] = time.perf_counter() - t0
        t1 = time.perf_counter()
        _say(f"[2/2] preparing the frame database in {out / 'db'}")
        rep = prepare(inputs, out / "db", PrepareConfig(split_file=str(split_file) if split_file else None),
                      progress=progress)
        timings["prepare"] = time.perf_counter() - t1
    summary = {"db": str(rep.db), "videos": len(rep.splits), "frames": rep.frames, "splits": rep.splits,
               "failed": rep.failed, "timings_s": {k: round(v, 2) for k, v in timings.items()},
               "total_s": round(time.perf_counter() - t0, 2)}
    atomic_write_json(out / "summary.json", summary)
    counts = {s: sum(1 for v in rep.splits.values() if v == s) for s in ("train", "val", "test")}
    print(f"demo: {len(rep.splits)} videos, {rep.frames} frames in {rep.db} "
          f"(train {counts['train']}, val {counts['val']}, test {counts['test']}); "
          f"{summary['total_s']:.0f} s. Summary: {out / 'summary.json'}")
    for vid, why in rep.failed.items():
        print(f"failed: {vid}: {why}", file=sys.stderr)
    return 0
