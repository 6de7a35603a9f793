"""Real still images as texture sources of estimator pairs: loading (folders, .npy stacks, videos), the
validation hold-out, texture and mixed batches, a tiny texture-only training run, and bad paths."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
import torch
import torch.nn.functional as F

from endomotion.cli import main
from endomotion.errors import EndomotionError
from endomotion.estimation.deep import load_estimator
from endomotion.estimation.pair_dataset import MixedPairDataset, PairSampler
from endomotion.estimation.pairs import PairSynthesisConfig, make_batch
from endomotion.estimation.textures import TexturePairDataset, load_textures, to_frame_size
from endomotion.estimation.train import EstimatorTrainConfig, train_estimator
from endomotion.geometry import warp_to_reference

from ..test_bad_inputs import error_line


def smooth_images(n: int, size: tuple[int, int], seed: int = 0) -> np.ndarray:
    """``(n, H, W, 3)`` uint8 smooth random textures."""
    g = torch.Generator().manual_seed(seed)
    img = F.interpolate(torch.rand(n, 3, 6, 8, generator=g), size=size, mode="bicubic", align_corners=False)
    return (img.clamp(0, 1) * 255).round().to(torch.uint8).permute(0, 2, 3, 1).numpy().copy()


def write_pngs(folder, images) -> None:
    folder.mkdir(parents=True, exist_ok=True)
    for i, img in enumerate(images):
        cv2.imwrite(str(folder / f"img_{i:02d}.png"), cv2.cvtColor(img, cv2.COLOR_RGB2BGR))


# ------------------------------------------------------------------------------------------------ loading
def test_the_largest_centred_rectangle_of_the_frame_aspect_is_kept():
    img = np.full((100, 300, 3), 128, np.uint8)      # 3:1; the centred 4:3 part is columns 83..216
    img[:, :80] = (255, 0, 0)
    img[:, -80:] = (0, 0, 255)
    out = to_frame_size(img, (240, 320))
    assert out.shape == (240, 320, 3) and out.dtype == np.uint8
    assert np.abs(out.astype(int) - 128).max() <= 2   # neither side band is left
    tall = np.zeros((400, 100, 3), np.uint8)
    tall[150:250] = 200
    assert to_frame_size(tall, (60, 80)).min() >= 190   # rows cropped about the centre


def test_a_folder_of_images_holds_out_every_tenth(tmp_path):
    images = smooth_images(12, (90, 150))
    write_pngs(tmp_path / "pngs", images)
    (tmp_path / "pngs" / "LICENSE").write_text("not an image")
    tex = load_textures([tmp_path / "pngs"], (120, 160), val_fraction=0.1)
    (src,) = tex.sources
    assert src.kind == "folder" and src.train.shape == (11, 120, 160, 3) and src.val.shape == (1, 120, 160, 3)
    assert np.array_equal(src.val[0], to_frame_size(images[9], (120, 160)))   # the 10th, by name
    assert src.summary() == {"path": str(tmp_path / "pngs"), "kind": "folder", "images": 12, "train": 11, "val": 1}
    (one,) = load_textures([tmp_path / "pngs" / "img_00.png"], (120, 160)).sources
    assert one.kind == "image" and len(one.train) == 1 and len(one.val) == 0


def test_an_npy_stack_holds_out_its_end(tmp_path):
    stack = smooth_images(10, (60, 80), seed=1)
    np.save(tmp_path / "stack.npy", stack)
    (src,) = load_textures([str(tmp_path / "stack.npy")], (240, 320), val_fraction=0.2).sources
    assert src.kind == "npy" and src.train.shape == (8, 240, 320, 3) and src.val.shape == (2, 240, 320, 3)
    assert np.array_equal(src.val[-1], to_frame_size(stack[-1], (240, 320)))
    tex = load_textures([tmp_path / "stack.npy", tmp_path / "stack.npy"], (240, 320), val_fraction=0.2)
    assert tex.train().shape == (16, 240, 320, 3) and len(tex) == 20


def test_a_video_is_cropped_to_its_field_of_view(tmp_path):
    from endomotion.io.video import write_video

    h, w = 180, 320                                   # 16:9 with a circular field of view, black outside
    inside = smooth_images(12, (h, w), seed=2).astype(np.float32) * 0.6 + 80
    yy, xx = np.mgrid[:h, :w]
    disk = ((xx - w / 2) ** 2 + (yy - h / 2) ** 2) < (0.47 * h) ** 2
    frames = (inside * disk[None, ..., None]).astype(np.uint8)
    write_video(tmp_path / "clip.mp4", frames, fps=25.0)
    (src,) = load_textures([tmp_path / "clip.mp4"], (120, 160), val_fraction=0.25, frame_step=2).sources
    assert src.kind == "video" and src.train.shape[1:] == (120, 160, 3)
    assert len(src.train) + len(src.val) == 6 and len(src.val) == 2   # every other frame, the end held out
    # the crop lies inside the circle: no black corner survives
    corners = src.train[:, [0, 0, -1, -1], [0, -1, 0, -1]]
    assert corners.min() > 40, corners.min()


@pytest.mark.parametrize("case", ["missing", "empty", "garbage", "npy-shape", "suffix"])
def test_bad_texture_paths_are_one_line_errors(tmp_path, case):
    path = tmp_path / {"missing": "nope", "empty": "empty", "garbage": "bad.png", "npy-shape": "bad.npy",
                       "suffix": "notes.txt"}[case]
    if case == "empty":
        path.mkdir()
    elif case == "garbage":
        path.write_bytes(b"not a png")
    elif case == "npy-shape":
        np.save(path, np.zeros((4, 8, 8), np.float32))
    elif case == "suffix":
        path.write_text("x")
    with pytest.raises(EndomotionError) as e:
        load_textures([path])
    assert str(path) in str(e.value) and "\n" not in str(e.value)


# ------------------------------------------------------------------------------------------------ pairs
def test_a_texture_batch_has_the_exact_synthetic_target():
    ds = TexturePairDataset(smooth_images(5, (240, 320), seed=3), seed=0)
    batch = torch.stack([ds[k] for k in range(4)])
    assert batch.shape == (4, 2, 3, 240, 320) and batch.dtype == torch.uint8
    assert torch.equal(batch[:, 0], batch[:, 1])       # one still image twice
    cfg = PairSynthesisConfig(out_size=(120, 160), photometric=None)
    a, b, duv = make_batch(batch[:, 0], batch[:, 1], torch.Generator().manual_seed(3), cfg)
    assert duv.abs().amax() > 5
    valid = warp_to_reference(torch.ones_like(b), duv) > 0.999
    valid &= F.max_pool2d((~valid).float(), 5, 1, 2) == 0
    assert valid.float().mean() > 0.5
    err = (warp_to_reference(b, duv) - a).abs()[valid].mean()
    wrong = (warp_to_reference(b, -duv) - a).abs()[valid].mean()
    assert err < 0.01 and wrong > 5 * err, (err, wrong)


def test_the_texture_share_of_each_batch_is_whole_pairs_and_exact_over_the_epoch():
    s = PairSampler(40, seed=1, share=0.3, batch_size=4)
    bits = np.array(list(s)) & 1
    per_batch = bits.reshape(10, 4).sum(1)
    assert set(per_batch.tolist()) <= {1, 2} and per_batch.sum() == 12
    assert (np.array(list(PairSampler(8, share=1.0, batch_size=4))) & 1).all()
    first, second = TexturePairDataset(np.zeros((2, 8, 8, 3), np.uint8)), TexturePairDataset(
        np.full((2, 8, 8, 3), 255, np.uint8))
    mixed = MixedPairDataset(first, second)
    assert [int(mixed[k].float().mean()) for k in list(PairSampler(4, share=0.5, batch_size=4))] == [255, 255, 0, 0]


# ------------------------------------------------------------------------------------------------ training
@pytest.mark.filterwarnings("ignore::DeprecationWarning")
def test_a_tiny_run_on_textures_only(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    write_pngs(tmp_path / "pngs", smooth_images(10, (90, 150)))
    np.save(tmp_path / "stack.npy", smooth_images(4, (60, 80), seed=1))
    cfg = EstimatorTrainConfig(backbone="resnet18", input_size=(60, 80), epochs=1, steps_per_epoch=2, batch_size=2,
                               val_steps=1, num_workers=0, accelerator="cpu", devices=1, precision="32",
                               progress_bar=False, out_dir="run", textures=["pngs", "stack.npy"])
    path = train_estimator(None, None, cfg, command="pytest textures")
    assert path.is_file() and path.name == "estimator.pt"
    meta = load_estimator(path).meta
    tex = meta["trained_on"]["textures"]
    assert meta["trained_on"]["db"] is None and meta["trained_on"]["segments"] == 0
    assert tex["share"] == 1.0 and tex["images"] == 14 and tex["size"] == [240, 320]
    assert [(s["path"], s["kind"], s["images"], s["val"]) for s in tex["sources"]] == [
        ("pngs", "folder", 10, 1), ("stack.npy", "npy", 4, 0)]
    assert meta["metrics"]["global_step"] == 2 and meta["metrics"]["val_mpd"] is not None
    assert meta["config"]["textures"] == ["pngs", "stack.npy"]


@pytest.mark.filterwarnings("ignore::DeprecationWarning")
def test_a_run_without_validation_exports_its_last_epoch(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    np.save(tmp_path / "stack.npy", smooth_images(4, (60, 80), seed=2))
    cfg = EstimatorTrainConfig(backbone="resnet18", input_size=(60, 80), epochs=1, steps_per_epoch=1, batch_size=2,
                               val_steps=0, num_workers=0, accelerator="cpu", devices=1, precision="32",
                               progress_bar=False, out_dir="run", textures=["stack.npy"])
    meta = load_estimator(train_estimator(None, None, cfg, command="pytest")).meta
    assert meta["metrics"]["checkpoint"] == "last.ckpt" and meta["metrics"]["val_mpd"] is None


@pytest.mark.parametrize("args", [["train-estimator", "--textures", "{tmp}/nope"],
                                  ["train-estimator", "--textures", "{tmp}/empty"],
                                  ["train-estimator"]])
def test_train_estimator_without_pairs_is_one_line(tmp_path, capsys, args):
    (tmp_path / "empty").mkdir()
    args = [a.format(tmp=tmp_path) for a in args] + ["--out", str(tmp_path / "run")]
    line = error_line(capsys, main(args))
    assert ("nope" in line or "empty" in line) if len(args) > 3 else "--textures" in line
