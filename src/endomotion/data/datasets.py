"""Dataset conventions: which files are videos, their ids, excluded videos, and AutoLaparo labels.

============ ============================ ================== ==============
dataset      files                        excluded (paper)   default crop
============ ============================ ================== ==============
cholec80     ``videoNN.mp4``              22, 40, 65, 80     ``auto``
heichole     ``Hei-CholeNN.mp4`` (any)    19, 21, 23         ``auto``
autolaparo   Task-2 clips ``NN.mp4``      --                 ``none``
generic      any video PyAV reads         --                 ``auto``
============ ============================ ================== ==============

The video id is the file's stem. AutoLaparo clip numbers are the digits of the stem (1-based), matched to
``laparoscope_motion_label.csv`` (columns ``Clip``, ``Label``) or the official release's tab-separated
``camera_motion_label.txt`` (second column is the label).
"""

from __future__ import annotations

import csv
import re
from dataclasses import dataclass
from pathlib import Path

from ..errors import EndomotionError, UsageError
from ..io.video import VIDEO_SUFFIXES

__all__ = ["DATASETS", "DatasetSpec", "discover_videos", "AUTOLAPARO_LABELS", "read_autolaparo_labels",
           "find_label_file", "video_number"]

AUTOLAPARO_LABELS = {0: "static", 1: "up", 2: "down", 3: "left", 4: "right", 5: "zoom_in", 6: "zoom_out"}
"""AutoLaparo Task-2 label ids and their names (our motion class names)."""


@dataclass(frozen=True)
class DatasetSpec:
    name: str
    excluded: frozenset[int] = frozenset()
    default_crop: str = "auto"
    pattern: str | None = None  # regex on the stem; files not matching are ignored


DATASETS: dict[str, DatasetSpec] = {
    "cholec80": DatasetSpec("cholec80", frozenset({22, 40, 65, 80}), "auto", r"^video\d+$"),
    "heichole": DatasetSpec("heichole", frozenset({19, 21, 23}), "auto", None),
    "autolaparo": DatasetSpec("autolaparo", frozenset(), "none", r"\d+"),
    "generic": DatasetSpec("generic"),
}


def video_number(stem: str) -> int | None:
    """The last run of digits in a file stem (``video07`` -> 7, ``Hei-Chole12`` -> 12), or None."""
    m = re.findall(r"\d+", stem)
    return int(m[-1]) if m else None


def discover_videos(inputs: list[str | Path], dataset: str = "generic") -> list[tuple[str, Path]]:
    """Video files under ``inputs`` (files and folders, recursively), as ``(video_id, path)`` sorted by id.

    Raises:
        UsageError: unknown dataset, a missing input, or two videos with the same id.
        EndomotionError: no video found.
    """
    if dataset not in DATASETS:
        raise UsageError(f"unknown dataset {dataset!r} (choose from {', '.join(DATASETS)})")
    spec = DATASETS[dataset]
    found: dict[str, Path] = {}
    for inp in inputs:
        p = Path(inp)
        if not p.exists():
            raise UsageError(f"{p}: no such file or directory")
        files = [p] if p.is_file() else sorted(f for f in p.rglob("*")
                                               if f.suffix.lower() in VIDEO_SUFFIXES and f.is_file())
        for f in files:
            stem = f.stem
            if p.is_dir() and stem.startswith("."):
                continue
            if spec.pattern and not re.search(spec.pattern, stem) and not p.is_file():
                continue
            num = video_number(stem)
            if num is not None and num in spec.excluded:
                continue
            if stem in found and found[stem].resolve() != f.resolve():
                raise UsageError(f"two videos have the id {stem!r}: {found[stem]} and {f}")
            found[stem] = f
    if not found:
        raise EndomotionError(f"no video files found in {', '.join(map(str, inputs))} "
                              f"(looked for {', '.join(VIDEO_SUFFIXES)})")
    return sorted(found.items())


def find_label_file(inputs: list[str | Path]) -> Path | None:
    """An AutoLaparo label file in (or beside) the inputs, if any."""
    names = ("laparoscope_motion_label.csv", "camera_motion_label.txt")
    for inp in inputs:
        p = Path(inp)
        for d in ([p] if p.is_dir() else []) + [p.parent, p.parent.parent]:
            for n in names:
                if (d / n).is_file():
                    return d / n
    return None


def read_autolaparo_labels(path: str | Path) -> dict[int, int]:
    """Clip number (1-based) -> label id (0..6) from either AutoLaparo label format.

    Raises:
        EndomotionError: unreadable file, wrong columns, a label outside 0..6.
    """
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8-sig")
    except OSError as e:
        raise EndomotionError(f"{p}: cannot read labels ({e.strerror})") from None
    labels: dict[int, int] = {}
    if p.suffix.lower() == ".csv":
        rows = list(csv.DictReader(text.splitlines()))
        if not rows or not {"Clip", "Label"} <= set(rows[0].keys()):
            raise EndomotionError(f"{p}: expected columns Clip, Label")
        pairs = [(r["Clip"], r["Label"]) for r in rows]
    else:
        pairs = []
        for line in text.splitlines():
            parts = line.strip().split("\t") if "\t" in line else line.split()
            if len(parts) < 2 or not parts[1].strip().lstrip("-").isdigit():
                continue  # header or blank
            pairs.append((parts[0], parts[1]))
    for clip, lab in pairs:
        try:
            c = video_number(str(clip))
            v = int(str(lab).strip())
        except ValueError:
            raise EndomotionError(f"{p}: malformed row {clip!r}, {lab!r}") from None
        if c is None or v not in AUTOLAPARO_LABELS:
            raise EndomotionError(f"{p}: label {lab!r} of clip {clip!r} is not one of 0..6")
        labels[c] = v
    if not labels:
        raise EndomotionError(f"{p}: no labels found")
    return labels
