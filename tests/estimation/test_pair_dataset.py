"""Frame-pair dataset and sampler over still segments: deterministic keys, gaps, both orders, per-epoch draws."""

from __future__ import annotations

import torch

from endomotion.estimation.pair_dataset import PairSampler, StillPairDataset
from endomotion.io.store import FrameStore


def test_still_pair_dataset_and_sampler(db):
    segs = [("still_a", 2, 15)]
    ds = StillPairDataset(db, segs, max_gap=5, seed=3)
    assert len(ds) == 14
    item = ds[123]
    assert item.shape == (2, 3, 240, 320) and item.dtype == torch.uint8
    assert torch.equal(item, ds[123])                              # deterministic per key
    pairs = [ds.pair_indices(k) for k in range(300)]
    assert all(v == "still_a" and 2 <= f1 <= 15 and 2 <= f2 <= 15 and 1 <= abs(f1 - f2) <= 5 for v, f1, f2 in pairs)
    assert any(f1 > f2 for _, f1, f2 in pairs) and any(f1 < f2 for _, f1, f2 in pairs)   # both orders
    store = FrameStore(db)
    v, f1, f2 = ds.pair_indices(7)
    assert torch.equal(ds[7], torch.from_numpy(store.read(v, [f1, f2])).permute(0, 3, 1, 2))

    s = PairSampler(10, seed=1)
    k0 = list(s)
    assert len(k0) == 10 and k0 == list(s)
    s.set_epoch(1)
    assert list(s) != k0
    fixed = PairSampler(10, seed=1, fixed=True)
    fixed.set_epoch(5)
    assert list(fixed) == k0
    assert list(PairSampler(10, seed=1, rank=1, world_size=2)) != list(PairSampler(10, seed=1, rank=0, world_size=2))

    loader = torch.utils.data.DataLoader(ds, batch_size=4, sampler=PairSampler(8, seed=0))
    batch = next(iter(loader))
    assert batch.shape == (4, 2, 3, 240, 320)


def test_one_frame_segment_gives_a_static_pair(db):
    ds = StillPairDataset(db, [("still_a", 4, 4)])
    v, f1, f2 = ds.pair_indices(0)
    assert f1 == f2 == 4
