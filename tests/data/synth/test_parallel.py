"""Videos rendered in worker processes are those rendered one by one (the same ground truth byte for byte, the same
frames after decoding: the H.264 bytes may differ with the encoder's threading), and `synthesize` reuses them."""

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
    b, a = _digests(tmp_path / "b"), _digests(tmp_path / "a")
    assert {k: v for k, v in b.items() if k.startswith("synth") and not k.endswith(".mp4")} == \
        {k: v for k, v in a.items() if not k.endswith(".mp4")}
    import numpy as np

    from endomotion.io.video import iter_frames

    for k in ("synth_000.mp4", "synth_001.mp4"):
        fa, fb = list(iter_frames(tmp_path / "a" / k)), list(iter_frames(tmp_path / "b" / k))
        assert len(fa) == len(fb) and max(np.abs(x.astype(int) - y).mean() for x, y in zip(fa, fb)) < 1.0
    assert render_parallel(tmp_path / "b", [("synth", 4, 2)], cfg, workers=2) == []
