"""Shared fixtures (paths to the test data beside the checkout, skipped with a reason when absent; tiny DBs) and
helpers used by several folders."""

from __future__ import annotations

from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
SHARED_DATA = (REPO / ".." / "shared" / "data").resolve()


@pytest.fixture(scope="session")
def endo_mp4() -> Path:
    p = SHARED_DATA / "endo.mp4"
    if not p.is_file():
        pytest.skip(f"test clip not found at {p} (expected ../shared/data/endo.mp4 beside the checkout)")
    return p


@pytest.fixture(scope="session")
def endo_crops():
    import numpy as np

    p = SHARED_DATA / "endo_crops_240x320.npy"
    if not p.is_file():
        pytest.skip(f"test crops not found at {p} (expected ../shared/data/endo_crops_240x320.npy)")
    return np.load(p)


@pytest.fixture(scope="session")
def tiny_db(tmp_path_factory):
    """Two synthetic policy videos (2 s, 426x240) prepared into a DB with truth."""
    from endomotion.data.prepare import PrepareConfig, prepare
    from endomotion.data.synth import SynthConfig, synthesize

    d = tmp_path_factory.mktemp("tinydb")
    synthesize(d / "v", videos=2, seconds=2.0, seed=5, config=SynthConfig(size=(240, 426), seconds=2.0))
    prepare([d / "v"], d / "db", PrepareConfig(test_fraction=0.0, val_fraction=0.0))
    return d / "db"


@pytest.fixture(scope="session")
def pred_db(tmp_path_factory):
    """Three synthetic policy videos (4 s, 426x240, truth at step 2), split train/train/val."""
    import json

    from endomotion.data.prepare import PrepareConfig, prepare
    from endomotion.data.synth import SynthConfig, synthesize

    d = tmp_path_factory.mktemp("preddb")
    synthesize(d / "v", videos=3, seconds=4.0, seed=11, config=SynthConfig(size=(240, 426), seconds=4.0, step=2))
    split = d / "split.json"
    split.write_text(json.dumps({"train": ["synth_000", "synth_001"], "val": ["synth_002"]}))
    prepare([d / "v"], d / "db", PrepareConfig(split_file=str(split)))
    return d / "db"


# tiny, fast predictor settings: N=4 recall frames 2 apart at 48x64 input
TINY = dict(backbone="resnet18", input_size=[48, 64], recall=4, preview=1, dn=2, dc=2, sampler="uniform",
            targets="truth", epochs=1, batch_size=8, lr=1e-3, milestones=[100], num_workers=0, precision="32",
            accelerator="cpu", devices=1, progress_bar=False, monitor="val/mpd")


def last_motion_predictor(recall: int = 4, backbone: str = "resnet18"):
    """A history predictor wired by hand to output its last input motion (Taylor O(0)), ignoring the frames:
    a known answer for the history plumbing (ReLUs pass ``[d, -d]``, the head takes their difference)."""
    import torch

    from endomotion.prediction.model import MotionPredictor

    m = MotionPredictor(backbone, recall, 1, history=True).eval()
    k = 8 * (recall - 1)
    with torch.no_grad():
        for p in list(m.history_net.parameters()) + list(m.head.parameters()):
            p.zero_()
        l1, l2 = m.history_net[0], m.history_net[2]
        eye = torch.eye(8)
        l1.weight[:8, k - 8 :] = eye
        l1.weight[8:16, k - 8 :] = -eye
        l2.weight[:16, :16] = torch.eye(16)
        h1, h2 = m.head[0], m.head[2]
        f = h1.in_features - l2.out_features  # image features come first
        h1.weight[:16, f : f + 16] = torch.eye(16)
        h2.weight[:, :8] = eye
        h2.weight[:, 8:16] = -eye
    return m


class MeanShift:
    """A cheap, exact-answer estimator: duv_x = 100 * (mean(img_tn) - mean(img_t)); picklable."""

    name = "meanshift"

    def estimate(self, img_t, img_tn):
        import torch

        from endomotion.estimation.base import EstimatorOutput

        d = (img_tn.mean(dim=(1, 2, 3)) - img_t.mean(dim=(1, 2, 3))) * 100
        duv = torch.zeros(len(d), 4, 2)
        duv[..., 0] = d[:, None]
        return EstimatorOutput(duv, torch.ones(len(d), dtype=torch.bool))


@pytest.fixture(autouse=True, scope="session")
def _private_cache(tmp_path_factory):
    """Caches the library writes (the live loop's exported image branch) go to a temporary folder, not ~/.cache."""
    import os

    old = os.environ.get("XDG_CACHE_HOME")
    os.environ["XDG_CACHE_HOME"] = str(tmp_path_factory.mktemp("cache"))
    yield
    if old is None:
        os.environ.pop("XDG_CACHE_HOME", None)
    else:
        os.environ["XDG_CACHE_HOME"] = old
