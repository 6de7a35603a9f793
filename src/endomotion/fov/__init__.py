"""Field of view: circle detection and the crop that ``prepare`` takes."""

from .crop import Circle, CropBox, apply_crop, crop_box_for_circle, full_frame_box
from .detect import FovConfig, VideoFov, combine_fits, detect_circle, detect_video, smooth_fits

__all__ = [
    "Circle",
    "CropBox",
    "apply_crop",
    "crop_box_for_circle",
    "full_frame_box",
    "FovConfig",
    "VideoFov",
    "combine_fits",
    "detect_circle",
    "detect_video",
    "smooth_fits",
]
