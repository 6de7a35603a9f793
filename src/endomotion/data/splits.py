"""Splits by video: test = 20 +- 1 % of frames, then validation = 20 +- 1 % of the remaining frames.

Frames of one video never cross splits. The assignment is a seeded search over video subsets for the
fractions closest to the targets (exact subset-sum is NP-hard; for hundreds of videos a randomised greedy
search with swaps finds a subset within tolerance almost always, and for a handful of videos it enumerates).
"""

from __future__ import annotations

import itertools
import json
from pathlib import Path

import numpy as np

from ..errors import UsageError

__all__ = ["assign_splits", "split_fractions", "read_split_file", "SPLITS"]

SPLITS = ("train", "val", "test")


def _best_subset(ids: list[str], frames: dict[str, int], target: float, rng: np.random.Generator,
                 tries: int = 2000) -> list[str]:
    total = sum(frames[i] for i in ids)
    if total == 0 or target <= 0:
        return []
    goal = target * total
    if len(ids) <= 14:  # enumerate all subsets (<= 16384)
        best, best_err = [], float("inf")
        order = list(rng.permutation(len(ids)))
        for r in range(1, len(ids)):
            for comb in itertools.combinations(order, r):
                err = abs(sum(frames[ids[k]] for k in comb) - goal)
                if err < best_err - 1e-9:
                    best, best_err = [ids[k] for k in comb], err
        return best
    best, best_err = [], float("inf")
    for _ in range(tries):
        perm = [ids[k] for k in rng.permutation(len(ids))]
        acc, chosen = 0, []
        for v in perm:
            if acc + frames[v] <= goal or not chosen:
                chosen.append(v)
                acc += frames[v]
        rest = [v for v in perm if v not in chosen]
        improved = True
        while improved:  # single swaps towards the goal
            improved = False
            for a in list(chosen):
                for b in rest:
                    new = acc - frames[a] + frames[b]
                    if abs(new - goal) < abs(acc - goal):
                        chosen.remove(a)
                        chosen.append(b)
                        rest.remove(b)
                        rest.append(a)
                        acc, improved = new, True
                        break
                if improved:
                    break
        err = abs(acc - goal)
        if err < best_err:
            best, best_err = list(chosen), err
        if best_err <= 0.001 * total:
            break
    return best


def assign_splits(frames: dict[str, int], *, test: float = 0.2, val: float = 0.2, seed: int = 0) -> dict[str, str]:
    """Video id -> ``"train" | "val" | "test"``.

    Args:
        frames: frame count per video.
        test: fraction of all frames for test.
        val: fraction of the remaining (non-test) frames for validation.
        seed: seed of the search (the result is a pure function of ``frames``, fractions and seed).
    """
    if not (0 <= test < 1 and 0 <= val < 1):
        raise UsageError(f"split fractions must lie in [0, 1): test={test}, val={val}")
    ids = sorted(frames)
    rng = np.random.default_rng(seed)
    out = {v: "train" for v in ids}
    test_ids = _best_subset(ids, frames, test, rng) if len(ids) >= 3 else []
    for v in test_ids:
        out[v] = "test"
    rest = [v for v in ids if out[v] == "train"]
    val_ids = _best_subset(rest, frames, val, rng) if len(rest) >= 2 else []
    for v in val_ids:
        out[v] = "val"
    return out


def split_fractions(frames: dict[str, int], splits: dict[str, str]) -> dict[str, float]:
    """Achieved fractions: ``test`` of all frames, ``val`` of the non-test frames, ``train`` of all frames."""
    total = sum(frames.values()) or 1
    by = {s: sum(n for v, n in frames.items() if splits.get(v) == s) for s in SPLITS}
    nontest = (total - by["test"]) or 1
    return {"train": by["train"] / total, "val": by["val"] / nontest, "test": by["test"] / total}


def read_split_file(path: str | Path) -> dict[str, str]:
    """A fixed split: JSON ``{"video01": "train", ...}`` or ``{"train": [...], "val": [...], "test": [...]}``,
    or CSV/TSV lines ``video,split``."""
    p = Path(path)
    if not p.is_file():
        raise UsageError(f"{p}: no such split file")
    text = p.read_text()
    out: dict[str, str] = {}
    if p.suffix.lower() == ".json":
        try:
            d = json.loads(text)
        except json.JSONDecodeError as e:
            raise UsageError(f"{p}: not valid JSON ({e})") from None
        if isinstance(d, dict) and set(d) <= set(SPLITS) and all(isinstance(x, list) for x in d.values()):
            for s, vids in d.items():
                out.update({str(v): s for v in vids})
        elif isinstance(d, dict):
            out = {str(k): str(v) for k, v in d.items()}
        else:
            raise UsageError(f"{p}: expected an object mapping videos to splits")
    else:
        for line in text.splitlines():
            parts = [x.strip() for x in line.replace("\t", ",").split(",")]
            if len(parts) >= 2 and parts[1] in SPLITS:
                out[parts[0]] = parts[1]
    bad = {s for s in out.values() if s not in SPLITS}
    if bad:
        raise UsageError(f"{p}: unknown split name(s) {sorted(bad)} (use train, val, test)")
    if not out:
        raise UsageError(f"{p}: no video assignments found")
    return out
