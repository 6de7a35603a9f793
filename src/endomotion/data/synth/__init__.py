"""Synthetic laparoscopy videos with exact ground-truth camera motion (``docs/synth.md``).

A video is a camera looking at a large textured "world" plane. The camera at frame ``t`` is a 3x3 matrix
``T_t`` mapping image pixels to world pixels (a similarity - centre, zoom, roll - with an optional tiny
perspective), so the true camera motion between frames ``t`` and ``t+dn`` is the homography
``H_src = inv(T_t) @ T_{t+dn}`` (frame ``t+dn`` pixels -> frame ``t`` pixels) and, in the 240x320 crop that
``prepare`` takes, ``H_crop = A @ H_src @ inv(A)`` with ``A = CropBox.source_to_crop()``.

On top of the camera image: a smooth breathing-like tissue deformation (object motion, not part of the
ground truth), one or two instruments that move on their own (tip and trocar fixed in world coordinates, so
they move with the scene when the camera moves), vignetting, flicker, noise, a circular field of view with a
black border and a burnt-in status overlay. The camera follows a simulated camera assistant
(:class:`CameraPolicy`), smoothly (``camera="policy"``, also ``"smooth"``) or as a person's hand does, with
breathing and heartbeat (``camera="human"``, :class:`HandMotion`); ``camera="still"`` keeps it fixed while tools
and tissue keep moving. Everything is
seeded: the same ``(config, seed)`` gives the same trajectory and the same frames.

One module a job:

* :mod:`.config` - :class:`SynthConfig`, :class:`CameraPolicy`, :class:`ToolMotion`, the seed's random streams;
* :mod:`.camera` - camera matrices, the field of view, world bounds, ground truth (:func:`ground_truth_duv`);
* :mod:`.policy` - the simulation's parts: :class:`CameraAssistant`, :class:`Instrument`, :class:`Trajectory`;
* :mod:`.simulate` - :func:`simulate`: one video's layout and frame loop -> :class:`Trajectory`;
* :mod:`.hand` - ``camera="human"``: :class:`~.hand.HumanAssistant`, the hand's moves and perturbations;
* :mod:`.texture` - the world texture (procedural, or a mosaic of images);
* :mod:`.render` - frames of a trajectory (deformation, tools, optics, overlay);
* :mod:`.files` - videos and ground-truth files (:func:`synthesize_video`, :func:`synthesize`);
* :mod:`.fov` - single synthetic frames with a known field-of-view circle (detection tests and benchmarks).
"""

from .camera import camera_matrix, ground_truth_duv, min_jerk, still_fraction
from .config import CAMERA_MODES, CameraPolicy, HandMotion, SynthConfig, ToolMotion
from .files import SIDECAR_KEY, SIDECAR_VERSION, SynthVideo, is_complete, synthesize, synthesize_video, video_seeds
from .policy import Trajectory
from .simulate import simulate

__all__ = [
    "CAMERA_MODES",
    "SIDECAR_KEY",
    "SIDECAR_VERSION",
    "CameraPolicy",
    "HandMotion",
    "ToolMotion",
    "SynthConfig",
    "Trajectory",
    "SynthVideo",
    "camera_matrix",
    "min_jerk",
    "simulate",
    "ground_truth_duv",
    "still_fraction",
    "synthesize_video",
    "synthesize",
    "video_seeds",
    "is_complete",
]
