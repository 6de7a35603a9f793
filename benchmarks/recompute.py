"""Recompute an evaluation's figures independently and check its files against them.

    python benchmarks/recompute.py DEMO_DIR          # a demo folder: evaluation/, vs_estimator/, real_footage/
    python benchmarks/recompute.py EVAL_DIR [--db DB] [--motion TABLE] [--history | --no-history]

The scored sequences are rebuilt from the DB (splits and frame counts of manifest.json, the spec of results.json)
and the raw motion tables, never from per_sequence.parquet; σ, the subsets, zero, Taylor O(0)/O(1)/O(2) and the
Kalman filter (refitted) are recomputed from them and compared with results.json and per_sequence.parquet
(:mod:`endomotion.evaluation.recompute`). Exit code 1 and every disagreement listed on a mismatch.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path


def _targets(folder: Path, db: Path | None, motion: Path | None) -> list[tuple[Path, dict]]:
    """(evaluation folder, check_evaluation's options) of a demo folder (its summary.json: also its real-footage
    check, on the clip's own DB with the baselines fitted on the demo DB) or of one evaluation folder, and of the
    further evaluations in its sub-folders."""
    summary = folder / "summary.json"
    real = None
    if summary.is_file():
        s = json.loads(summary.read_text())
        real = folder / "real" / "db"
        folder, db, motion = Path(s["evaluation"]), db or Path(s["db"]), motion or Path(s["motion"])
    if not (folder / "results.json").is_file():
        raise SystemExit(f"{folder}: no results.json (and no demo summary.json)")
    subs = sorted(p.parent for p in folder.glob("*/results.json") if (p.parent / "per_sequence.parquet").is_file())
    out = []
    for f in [folder, *subs]:
        if f.name == "real_footage" and real is not None:
            out.append((f, {"db": real, "motion": next(real.glob("motion_*_step5.parquet")), "fit_db": db,
                            "fit_motion": motion}))
        else:
            out.append((f, {"db": db, "motion": motion}))
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("folder", type=Path, help="a demo folder (summary.json) or an evaluation folder (results.json)")
    ap.add_argument("--db", type=Path, help="the frame store (default: results.json's db)")
    ap.add_argument("--motion", type=Path, help="the estimator's motion table (default: config.yaml's, in the DB)")
    ap.add_argument("--history", action=argparse.BooleanOptionalAction, default=None,
                    help="whether the scored sequences needed all recall motions (default: results.json spec)")
    a = ap.parse_args(argv)
    from endomotion.errors import EvaluationError
    from endomotion.evaluation.recompute import check_evaluation

    failed = 0
    for folder, opts in _targets(a.folder, a.db, a.motion):
        try:
            rec = check_evaluation(folder, history=a.history, **opts)
        except EvaluationError as e:
            failed += 1
            print(f"MISMATCH {e}", file=sys.stderr)
            continue
        res = json.loads((folder / "results.json").read_text())
        means = ", ".join(f"{b} {v[rec.subsets['anchor']].mean():.2f} px" for b, v in rec.mpd.items()) \
            if rec.subsets["anchor"].any() else "no means"
        print(f"ok {folder}: {'; '.join(rec.checks)}")
        print(f"   target {res['target']}, {int(rec.subsets['anchor'].sum())} anchors: {means}")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
