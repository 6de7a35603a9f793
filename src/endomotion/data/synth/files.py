"""Files of a synthetic video: rendering it to ``.mp4`` and writing its ground truth and sidecar.

:func:`synthesize_video` writes ``out_dir/{video_id}``: ``.mp4`` (first, atomically), ``.motion.parquet``
(ground-truth motion table), ``.camera.npy`` (``T_t``, float64 ``(n, 3, 3)``) and the ``.json`` sidecar, last:
a video is complete (:func:`is_complete`) when its sidecar exists and matches. :func:`synthesize` renders a
resumable set of videos with seeds from :func:`video_seeds`.
"""

from __future__ import annotations

import dataclasses
import json
import os
import queue
import threading
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ... import WORK_SIZE
from ...errors import ConfigError
from ...fov.crop import Circle, CropBox
from ...io.atomic import atomic_path, atomic_write_json
from ...io.motion_table import MotionTable, write_motion_table
from ...io.video import VideoWriter
from .camera import _apply, ground_truth_duv, still_fraction
from .config import SynthConfig
from .policy import Trajectory
from .render import _Renderer
from .simulate import simulate

__all__ = ["SIDECAR_KEY", "SIDECAR_VERSION", "SynthVideo", "synthesize_video", "synthesize", "synthesize_splits",
           "video_seeds", "is_complete"]

SIDECAR_KEY = "endomotion_synth"
SIDECAR_VERSION = 1


@dataclass
class SynthVideo:
    """One synthetic video: its files and what happened in it.

    ``camera`` is ``T_t`` (image -> world, float64 ``(n, 3, 3)``), ``tips`` the instrument tips in frame pixels
    ``(n, k, 2)`` (``tips_crop()`` in 240x320 crop pixels), ``events`` the camera moves (see :class:`Trajectory`).
    ``skipped`` is true when :func:`synthesize` found the video complete and did not render it again
    (the arrays are then re-simulated, which is exact).
    """

    video_id: str
    video_path: Path
    motion_path: Path
    sidecar_path: Path
    camera_path: Path | None
    seed: int | np.random.SeedSequence
    config: SynthConfig
    trajectory: Trajectory
    skipped: bool = False

    @property
    def n_frames(self) -> int:
        return self.trajectory.n_frames

    @property
    def circle(self) -> Circle:
        return self.trajectory.circle

    @property
    def crop_box(self) -> CropBox:
        return self.trajectory.crop_box

    @property
    def camera(self) -> np.ndarray:
        return self.trajectory.camera

    @property
    def tips(self) -> np.ndarray:
        return self.trajectory.tips

    @property
    def events(self) -> list[dict]:
        return self.trajectory.events

    def tips_crop(self) -> np.ndarray:
        """Tips in crop pixels ``(n, k, 2)``."""
        return _apply(self.crop_box.source_to_crop(), self.tips)

    def still_fraction(self, step: int | None = None) -> float:
        """Fraction of pairs ``(t, t+step)`` (default ``config.step``) with exactly zero camera motion."""
        return still_fraction(self.camera, self.config.step if step is None else step)


def _paths(out_dir: Path, video_id: str) -> dict[str, Path]:
    return {
        "video": out_dir / f"{video_id}.mp4",
        "motion": out_dir / f"{video_id}.motion.parquet",
        "camera": out_dir / f"{video_id}.camera.npy",
        "sidecar": out_dir / f"{video_id}.json",
    }


def _seed_json(seed: int | np.random.SeedSequence) -> Any:
    if isinstance(seed, np.random.SeedSequence):
        return {"entropy": int(seed.entropy), "spawn_key": [int(k) for k in seed.spawn_key]}  # type: ignore[arg-type]
    return int(seed)


def is_complete(out_dir: str | os.PathLike, video_id: str, config: SynthConfig,
                seed: int | np.random.SeedSequence) -> bool:
    """Whether ``out_dir/{video_id}`` was fully written by :func:`synthesize_video` with this config and seed."""
    p = _paths(Path(out_dir), video_id)
    need = [p["video"], p["motion"], p["sidecar"]] + ([p["camera"]] if config.store_camera else [])
    if not all(q.is_file() and q.stat().st_size > 0 for q in need):
        return False
    try:
        meta = json.loads(p["sidecar"].read_text())[SIDECAR_KEY]
    except (OSError, ValueError, KeyError, TypeError):
        return False
    want_cfg = json.loads(json.dumps(config.to_dict()))
    return (meta.get("version") == SIDECAR_VERSION and meta.get("video") == video_id
            and meta.get("seed") == _seed_json(seed) and meta.get("frames") == config.n_frames
            and meta.get("config") == want_cfg)


def _progress_fn(progress: Any, total: int, description: str = "synthesize") -> Callable[[int], None] | None:
    """``done_frames -> None`` for a callable(done, total), an ``endomotion.utils.progress.Progress``
    (``task``/``advance``) or a rich ``Progress`` (``add_task``/``update``)."""
    if progress is None:
        return None
    if hasattr(progress, "task") and hasattr(progress, "advance"):  # endomotion.utils.progress.Progress
        tid = progress.task(description, total=total)
        state = [0]

        def advance(done: int) -> None:
            if done > state[0]:
                progress.advance(tid, done - state[0])
                state[0] = done

        return advance
    if hasattr(progress, "add_task") and hasattr(progress, "update"):  # rich.progress.Progress
        task = progress.add_task(description, total=total)
        return lambda done: progress.update(task, completed=done)
    if callable(progress):
        return lambda done: progress(done, total)
    raise TypeError("progress must be a callable(done, total), an endomotion Progress or a rich Progress")


def synthesize_video(
    out_dir: str | os.PathLike,
    video_id: str,
    config: SynthConfig | None = None,
    seed: int | np.random.SeedSequence = 0,
    *,
    camera_path: np.ndarray | Callable[[int], np.ndarray] | None = None,
    progress: Any = None,
) -> SynthVideo:
    """Render one synthetic video with its ground truth.

    Writes ``out_dir/{video_id}.mp4`` (atomically, first), ``.motion.parquet`` (one row per frame ``t`` with
    ``t + step < n``: duv in 240x320 crop pixels of ``crop_box_for_circle(circle, size)``), ``.camera.npy``
    (``T_t``, if ``config.store_camera``) and the ``.json`` sidecar (last).

    Args:
        config: defaults to :class:`SynthConfig()`.
        seed: the video's seed (the same seed and config give the same video).
        camera_path: scripted camera instead of the policy (see :func:`simulate`).
        progress: optional ``callable(done_frames, total_frames)``, an ``endomotion.utils.progress.Progress``
            or a rich ``Progress``.
    """
    config = config or SynthConfig()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    p = _paths(out, video_id)
    for key in ("sidecar", "motion", "camera"):  # a stale sidecar must never describe a new video
        p[key].unlink(missing_ok=True)
    traj = simulate(config, seed, camera_path=camera_path)
    renderer = _Renderer(config, traj, seed)
    n = traj.n_frames
    tick = _progress_fn(progress, n)
    with VideoWriter(p["video"], config.fps, crf=config.crf) as writer:
        _encode_pipelined(writer, (renderer.render(i) for i in range(n)), tick)
    _write_ground_truth(p, video_id, config, seed, traj)
    return SynthVideo(video_id, p["video"], p["motion"], p["sidecar"], p["camera"] if config.store_camera else None,
                      seed, config, traj)


def _encode_pipelined(writer: VideoWriter, frames: Any, tick: Callable[[int], None] | None) -> None:
    """Render (this thread) and encode (a worker thread) in parallel; OpenCV and FFmpeg release the GIL.

    An error on either side stops both and is raised here (the writer then discards its temporary file).
    """
    q: queue.Queue = queue.Queue(maxsize=4)
    errors: list[BaseException] = []

    def work() -> None:
        try:
            while (item := q.get()) is not None:
                writer.write(item)
        except BaseException as e:  # noqa: BLE001 - re-raised in the caller's thread
            errors.append(e)
            while q.get() is not None:  # keep the producer from blocking
                pass

    th = threading.Thread(target=work, name="endomotion-synth-encode", daemon=True)
    th.start()
    try:
        for i, frame in enumerate(frames):
            if errors:
                break
            q.put(frame)
            if tick is not None:
                tick(i + 1)
    finally:
        q.put(None)
        th.join()
    if errors:
        raise errors[0]


def _write_ground_truth(p: dict[str, Path], video_id: str, config: SynthConfig, seed: Any, traj: Trajectory) -> None:
    step = int(config.step)
    duv = ground_truth_duv(traj.camera, step, traj.crop_box)
    m = duv.shape[0]
    h, w = config.size
    meta = {
        "producer": "endomotion synth",
        "estimator": "truth",
        "resolution": f"{WORK_SIZE[0]}x{WORK_SIZE[1]}",
        "seed": json.dumps(_seed_json(seed)),
        "camera": config.camera,
        "source_size": f"{h}x{w}",
        "fps": f"{config.fps:g}",
    }
    table = MotionTable(np.full(m, video_id, dtype=object), np.arange(m, dtype=np.int64), step, duv, None, meta)
    write_motion_table(p["motion"], table)
    if config.store_camera:
        with atomic_path(p["camera"]) as tmp, open(tmp, "wb") as fh:
            np.save(fh, traj.camera.astype(np.float64))
    sidecar = {
        SIDECAR_KEY: {
            "version": SIDECAR_VERSION,
            "video": video_id,
            "seed": _seed_json(seed),
            "size": [h, w],
            "fps": float(config.fps),
            "frames": traj.n_frames,
            "step": step,
            "circle": traj.circle.to_dict(),
            "crop_box": traj.crop_box.to_dict(),
            "camera": config.camera,
            "world_size": list(traj.world_size),
            "n_tools": traj.n_tools,
            "still_fraction": {"step_1": still_fraction(traj.camera, 1),
                               f"step_{step}": still_fraction(traj.camera, step)},
            "events": traj.events,
            "config": config.to_dict(),
        }
    }
    if config.policy.cue > 0:  # only then: cue-free sidecars stay those written before the cue existed
        sidecar[SIDECAR_KEY]["cue_frames"] = _runs(traj.cue_on)
    atomic_write_json(p["sidecar"], sidecar)


def _runs(on: np.ndarray) -> list[list[int]]:
    """``[[start, stop], ...]``: the runs of true frames ``start .. stop - 1`` of a boolean ``(n,)`` array."""
    d = np.diff(np.concatenate([[0], np.asarray(on, dtype=np.int8), [0]]))
    return [[int(a), int(b)] for a, b in zip(np.flatnonzero(d == 1), np.flatnonzero(d == -1))]


def video_seeds(seed: int, videos: int) -> list[int]:
    """Per-video seeds: ``SeedSequence(seed).spawn(videos)``, each turned into a 63-bit int."""
    kids = np.random.SeedSequence(int(seed)).spawn(int(videos))
    return [int(k.generate_state(1, np.uint64)[0] >> np.uint64(1)) for k in kids]


def render_parallel(out_dir: str | os.PathLike, groups: list[tuple[str, int, int]], config: SynthConfig, *,
                    workers: int, progress: Callable[[int], None] | None = None) -> list[str]:
    """Render the missing videos of several :func:`synthesize` calls at once, ``workers`` at a time in worker
    processes (spawned: no fork of a process that holds threads). ``groups``: ``(prefix, seed, videos)`` as
    :func:`synthesize` takes them, with ``config.seconds`` already set. The videos are those rendered one by one
    (each depends on its config and seed only: the same ground-truth files byte for byte, the same frames; the
    H.264 bytes may differ with the encoder's threading); :func:`synthesize` then finds them complete.
    ``progress(done_frames)`` advances per finished video. Returns the ids rendered. (Spawned workers import the
    caller's main module: a script that calls this needs the ``if __name__ == "__main__":`` guard.)
    """
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor, as_completed

    out = Path(out_dir)
    todo = [(f"{prefix}_{k:03d}", s) for prefix, seed, videos in groups
            for k, s in enumerate(video_seeds(seed, videos)) if not is_complete(out, f"{prefix}_{k:03d}", config, s)]
    if not todo:
        return []
    if workers <= 1 or len(todo) == 1:
        for vid, s in todo:
            synthesize_video(out, vid, config, s)
        return [vid for vid, _ in todo]
    done = 0
    with ProcessPoolExecutor(max_workers=min(workers, len(todo)), mp_context=mp.get_context("spawn")) as pool:
        for f in as_completed([pool.submit(synthesize_video, out, vid, config, s) for vid, s in todo]):
            f.result()  # a worker's error surfaces here, as in the serial path
            done += 1
            if progress is not None:
                progress(done * config.n_frames)
    return [vid for vid, _ in todo]


def synthesize(
    out_dir: str | os.PathLike,
    *,
    videos: int,
    seconds: float,
    seed: int,
    config: SynthConfig | None = None,
    prefix: str = "synth",
    progress: Any = None,
    workers: int = 1,
) -> list[SynthVideo]:
    """Render ``videos`` synthetic videos ``{prefix}_{k:03d}`` of ``seconds`` each into ``out_dir`` (resumable).

    Videos whose files are complete for the same config and seed are skipped (their arrays re-simulated).

    Args:
        seed: base seed; per-video seeds come from :func:`video_seeds` (different seeds give disjoint videos).
        config: defaults to :class:`SynthConfig()`; ``seconds`` overrides ``config.seconds``.
        progress: optional ``callable(done_frames, total_frames)`` over all videos, an
            ``endomotion.utils.progress.Progress`` (one task) or a rich ``Progress``.
        workers: render this many videos at once in worker processes (1: in this process). The videos are the
            same either way (each depends on its own seed only); with workers, progress advances per video.
    """
    if videos < 0:
        raise ConfigError(f"videos must be >= 0, got {videos}")
    config = dataclasses.replace(config or SynthConfig(), seconds=float(seconds))
    out = Path(out_dir)
    seeds = video_seeds(seed, videos)
    n = config.n_frames
    tick = _progress_fn(progress, n * videos, f"synthesize {prefix}")
    results: list[SynthVideo] = []
    rendered = set(render_parallel(out, [(prefix, seed, videos)], config, workers=workers, progress=tick)
                   if workers > 1 else ())
    if rendered:
        tick = None  # advanced per video already
    for k, s in enumerate(seeds):
        vid = f"{prefix}_{k:03d}"
        if is_complete(out, vid, config, s):
            p = _paths(out, vid)
            traj = simulate(config, s)
            results.append(SynthVideo(vid, p["video"], p["motion"], p["sidecar"],
                                      p["camera"] if config.store_camera else None, s, config, traj,
                                      skipped=vid not in rendered))
        else:
            sub = None if tick is None else (lambda done, total, base=k * n: tick(base + done))
            results.append(synthesize_video(out, vid, config, s, progress=sub))
        if tick is not None:
            tick((k + 1) * n)
    return results


def synthesize_splits(out_dir: str | os.PathLike, groups: list[tuple[str, int, int]], config: SynthConfig, *,
                      workers: int, progress: Any = None) -> dict[str, str]:
    """The videos of a split DB: ``groups`` ``(split, seed, videos)``, each rendered as ``synthesize(prefix=split)``,
    all of them in one pool of ``workers`` processes (:func:`render_parallel`); writes ``out_dir/splits.json``
    (video id -> split, the ``prepare --split-file`` format) atomically and returns it. Resumable."""
    render_parallel(out_dir, groups, config, workers=workers,
                    progress=_progress_fn(progress, config.n_frames * sum(n for _, _, n in groups), "synthesize"))
    splits: dict[str, str] = {}
    for split, seed, videos in groups:
        for v in synthesize(out_dir, videos=videos, seconds=config.seconds, seed=seed, config=config, prefix=split,
                            progress=progress):
            splits[v.video_id] = split
    atomic_write_json(Path(out_dir) / "splits.json", splits)
    return splits
