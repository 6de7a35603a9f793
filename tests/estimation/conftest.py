import pytest

from endomotion.data.prepare import PrepareConfig, prepare
from endomotion.data.synth import SynthConfig, synthesize


@pytest.fixture(scope="session")
def tiny_db(tmp_path_factory):
    """Two synthetic policy videos (2 s, 426x240) prepared into a DB with truth."""
    d = tmp_path_factory.mktemp("tinydb")
    synthesize(d / "v", videos=2, seconds=2.0, seed=5, config=SynthConfig(size=(240, 426), seconds=2.0))
    prepare([d / "v"], d / "db", PrepareConfig(test_fraction=0.0, val_fraction=0.0))
    return d / "db"
