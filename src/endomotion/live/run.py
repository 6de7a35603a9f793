"""``endomotion live`` as a function: a source through an :class:`~endomotion.live.assistant.Assistant` into a JSONL
file, an overlay video and a ROS 2 bag, with a summary of what happened (latency, drops, resets)."""

from __future__ import annotations

import gc
import json
import math
import os
import sys
import time
from contextlib import ExitStack, contextmanager
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from ..errors import UsageError
from ..io.atomic import finite_json
from .assistant import Assistant, LiveConfig

__all__ = ["LiveSummary", "run_live", "loop_settings", "torch_threads", "SWITCH_INTERVAL_S"]

SWITCH_INTERVAL_S = 5e-4
"""The interpreter's thread switch interval during a live run (``sys.setswitchinterval``; Python's default 5 ms)."""


@dataclass
class LiveSummary:
    """What a live run did. Latencies in ms per prediction, from its frame's arrival (before decoding) to the
    prediction (``Prediction.latency_ms``); ``decode_*``: the decoding's share of them (``Prediction.decode_ms``)."""

    predictions: int = 0
    frames: int = 0
    frames_used: int = 0
    dropped: int = 0
    held: int = 0
    resets: int = 0
    skipped: int = 0
    stalled: bool = False
    latency_p50_ms: float = math.nan
    latency_p99_ms: float = math.nan
    latency_max_ms: float = math.nan
    decode_p50_ms: float = math.nan
    decode_p99_ms: float = math.nan
    wall_s: float = 0.0
    source_fps: float | None = None
    predictor_fps: float = 25.0
    fps_recorded: bool = True
    outputs: dict[str, str] = field(default_factory=dict)

    def line(self) -> str:
        """The one-line summary ``live`` prints."""
        extra = [f"{self.dropped} dropped"] if self.dropped else []
        extra += [f"{self.held} held"] if self.held else []
        extra += [f"{self.resets} view/buffer restarts"] if self.resets else []
        extra += ["the stream stalled"] if self.stalled else []
        rate = "" if self.fps_recorded else f" (checkpoint has no fps: assumed {self.predictor_fps:g})"
        return (f"live: {self.predictions} predictions from {self.frames} frames in {self.wall_s:.1f} s; latency p50 "
                f"{self.latency_p50_ms:.1f} ms, p99 {self.latency_p99_ms:.1f} ms from the frame's arrival "
                f"(its decoding p50 {self.decode_p50_ms:.1f} ms, p99 {self.decode_p99_ms:.1f} ms){rate}"
                + (f"; {', '.join(extra)}" if extra else ""))

    def to_dict(self) -> dict:
        return asdict(self)


@contextmanager
def torch_threads(n: int):
    """torch's intra-op threads for a live run, restored after. With ``LiveConfig.parallel`` one: the image branch
    has the other core, and the loop's small tensor operations split over two busy cores wait for the slower half."""
    import torch

    before = torch.get_num_threads()
    torch.set_num_threads(max(1, int(n)))
    try:
        yield
    finally:
        torch.set_num_threads(before)


@contextmanager
def loop_settings():
    """The process settings of a live loop, restored after (``run_live`` and ``benchmarks/live.py``):

    - what start-up made (torch, the models) is frozen out of the garbage collector's way: a full collection
      over it would pause a prediction by tens of ms;
    - the interpreter's thread switch interval is :data:`SWITCH_INTERVAL_S`: the image branch's thread gets the
      interpreter back within 0.5 ms of its onnxruntime / torch call, not the 5 ms the estimator's Python would
      hold it for by default.
    """
    gc.collect()
    gc.freeze()
    interval = sys.getswitchinterval()
    sys.setswitchinterval(SWITCH_INTERVAL_S)
    try:
        yield
    finally:
        sys.setswitchinterval(interval)
        gc.unfreeze()


def _refuse_existing(paths: list[Path | None], overwrite: bool) -> None:
    for p in paths:
        if p is not None and p.exists() and not overwrite:
            raise UsageError(f"{p} exists (use --overwrite to replace it)")


def _finish_part(part: Path, final: Path) -> None:
    """Rename the JSONL when the stream ends; on an error or Ctrl-C too, since every line in it is a whole record
    (the caller's error message still says the run failed)."""
    if part.exists():
        os.replace(part, final)


def run_live(source: str, checkpoint: str | os.PathLike, *, estimator: str = "guided_fast", weights: str | None = None,
             backend: str = "onnxruntime", config: LiveConfig | None = None, out: str | os.PathLike | None = None,
             overlay: str | os.PathLike | None = None, ros2_bag: str | os.PathLike | None = None,
             realtime: bool = False, topic: str | None = None, fps: float | None = None, threads: int | None = None,
             stall_timeout_s: float = 5.0, overwrite: bool = False, max_frames: int | None = None,
             echo=None) -> LiveSummary:
    """Run the assistant on ``source`` (a video file, ``/dev/videoN``, a stream URL, a folder of images, a ROS
    bag with ``topic``: :func:`~endomotion.live.sources.open_source`; or an opened
    :class:`~endomotion.live.sources.FrameSource`).

    Args:
        checkpoint: the predictor (``.pt``; ``.onnx`` with ``backend="onnxruntime"``, which also exports a ``.pt``
            on the fly). estimator, weights: the motion estimator (default ``guided_fast``: ``guided`` with fewer
            corners and no network pass, for a bounded time per pair; the shipped network's weights).
        out: JSONL file, one :meth:`~endomotion.live.assistant.Prediction.to_json` per line, flushed per line
            into ``FILE.part`` and renamed when the stream ends (stops, stalls, is interrupted); ``"-"``: stdout.
        overlay: an overlay video (the predicted view in yellow over the live crop). ros2_bag: a ROS 2 bag with
            ``geometry_msgs/TwistStamped`` and the ``duv`` (``std_msgs/Float32MultiArray``); after the last
            prediction a zero twist ``timeout_s`` later (the watchdog).
        realtime: read a file at its frame rate, dropping frames only when behind. fps: of a folder of images.
        threads: torch intra-op threads (default 1 with ``config.parallel`` and the torch backend, else all usable
            cores). max_frames: stop after this many frames.
        echo: a callable given each JSON line (e.g. ``print`` for a progress view); None: nothing.

    Raises:
        UsageError, VideoError, CheckpointError: bad arguments, a missing or unreadable source or checkpoint (one
            line each, before any output is created).
    """

    from ..utils.machine import usable_cores
    from .sources import FrameSource, open_source

    cfg = config or LiveConfig()
    out_path = None if out in (None, "-") else Path(out)
    paths = [out_path, Path(overlay) if overlay else None, Path(ros2_bag) if ros2_bag else None]
    _refuse_existing(paths, overwrite)
    src = source if isinstance(source, FrameSource) else open_source(str(source), topic=topic, realtime=realtime,
                                                                     fps=fps, stall_timeout_s=stall_timeout_s)
    summary = LiveSummary()
    lat: list[float] = []
    dec: list[float] = []
    with ExitStack() as stack:
        stack.enter_context(torch_threads(int(threads or (1 if cfg.parallel else usable_cores()))))
        stack.enter_context(src)
        assistant = Assistant.from_checkpoint(checkpoint, estimator=estimator, weights=weights, backend=backend,
                                              config=cfg)
        summary.predictor_fps, summary.fps_recorded = assistant.fps, assistant.fps_recorded
        stack.enter_context(loop_settings())
        summary.source_fps = getattr(src, "fps", None)
        sink = None
        if out_path is not None:  # flushed per line into FILE.part, renamed when the stream ends (or Ctrl-C)
            part = out_path.with_name(out_path.name + ".part")
            out_path.parent.mkdir(parents=True, exist_ok=True)
            stack.callback(_finish_part, part, out_path)  # registered first: runs after the file is closed
            sink = stack.enter_context(open(part, "w", encoding="utf-8"))
        elif out == "-":
            sink = sys.stdout
        writer = None
        if overlay:
            from ..io.video import VideoWriter

            writer = stack.enter_context(VideoWriter(overlay, fps=assistant.fps))
        bag = None
        if ros2_bag:
            from .rosbag import RosBagWriter

            bag = stack.enter_context(RosBagWriter(ros2_bag, overwrite=overwrite))
        last = {"p": None, "at": -1}
        t_start = time.perf_counter()

        def on_frame(a: Assistant, p) -> None:
            if writer is None or a.current_crop is None:
                return
            from .overlay import draw_prediction

            if p is not None:
                last["p"], last["at"] = p, a.frames_used
            q = last["p"]
            fresh = q is not None and a.frames_used - last["at"] <= a.every
            writer.write(draw_prediction(a.current_crop, q.duv if fresh else None, q.label if fresh else None,
                                         servo=q.servo if fresh else None, stale=q is not p))

        last_time = None
        for n, p in enumerate(assistant.run(src, on_frame=on_frame, max_frames=max_frames)):
            rec = p.to_json()
            line = json.dumps(finite_json(rec), allow_nan=False)  # a non-finite value as null, as every writer
            if sink is not None:
                sink.write(line + "\n")
                sink.flush()
            if bag is not None:
                bag.write(p.time, p.twist.v, p.twist.w, p.duv)
            if echo is not None:
                echo(line)
            lat.append(p.latency_ms)
            dec.append(p.decode_ms)
            last_time = p.time
            summary.predictions = n + 1
        if bag is not None and last_time is not None:  # the watchdog's zero after the last prediction
            bag.write(last_time + cfg.servo.timeout_s, np.zeros(3), np.zeros(3), np.full((4, 2), np.nan))
        summary.frames, summary.frames_used = assistant.frames_in, assistant.frames_used
        summary.held, summary.resets, summary.skipped = assistant.frames_held, assistant.resets, assistant.skipped
        summary.dropped = int(getattr(src, "dropped", 0))
        summary.stalled = bool(getattr(src, "stalled", False))
        summary.wall_s = time.perf_counter() - t_start
    if lat:
        a = np.asarray(lat)
        summary.latency_p50_ms, summary.latency_p99_ms = float(np.percentile(a, 50)), float(np.percentile(a, 99))
        summary.latency_max_ms = float(a.max())
        summary.decode_p50_ms, summary.decode_p99_ms = (float(v) for v in np.percentile(dec, [50, 99]))
    summary.outputs = {k: str(v) for k, v in (("out", out_path), ("overlay", overlay), ("ros2_bag", ros2_bag)) if v}
    return summary
