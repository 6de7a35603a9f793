"""Estimator benchmark (Table 1 of Huber et al. 2022 on synthetic ground truth): deep vs SIFT vs MAGSAC vs ORB
(vs LoFTR with --loftr-weights). A thin wrapper of `endomotion bench-estimators`:

    python benchmarks/estimators.py [--pairs 600] [--videos 8] [--weights F] [--loftr-weights F] [--out DIR]
"""

import sys

from endomotion.cli import main

if __name__ == "__main__":
    sys.exit(main(["bench-estimators", *sys.argv[1:]]))
