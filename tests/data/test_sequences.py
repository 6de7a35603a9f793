"""Sequences, anchors (aligned with the predicted step, sigma from training videos only), samplers."""

import numpy as np
import pytest
import torch

from endomotion.data.sequences import (
    ResizedFrames,
    SequenceDataset,
    SequenceIndex,
    SequenceSpec,
    anchor_mask,
    make_sampler,
    sigma_from_table,
)
from endomotion.errors import MotionTableError, UsageError
from endomotion.io.motion_table import MotionTable
from endomotion.io.store import FrameStore, FrameWriter, VideoEntry


@pytest.fixture(scope="module")
def db(tmp_path_factory, endo_crops):
    root = tmp_path_factory.mktemp("seqdb")
    entries = []
    for v, n in (("a", 120), ("b", 90)):
        with FrameWriter(root / "frames" / f"{v}.jpgs") as w:
            for i in range(n):
                f = endo_crops[i % 20].copy()
                f[:8, :8] = i  # frame index stamp
                w.append(f)
        entries.append(VideoEntry(v, f"{v}.mp4", 25.0, n, "train" if v == "a" else "val"))
    FrameStore.write_manifest(root, entries)
    return root


def table_with_motion(frames_moving: dict[str, list[int]], n: dict[str, int], step=5, k=10.0):
    vids, fr, duv = [], [], []
    for v, nn in n.items():
        for t in range(nn - step):
            vids.append(v)
            fr.append(t)
            d = np.zeros((4, 2), np.float32)
            if t in frames_moving.get(v, []):
                d[:, 0] = k
            duv.append(d)
    return MotionTable(vids, fr, step, np.array(duv), None)


class TestSpecAndIndex:
    def test_paper_defaults(self):
        s = SequenceSpec()
        assert (s.recall, s.preview, s.dn, s.dc, s.length, s.span) == (14, 1, 5, 5, 15, 71)
        assert s.offsets().tolist() == list(range(0, 75, 5))

    def test_index_starts(self, db):
        idx = SequenceIndex.build(FrameStore(db), ["a", "b"], SequenceSpec())
        a = idx.start[idx.video == "a"]
        assert a.tolist() == list(range(0, 120 - 71 + 1, 5))
        assert (idx.start[idx.video == "b"] + 70 < 90).all()
        sh = idx.shifted(3)
        assert (sh.start % 5 == 3).all() and (sh.start + 70 < np.array([sh.frames[v] for v in sh.video])).all()

    def test_no_sequences(self, db):
        with pytest.raises(UsageError, match="no sequences"):
            SequenceIndex.build(FrameStore(db), ["b"], SequenceSpec(recall=30))
        with pytest.raises(UsageError):
            SequenceSpec(dn=0)

    def test_dataset_item(self, db):
        idx = SequenceIndex.build(FrameStore(db), ["a"], SequenceSpec())
        ds = SequenceDataset(db, idx)
        item = ds[2]
        assert item["clip"].shape == (15, 3, 240, 320) and item["clip"].dtype == torch.uint8
        assert item["frames"].tolist() == list(range(10, 85, 5))
        stamps = item["clip"][:, 0, 2, 2].int().tolist()  # JPEG keeps the 8x8 stamp to within a few levels
        assert all(abs(s - f) <= 4 for s, f in zip(stamps, item["frames"].tolist()))

    def test_dataset_item_small_recall_and_pairs(self, db):
        idx = SequenceIndex.build(FrameStore(db), ["a"], SequenceSpec())
        full = SequenceDataset(db, idx)[2]["clip"]
        item = SequenceDataset(db, idx, input_size=(60, 80), pair_range=(10, 14))[2]
        assert item["recall"].shape == (14, 3, 60, 80) and item["pairs"].shape == (5, 3, 240, 320)
        assert torch.equal(item["pairs"], full[10:15])
        assert "clip" not in item


    def test_frame_cache_gives_the_same_items(self, db):
        store = FrameStore(db)
        idx = SequenceIndex.build(store, ["a", "b"], SequenceSpec()).shifted(2)
        cache = ResizedFrames.build(store, ["a", "b"], (48, 64), chunk=7)  # chunks that do not divide a video
        assert cache.frames["a"].shape == (120, 48, 64, 3) and cache.frames["b"].shape == (90, 48, 64, 3)
        assert cache.nbytes == ResizedFrames.bytes_needed(store, ["a", "b"], (48, 64)) == 210 * 48 * 64 * 3
        plain = SequenceDataset(db, idx, input_size=(48, 64), pair_range=(12, 14))
        cached = SequenceDataset(db, idx, input_size=(48, 64), pair_range=(12, 14), cache=cache)
        for i in (0, len(idx) - 1, 7):
            a, b = plain[i], cached[i]
            assert a.keys() == b.keys()
            for k in ("recall", "pairs", "frames"):
                assert torch.equal(a[k], b[k]), k
        with pytest.raises(UsageError, match="frame cache"):
            SequenceDataset(db, idx, input_size=(60, 80), cache=cache)

class TestAnchors:
    def test_aligned_with_predicted_step(self, db):
        store = FrameStore(db)
        spec = SequenceSpec()
        idx = SequenceIndex.build(store, ["a"], spec)
        # the motion to predict for the sequence starting at 10 is (75, 80): last recall 10 + 13*5 = 75
        table = table_with_motion({"a": [75]}, {"a": 120, "b": 90})
        m = anchor_mask(idx, table, sigma=1.0)
        assert idx.start[m].tolist() == [10]
        shifted = anchor_mask(idx, table, sigma=1.0, anchor_shift=10)  # the authors' 2*dn
        assert idx.start[shifted].tolist() == [0]

    def test_sigma_from_training_videos_only(self):
        moving = {"a": [0, 1, 2, 3], "b": list(range(80))}
        table = table_with_motion(moving, {"a": 40, "b": 90}, k=10.0)
        s_train = sigma_from_table(table, ["a"])
        s_all = float(np.std(np.r_[[10.0] * 4, [0.0] * 31, [10.0] * 80, [0.0] * 5]))
        assert s_train == pytest.approx(float(np.std([10.0] * 4 + [0.0] * 31)), rel=1e-5)
        assert s_train != pytest.approx(s_all)

    def test_sigma_of_one_step(self):
        """``step`` keeps only the pairs at that Δn; without it every step of the videos counts (as before)."""
        t5 = table_with_motion({"a": [0, 1, 2, 3]}, {"a": 40}, step=5, k=10.0)   # 35 pairs, 4 moving by 10 px
        t2 = table_with_motion({"a": list(range(30))}, {"a": 40}, step=2, k=50.0)  # 38 pairs, 30 moving by 50 px
        both = MotionTable.concat([t5, t2])
        want5 = float(np.std([10.0] * 4 + [0.0] * 31))
        assert sigma_from_table(both, ["a"], step=5) == pytest.approx(want5, rel=1e-5)
        assert sigma_from_table(both, ["a"], step=2) == pytest.approx(float(np.std([50.0] * 30 + [0.0] * 8)), rel=1e-5)
        mixed = float(np.std([10.0] * 4 + [0.0] * 31 + [50.0] * 30 + [0.0] * 8))
        assert sigma_from_table(both, ["a"]) == pytest.approx(mixed, rel=1e-5)
        with pytest.raises(MotionTableError, match="step 3"):
            sigma_from_table(both, ["a"], step=3)

    def test_table_not_matching(self, db):
        idx = SequenceIndex.build(FrameStore(db), ["a"], SequenceSpec())
        with pytest.raises(MotionTableError, match="does not match"):
            anchor_mask(idx, table_with_motion({}, {"zzz": 100}), 1.0)
        with pytest.raises(MotionTableError, match="step 5"):
            anchor_mask(idx, table_with_motion({}, {"a": 120}, step=3), 1.0)
        with pytest.raises(MotionTableError, match="no valid pairs"):
            sigma_from_table(table_with_motion({}, {"a": 120}), ["b"])


class TestSamplers:
    def test_kinds(self):
        anchors = np.zeros(100, bool)
        anchors[[3, 50]] = True
        assert sorted(make_sampler("anchors", anchors)) == [3, 50]
        w = list(make_sampler("weighted", anchors, weight=50.0, num_samples=2000))
        frac = np.isin(w, [3, 50]).mean()
        assert 0.35 < frac < 0.65  # 2*50 / (98 + 100) = 0.505
        assert sorted(make_sampler("uniform", anchors)) == list(range(100))
        with pytest.raises(UsageError):
            make_sampler("anchors", np.zeros(5, bool))
        with pytest.raises(UsageError):
            make_sampler("magic", anchors)


class TestResizeConvention:
    """Predictor inputs are resized with ``cv2.INTER_AREA`` (pixel centres: ``x' = (x + 0.5) W'/W - 0.5``) while
    motions are rescaled with :func:`~endomotion.geometry.rescale_duv` (corner pixels to corner pixels:
    ``x' = x (W'-1)/(W-1)``). The two scales differ by under 0.5 % of a motion at the demo's 96x128."""

    @staticmethod
    def _texture(rng, shape):
        import cv2

        base = rng.standard_normal((shape[0] // 8, shape[1] // 8)).astype(np.float32)
        img = cv2.resize(base, (shape[1], shape[0]), interpolation=cv2.INTER_CUBIC)
        img = (img - img.min()) / (img.max() - img.min()) * 255
        return np.repeat(img[..., None], 3, axis=2).astype(np.uint8)

    def test_inter_area_follows_pixel_centres_and_rescale_duv_is_within_half_a_percent(self):
        import cv2
        import torch

        from endomotion.data.sequences import resize_frames
        from endomotion.geometry import rescale_duv

        rng = np.random.default_rng(0)
        canvas = self._texture(rng, (320, 420))
        dx, dy = 20, 12
        a = canvas[40:280, 50:370]                       # (240, 320, 3)
        b = canvas[40 + dy:280 + dy, 50 + dx:370 + dx]   # content moved by (-dx, -dy): frame b's corners lie at +(dx, dy) in a
        small = resize_frames(np.stack([a, b]), (96, 128))
        duv = rescale_duv(torch.tensor([[float(dx), float(dy)]]).expand(4, 2), (240, 320), (96, 128))[0]
        # ECC from rescale_duv's answer: small[0](x) = small[1](x + t) with t = -(motion at 96x128)
        warp = np.array([[1, 0, -float(duv[0])], [0, 1, -float(duv[1])]], dtype=np.float32)
        crit = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 500, 1e-8)
        _, warp = cv2.findTransformECC(small[0, ..., 0].astype(np.float32), small[1, ..., 0].astype(np.float32), warp,
                                       cv2.MOTION_TRANSLATION, crit, None, 1)
        mx, my = -float(warp[0, 2]), -float(warp[1, 2])
        # INTER_AREA: the measured shift is the pixel-centre scale W'/W of the integer shift
        assert abs(mx - dx * 128 / 320) < 0.02 and abs(my - dy * 96 / 240) < 0.02
        # the align-corners rescaling differs from it by less than 0.5 % of the motion
        assert abs(float(duv[0]) - dx * 128 / 320) < 0.005 * dx
        assert abs(float(duv[1]) - dy * 96 / 240) < 0.005 * dy
        assert abs(float(duv[0]) - dx * 128 / 320) > 0.001 * dx   # ... and it is a real, known difference
