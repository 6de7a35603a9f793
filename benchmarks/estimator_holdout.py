"""Hold-out check of the motion estimators (``endomotion.evaluation.holdout``): synthesise easy, real-texture and
tissue-flap videos with exact truth into FOLDER (reused when the options match), run ``estimate`` per estimator,
score per video and category, and check one estimator against the acceptance criteria:

    python benchmarks/estimator_holdout.py FOLDER [--estimators deep sift magsac orb] [--check deep] [--out DIR]
        [--easy 2] [--textures IMG ...] [--flap-videos 3] [--flap-textures IMG ...] [--seconds 8] [--size 1280x720]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from endomotion.evaluation.holdout import DEFAULT_TEXTURES, SHARED_TEXTURES, HoldoutConfig, format_holdout, run_holdout


def _size(s: str) -> tuple[int, int]:
    w, h = s.lower().split("x")
    return int(h), int(w)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("folder", type=Path, help="where the videos and the frame store are made (and reused)")
    p.add_argument("--estimators", nargs="+", default=["deep", "sift", "magsac", "orb"],
                   help="registry names (endomotion.estimation.registry.ESTIMATORS)")
    p.add_argument("--check", default=None, help="estimator whose figures get the PASS/FAIL criteria")
    p.add_argument("--out", type=Path, default=None, help="write results.json and table.md here")
    p.add_argument("--easy", type=int, default=2, help="procedural videos")
    p.add_argument("--textures", nargs="*", type=Path,
                   default=[SHARED_TEXTURES / t for t in DEFAULT_TEXTURES[:4]], help="one real-texture video each")
    p.add_argument("--flap-videos", type=int, default=3, help="tissue-flap videos (odd ones on --flap-textures)")
    p.add_argument("--flap-textures", nargs="*", type=Path, default=[SHARED_TEXTURES / t for t in DEFAULT_TEXTURES[4:]])
    p.add_argument("--flap", type=float, default=0.3, help="flap area, fraction of the crop region")
    p.add_argument("--flap-px", type=float, default=60.0, help="peak flap displacement, px at 1280 width")
    p.add_argument("--seconds", type=float, default=8.0)
    p.add_argument("--size", type=_size, default=(720, 1280), help="WIDTHxHEIGHT")
    p.add_argument("--seed", type=int, default=2025)
    p.add_argument("--step", type=int, default=5)
    p.add_argument("--device", default="cpu")
    a = p.parse_args(argv)
    cfg = HoldoutConfig(easy=a.easy, textures=[str(t) for t in a.textures], flap_videos=a.flap_videos,
                        flap_textures=[str(t) for t in a.flap_textures], flap=a.flap, flap_px=a.flap_px,
                        seconds=a.seconds, size=a.size, seed=a.seed, step=a.step)
    res = run_holdout(a.folder, a.estimators, cfg, out=a.out, check=a.check, device=a.device)
    print(format_holdout(res))
    return 0 if res.get("check", {}).get("passed", True) else 1


if __name__ == "__main__":
    sys.exit(main())
