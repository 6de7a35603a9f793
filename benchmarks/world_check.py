"""The real-motion world check on a demo's test videos, from its truth.parquet (sigma from the training split's truth):
median step-to-step correlation <= 0.60, on anchors O(1) >= 1.15x zero and O(2) >= 1.20x O(1), anchors 5-45 %.

    python benchmarks/world_check.py DEMO_DIR/db
"""

import sys

import numpy as np

from endomotion.evaluation.shape import shape_of
from endomotion.evaluation.stats import sigma_of
from endomotion.io.motion_table import MotionTable, read_motion_table
from endomotion.io.store import FrameStore


def main(root: str) -> int:
    db, t = FrameStore(root), read_motion_table(f"{root}/truth.parquet")
    train, test = [e.id for e in db.videos("train")], [e.id for e in db.videos("test")]
    ok = (t.step == 5) & np.isin(t.video.astype(str), train) & t.valid
    sigma = float(sigma_of(t.duv[ok]))
    k = np.isin(t.video.astype(str), test)
    s = shape_of(MotionTable(t.video[k], t.frame[k], t.step[k], t.duv[k], t.valid[k], t.metadata), sigma=sigma)
    good = (s.correlation_median <= 0.60 and s.o1_over_zero >= 1.15 and s.o2_over_o1 >= 1.20
            and 0.05 <= s.anchor_share <= 0.45)
    print(f"{'ok' if good else 'MISSED'} {root}: {len(test)} test videos, sigma {sigma:.2f} px (train truth): "
          f"step corr median {s.correlation_median:.2f} (<= 0.60), O(1)/zero {s.o1_over_zero:.2f} (>= 1.15), "
          f"O(2)/O(1) {s.o2_over_o1:.2f} (>= 1.20), anchors {100 * s.anchor_share:.1f} % (5-45 %)")
    return 0 if good else 1


if __name__ == "__main__":
    sys.exit(main(sys.argv[1]))
