"""AutoLaparo label evaluation on a synthetic AutoLaparo-format DB whose labels come from the known motion."""

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
import torch

from endomotion.errors import EndomotionError, StoreError
from endomotion.evaluation.autolaparo import LABELS, classify_labels, evaluate_autolaparo, plot_displacements
from endomotion.geometry import center_displacement, homography_to_duv
from endomotion.io.motion_table import read_motion_table
from endomotion.io.store import FrameStore
from endomotion.prediction.checkpoint import save_predictor
from endomotion.prediction.model import MotionPredictor


def H(tx=0.0, ty=0.0, s=1.0):
    c = torch.tensor([159.5, 119.5], dtype=torch.float64)
    M = torch.eye(3, dtype=torch.float64)
    M[0, 0] = M[1, 1] = s
    M[:2, 2] = c * (1 - s) + torch.tensor([tx, ty], dtype=torch.float64)
    return M


class TestClassify:
    def test_every_label(self):
        duv = homography_to_duv(torch.stack([H(), H(0, -9), H(0, 9), H(-9, 0), H(9, 0), H(s=0.9), H(s=1.1)]), (240, 320))
        assert classify_labels(duv, sigma=1.0).tolist() == [0, 1, 2, 3, 4, 5, 6]
        assert LABELS == ("static", "up", "down", "left", "right", "zoom_in", "zoom_out")


@pytest.fixture(scope="class")
def al_db(pred_db):
    """The synthetic DB relabelled AutoLaparo-style: each clip's label is its true motion at t = 2.4 s."""
    truth = read_motion_table(pred_db / "truth.parquet")
    db = FrameStore(pred_db)
    rows = []
    for e in db.videos():
        t = int(round(2.4 * e.fps)) - 2  # the pair (t, t + dn) ends at the preview frame
        i = truth.lookup(e.id, np.array([t]), 2)[0]
        rows.append((e.id, int(classify_labels(truth.duv[i : i + 1], sigma=1.0)[0])))
    pq.write_table(pa.table({"video": [r[0] for r in rows], "clip": [1, 2, 3], "label": [r[1] for r in rows],
                             "label_name": [LABELS[r[1]] for r in rows]}), pred_db / "labels.parquet")
    yield pred_db
    (pred_db / "labels.parquet").unlink()


class TestEvaluate:
    @pytest.mark.slow
    def test_truth_classifies_perfectly(self, al_db, tmp_path):
        ck = tmp_path / "p.pt"
        save_predictor(ck, MotionPredictor("resnet18", recall=4), {"dn": 2, "input_size": [48, 64], "sigma": 1.0})
        from ..conftest import last_motion_predictor
        ck0 = tmp_path / "o0.pt"
        save_predictor(ck0, last_motion_predictor(recall=4), {"dn": 2, "input_size": [48, 64], "sigma": 1.0})
        res = evaluate_autolaparo(al_db, [ck, ck0], motion=al_db / "truth.parquet", at_seconds=2.4,
                                  names=["r18", "o0"])
        assert res["summary"]["estimator"]["accuracy"] == 1.0  # the "estimator" here is the truth itself
        assert set(res["summary"]) == {"estimator", "taylor_o1", "r18", "o0"}
        # the history predictor gets each clip's own recall motions: it repeats the last one (f - dn -> f)
        truth = read_motion_table(al_db / "truth.parquet")
        last = np.stack([truth.duv[truth.lookup(v, np.array([f - 2]), 2)[0]]
                         for v, f in zip(res["clips"]["video"], res["clips"]["frame"])])
        d = center_displacement(torch.from_numpy(last), (240, 320), normalize=True).numpy()
        np.testing.assert_allclose(res["clips"]["o0_dx"], d[:, 0], atol=1e-4)
        np.testing.assert_allclose(res["clips"]["o0_dy"], d[:, 1], atol=1e-4)
        conf = np.array(res["summary"]["r18"]["confusion"])
        assert conf.shape == (7, 7) and conf.sum() == 3
        plot_displacements(res, tmp_path / "box.png")
        assert (tmp_path / "box.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"

    @pytest.mark.slow
    def test_bad_input(self, al_db, tmp_path):
        ck = tmp_path / "p.pt"
        save_predictor(ck, MotionPredictor("resnet18", recall=4), {"dn": 2, "input_size": [48, 64], "sigma": 1.0})
        with pytest.raises(EndomotionError, match="too few"):
            evaluate_autolaparo(al_db, [ck], motion=al_db / "truth.parquet", at_seconds=30.0)
        with pytest.raises(EndomotionError, match="step 5"):  # no checkpoint: the paper's dn = 5
            evaluate_autolaparo(al_db, [], motion=al_db / "truth.parquet", sigma=1.0)

    def test_no_labels(self, tiny_db):
        with pytest.raises(StoreError, match="labels.parquet"):
            evaluate_autolaparo(tiny_db, [], motion=tiny_db / "truth.parquet")
