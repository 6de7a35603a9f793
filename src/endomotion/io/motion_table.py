"""The motion table: the Parquet exchange format that every stage writes and reads.

One row per frame pair ``(t, t+step)`` of a video:

========== ========= ==============================================================
column     type      meaning
========== ========= ==============================================================
video      string    video id
frame      int64     index of frame ``t`` in the source video (its own frame rate)
step       int64     ``dn``: the pair is ``(frame, frame + step)``
tl_x..bl_y float32   ``duv`` (TL, TR, BR, BL corners, each x then y) in pixels at 240x320
valid      bool      optional; ``False`` where an estimator failed (``duv`` is then NaN)
err_px     float32   optional; the estimator's expected mean corner error in px (lower is better; NaN where
                     unknown). A confidence for downstream use, not a gate: ``valid`` is the only gate
========== ========= ==============================================================

File metadata (Parquet key/value) records ``producer``, ``estimator``, ``resolution`` (``"240x320"``) and
``convention``; ``endomotion estimate`` with a network (``guided``, ``deep``) adds ``weights``, a digest of the
network's weights (:func:`~endomotion.estimation.offline.weights_hash`). Ground truth and estimates share the
format. ``endomotion estimate`` writes its table next to the frame store as
``DB/motion_<estimator>_step<dn>.parquet`` (:func:`motion_table_path`, :func:`find_motion_tables`).
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from .. import WORK_SIZE, __version__
from ..errors import MotionTableError, first_line
from .atomic import atomic_path

__all__ = ["MotionTable", "DUV_COLUMNS", "CONVENTION", "read_motion_table", "write_motion_table", "motion_table_path",
           "find_motion_tables"]

DUV_COLUMNS = ("tl_x", "tl_y", "tr_x", "tr_y", "br_x", "br_y", "bl_x", "bl_y")
CONVENTION = "endomotion-duv-xy-v1"
_META_PREFIX = "endomotion."


@dataclass
class MotionTable:
    """Motions of frame pairs, column-wise.

    Attributes:
        video: ``(N,)`` video ids (str).
        frame: ``(N,)`` int64 index of frame ``t``.
        step: ``(N,)`` int64 ``dn``.
        duv: ``(N, 4, 2)`` float32 in pixels at ``resolution``.
        valid: ``(N,)`` bool.
        metadata: str -> str (producer, estimator, resolution, convention, ...).
        err_px: ``(N,)`` float32 expected mean corner error in px, or None (the estimator gives none).
    """

    video: np.ndarray
    frame: np.ndarray
    step: np.ndarray
    duv: np.ndarray
    valid: np.ndarray
    metadata: dict[str, str] = field(default_factory=dict)
    err_px: np.ndarray | None = None

    def __post_init__(self) -> None:
        n = len(self.frame)
        self.video = np.asarray(self.video, dtype=object)
        self.frame = np.asarray(self.frame, dtype=np.int64)
        self.step = np.broadcast_to(np.asarray(self.step, dtype=np.int64), (n,)).copy()
        self.duv = np.asarray(self.duv, dtype=np.float32).reshape(n, 4, 2)
        self.valid = (np.ones(n, dtype=bool) if self.valid is None
                      else np.broadcast_to(np.asarray(self.valid, dtype=bool), (n,)).copy())
        if self.err_px is not None:
            self.err_px = np.broadcast_to(np.asarray(self.err_px, dtype=np.float32), (n,)).copy()
        if not (len(self.video) == n == len(self.duv)):
            raise MotionTableError(f"motion table columns differ in length: video {len(self.video)}, "
                                   f"frame {n}, duv {len(self.duv)}")
        self.metadata.setdefault("resolution", f"{WORK_SIZE[0]}x{WORK_SIZE[1]}")
        self.metadata.setdefault("convention", CONVENTION)

    def __len__(self) -> int:
        return len(self.frame)

    @property
    def resolution(self) -> tuple[int, int]:
        h, w = self.metadata["resolution"].split("x")
        return int(h), int(w)

    def select(self, mask: np.ndarray) -> MotionTable:
        """Rows where ``mask`` (bool ``(N,)`` or integer indices) holds."""
        return MotionTable(self.video[mask], self.frame[mask], self.step[mask], self.duv[mask], self.valid[mask],
                           dict(self.metadata), None if self.err_px is None else self.err_px[mask])

    def videos(self) -> list[str]:
        """Video ids in order of first appearance."""
        _, idx = np.unique(self.video.astype(str), return_index=True)
        return [str(self.video[i]) for i in sorted(idx)]

    def for_video(self, video: str) -> MotionTable:
        return self.select(self.video.astype(str) == video)

    def lookup(self, video: str, frames: np.ndarray, step: int) -> np.ndarray:
        """Row indices of ``(video, frames[i], step)``; ``-1`` where absent. ``frames`` any int shape."""
        frames = np.asarray(frames, dtype=np.int64)
        rows = np.flatnonzero((self.video.astype(str) == video) & (self.step == step))
        if rows.size == 0:
            return np.full(frames.shape, -1, dtype=np.int64)
        order = np.argsort(self.frame[rows], kind="stable")
        sorted_frames = self.frame[rows][order]
        pos = np.searchsorted(sorted_frames, frames)
        pos_c = np.clip(pos, 0, len(sorted_frames) - 1)
        hit = sorted_frames[pos_c] == frames
        return np.where(hit, rows[order][pos_c], -1)

    @staticmethod
    def concat(tables: list[MotionTable]) -> MotionTable:
        if not tables:
            raise MotionTableError("no motion tables to concatenate")
        res = {t.metadata.get("resolution") for t in tables}
        if len(res) > 1:
            raise MotionTableError(f"motion tables at different resolutions: {sorted(res)}")
        err = None  # kept where any table has it; NaN (unknown) for the rows of those that do not
        if any(t.err_px is not None for t in tables):
            err = np.concatenate([np.full(len(t), np.nan, np.float32) if t.err_px is None else t.err_px
                                  for t in tables])
        return MotionTable(
            np.concatenate([t.video for t in tables]), np.concatenate([t.frame for t in tables]),
            np.concatenate([t.step for t in tables]), np.concatenate([t.duv for t in tables]),
            np.concatenate([t.valid for t in tables]), dict(tables[0].metadata), err,
        )

    def to_arrow(self) -> pa.Table:
        flat = self.duv.reshape(-1, 8)
        cols = {
            "video": pa.array(self.video.astype(str), type=pa.string()),
            "frame": pa.array(self.frame, type=pa.int64()),
            "step": pa.array(self.step, type=pa.int64()),
        }
        for j, name in enumerate(DUV_COLUMNS):
            cols[name] = pa.array(flat[:, j], type=pa.float32())
        cols["valid"] = pa.array(self.valid, type=pa.bool_())
        if self.err_px is not None:
            cols["err_px"] = pa.array(self.err_px, type=pa.float32())
        meta = {f"{_META_PREFIX}{k}": str(v) for k, v in self.metadata.items()}
        meta.setdefault(f"{_META_PREFIX}library_version", __version__)
        return pa.table(cols).replace_schema_metadata(meta)

    @classmethod
    def from_arrow(cls, table: pa.Table, *, source: str = "motion table") -> MotionTable:
        names = set(table.column_names)
        missing = [c for c in ("video", "frame", "step", *DUV_COLUMNS) if c not in names]
        if missing:
            raise MotionTableError(f"{source}: missing column(s) {', '.join(missing)} "
                                   f"(expected video, frame, step, {', '.join(DUV_COLUMNS)}[, valid])")
        for c in ("video", "frame", "step"):
            nulls = table.column(c).null_count
            if nulls:
                raise MotionTableError(f"{source}: column {c!r} has {nulls} empty value(s)")
        for c in ("frame", "step"):
            col = table.column(c)
            whole = pa.types.is_floating(col.type) and bool(np.all(np.mod(col.to_numpy(), 1) == 0))
            if not (pa.types.is_integer(col.type) or whole):
                raise MotionTableError(f"{source}: column {c!r} is {col.type}, expected integers")
        try:
            video = np.asarray(table.column("video").cast(pa.string()).to_pylist(), dtype=object)
            frame = table.column("frame").to_numpy().astype(np.int64)
            step = table.column("step").to_numpy().astype(np.int64)
            duv = np.stack([table.column(c).to_numpy(zero_copy_only=False).astype(np.float32) for c in DUV_COLUMNS],
                           axis=1).reshape(-1, 4, 2)
            valid = (table.column("valid").to_numpy(zero_copy_only=False).astype(bool) if "valid" in names
                     else np.ones(len(frame), dtype=bool))
            err = (table.column("err_px").cast(pa.float32()).fill_null(float("nan")).to_numpy(zero_copy_only=False)
                   if "err_px" in names else None)
        except (pa.ArrowInvalid, pa.ArrowTypeError, ValueError, TypeError) as e:
            raise MotionTableError(f"{source}: wrong column types ({e})") from None
        if any(v is None for v in video):
            raise MotionTableError(f"{source}: empty video id")
        bad = ~np.isfinite(duv).all(axis=(1, 2)) & valid
        if bad.any():
            i = int(np.flatnonzero(bad)[0])
            raise MotionTableError(f"{source}: non-finite duv in a row marked valid "
                                   f"(video {video[i]}, frame {frame[i]}); mark failures with valid=False")
        if (step <= 0).any():
            raise MotionTableError(f"{source}: step must be positive")
        if err is not None and (err < 0).any():
            raise MotionTableError(f"{source}: negative err_px (an expected error in px is >= 0; NaN = unknown)")
        if (frame < 0).any():
            raise MotionTableError(f"{source}: negative frame index {int(frame.min())}")
        _check_unique(video, frame, step, source)
        raw = table.schema.metadata or {}
        try:
            meta = {k.decode()[len(_META_PREFIX):]: v.decode() for k, v in raw.items()
                    if k.decode().startswith(_META_PREFIX)}
        except UnicodeDecodeError:
            raise MotionTableError(f"{source}: file metadata is not UTF-8 text") from None
        if meta.get("convention", CONVENTION) != CONVENTION:
            raise MotionTableError(f"{source}: convention {meta['convention']!r} is not {CONVENTION!r}")
        res = meta.get("resolution", "240x320").split("x")
        if len(res) != 2 or not all(x.isdigit() and int(x) > 0 for x in res):
            raise MotionTableError(f"{source}: metadata 'resolution' is {meta['resolution'][:20]!r}, expected HxW")
        return cls(video, frame, step, duv, valid, meta, err)


def _check_unique(video: np.ndarray, frame: np.ndarray, step: np.ndarray, source: str) -> None:
    """One row per pair ``(video, frame, step)``: a duplicate would make :meth:`MotionTable.lookup` ambiguous."""
    if len(frame) < 2:
        return
    _, codes = np.unique(video.astype(str), return_inverse=True)
    order = np.lexsort((step, frame, codes))
    keys = np.stack([codes[order], frame[order], step[order]], axis=1)
    dup = np.flatnonzero((keys[1:] == keys[:-1]).all(axis=1))
    if dup.size:
        i = order[dup[0]]
        raise MotionTableError(f"{source}: {dup.size} duplicate row(s), e.g. video {video[i]}, frame {frame[i]}, "
                               f"step {step[i]}")


def write_motion_table(path: str | os.PathLike, table: MotionTable) -> None:
    """Write ``table`` to Parquet at ``path`` atomically."""
    with atomic_path(path) as tmp:
        pq.write_table(table.to_arrow(), tmp, compression="zstd")


def read_motion_table(path: str | os.PathLike) -> MotionTable:
    """Read and validate a motion table.

    Raises:
        MotionTableError: missing file, not Parquet, wrong columns, non-finite valid rows, wrong convention.
    """
    p = Path(path)
    if not p.is_file():
        raise MotionTableError(f"{p}: no such motion table")
    try:
        table = pq.read_table(p)
    except (pa.ArrowInvalid, OSError) as e:
        why = first_line(e).replace(f"Could not open Parquet input source '{p}': ", "")  # the path is said once
        raise MotionTableError(f"{p}: not a Parquet motion table ({why[:80]})") from None
    return MotionTable.from_arrow(table, source=str(p))


def motion_table_path(db: str | os.PathLike, estimator: str, step: int) -> Path:
    """Where ``endomotion estimate`` writes the table of ``estimator`` at frame step ``step`` by default.

    Returns:
        ``db/motion_<estimator>_step<step>.parquet``.
    """
    return Path(db) / f"motion_{estimator}_step{int(step)}.parquet"


def find_motion_tables(db: str | os.PathLike, step: int) -> list[Path]:
    """The motion tables of any estimator at ``step`` in ``db`` (:func:`motion_table_path` names), sorted by name."""
    return sorted(Path(db).glob(motion_table_path(".", "*", step).name))
