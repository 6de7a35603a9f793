"""How predictable is the next camera motion of the synthetic camera assistant, with perfect perception?

Simulates camera-assistant trajectories (``endomotion.data.synth.simulate``: no rendering, seconds per
video), cuts them into the paper's sequences (N = 14 recall + 1 preview frames, dn = dc = 5) and compares,
on anchor sequences (target mean corner norm > sigma of the training trajectories) and on all sequences:

* Taylor O(0)/O(1)/O(2) on the recall motions (``endomotion.prediction.taylor``);
* small MLPs trained with the MPD loss on what a perfect predictor could read from the frames:
  the 13 recall motions ("history"), the active instrument tip's positions in the 14 recall frames
  ("tip"), or both.

This bounds what the image predictor can reach on ``endomotion synth`` data and shows where its information
lies; ``--noise`` adds Gaussian noise (px at 240x320, per corner coordinate) to the recall motions the
methods see, as a stand-in for estimator error (targets stay exact).

    python benchmarks/learnability.py [--train 100] [--test 30] [--noise 0 2]
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch
from torch import nn

from endomotion.data.synth import SynthConfig, ground_truth_duv, simulate, video_seeds
from endomotion.geometry import corner_norm, mean_pairwise_distance
from endomotion.prediction.taylor import taylor

RECALL, DN, DC = 14, 5, 5


def sequences(seed: int, videos: int, cfg: SynthConfig) -> dict[str, torch.Tensor]:
    """Recall motions ``(S, N-1, 4, 2)``, tip positions ``(S, N, 2)`` (crop-normalised, centre 0) and targets
    ``(S, 4, 2)`` of every sequence of ``videos`` simulated trajectories."""
    hist, tips, target = [], [], []
    for s in video_seeds(seed, videos):
        tr = simulate(cfg, s)
        duv = ground_truth_duv(tr.camera, DN, tr.crop_box).astype(np.float32)
        b = tr.crop_box
        tip = np.stack([(tr.focus[:, 0] - b.x0) / b.w - 0.5, (tr.focus[:, 1] - b.y0) / b.h - 0.5], 1)
        for start in range(0, len(duv) - DN * (RECALL - 1), DC):
            frames = start + DN * np.arange(RECALL)
            hist.append(duv[frames[:-1]])
            target.append(duv[frames[-1]])
            tips.append(tip[frames].astype(np.float32))
    return {"hist": torch.from_numpy(np.stack(hist)), "tip": torch.from_numpy(np.stack(tips)),
            "target": torch.from_numpy(np.stack(target))}


def fit_mlp(train: dict, test: dict, inputs: tuple[str, ...], *, epochs: int, seed: int) -> torch.Tensor:
    """Train an MLP ``inputs -> next motion`` with the MPD loss; returns its test predictions ``(S, 4, 2)``."""
    scale = 20.0  # px: inputs and outputs of the motion path in units of W/16 at 320 width

    def features(d: dict) -> torch.Tensor:
        parts = [d["hist"].flatten(1) / scale if k == "hist" else d["tip"].flatten(1) for k in inputs]
        return torch.cat(parts, dim=1)

    torch.manual_seed(seed)
    x, xt = features(train), features(test)
    net = nn.Sequential(nn.Linear(x.shape[1], 256), nn.ReLU(), nn.Linear(256, 256), nn.ReLU(), nn.Linear(256, 8))
    opt = torch.optim.Adam(net.parameters(), lr=1e-3)
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, epochs)
    for _ in range(epochs):
        for j in torch.randperm(len(x)).split(128):
            loss = mean_pairwise_distance(net(x[j]).view(-1, 4, 2) * scale, train["target"][j]).mean()
            opt.zero_grad()
            loss.backward()
            opt.step()
        sched.step()
    with torch.no_grad():
        return net(xt).view(-1, 4, 2) * scale


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--train", type=int, default=100, help="training trajectories (seed 100)")
    ap.add_argument("--test", type=int, default=30, help="test trajectories (seed 300)")
    ap.add_argument("--seconds", type=float, default=30.0)
    ap.add_argument("--epochs", type=int, default=60)
    ap.add_argument("--noise", type=float, nargs="+", default=[0.0], help="px of noise on the recall motions")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    torch.set_num_threads(2)

    cfg = SynthConfig(size=(360, 640), seconds=args.seconds)
    t0 = time.perf_counter()
    train, test = sequences(100, args.train, cfg), sequences(300, args.test, cfg)
    sigma = float(corner_norm(train["target"]).std())
    anchor = corner_norm(test["target"]) > sigma
    print(f"{len(train['target'])} training / {len(test['target'])} test sequences "
          f"({args.train} / {args.test} trajectories of {args.seconds:g} s, "
          f"simulated in {time.perf_counter() - t0:.0f} s); "
          f"sigma {sigma:.2f} px; anchors {anchor.float().mean():.1%} of the test sequences\n")
    print("| noise (px) | method | anchor MPD | vs O(1) | all MPD | vs O(1) |")
    print("|---|---|---|---|---|---|")
    for noise in args.noise:
        g = torch.Generator().manual_seed(args.seed)
        noisy = [{**d, "hist": d["hist"] + noise * torch.randn(d["hist"].shape, generator=g)} for d in (train, test)]
        preds = {f"Taylor O({k})": taylor(noisy[1]["hist"], k)[:, 0] for k in (0, 1, 2)}
        for inputs in (("tip",), ("hist",), ("hist", "tip")):
            preds[f"MLP on {' + '.join(inputs)}"] = fit_mlp(noisy[0], noisy[1], inputs,
                                                            epochs=args.epochs, seed=args.seed)
        err = {k: mean_pairwise_distance(v, test["target"]) for k, v in preds.items()}
        base = err["Taylor O(1)"]
        for k, e in err.items():
            a, al = e[anchor].mean(), e.mean()
            print(f"| {noise:g} | {k} | {a:.2f} ± {e[anchor].std():.2f} | {a / base[anchor].mean() - 1:+.0%} | "
                  f"{al:.2f} ± {e.std():.2f} | {al / base.mean() - 1:+.0%} |", flush=True)


if __name__ == "__main__":
    main()
