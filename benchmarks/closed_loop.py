"""Closed loop: the four camera controllers of ``endomotion drive`` on the same simulated operations, one table.

Runs ``learned`` (the live assistant of --checkpoint), ``scripted`` (the world's own camera assistant, the teacher),
``reactive`` (a tip-centring servo given the tip) and ``static`` on the same seeds, each operation --seconds long,
and prints one Markdown table: per controller and figure the mean over seeds with a 95 % t-interval over seeds
(``mean [lo, hi]``; n = the number of seeds), and the issue's checks of the learned controller against the scripted
one per seed (docs/closed-loop.md). ``--doc FILE`` also writes the table, with its command and machine, between the
``<!-- closed-loop:begin -->`` / ``<!-- closed-loop:end -->`` markers of FILE.

    python benchmarks/closed_loop.py --checkpoint runs/demo/run/predictor.pt [--seeds 0 1 2 3 4] [--seconds 60]
        [--out DIR] [--doc docs/closed-loop.md] [--controllers learned scripted reactive static]
"""

from __future__ import annotations

import argparse
import json
import math
import re
import shlex
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import machine_header, md_table

FIGURES = ("tip_in_view", "tip_central", "centring_error", "shaking", "path_px", "moves_per_min")
BEGIN, END = "<!-- closed-loop:begin -->", "<!-- closed-loop:end -->"


def interval(x: list[float]) -> tuple[float, float, float]:
    """Mean and 95 % t-interval over seeds (the mean itself twice for one seed)."""
    from scipy import stats

    a = np.asarray(x, dtype=np.float64)
    m = float(a.mean())
    if a.size < 2:
        return m, m, m
    h = float(stats.t.ppf(0.975, a.size - 1) * a.std(ddof=1) / math.sqrt(a.size))
    return m, m - h, m + h


def fmt(x: list[float], digits: int = 3, share: bool = False) -> str:
    m, lo, hi = interval(x)
    lo, hi = max(lo, 0.0), min(hi, 1.0) if share else hi  # every figure is >= 0, shares <= 1
    return f"{m:.{digits}f} [{lo:.{digits}f}, {hi:.{digits}f}]"


def checks(runs: dict[str, list[dict]]) -> list[str]:
    """The issue's targets of ``learned`` against ``scripted``, where both ran."""
    if "learned" not in runs or "scripted" not in runs:
        return []
    L, S = runs["learned"], runs["scripted"]
    ok_view = all(a["tip_in_view"] >= 0.99 and a["tip_in_view"] >= b["tip_in_view"] - 0.005 for a, b in zip(L, S))
    mean = lambda rs, k: float(np.mean([r[k] for r in rs]))
    yes = lambda ok: "yes" if ok else "no"
    p99 = [r["latency_ms"]["p99"] for r in L if r.get("latency_ms")]
    wall = [r["timing"]["loop_s"] * 60.0 / r["seconds"] for r in L]
    out = [
        f"- tip_in_view >= 0.99 and >= scripted's - 0.005 on every seed: {'yes' if ok_view else 'no'} "
        f"(learned {[round(r['tip_in_view'], 3) for r in L]}, scripted {[round(r['tip_in_view'], 3) for r in S]})",
        f"- mean centring_error <= scripted's: {yes(mean(L, 'centring_error') <= mean(S, 'centring_error'))} "
        f"({mean(L, 'centring_error'):.3f} vs {mean(S, 'centring_error'):.3f})",
        f"- mean shaking <= scripted's: {'yes' if mean(L, 'shaking') <= mean(S, 'shaking') else 'no'} "
        f"({mean(L, 'shaking'):.3f} vs {mean(S, 'shaking'):.3f})",
    ]
    if p99:
        out.append(f"- latency p99 <= 50 ms: {'yes' if max(p99) <= 50 else 'no'} (max over seeds {max(p99):.1f} ms)")
    out.append(f"- a 60 s learned drive <= 180 s: {'yes' if max(wall) <= 180 else 'no'} (loop, scaled to 60 s: "
               f"max {max(wall):.1f} s)")
    return out


def table(runs: dict[str, list[dict]]) -> str:
    header = ["controller", "n", *FIGURES, "latency p50 / p99 ms", "loop / real time"]
    rows = []
    for c, rs in runs.items():
        lat = [r["latency_ms"] for r in rs if r.get("latency_ms")]
        rows.append([c, len(rs), *[fmt([r[k] for r in rs], 1 if k in ("path_px", "moves_per_min") else 3,
                                       share=k.startswith("tip_")) for k in FIGURES],
                     (f"{np.mean([x['p50'] for x in lat]):.1f} / {np.mean([x['p99'] for x in lat]):.1f}"
                      if lat else "-"),
                     f"{np.mean([r['timing']['realtime_factor'] for r in rs]):.2f}"])
    return md_table(header, rows)


def main(argv=None) -> int:
    from endomotion.drive.run import DriveConfig, drive

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--checkpoint", help="the learned controller's predictor.pt (without it: no learned row)")
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2, 3, 4])
    ap.add_argument("--seconds", type=float, default=60.0)
    ap.add_argument("--controllers", nargs="+", default=["learned", "scripted", "reactive", "static"])
    ap.add_argument("--backend", default="onnxruntime", choices=["torch", "onnxruntime"])
    ap.add_argument("--out", type=Path, help="keep every drive's files in OUT/CONTROLLER_SEED")
    ap.add_argument("--json", type=Path, help="write every drive's drive.json content here (a list)")
    ap.add_argument("--doc", type=Path, help="write the table between the closed-loop markers of this Markdown file")
    args = ap.parse_args(argv)
    controllers = [c for c in args.controllers if c != "learned" or args.checkpoint]
    if len(controllers) < len(args.controllers):
        print("no --checkpoint: the learned controller is left out", file=sys.stderr)

    runs: dict[str, list[dict]] = {c: [] for c in controllers}
    t0 = time.perf_counter()
    for seed in args.seeds:
        for c in controllers:
            cfg = DriveConfig(controller=c, seed=seed, seconds=args.seconds, backend=args.backend)
            out = args.out / f"{c}_{seed}" if args.out else None
            res = drive(cfg, checkpoint=args.checkpoint if c == "learned" else None, out=out, overwrite=True)
            runs[c].append(res.summary)
            m = res.summary
            print(f"{c:9s} seed {seed}: tip in view {m['tip_in_view']:.3f}, centring {m['centring_error']:.3f}, "
                  f"shaking {m['shaking']:.3f}, loop {m['timing']['loop_s']:.1f} s", file=sys.stderr, flush=True)
    total = time.perf_counter() - t0
    cmd = "python benchmarks/closed_loop.py " + " ".join(shlex.quote(a) for a in (argv or sys.argv[1:]))
    text = "\n".join([
        f"Command: `{cmd}` ({len(args.seeds)} seeds x {args.seconds:g} s, seeds {args.seeds}; {total:.0f} s in all)",
        "",
        f"{machine_header()}",
        "",
        "Mean over seeds [95 % t-interval over seeds, clipped to the figure's range].",
        "",
        table(runs),
        "",
        *checks(runs),
    ])
    print(text)
    if args.json:
        args.json.write_text(json.dumps([r for rs in runs.values() for r in rs], indent=1) + "\n")
    if args.doc:
        doc = args.doc.read_text()
        if BEGIN not in doc or END not in doc:
            raise SystemExit(f"{args.doc} has no {BEGIN} ... {END} markers")
        new = re.sub(re.escape(BEGIN) + ".*?" + re.escape(END), lambda _: f"{BEGIN}\n{text}\n{END}", doc,
                     flags=re.S)
        args.doc.write_text(new)
    return 0


if __name__ == "__main__":
    sys.exit(main())
