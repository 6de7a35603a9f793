"""Exported models vs torch in one run: latency at batch 1 on the CPU (onnxruntime and TorchScript against the
torch module, same thread count) and the parity of their outputs.

* predictor: the demo's size, ResNet-18, N = 14, M = 1 at 96x128 with history and residual O(1) (random weights
  unless --checkpoint: the cost does not depend on them); one call ``model(clip, history)``;
* estimator: the shipped checkpoint, ``DeepEstimator.estimate`` of one 240x320 pair (resized to the network's
  120x160 inside, as the torch path does) and the network alone at 120x160.

    python benchmarks/export.py [--threads 2] [--repeats 60] [--checkpoint predictor.pt] [--out DIR]

Torch runs float32 (no autocast) in inference mode; onnxruntime on its CPU provider with ``--threads`` intra-op
threads; torch with ``torch.set_num_threads(--threads)``. Timings interleave the backends in rounds (a neighbour's
load falls on all of them alike); the table gives medians and minima (the minimum is the figure least disturbed
by other jobs on shared cores) and their ratios to torch.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import machine_header, md_table

from endomotion.deploy import export_model, load_exported
from endomotion.estimation.deep import load_estimator
from endomotion.estimation.registry import default_estimator_path
from endomotion.geometry import mean_pairwise_distance
from endomotion.prediction.checkpoint import save_predictor
from endomotion.prediction.model import MotionPredictor

SHARED = Path(__file__).resolve().parents[1] / ".." / "shared" / "data" / "endo_crops_240x320.npy"


def time_interleaved(fns: dict, repeats: int, warmup: int = 5, rounds: int = 6) -> dict[str, list[float]]:
    """``{name: [ms per call]}``: ``warmup`` calls each, then ``rounds`` rounds of ``repeats / rounds`` calls of
    each function in turn."""
    for f in fns.values():
        for _ in range(warmup):
            f()
    out: dict[str, list[float]] = {k: [] for k in fns}
    per = max(1, repeats // rounds)
    for _ in range(rounds):
        for k, f in fns.items():
            for _ in range(per):
                t = time.perf_counter()
                f()
                out[k].append(1e3 * (time.perf_counter() - t))
    return out


def frames(n: int) -> torch.Tensor:
    """``n + 1`` consecutive real frames at 240x320 (the test crops), else smooth random texture."""
    if SHARED.is_file():
        return torch.from_numpy(np.load(SHARED)[: n + 1]).permute(0, 3, 1, 2).float() / 255
    g = torch.Generator().manual_seed(0)
    x = torch.rand(n + 1, 3, 30, 40, generator=g)
    return torch.nn.functional.interpolate(x, size=(240, 320), mode="bicubic", align_corners=False).clamp(0, 1)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--threads", type=int, default=2, help="intra-op threads of every backend")
    p.add_argument("--repeats", type=int, default=60, help="timed calls per backend and model")
    p.add_argument("--checkpoint", type=Path, help="a predictor checkpoint (default: the demo's shape, random)")
    p.add_argument("--out", type=Path, help="write results.json here")
    a = p.parse_args(argv)
    torch.set_num_threads(a.threads)
    print(machine_header())
    tmp = Path(tempfile.mkdtemp(prefix="bench_export_"))
    rows, results = [], {}

    # -- predictor
    if a.checkpoint:
        ckpt = a.checkpoint
    else:
        torch.manual_seed(0)
        model = MotionPredictor("resnet18", 14, 1, history=True, residual=1, fc_init_std=0.05)
        ckpt = save_predictor(tmp / "predictor.pt", model, {"input_size": [96, 128], "dn": 5, "dc": 5})
    from endomotion.prediction.checkpoint import load_predictor

    model, meta = load_predictor(ckpt)
    h, w = meta["input_size"]
    runners = {}
    for fmt in ("onnx", "torchscript"):
        runners[fmt], _ = load_exported(export_model(ckpt, tmp / f"predictor.{fmt}", fmt), threads=a.threads)
    g = torch.Generator().manual_seed(1)
    clip = torch.rand(1, model.recall, 3, h, w, generator=g)
    hist = torch.randn(1, model.recall - 1, 4, 2, generator=g) * 3 if model.history else None

    def torch_pred():
        with torch.inference_mode():
            return model(clip, hist)

    fns = {"torch": torch_pred, "onnxruntime": lambda: runners["onnx"](clip, hist),
           "torchscript": lambda: runners["torchscript"](clip, hist)}
    ms = time_interleaved(fns, a.repeats)
    want = torch_pred()
    label = f"predictor {meta['backbone']} N={model.recall} {h}x{w} history={model.history} residual={model.residual}"
    results["predictor"] = _rows(label, fns, ms, want, rows)

    # -- estimator
    est_path = default_estimator_path()
    torch_est = load_estimator(est_path, amp=None, refine=0, channels_last=True)
    ests = {"torch": torch_est}
    for fmt in ("onnx", "torchscript"):
        ests[fmt], _ = load_exported(export_model(est_path, tmp / f"estimator.{fmt}", fmt), threads=a.threads,
                                     refine=0)
    x = frames(1)
    img_t, img_tn = x[:1], x[1:2]
    fns = {"torch": lambda: torch_est.estimate(img_t, img_tn).duv,
           "onnxruntime": lambda: ests["onnx"].estimate(img_t, img_tn).duv,
           "torchscript": lambda: ests["torchscript"].estimate(img_t, img_tn).duv}
    ms = time_interleaved(fns, a.repeats)
    size = "x".join(map(str, torch_est.input_size))
    results["estimator"] = _rows(f"shipped estimator, estimate() of a 240x320 pair (net at {size})", fns, ms,
                                 fns["torch"](), rows)
    xs = torch.nn.functional.interpolate(x, size=torch_est.input_size, mode="bilinear", align_corners=True)

    def net(m):
        def run():
            with torch.inference_mode():
                return m(xs[:1], xs[1:2])
        return run

    fns = {"torch": net(torch_est.model), "onnxruntime": net(ests["onnx"].model),
           "torchscript": net(ests["torchscript"].model)}
    ms = time_interleaved(fns, a.repeats)
    results["estimator_net"] = _rows(f"shipped estimator, the network alone at {size}", fns, ms, fns["torch"](), rows)

    print(f"\nbatch 1, {a.threads} threads, {a.repeats} calls per backend (ratios to torch of the medians and of "
          "the fastest calls; parity: mean corner distance to torch, px)\n")
    print(md_table(["model", "backend", "median ms", "min ms", "ratio (median)", "ratio (min)", "parity px"], rows))
    if a.out:
        a.out.mkdir(parents=True, exist_ok=True)
        (a.out / "results.json").write_text(json.dumps({"threads": a.threads, "results": results}, indent=2) + "\n")
    return 0


def _rows(label: str, fns: dict, ms: dict, want: torch.Tensor, rows: list) -> dict:
    base, base_min = statistics.median(ms["torch"]), min(ms["torch"])
    out = {}
    for k, f in fns.items():
        med, low = statistics.median(ms[k]), min(ms[k])
        parity = float(mean_pairwise_distance(f().reshape(want.shape), want).mean())
        rows.append([label, k, round(med, 1), round(low, 1), round(med / base, 2), round(low / base_min, 2),
                     f"{parity:.2g}"])
        out[k] = {"median_ms": med, "min_ms": low, "ratio_median": med / base, "ratio_min": low / base_min,
                  "parity_px": parity}
    return out


if __name__ == "__main__":
    sys.exit(main())
