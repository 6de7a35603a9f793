"""Shared by the visualisation tests: the PNG signature, two Lightning metrics.csv versions and a results.json."""

from __future__ import annotations

from pathlib import Path

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


METRICS_V0 = """epoch,step,train/loss_step,train/loss_epoch,train/mpd_epoch,val/mpd,val/mpd_anchor,val/taylor_o1,val/taylor_o1_anchor,val/taylor_o2,val/taylor_o2_anchor
0,9,2.5,,,,,,,,
0,19,2.1,,,,,,,,
0,19,,,,3.1,4.0,3.5,4.6,3.9,5.2
0,19,,2.3,3.3,,,,,,
1,29,1.9,,,,,,,,
1,39,1.7,,,,,,,,
1,39,,,,2.9,3.8,3.5,4.6,3.9,5.2
1,39,,1.8,3.0,,,,,,
"""
METRICS_V1 = """epoch,step,train/loss_step,val/mpd,val/mpd_anchor,val/taylor_o1,val/taylor_o1_anchor,val/taylor_o2,val/taylor_o2_anchor,train/loss_epoch
2,49,1.5,,,,,,,
2,59,1.4,,,,,,,
2,59,,2.7,3.5,3.5,4.6,3.9,5.2,
2,59,,,,,,,,1.45
"""


def _write_metrics(root: Path) -> list[Path]:
    files = []
    for i, text in enumerate((METRICS_V0, METRICS_V1)):
        f = root / "logs" / f"version_{i}" / "metrics.csv"
        f.parent.mkdir(parents=True)
        f.write_text(text)
        files.append(f)
    return files


def _results() -> dict:
    def m(mean, std, median, base):
        return {"mean": mean, "std": std, "median": median, "vs_taylor_o1": (mean - base) / base}

    return {
        "target": "estimator",
        "sigma": 1.84,
        "split": "test",
        "db": "/data/runs/cholec80_db",
        "library_version": "0.1.0",
        "subsets": {
            "anchor": {"n": 412, "methods": {"taylor_o1": m(5.91, 3.20, 5.10, 5.91), "taylor_o2": m(6.83, 3.95, 5.88, 5.91),
                                             "resnet18": m(4.62, 2.71, 3.95, 5.91)},
                       "wilcoxon": {"taylor_o1 vs resnet18": {"statistic": 10233.0, "p": 1.2e-21},
                                    "taylor_o1 vs taylor_o2": {"statistic": 30512.0, "p": 3.4e-05},
                                    "taylor_o2 vs resnet18": {"statistic": 8120.0, "p": 6.0e-30}}},
            "all": {"n": 2048, "methods": {"taylor_o1": m(3.12, 2.40, 2.51, 3.12), "taylor_o2": m(3.60, 2.90, 2.80, 3.12),
                                          "resnet18": m(2.95, 2.10, 2.33, 3.12)},
                    "wilcoxon": {"taylor_o1 vs resnet18": {"statistic": 801234.0, "p": 2.0e-06}}},
        },
    }
