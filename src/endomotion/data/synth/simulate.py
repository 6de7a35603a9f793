"""One synthetic video without pixels: :func:`simulate` lays it out and runs the camera assistant of its camera mode
(:class:`~.policy.CameraAssistant`, or the hand-held :class:`~.hand.HumanAssistant`) and the instruments frame by
frame (the loop of :mod:`.policy`'s docstring), giving a :class:`~.policy.Trajectory`. Its own module so that the
two assistants' modules import only downwards (``hand`` builds on ``policy``; this module on both)."""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from ... import WORK_SIZE
from ...fov.crop import Circle, CropBox, crop_box_for_circle
from .camera import _apply, _draw_circle
from .config import SynthConfig, _hand_stream, _streams
from .hand import HumanAssistant
from .policy import CameraAssistant, Instruments, Scene, Trajectory

__all__ = ["simulate"]


def _scripted(camera_path: np.ndarray | Callable[[int], np.ndarray] | None, n: int) -> np.ndarray | None:
    if camera_path is None:
        return None
    if callable(camera_path):
        cams = np.stack([np.asarray(camera_path(i), dtype=np.float64) for i in range(n)])
    else:
        cams = np.asarray(camera_path, dtype=np.float64)
    if cams.shape != (n, 3, 3):
        raise ValueError(f"camera_path must give ({n}, 3, 3) cameras, got {cams.shape}")
    return cams


def simulate(
    config: SynthConfig,
    seed: int | np.random.SeedSequence,
    *,
    camera_path: np.ndarray | Callable[[int], np.ndarray] | None = None,
) -> Trajectory:
    """Run the camera assistant and the instruments for one video (cheap: no rendering).

    Args:
        config: the video's configuration.
        seed: the video's seed.
        camera_path: optional scripted camera instead of the policy: ``(n, 3, 3)`` cameras ``T_t`` (image ->
            world pixels, see :func:`camera_matrix`; world centre at ``world_size/2``) or a callable
            ``frame -> T``. The caller keeps it inside the world.
    """
    r_layout, r_cam, r_tool, _, _ = _streams(seed)
    n = config.n_frames
    pol = config.policy
    circle = _draw_circle(r_layout, config)
    box = crop_box_for_circle(circle, config.size, out_size=WORK_SIZE)
    scene = Scene.for_crop(config, box)
    n_visible = int(config.n_tools) if config.n_tools is not None else int(r_layout.integers(1, 3))
    n_tools = max(1, n_visible)  # without instruments the camera follows an invisible target that moves like one
    roll = math.radians(r_layout.uniform(-pol.initial_roll_deg, pol.initial_roll_deg))
    scripted = _scripted(camera_path, n)
    if config.camera == "human":  # a hand executes the decisions (its own stream: the others' draws are unchanged)
        assistant = HumanAssistant(scene, pol, r_cam, roll, config.hand, _hand_stream(seed), n)
    else:  # "policy" and "smooth" are the same simulation
        assistant = CameraAssistant(scene, pol, r_cam, roll, still=config.camera == "still")
    tools = Instruments.place(scene, config.tool_motion, pol, n_tools, r_layout, r_tool,
                              scripted[0] if scripted is not None else assistant.T)

    camera = np.empty((n, 3, 3), dtype=np.float64)
    params = np.empty((n, 4), dtype=np.float64)
    tips_w = np.zeros((n, n_tools, 2), dtype=np.float64)
    jaw = np.zeros((n, n_tools), dtype=np.float64)
    active = np.zeros(n, dtype=np.int64)
    cue_on = np.zeros(n, dtype=bool)
    for i in range(n):
        camera[i] = scripted[i] if scripted is not None else assistant.advance(i)
        params[i] = assistant.params
        tips_w[i], jaw[i], active[i] = tools.step(i, camera[i])
        if scripted is None:
            k = int(active[i])
            assistant.step(i, tips_w[i, k], k, tools.tools[k].working_since(i))
            cue_on[i] = assistant.reacting
    return _trajectory(config, scene, circle, box, camera, params, tips_w, jaw, active, assistant.events,
                       tools, n_visible, cue_on)


def _trajectory(config: SynthConfig, scene: Scene, circle: Circle, box: CropBox, camera: np.ndarray,
                params: np.ndarray, tips_w: np.ndarray, jaw: np.ndarray, active: np.ndarray, events: list[dict],
                tools: Instruments, n_visible: int, cue_on: np.ndarray) -> Trajectory:
    """The :class:`Trajectory`: tips in frame px, the invisible target dropped, events clipped to the video."""
    n = camera.shape[0]
    focus = tips_w[np.arange(n), active]
    tips_w, jaw = tips_w[:, :n_visible], jaw[:, :n_visible]
    tips = _apply(np.linalg.inv(camera)[:, None], tips_w) if n_visible else np.zeros((n, 0, 2))
    for ev in events:
        ev["end"] = min(ev["end"], n - 1)
        if not n_visible:
            ev["tool"] = -1
    entries = np.stack([t.entry for t in tools.tools])[:n_visible].reshape(-1, 2)
    return Trajectory(
        size=config.size, world_size=scene.geo.world_size, circle=circle, crop_box=box, camera=camera,
        params=params, tips_world=tips_w, tips=tips, entries_world=entries, jaw=jaw,
        active=active if n_visible else np.full(n, -1, dtype=np.int64), events=events,
        tool_width=config.tool_motion.width * config.size[1],
        focus_world=focus, focus=_apply(np.linalg.inv(camera), focus[:, None])[:, 0], cue_on=cue_on,
    )
