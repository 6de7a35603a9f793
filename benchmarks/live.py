"""The live loop's latency on the CPU, per component and in total, torch vs onnxruntime in one run.

Feeds a video (default the real clip ../shared/data/endo.mp4, 1280x720 at 25 fps, circular field of view) through
:class:`endomotion.live.assistant.Assistant` as fast as it goes, once per backend, and reports per component
n, p50/p99 in ms and as a share of the 40 ms frame budget at 25 fps: decode (PyAV, this process), field of view
(one detection per check), crop (crop + resize to 240x320), estimator (one pair), predictor (one pass), servo
(label, twist, trocar projection); the latency of a prediction on frames decoded first (push -> prediction: no
decoding in it) and streamed as ``endomotion live`` reads the file (its ``latency_ms``: from the frame's packet
demuxed, before decoding, to the prediction; with the decoding's share, ``decode_ms``); throughput (frames per
second through the loop, decoding included) and peak memory. The clip is played ``--loop`` times in a row (times
continued across the seams; 7 passes of the real clip give 337 predictions) so that the p99 rests on >= 300.

    python benchmarks/live.py [--video V] [--loop 7] [--checkpoint predictor.pt] [--estimator guided] [--threads 2]

Without --checkpoint a predictor of the demo's size is built with random weights (ResNet-18, N = 14 at 96x128,
history, residual O(1)): the cost does not depend on the weights. The backends run one after the other on the same
decoded frames, each after its own warm-up; on shared cores only ratios within one run compare.
"""

from __future__ import annotations

import argparse
import json
import resource
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import machine_header, md_table

from endomotion.io.video import iter_frames
from endomotion.live.assistant import Assistant, LiveConfig, load_live_predictor
from endomotion.live.run import loop_settings
from endomotion.live.sources import open_source
from endomotion.prediction.checkpoint import save_predictor
from endomotion.prediction.model import MotionPredictor

CLIP = Path(__file__).resolve().parents[1] / ".." / "shared" / "data" / "endo.mp4"
BUDGET_MS = 40.0
LIVE_CHECK_MS = 50.0  # p99 of the streamed latency on the real clip, quiet 2 cores
MIN_PREDICTIONS = 300


class _Looped:
    """A video read ``loop`` times in a row as ``endomotion live`` reads it: each pass its own source (decoded on
    demand by its reader thread, :meth:`prefetch` passed on), frame times and indices continued across the seams
    (a cut in the picture; the buffer carries on). The library's frames otherwise, stamps untouched."""

    realtime = live = False
    kind = "file"

    def __init__(self, video: Path, loop: int):
        self.video, self.loop, self._src = video, loop, None

    def prefetch(self) -> None:
        if self._src is not None:
            self._src.prefetch()

    def __iter__(self):
        t0, i0 = 0.0, 0
        for _ in range(self.loop):
            with open_source(str(self.video)) as s:
                self._src, last = s, None
                for f in s:
                    last = f
                    yield f if i0 == 0 else replace(f, index=f.index + i0, time=f.time + t0)
                self._src = None
            if last is not None:
                t0, i0 = t0 + last.time + 1.0 / s.fps, i0 + last.index + 1


def _demo_predictor(folder: Path) -> Path:
    torch.manual_seed(0)
    p = folder / "demo_shaped.pt"
    m = MotionPredictor("resnet18", 14, 1, history=True, residual=1)
    save_predictor(p, m, {"dn": 5, "dc": 5, "input_size": [96, 128], "sigma": 10.0, "fps": 25.0})
    return p


def _decode(video: Path) -> tuple[list[np.ndarray], list[float]]:
    frames, times = [], []
    it = iter_frames(video)
    while True:
        t = time.perf_counter()
        try:
            f = next(it)
        except StopIteration:
            break
        times.append(time.perf_counter() - t)
        frames.append(f)
    return frames, times


def _run(frames, video: Path, predictor, meta, estimator: str, crop: str, corners: int | None = None,
         loop: int = 1) -> dict:
    from endomotion.estimation.registry import make_estimator

    est = make_estimator(estimator)
    if corners:
        est.max_corners = corners
    a = Assistant(predictor, est, meta, LiveConfig(crop=crop))
    a.warmup()
    lat = []
    with loop_settings():
        t0 = time.perf_counter()
        for k in range(loop):
            for i, f in enumerate(frames):
                p = a.push(f, (k * len(frames) + i) / 25.0)  # decoded already: push -> prediction
                if p is not None:
                    lat.append(p.latency_ms / 1e3)
        wall = time.perf_counter() - t0
        timings = {k: list(v) for k, v in a.timings.items()}
        # as `endomotion live` runs: decoded on demand by the source's reader thread, beside the loop's idle frames
        b = Assistant(predictor, est, meta, LiveConfig(crop=crop))
        b.warmup()
        t1 = time.perf_counter()
        streamed = [(p.latency_ms / 1e3, p.decode_ms / 1e3) for p in b.run(_Looped(video, loop))]
        stream_wall = time.perf_counter() - t1
    return {"timings": timings, "latency": lat, "wall": wall, "frames": len(frames) * loop,
            "network_pairs": a.network_pairs, "pairs": len(timings["estimator"]),
            "streamed": [s for s, _ in streamed], "streamed_decode": [d for _, d in streamed],
            "stream_wall": stream_wall}


def _row(name: str, values: list[float]) -> list:
    if not values:
        return [name, 0, "-", "-", "-", "-"]
    v = np.asarray(values) * 1e3
    p50, p99 = float(np.percentile(v, 50)), float(np.percentile(v, 99))
    return [name, len(v), round(p50, 2), round(p99, 2), f"{p50 / BUDGET_MS:.2f}", f"{p99 / BUDGET_MS:.2f}"]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--video", type=Path, default=CLIP)
    ap.add_argument("--loop", type=int, default=7,
                    help=f"play the video this many times in a row (the real clip: 7 give >= {MIN_PREDICTIONS} "
                         "predictions)")
    ap.add_argument("--checkpoint", type=Path)
    ap.add_argument("--estimator", default="guided_fast")
    ap.add_argument("--crop", default="auto")
    ap.add_argument("--threads", type=int, default=1, help="torch threads (live's default: 1, beside the estimator)")
    ap.add_argument("--backends", nargs="+", default=["torch", "onnxruntime"])
    ap.add_argument("--json", type=Path)
    ap.add_argument("--cv-threads", type=int, help="cv2.setNumThreads (default: OpenCV's)")
    ap.add_argument("--corners", type=int, help="max_corners of the estimator (default: its own)")
    args = ap.parse_args()
    if args.loop < 1:
        ap.error(f"--loop must be >= 1, got {args.loop}")
    if not args.video.is_file():
        print(f"error: {args.video}: no such video (the real clip is ../shared/data/endo.mp4)", file=sys.stderr)
        return 1
    torch.set_num_threads(args.threads)
    if args.cv_threads is not None:
        import cv2

        cv2.setNumThreads(args.cv_threads)
    frames, decode = _decode(args.video)
    print(machine_header())
    print(f"video {args.video.name}: {len(frames)} frames {frames[0].shape[1]}x{frames[0].shape[0]}, played "
          f"{args.loop} time(s); estimator {args.estimator}; torch threads {args.threads}; crop {args.crop}\n")
    out = {}
    with tempfile.TemporaryDirectory() as tmp:
        ck = args.checkpoint or _demo_predictor(Path(tmp))
        for backend in args.backends:
            predictor, meta = load_live_predictor(ck, backend=backend)
            r = _run(frames, args.video, predictor, meta, args.estimator, args.crop, args.corners, args.loop)
            r["decode"] = decode
            out[backend] = r
    header = ["component", "n", "p50 ms", "p99 ms", "p50 / 40 ms", "p99 / 40 ms"]
    summary = {}
    for backend, r in out.items():
        rows = [_row("decode (1280x720)" if frames[0].shape[1] == 1280 else "decode", r["decode"])]
        rows += [_row(k, v) for k, v in r["timings"].items()]
        rows.append(_row("latency, frames decoded first (push -> prediction)", r["latency"]))
        rows.append(_row("latency_ms, streamed as `endomotion live` (packet demuxed -> prediction)",
                         r["streamed"]))
        rows.append(_row("decode_ms: its decoding of the prediction's frame", r["streamed_decode"]))
        fps = r["frames"] / (r["wall"] + sum(r["decode"]) * args.loop)
        print(f"## backend {backend}: {len(r['latency'])} predictions, {fps:.1f} frames/s through the loop "
              f"(decoding included; real time needs 25); the estimator's network ran for {r['network_pairs']} of "
              f"{r['pairs']} pairs\n")
        print(md_table(header, rows) + "\n")
        lat = np.asarray(r["latency"]) * 1e3
        st = np.asarray(r["streamed"]) * 1e3
        dec = np.asarray(r["streamed_decode"]) * 1e3
        p50, p99 = (float(v) for v in np.percentile(st, [50, 99]))
        d50, d99 = (float(v) for v in np.percentile(dec, [50, 99]))
        share = float(dec.sum() / st.sum())
        print(f"streamed: n = {len(st)} predictions, latency_ms p50 {p50:.1f} ms, p99 {p99:.1f} ms; decode_ms p50 "
              f"{d50:.1f} ms, p99 {d99:.1f} ms ({share:.0%} of the latency); {r['frames'] / r['stream_wall']:.1f} "
              "frames/s with decoding")
        few = f" (n = {len(st)} < {MIN_PREDICTIONS}: a p99 of few; more with --loop)" if len(st) < MIN_PREDICTIONS \
            else ""
        print(f"live check, streamed p99 <= {LIVE_CHECK_MS:g} ms (the real clip, quiet 2 cores): p99 {p99:.1f} ms "
              f"over n = {len(st)}: {'ok' if p99 <= LIVE_CHECK_MS else 'OVER'}{few}\n")
        summary[backend] = {"n": len(lat), "p50_ms": float(np.percentile(lat, 50)),
                            "p99_ms": float(np.percentile(lat, 99)), "streamed_n": len(st),
                            "streamed_p50_ms": p50, "streamed_p99_ms": p99, "streamed_decode_p50_ms": d50,
                            "streamed_decode_p99_ms": d99, "streamed_decode_share": share,
                            "fps": fps, "predictor_p50_ms": float(np.median(r["timings"]["predictor"]) * 1e3)}
    if len(summary) > 1 and "torch" in summary:
        for b, s in summary.items():
            if b != "torch":
                print(f"{b} / torch: latency p50 {s['p50_ms'] / summary['torch']['p50_ms']:.2f}, p99 "
                      f"{s['p99_ms'] / summary['torch']['p99_ms']:.2f}, predictor p50 "
                      f"{s['predictor_p50_ms'] / summary['torch']['predictor_p50_ms']:.2f}")
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(f"peak memory (max RSS of this process, all {len(frames)} decoded frames held): {peak:.0f} MiB")
    if args.json:
        args.json.write_text(json.dumps({"summary": summary, "peak_rss_mib": peak}, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
