"""Videos rendered in worker processes are the files rendered one by one, and `synthesize` then reuses them."""

from __future__ import annotations

import hashlib

from endomotion.data.synth import SynthConfig, synthesize
from endomotion.data.synth.files import render_parallel


def _digests(folder) -> dict[str, str]:
    return {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted(folder.iterdir())}


def test_parallel_is_bit_identical_and_resumed(tmp_path):
    cfg = SynthConfig(size=(120, 160), seconds=1.0)
    serial = synthesize(tmp_path / "a", videos=2, seconds=1.0, seed=4, config=cfg)
    ticks = []
    done = render_parallel(tmp_path / "b", [("synth", 4, 2), ("other", 9, 1)], cfg, workers=2, progress=ticks.append)
    assert sorted(done) == ["other_000", "synth_000", "synth_001"] and ticks[-1] == 3 * cfg.n_frames
    again = synthesize(tmp_path / "b", videos=2, seconds=1.0, seed=4, config=cfg, workers=2)
    assert [v.skipped for v in again] == [True, True] and [v.skipped for v in serial] == [False, False]
    b = _digests(tmp_path / "b")
    assert {k: v for k, v in b.items() if k.startswith("synth")} == _digests(tmp_path / "a")
    assert render_parallel(tmp_path / "b", [("synth", 4, 2)], cfg, workers=2) == []
