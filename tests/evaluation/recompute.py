"""The independent recomputation the tests use (``tests/test_demo.py``): a thin wrapper of
:func:`endomotion.evaluation.recompute.check_evaluation`, which rebuilds the scored sequences from the DB and the
raw motion tables (never from ``per_sequence.parquet``) and raises on any disagreement with the evaluation's files.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pyarrow.parquet as pq

from endomotion.evaluation.recompute import check_evaluation


def recompute(db: Path, motion: Path, per_sequence: Path, dn: int | None = None) -> dict[str, np.ndarray]:
    """Check the evaluation beside ``per_sequence`` (raises
    :class:`~endomotion.evaluation.recompute.RecomputeMismatch`), and return ``sigma`` and, in the row order of
    ``per_sequence``: anchor, onset, still, and the MPD of every baseline (arrays). ``dn`` is read from
    ``results.json`` (the argument is kept for old callers and must agree)."""
    rec = check_evaluation(Path(per_sequence).parent, db=db, motion=motion)
    rows = pq.read_table(per_sequence).to_pydict()
    pos = {k: i for i, k in enumerate(rec.keys())}
    at = np.array([pos[(str(v), int(f))] for v, f in zip(rows["video"], rows["frame"])], dtype=np.int64)
    if dn is not None:
        frame_step = np.diff(np.sort(rec.frame[rec.video == rec.video[0]])) if len(rec.frame) > 1 else []
        assert len(frame_step) == 0 or int(frame_step.min()) % int(dn) == 0
    return {"sigma": rec.sigma, **{k: v[at] for k, v in rec.subsets.items()}, **{k: v[at] for k, v in rec.mpd.items()}}
