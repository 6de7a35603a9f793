"""Geometry of camera motion: the one implementation of ``docs/conventions.md``."""

from .homography import (
    Size,
    compose_duv,
    compose_sequence,
    duv_to_homography,
    homography_to_duv,
    image_corners,
    invert_duv,
    rescale_duv,
    rescale_homography,
    resize_images,
    warp_to_reference,
    warp_to_target,
)
from .metrics import center_displacement, corner_norm, mean_pairwise_distance

__all__ = [
    "Size",
    "center_displacement",
    "compose_duv",
    "compose_sequence",
    "corner_norm",
    "duv_to_homography",
    "homography_to_duv",
    "image_corners",
    "invert_duv",
    "mean_pairwise_distance",
    "rescale_duv",
    "rescale_homography",
    "resize_images",
    "warp_to_reference",
    "warp_to_target",
]
