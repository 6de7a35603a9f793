"""``endomotion estimate``: the motion table of every frame pair ``(t, t+step)`` of every video in a DB.

Runs through Lightning's ``trainer.predict`` so the same code is batched on one accelerator, on several
GPUs or nodes (DDP: each rank takes every ``world_size``-th pair), or on CPU processes. Feature estimators
run inside the DataLoader worker processes (parallel over CPU cores); the deep estimator runs batched in
the main process on the accelerator while workers decode frames.

Resumable per video: each rank writes a part file per video as soon as it has all its pairs of that
video (``<out>.parts/``); a rerun skips videos whose parts are complete. The final table is written
atomically and the parts are removed. A rerun reuses only parts it would make again: ``fingerprint.json`` in
the parts folder records the estimator (name, settings such as ``amp``/``refine``/thresholds, a hash of its
weights), the step, the library version and each video's identity (frame count, digest of its frame index);
parts of other settings, of videos prepared again since, or without a readable fingerprint are discarded (a
``note:`` line on stderr says so).
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import re
import shutil
import sys
from dataclasses import dataclass
from pathlib import Path

import lightning as L
import numpy as np
import torch
from lightning.pytorch.callbacks import BasePredictionWriter
from torch.utils.data import DataLoader, Dataset, Sampler

from .. import __version__
from ..errors import EndomotionError, StoreError, UsageError
from ..io.atomic import atomic_write_json
from ..io.motion_table import MotionTable, read_motion_table, write_motion_table
from ..io.store import FrameStore
from .base import Estimator, EstimatorOutput, network_of

__all__ = ["EstimateConfig", "estimate_db", "PairDataset", "fingerprint", "weights_hash"]


@dataclass
class EstimateConfig:
    """Options of :func:`estimate_db`."""

    step: int = 5                   # dn: pairs (t, t + step)
    batch_size: int | None = None   # pairs per batch (default: 64 deep, 8 features)
    num_workers: int | None = None  # DataLoader workers (default: CPU count, at most 8)
    accelerator: str = "auto"       # auto | cpu | gpu
    devices: int | str = "auto"     # devices per node
    num_nodes: int = 1
    strategy: str = "auto"          # auto | ddp | ddp_spawn ...
    split: str | None = None        # only videos of this split (default: all)
    progress: bool = True


def _to_float(x: torch.Tensor) -> torch.Tensor:
    return x.float().div_(255.0)


def _err_of(out: EstimatorOutput) -> torch.Tensor:
    """The output's ``err_px`` on the CPU, NaN where the estimator gives none."""
    if out.err_px is None:
        return torch.full((out.duv.shape[0],), float("nan"))
    return out.err_px.detach().float().cpu()


class PairDataset(Dataset):
    """Pairs ``(video, t)`` of a DB; item: ``{"vid", "t", "frames" (2, 3, H, W) uint8}``, or, with a worker
    estimator, the estimate itself (``duv``, ``valid``) computed in the worker process."""

    def __init__(self, db_root: str | Path, videos: list[str], step: int, worker_estimator: Estimator | None = None):
        self.db = FrameStore(db_root)
        self.videos = videos
        self.step = step
        self.worker_estimator = worker_estimator
        counts = [max(0, self.db.num_frames(v) - step) for v in videos]
        self.offsets = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)

    def __len__(self) -> int:
        return int(self.offsets[-1])

    def locate(self, i: int) -> tuple[int, int]:
        vi = int(np.searchsorted(self.offsets, i, side="right") - 1)
        return vi, int(i - self.offsets[vi])

    def __getitem__(self, i: int) -> dict:
        vi, t = self.locate(i)
        frames = self.db.read_tensor(self.videos[vi], [t, t + self.step], dtype=torch.uint8)   # (2, 3, H, W)
        item = {"vid": vi, "t": t}
        if self.worker_estimator is not None:
            with torch.inference_mode():
                out = self.worker_estimator.estimate(_to_float(frames[:1]), _to_float(frames[1:]))
            item.update(duv=out.duv[0].float(), valid=out.valid[0], err=_err_of(out)[0])
        else:
            item["frames"] = frames
        return item


class _RankSampler(Sampler[int]):
    """Every ``world``-th index from ``rank``, in order, without the padding of ``DistributedSampler``."""

    def __init__(self, n: int, rank: int, world: int):
        self.idx = range(rank, n, world)

    def __iter__(self):
        return iter(self.idx)

    def __len__(self) -> int:
        return len(self.idx)


class _EstimateModule(L.LightningModule):
    def __init__(self, estimator: Estimator, dataset: PairDataset, batch_size: int, num_workers: int, in_worker: bool):
        super().__init__()
        self.estimator = estimator
        self.net = network_of(estimator)  # registered so Lightning moves it; None for feature estimators
        self.allow_zero_length_dataloader_with_multiple_devices = True  # a rank may have no pairs left
        self.dataset = dataset
        self.batch_size = batch_size
        self.num_workers = num_workers
        self.in_worker = in_worker

    def predict_dataloader(self):
        sampler = _RankSampler(len(self.dataset), self.global_rank, self.trainer.world_size)
        return DataLoader(self.dataset, batch_size=self.batch_size, sampler=sampler, num_workers=self.num_workers,
                          persistent_workers=False, pin_memory=self.device.type == "cuda")

    def on_predict_start(self) -> None:
        if hasattr(self.estimator, "to"):
            self.estimator.to(self.device)

    def predict_step(self, batch, batch_idx):
        if self.in_worker:
            return {"vid": batch["vid"], "t": batch["t"], "duv": batch["duv"], "valid": batch["valid"],
                    "err": batch["err"]}
        frames = _to_float(batch["frames"])
        out: EstimatorOutput = self.estimator.estimate(frames[:, 0], frames[:, 1])
        return {"vid": batch["vid"], "t": batch["t"], "duv": out.duv.float().cpu(), "valid": out.valid.cpu(),
                "err": _err_of(out)}


class _PartWriter(BasePredictionWriter):
    """Collects a rank's predictions and writes one part file per video as soon as the video is complete."""

    def __init__(self, parts: Path, dataset: PairDataset, meta: dict):
        super().__init__(write_interval="batch")
        self.parts = parts
        self.ds = dataset
        self.meta = meta

    def on_predict_start(self, trainer, pl_module) -> None:
        r, w = trainer.global_rank, trainer.world_size
        self.rank, self.world = r, w
        self.expected = {}
        for vi in range(len(self.ds.videos)):
            lo, hi = int(self.ds.offsets[vi]), int(self.ds.offsets[vi + 1])
            first = lo + ((r - lo) % w)
            self.expected[vi] = len(range(first, hi, w))
        self.buf: dict[int, list] = {vi: [] for vi in self.expected}
        for vi, n in self.expected.items():
            if n == 0:
                self._flush(vi)

    def _flush(self, vi: int) -> None:
        rows = self.buf.pop(vi, [])
        vid = self.ds.videos[vi]
        t = np.array([r[0] for r in rows], dtype=np.int64)
        duv = np.stack([r[1] for r in rows]).astype(np.float32) if rows else np.zeros((0, 4, 2), np.float32)
        valid = np.array([r[2] for r in rows], dtype=bool)
        err = np.array([r[3] for r in rows], dtype=np.float32)
        duv[~valid] = np.nan
        err[~valid] = np.nan
        order = np.argsort(t, kind="stable")
        table = MotionTable(np.full(len(t), vid, dtype=object), t[order], self.ds.step, duv[order], valid[order],
                            dict(self.meta), err[order] if np.isfinite(err).any() else None)
        write_motion_table(self.parts / f"{vid}.r{self.rank}of{self.world}.parquet", table)

    def write_on_batch_end(self, trainer, pl_module, prediction, batch_indices, batch, batch_idx, dataloader_idx=0):
        vids = prediction["vid"].tolist()
        ts = prediction["t"].tolist()
        duv = prediction["duv"].numpy()
        valid = prediction["valid"].numpy()
        err = prediction["err"].numpy()
        touched = set()
        for k, vi in enumerate(vids):
            self.buf[vi].append((ts[k], duv[k], bool(valid[k]), float(err[k])))
            touched.add(vi)
        for vi in touched:
            if len(self.buf[vi]) == self.expected[vi]:
                self._flush(vi)


def _complete_parts(parts: Path, vid: str) -> list[Path] | None:
    """The rank parts of ``vid`` if they form a complete set (same world size, all ranks), else None."""
    found = sorted(parts.glob(f"{vid}.r*of*.parquet"))
    by_world: dict[int, list[Path]] = {}
    for p in found:
        tag = p.name[len(vid) + 2 : -len(".parquet")]
        try:
            r, w = (int(x) for x in tag.split("of"))
        except ValueError:
            continue
        by_world.setdefault(w, []).append(p)
    for w, ps in by_world.items():
        if len(ps) == w:
            return ps
    return None


_RUNTIME = frozenset({"name", "device", "batch_size", "channels_last", "last_inliers", "last_source",
                      "last_network", "meta", "weights"})
"""Estimator attributes that are not settings of its output (how and where it runs, what it last did)."""


def _settings(estimator) -> dict:
    """The estimator's public scalar attributes (thresholds, ``amp``, ``refine``...), ``torch.dtype`` as text."""
    out = {}
    for k, v in sorted(vars(estimator).items()):
        if k.startswith("_") or k in _RUNTIME:
            continue
        if isinstance(v, torch.dtype):
            v = str(v)
        if isinstance(v, (tuple, list)) and all(isinstance(x, (bool, int, float, str)) for x in v):
            v = list(v)  # input_size and the like
        if v is None or isinstance(v, (bool, int, float, str, list)):
            out[k] = v
    if hasattr(estimator, "prior_settings"):  # the guided estimator: its prior's settings change its output too
        out["prior"] = estimator.prior_settings
    return out


def weights_hash(net: torch.nn.Module | None) -> str | None:
    """A digest of ``net``'s state dict (names, dtypes, shapes and values); None without a network."""
    if net is None:
        return None
    h = hashlib.blake2b(digest_size=16)
    for k, t in net.state_dict().items():
        t = t.detach().to("cpu").contiguous()
        h.update(f"{k}:{t.dtype}:{tuple(t.shape)};".encode())
        h.update(t.reshape(-1).view(torch.uint8).numpy().data if t.numel() else b"")
    return h.hexdigest()


def fingerprint(estimator, db: FrameStore, videos: list[str], step: int) -> dict:
    """What the parts of an estimate depend on: the estimator (name, settings, a hash of its weights), the step,
    the library version, and per video its frame count and a digest of its frame file's index (the JPEG sizes:
    another preparation of the video gives another digest)."""
    def video(v: str) -> str:
        r = db.reader(v)
        return f"{r.num_frames} frames, index {hashlib.blake2b(r.offsets.tobytes(), digest_size=8).hexdigest()}"

    return {"estimator": getattr(estimator, "name", type(estimator).__name__), "settings": _settings(estimator),
            "weights": weights_hash(network_of(estimator)), "step": int(step), "library_version": __version__,
            "videos": {v: video(v) for v in videos}}


def _part_files(parts: Path, vid: str) -> list[Path]:
    return [p for p in parts.iterdir() if p.name == f"{vid}.parquet" or re.fullmatch(
        re.escape(vid) + r"\.r\d+of\d+\.parquet", p.name)]


def _reuse_matching_parts(parts: Path, fp: dict) -> None:
    """Keep the parts that ``fp`` would make again, remove the others (saying why on stderr), record ``fp``.

    Parts of another estimator, settings, weights, step or library version are all removed; of the same, only
    those of videos whose identity changed (or that are not estimated now). Parts without a readable
    fingerprint (a run of an older version, or a damaged folder) are removed: their origin is unknown.
    """
    fp_path = parts / "fingerprint.json"
    found = [p for p in parts.iterdir() if p.suffix == ".parquet"]
    try:
        old = json.loads(fp_path.read_text(encoding="utf-8")) if fp_path.is_file() else None
    except (OSError, ValueError):
        old = None
    if not (isinstance(old, dict) and isinstance(old.get("videos"), dict)):
        old = None
    common = {k: v for k, v in fp.items() if k != "videos"}
    if old is None or {k: old.get(k) for k in common} != common:
        if found:
            from ..utils.resume import differences, format_differences

            recorded = {k: v for k, v in (old or {}).items() if k != "videos"}
            why = ("no readable fingerprint" if old is None else
                   f"made with other settings: {format_differences(differences(recorded, common, missing='unset'))}")
            print(f"note: {parts}: discarding {len(found)} part file(s) of an earlier estimate ({why})",
                  file=sys.stderr)
        shutil.rmtree(parts)
        parts.mkdir(parents=True)
    else:
        for vid, ident in old.get("videos", {}).items():
            if fp["videos"].get(vid) != ident:
                for p in _part_files(parts, str(vid)):
                    p.unlink()
    atomic_write_json(fp_path, fp)


def estimate_db(db_root: str | Path, estimator: Estimator, out: str | Path,
                config: EstimateConfig | None = None) -> MotionTable:
    """Write the motion table of all pairs ``(t, t+step)`` of the DB's videos to ``out`` (Parquet).

    Raises:
        StoreError: empty, broken or incomplete DB. UsageError: bad step.
    """
    cfg = config or EstimateConfig()
    if cfg.step <= 0:
        raise UsageError(f"step must be positive, got {cfg.step}")
    db = FrameStore(db_root)
    db.require_complete()  # a DB still being prepared (other shards) has no splits yet
    entries = db.videos(cfg.split)
    if not entries:
        raise StoreError(f"{db_root}: no videos{' in split ' + cfg.split if cfg.split else ''} to estimate")
    videos = [e.id for e in entries if e.frames > cfg.step]
    if not videos:
        raise UsageError(f"step {cfg.step} leaves no frame pairs: every video has at most {cfg.step} frames")
    for v in videos:
        db.reader(v)  # fail early on missing frame files
    out = Path(out)
    with _writer_lock(out):
        return _estimate(db_root, db, videos, estimator, out, cfg)


def _launched_rank() -> int:
    """The global rank a launcher (Lightning's DDP subprocesses, torchrun, SLURM srun) gave this process; 0 if none."""
    import os

    for key in ("RANK", "SLURM_PROCID", "LOCAL_RANK"):
        if os.environ.get(key, "").isdigit():
            return int(os.environ[key])
    return 0


@contextlib.contextmanager
def _writer_lock(out: Path):
    """One writer per motion table: a second ``estimate`` into the same file refuses at once (rank 0 holds the
    lock; the other ranks of a DDP run write only their parts)."""
    from ..io.lock import LockHeld, file_lock

    if _launched_rank() != 0:
        yield
        return
    out.parent.mkdir(parents=True, exist_ok=True)
    try:
        with file_lock(out.with_name(out.name + ".lock"), blocking=False):
            yield
    except LockHeld:
        raise StoreError(f"another `endomotion estimate` is writing {out}; wait for it to finish, "
                         f"or write another --out") from None


def _estimate(db_root, db: FrameStore, videos: list[str], estimator: Estimator, out: Path,
              cfg: EstimateConfig) -> MotionTable:
    parts = out.with_name(out.name + ".parts")
    parts.mkdir(parents=True, exist_ok=True)
    for stale in parts.glob(".*.tmp*"):
        stale.unlink(missing_ok=True)
    meta = {"producer": f"endomotion estimate {__version__}",
            "estimator": getattr(estimator, "name", type(estimator).__name__),
            "db": str(Path(db_root).name)}
    fp = fingerprint(estimator, db, videos, cfg.step)
    if fp["weights"] is not None:  # which network made the motions (train warns about the shipped one on real video)
        meta["weights"] = fp["weights"]
    _reuse_matching_parts(parts, fp)
    pending = [v for v in videos if not (parts / f"{v}.parquet").is_file() and _complete_parts(parts, v) is None]
    if pending:
        in_worker = network_of(estimator) is None
        import os
        workers = cfg.num_workers if cfg.num_workers is not None else min(8, os.cpu_count() or 1)
        bs = cfg.batch_size or (8 if in_worker else 64)
        ds = PairDataset(db_root, pending, cfg.step, estimator if in_worker else None)
        module = _EstimateModule(estimator, ds, bs, workers, in_worker)
        trainer = L.Trainer(accelerator=cfg.accelerator if not in_worker else "cpu",
                            devices=cfg.devices if not in_worker else 1, num_nodes=cfg.num_nodes,
                            strategy=cfg.strategy, logger=False, enable_checkpointing=False,
                            enable_progress_bar=cfg.progress, enable_model_summary=False,
                            use_distributed_sampler=False, callbacks=[_PartWriter(parts, ds, meta)])
        trainer.predict(module, return_predictions=False)
        trainer.strategy.barrier()  # every rank's parts are written before rank 0 merges them
        if not trainer.is_global_zero:
            return None  # type: ignore[return-value]
    tables = []
    for v in videos:
        final = parts / f"{v}.parquet"
        if not final.is_file():
            ps = _complete_parts(parts, v)
            if ps is None:
                raise EndomotionError(f"estimation of {v} did not complete; rerun to resume")
            t = MotionTable.concat([read_motion_table(p) for p in ps])
            t = t.select(np.argsort(t.frame, kind="stable"))
            write_motion_table(final, t)
            for p in ps:
                p.unlink()
        tables.append(read_motion_table(final))
    table = MotionTable.concat(tables)
    table.metadata.update(meta)
    write_motion_table(out, table)
    shutil.rmtree(parts, ignore_errors=True)
    return table
