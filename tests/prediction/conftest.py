import json

import pytest

from endomotion.data.prepare import PrepareConfig, prepare
from endomotion.data.synth import SynthConfig, synthesize


@pytest.fixture(scope="session")
def pred_db(tmp_path_factory):
    """Three synthetic policy videos (4 s, 426x240), split train/train/val, with truth (step 2 and 5)."""
    d = tmp_path_factory.mktemp("preddb")
    for step, sub in ((2, "v2"),):
        synthesize(d / sub, videos=3, seconds=4.0, seed=11, config=SynthConfig(size=(240, 426), seconds=4.0, step=step))
    split = d / "split.json"
    split.write_text(json.dumps({"train": ["synth_000", "synth_001"], "val": ["synth_002"]}))
    prepare([d / "v2"], d / "db", PrepareConfig(split_file=str(split)))
    return d / "db"


# tiny, fast settings: N=4 recall frames 2 apart at 48x64 input
TINY = dict(backbone="resnet18", input_size=[48, 64], recall=4, preview=1, dn=2, dc=2, sampler="uniform",
            targets="truth", epochs=1, batch_size=8, lr=1e-3, milestones=[100], num_workers=0, precision="32",
            accelerator="cpu", devices=1, progress_bar=False, monitor="val/mpd")
