"""Real still images as texture sources for training the deep estimator.

A texture pair is one still image twice: a still camera with nothing moving, to which the training step then
applies the synthetic homography, flips, shading and photometric augmentation of :func:`.pairs.make_batch`,
exactly as to the frame pairs of still-camera segments. So any real surgical image can teach the network the
look of real tissue, without a frame store or still-camera segments.

Sources (:func:`load_textures`), each a path:

* a folder: its images (``.jpg``, ``.jpeg``, ``.png``, ``.bmp``, ``.tif``, ``.tiff``), ``.npy`` stacks and
  videos, sorted by name (not its subfolders);
* a single image;
* a ``.npy`` stack ``(N, H, W, 3)`` uint8 RGB (or one ``(H, W, 3)`` image);
* a video (``.mp4``, ``.avi``, ``.mov``, ``.mkv``, ``.webm``, ``.m4v``, ``.mpg``, ``.mpeg``), read with
  :mod:`endomotion.io.video`; its field of view is found and cropped as ``prepare`` does (the circle on frames
  spread over the video, :func:`~endomotion.fov.crop.crop_box_for_circle` for the largest 4:3 rectangle in
  it), and every ``frame_step``-th frame is one still. A video's frames are stills here: two frames of it are
  never paired (its camera may move); still-camera clips whose tools and tissue move are better prepared into a
  frame store and used as segments.

The files are read by :mod:`endomotion.io.textures` (as the synthetic world's textures are). Every image is
converted once, at load, to the frame size of the frame store (240x320 by default): the largest
centred rectangle of that aspect (images, ``.npy``) or the field-of-view crop (videos), resized.

Validation (:func:`split_textures`): a sequence (a video or a ``.npy`` stack, consecutive frames) holds out its
last ``val_fraction`` as segments do; a set of stills (the images of a folder) holds out every ``k``-th image,
``k = round(1 / val_fraction)``. A single image stays in training.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np
import torch
from torch import Tensor

from .. import WORK_SIZE
from ..errors import EndomotionError
from ..geometry import Size
from ..io.textures import IMAGE_SUFFIXES, VIDEO_SUFFIXES, read_image, read_npy, texture_files, texture_kind

__all__ = ["IMAGE_SUFFIXES", "VIDEO_SUFFIXES", "TextureSource", "TextureSet", "load_textures", "split_textures",
           "to_frame_size", "TexturePairDataset"]

_FOV_SAMPLES = 8  # frames a video's field of view is found on (prepare's default fov_samples is larger)


@dataclass
class TextureSource:
    """One source path as given, with its images split into training and validation."""

    path: str
    kind: str                    # folder / image / npy / video
    train: np.ndarray            # (N, H, W, 3) uint8
    val: np.ndarray              # (M, H, W, 3) uint8

    def summary(self, path: str | None = None) -> dict:
        n_t, n_v = len(self.train), len(self.val)
        return {"path": path if path is not None else self.path, "kind": self.kind, "images": n_t + n_v,
                "train": n_t, "val": n_v}


@dataclass
class TextureSet:
    """All texture sources of a run (:func:`load_textures`)."""

    sources: list[TextureSource] = field(default_factory=list)
    size: Size = WORK_SIZE

    def train(self) -> np.ndarray:
        return _stack([s.train for s in self.sources], self.size)

    def val(self) -> np.ndarray:
        return _stack([s.val for s in self.sources], self.size)

    def __len__(self) -> int:
        return sum(len(s.train) + len(s.val) for s in self.sources)


def _stack(parts: list[np.ndarray], size: Size) -> np.ndarray:
    parts = [p for p in parts if len(p)]
    if not parts:
        return np.zeros((0, *size, 3), dtype=np.uint8)
    return np.ascontiguousarray(np.concatenate(parts))


# ------------------------------------------------------------------------------------------------ conversion
def to_frame_size(img: np.ndarray, size: Size) -> np.ndarray:
    """uint8 RGB ``(H, W, 3)``: the largest centred rectangle of ``size``'s aspect, resized to ``size``."""
    from ..io.video import shrink

    h, w = img.shape[:2]
    th, tw = int(size[0]), int(size[1])
    if w * th > tw * h:          # wider than the target: crop columns
        cw = max(1, int(round(h * tw / th)))
        x0 = (w - cw) // 2
        img = img[:, x0 : x0 + cw]
    elif w * th < tw * h:        # taller: crop rows
        ch = max(1, int(round(w * th / tw)))
        y0 = (h - ch) // 2
        img = img[y0 : y0 + ch]
    img = np.ascontiguousarray(img)
    if img.shape[0] < th or img.shape[1] < tw:   # enlarging (small stills): bilinear
        return cv2.resize(img, (tw, th), interpolation=cv2.INTER_LINEAR)
    return np.ascontiguousarray(shrink(img, (th, tw)))


def _read_image(path: Path, size: Size) -> np.ndarray:
    return to_frame_size(read_image(path), size)


def _read_npy(path: Path, size: Size) -> np.ndarray:
    return np.stack([to_frame_size(np.asarray(a), size) for a in read_npy(path)])


def _video_box(path: Path, size: Size):
    """The field-of-view crop of a video, found as ``prepare`` finds it (a centred rectangle without a circle)."""
    from ..fov.crop import CropBox, content_bounds, crop_box_for_circle
    from ..fov.detect import combine_fits, detect_circle
    from ..io.video import iter_frames, probe, sample_keyframes

    info = probe(path)
    frames = sample_keyframes(path, _FOV_SAMPLES)[1]
    if len(frames) < 3:   # short clips have few keyframes: the first frames instead (as prepare does)
        frames = frames + list(iter_frames(path, stop=2 * _FOV_SAMPLES))[::2]
    circle = combine_fits([detect_circle(f) for f in frames])
    if circle is not None:
        try:
            return crop_box_for_circle(circle, info.size, out_size=size, bounds=content_bounds(frames, circle))
        except ValueError:
            pass
    fh, fw = info.size
    th, tw = size
    cw, ch = (int(round(fh * tw / th)), fh) if fw * th > tw * fh else (fw, int(round(fw * th / tw)))
    return CropBox((fw - cw) // 2, (fh - ch) // 2, cw, ch, (int(th), int(tw)))


def _read_video(path: Path, size: Size, frame_step: int) -> np.ndarray:
    from ..errors import VideoError
    from ..io.video import iter_cropped_frames

    try:
        box = _video_box(path, size)
        frames = [f for i, f in enumerate(iter_cropped_frames(path, box)) if i % frame_step == 0]
    except VideoError as e:
        raise EndomotionError(f"texture {e}") from None
    if not frames:
        raise EndomotionError(f"texture {path}: no decodable video frame")
    return np.stack(frames)


# ------------------------------------------------------------------------------------------------ loading
def _split(frames: np.ndarray, sequence: bool, val_fraction: float) -> tuple[np.ndarray, np.ndarray]:
    n = len(frames)
    if val_fraction <= 0 or n < 2:
        return frames, frames[:0]
    if sequence:   # the end, as split_segments does for a segment
        k = int(round(n * val_fraction))
        if k < 1 or n - k < 1:
            return frames, frames[:0]
        return frames[: n - k], frames[n - k :]
    step = max(2, int(round(1.0 / val_fraction)))
    held = np.zeros(n, dtype=bool)
    held[step - 1 :: step] = True
    return frames[~held], frames[held]


def split_textures(frames: np.ndarray, kind: str, val_fraction: float) -> tuple[np.ndarray, np.ndarray]:
    """``(train, val)`` of one source's images: a sequence (video, npy) holds out its end, stills every k-th."""
    return _split(frames, kind in ("video", "npy"), val_fraction)


def _load_one(path: str, size: Size, val_fraction: float, frame_step: int) -> TextureSource:
    p = Path(path)
    if p.is_dir():
        files = texture_files(p)
        if not files:
            raise EndomotionError(f"texture folder {path}: no images, .npy stacks or videos in it "
                                  f"({', '.join(IMAGE_SUFFIXES + ('.npy',) + VIDEO_SUFFIXES)})")
        stills = [_read_image(f, size) for f in files if texture_kind(f) == "image"]
        train, val = _split(np.stack(stills), False, val_fraction) if stills else (None, None)
        trains, vals = ([train], [val]) if stills else ([], [])
        for f in files:
            if texture_kind(f) in ("npy", "video"):
                t, v = split_textures(_read(f, size, frame_step), texture_kind(f), val_fraction)
                trains.append(t)
                vals.append(v)
        return TextureSource(path, "folder", _stack(trains, size), _stack(vals, size))
    if not p.exists():
        raise EndomotionError(f"texture {path}: no such file or folder")
    kind = texture_kind(p)
    if kind is None:
        raise EndomotionError(f"texture {path}: not an image, .npy stack or video (by its suffix)")
    train, val = split_textures(_read(p, size, frame_step), kind, val_fraction)
    return TextureSource(path, kind, train, val)


def _read(p: Path, size: Size, frame_step: int) -> np.ndarray:
    kind = texture_kind(p)
    if kind == "image":
        return _read_image(p, size)[None]
    if kind == "npy":
        return _read_npy(p, size)
    return _read_video(p, size, frame_step)


def load_textures(paths: list[str | os.PathLike], size: Size = WORK_SIZE, *, val_fraction: float = 0.1,
                  frame_step: int = 1) -> TextureSet:
    """Read every texture source, convert its images to ``size`` and split them (see the module's docstring).

    Args:
        paths: folders, images, ``.npy`` stacks or videos.
        size: ``(H, W)`` of the images (the frame store's frame size).
        val_fraction: share held out for validation (0: none).
        frame_step: keep every ``frame_step``-th frame of a video.

    Raises:
        EndomotionError: a path that is missing, empty, unreadable or of an unknown kind (one line naming it).
    """
    if frame_step < 1:
        raise ValueError(f"frame_step must be >= 1, got {frame_step}")
    size = (int(size[0]), int(size[1]))
    return TextureSet([_load_one(str(p), size, val_fraction, int(frame_step)) for p in paths], size)


# ------------------------------------------------------------------------------------------------ dataset
class TexturePairDataset(torch.utils.data.Dataset):
    """uint8 pairs ``(2, 3, H, W)``: one still image twice, chosen uniformly by ``(seed, key)``.

    Args:
        images: ``(N, H, W, 3)`` uint8 RGB (shared, not copied, by forked data-loader workers).
        seed: dataset seed.
    """

    def __init__(self, images: np.ndarray, *, seed: int = 0):
        if images.ndim != 4 or images.shape[-1] != 3 or images.dtype != np.uint8 or len(images) == 0:
            raise EndomotionError("no texture images to sample training pairs from")
        self.images = images
        self.seed = int(seed)

    def __len__(self) -> int:
        return len(self.images)

    def image_index(self, key: int) -> int:
        return int(np.random.default_rng([self.seed, int(key)]).integers(0, len(self.images)))

    def __getitem__(self, key: int) -> Tensor:
        img = torch.from_numpy(self.images[self.image_index(int(key))]).permute(2, 0, 1)
        return torch.stack([img, img]).contiguous()
