"""PairMotions: the motions of a sequence's consecutive pairs looked up in a motion table (known answers)."""

import numpy as np
import pytest

from endomotion.errors import MotionTableError
from endomotion.io.motion_table import MotionTable
from endomotion.prediction.data import PairMotions


def table():
    """Video a: pairs at frames 0, 1, 2 (frame 1 invalid) with step 2, and one step-3 row; video b: frame 0."""
    duv = np.arange(5 * 8, dtype=np.float32).reshape(5, 4, 2)
    return MotionTable(["a", "a", "a", "a", "b"], [0, 1, 2, 0, 0], [2, 2, 2, 3, 2], duv,
                       [True, False, True, True, True])


def test_known_answer():
    t = table()
    duv, valid = PairMotions(t, 2)("a", np.array([0, 1, 2, 3]))  # three pairs: frames 0-1, 1-2, 2-3
    assert duv.shape == (3, 4, 2) and duv.dtype == np.float32
    np.testing.assert_array_equal(duv, t.duv[:3])  # the step-3 row of frame 0 is not used
    assert valid.tolist() == [True, False, True]


def test_frames_past_the_table_and_unknown_videos_are_invalid():
    pm = PairMotions(table(), 2)
    duv, valid = pm("a", np.array([2, 3, 4, 5]))
    np.testing.assert_array_equal(duv[0], table().duv[2])
    assert np.isnan(duv[1:]).all() and valid.tolist() == [True, False, False]
    duv, valid = pm("b", np.array([0, 1]))
    np.testing.assert_array_equal(duv[0], table().duv[4])
    assert valid.tolist() == [True]
    duv, valid = pm("nope", np.array([0, 1, 2]))
    assert duv.shape == (2, 4, 2) and np.isnan(duv).all() and not valid.any()


def test_step_must_be_in_the_table():
    with pytest.raises(MotionTableError, match="no pairs with step 5 .*its steps: \\[2, 3\\]"):
        PairMotions(table(), 5)


def test_err_px_known_answer_and_unknown_is_nan():
    t = table()
    t.err_px = np.array([0.4, 3.0, np.nan, 9.0, 0.5], np.float32)  # the step-3 row (9 px) is not used
    pm = PairMotions(t, 2)
    np.testing.assert_array_equal(pm.err("a", np.array([0, 1, 2, 3, 4])), np.float32([0.4, 3.0, np.nan, np.nan]))
    np.testing.assert_array_equal(pm.err("b", np.array([0, 1, 2])), np.float32([0.5, np.nan]))
    assert np.isnan(pm.err("nope", np.array([0, 1, 2]))).all()
    assert np.isnan(PairMotions(table(), 2).err("a", np.array([0, 1, 2]))).all()  # a table without err_px


def test_datamodule_masks_the_sequences_of_large_err_px_pairs(pred_db):
    """A table with err_px: each sequence's items carry its pairs' err_px; with max_target_err_px the
    sequences that need a pair above it are not valid for the loss, the others are; None changes nothing."""
    import torch

    from endomotion.io.motion_table import read_motion_table
    from endomotion.prediction.config import PredictorTrainConfig
    from endomotion.prediction.data import SequenceDataModule
    from endomotion.prediction.module import PredictionModule

    from ..conftest import TINY

    t = read_motion_table(pred_db / "truth.parquet")
    t.err_px = np.where(t.frame % 10 == 4, 2.5, 0.4).astype(np.float32)  # every 5th pair of step 2 is poor
    t.err_px[t.frame == 0] = np.nan                                      # unknown: kept
    valid = {}
    for thr in (None, 1.0):
        c = PredictorTrainConfig(**{**TINY, "targets": "table", "max_target_err_px": thr})
        dm = SequenceDataModule(pred_db, t, c)
        ds = dm.val_dataloader().dataset
        batch = torch.utils.data.default_collate([ds[i] for i in range(len(ds))])
        mod = PredictionModule(c, None, sigma=dm.sigma)
        eye = torch.eye(3, dtype=torch.float64)[None].expand(len(ds), 3, 3)
        valid[thr] = mod.targets(eye, batch)[2]
        frames = batch["frames"][:, :-1]  # (B, 4): the needed pairs' first frames
        poor = ((frames % 10) == 4).any(dim=1)
        assert torch.equal(torch.isnan(batch["pair_err"]), frames == 0)
    assert valid[None].all() and poor.any() and not poor.all()
    assert torch.equal(valid[1.0], ~poor)


def test_datamodule_frame_cache_when_it_fits(pred_db):
    """The train and val frames at the input size are decoded once when they fit frame_cache_mb (the loaders'
    datasets share that cache and give the items of the uncached datasets); 0 turns it off."""
    import torch

    from endomotion.prediction.config import PredictorTrainConfig
    from endomotion.prediction.data import SequenceDataModule

    from ..conftest import TINY

    c = PredictorTrainConfig(**{**TINY, "targets": "truth"})
    dm = SequenceDataModule(pred_db, pred_db / "truth.parquet", c)
    cache = dm.frame_cache()
    assert cache is not None and sorted(cache.frames) == sorted(dm.train_videos + dm.val_videos)
    assert cache.size == tuple(c.input_size) and dm.frame_cache() is cache
    ds = dm.val_dataloader().dataset
    assert ds.cache is cache
    off = SequenceDataModule(pred_db, pred_db / "truth.parquet", PredictorTrainConfig(**{**TINY, "targets": "truth",
                                                                                         "frame_cache_mb": 0}))
    plain = off.val_dataloader().dataset
    assert off.frame_cache() is None and plain.cache is None
    for i in (0, len(ds) - 1):
        a, b = ds[i], plain[i]
        assert torch.equal(a["recall"], b["recall"]) and torch.equal(a["frames"], b["frames"])
        torch.testing.assert_close(a["pair_duv"], b["pair_duv"], rtol=0, atol=0, equal_nan=True)
