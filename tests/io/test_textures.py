"""The one reader of texture files (synthetic world and estimator training): the bytes of cv2.imread, .npy
stacks, kinds by suffix, one-line errors of the caller's class."""

from pathlib import Path

import cv2
import numpy as np
import pytest

from endomotion.errors import ConfigError, EndomotionError
from endomotion.io.textures import read_image, read_npy, texture_files, texture_kind

TEXTURES = (Path(__file__).resolve().parents[2] / ".." / "shared" / "data" / "textures").resolve()


def _imread_rgb(path) -> np.ndarray:
    """What ``data.synth.texture`` read before issue 24."""
    return cv2.cvtColor(cv2.imread(str(path), cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB)


def test_an_image_is_read_as_cv2_imread_reads_it(tmp_path):
    img = np.random.default_rng(0).integers(0, 256, (20, 30, 3), dtype=np.uint8)
    for name in ("a.png", "a.jpg", "ü é.png"):
        _, data = cv2.imencode(Path(name).suffix, img[..., ::-1])
        (tmp_path / name).write_bytes(data.tobytes())
        got = read_image(tmp_path / name)
        assert got.dtype == np.uint8 and got.shape == (20, 30, 3)
        if name.isascii():
            assert np.array_equal(got, _imread_rgb(tmp_path / name))
    assert np.array_equal(read_image(tmp_path / "a.png"), img)


@pytest.mark.skipif(not TEXTURES.is_dir(), reason=f"shared textures not found at {TEXTURES}")
def test_the_shared_textures_are_read_as_cv2_imread_reads_them():
    files = [f for f in texture_files(TEXTURES) if texture_kind(f) == "image"]
    assert len(files) >= 50 and not any(f.name == "LICENSE" for f in texture_files(TEXTURES))
    for f in files:
        assert np.array_equal(read_image(f), _imread_rgb(f)), f


def test_npy_stacks(tmp_path):
    stack = np.random.default_rng(1).integers(0, 256, (3, 8, 9, 3), dtype=np.uint8)
    np.save(tmp_path / "s.npy", stack)
    np.save(tmp_path / "one.npy", stack[0])
    np.save(tmp_path / "f.npy", stack.astype(np.float32) / 255)
    assert np.array_equal(read_npy(tmp_path / "s.npy"), stack)
    assert read_npy(tmp_path / "one.npy").shape == (1, 8, 9, 3)
    assert read_npy(tmp_path / "f.npy", uint8=False).dtype == np.float32
    with pytest.raises(EndomotionError, match="uint8 RGB stack"):
        read_npy(tmp_path / "f.npy")


@pytest.mark.parametrize("case", ["missing", "folder", "garbage", "npy-shape", "npy-empty", "npy-garbage"])
def test_errors_are_one_line_of_the_callers_class(tmp_path, case):
    path = tmp_path / {"missing": "nope.png", "folder": "dir.png", "garbage": "bad.png", "npy-shape": "bad.npy",
                       "npy-empty": "empty.npy", "npy-garbage": "junk.npy"}[case]
    if case == "folder":
        path.mkdir()
    elif case in ("garbage", "npy-garbage"):
        path.write_bytes(b"not an image")
    elif case == "npy-shape":
        np.save(path, np.zeros((4, 8, 8), np.uint8))
    elif case == "npy-empty":
        np.save(path, np.zeros((0, 8, 8, 3), np.uint8))
    read = read_npy if path.suffix == ".npy" else read_image
    with pytest.raises(ConfigError) as e:
        read(path, what="synth texture", error=ConfigError)
    msg = str(e.value)
    assert msg.startswith(f"synth texture {path}: ") and "\n" not in msg


def test_kinds_and_folders(tmp_path):
    for name in ("b.JPG", "a.png", "c.npy", "d.mp4", "e.ts", "notes.txt"):
        (tmp_path / name).write_bytes(b"")
    (tmp_path / "sub.png").mkdir()
    assert [texture_kind(tmp_path / n) for n in ("b.JPG", "c.npy", "d.mp4", "e.ts")] == ["image", "npy", "video",
                                                                                         None]
    assert [f.name for f in texture_files(tmp_path)] == ["a.png", "b.JPG", "c.npy", "d.mp4"]
