"""Configuration of a synthetic video and its random streams.

:class:`SynthConfig` is everything a video depends on besides its seed (plain types, YAML/JSON round trip);
:class:`CameraPolicy` parametrises the simulated camera assistant and :class:`ToolMotion` the instruments
(``docs/synth.md``). :func:`_streams` turns a seed into the five independent generators the simulation,
the texture and the renderer draw from, so that each part's draws never shift another's.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ...config import from_dict, to_dict
from ...errors import ConfigError

__all__ = ["CAMERA_MODES", "CUE_FIELDS", "FLAP_FIELDS", "HAND_FIELDS", "CameraPolicy", "HandMotion", "ToolMotion",
           "SynthConfig"]


@dataclass
class CameraPolicy:
    """The simulated camera assistant (``docs/synth.md``). Durations in seconds, distances as fractions of the
    half-diagonal of the crop region (the 4:3 box that ``prepare`` takes) unless noted."""

    recenter_threshold: float = 0.35  # tip farther than this from the crop centre starts the reaction clock
    # s the tip must stay off-centre before the camera moves (per event)
    reaction_delay: tuple[float, float] = (0.3, 0.8)
    pan_duration: tuple[float, float] = (0.6, 1.6)  # s of a re-centring move (minimum-jerk); longer pans take longer
    recenter_residual: float = 0.08  # the tip ends up within this distance of the centre after re-centring
    min_move: float = 0.04  # a re-centring that would move the tip by less than this is not done
    # s of still camera with the active tool working before a zoom-in may come
    zoom_in_after: tuple[float, float] = (1.5, 4.0)
    zoom_in_prob: float = 0.5  # probability that such an opportunity is taken (else wait again)
    zoom_out_distance: float = 0.6  # a re-centring from farther than this may also zoom out ...
    zoom_out_prob: float = 0.6  # ... with this probability when zoomed in (magnification > 1) ...
    wide_zoom_out_prob: float = 0.15  # ... and with this one otherwise
    zoom_factor: tuple[float, float] = (1.15, 1.4)  # magnification change of one zoom step
    zoom_range: tuple[float, float] = (0.85, 1.7)  # allowed magnification (1 = the start)
    zoom_duration: tuple[float, float] = (0.8, 1.6)  # s of a zoom-in move
    roll_prob: float = 0.1  # probability that a move also rolls the camera
    roll_deg: tuple[float, float] = (2.0, 6.0)  # size of one roll change, degrees
    roll_max_deg: float = 10.0  # |roll| limit, degrees
    initial_roll_deg: float = 3.0  # the start roll is drawn in +-this, degrees
    # perspective: relative scale change across the half-width when panned fully sideways (0 = similarity)
    tilt: float = 0.02
    # anticipation cue: opacity in [0, 1] of a green ring drawn around the followed tip while the reaction clock
    # runs (the frames before a re-centring starts); 0 = off, left out of to_dict() then (older sidecars match)
    cue: float = 0.0


@dataclass
class ToolMotion:
    """How the instruments move (durations in s; distances as for :class:`CameraPolicy`; sizes in frame widths)."""

    work_duration: tuple[float, float] = (1.2, 4.0)  # working phase of the active (dominant-hand) tool
    assist_work_duration: tuple[float, float] = (5.0, 14.0)  # working phase of the second (assisting) tool
    relocate_duration: tuple[float, float] = (0.5, 1.3)  # relocation move (minimum-jerk)
    far_prob: float = 0.75  # probability that a relocation of the active tool goes off-centre
    assist_far_prob: float = 0.25  # the same for the assisting tool
    far_distance: tuple[float, float] = (0.45, 0.9)  # distance of an off-centre target from the crop centre
    near_distance: tuple[float, float] = (0.05, 0.2)  # step of a local relocation
    switch_prob: float = 0.3  # probability that a far relocation of the assisting tool makes it the active one
    jitter: float = 0.01  # working jitter amplitude (frame widths)
    stroke: float = 0.015  # back-and-forth working stroke along the shaft (frame widths)
    width: float = 0.042  # shaft width at the tip at zoom 1 (frame widths)
    jaw_rate: tuple[float, float] = (0.15, 0.6)  # jaw open/close cycles per second
    # probability of a black (insulated) shaft with metallic jaws instead of a metallic one
    dark_shaft_prob: float = 0.3


@dataclass
class HandMotion:
    """How a person's hand and the patient's body move the camera in ``camera="human"`` (``docs/synth.md``).

    The camera assistant decides as in ``"policy"`` (:class:`CameraPolicy`: re-centre on the followed tip after a
    reaction delay, zoom in on a tool working in place, zoom out after far relocations) but executes each move
    as a person does, and a hand never holds still. Durations in s, distances in crop half-diagonals (as
    :class:`CameraPolicy`) of the image, magnification changes as fractions."""

    # -- executing a decided move: one or more fast sub-moves, overshoot, a pause, a correction
    sub_duration: tuple[float, float] = (0.4, 1.2)  # s of one sub-move; longer for longer sub-moves ...
    pulse_duration: tuple[float, float] = (0.15, 0.35)  # ... made of minimum-jerk pulses this long (submovements) ...
    pulse_spacing: tuple[float, float] = (0.5, 1.2)  # ... starting this many pulse lengths apart (< 1 overlaps)
    split_prob: float = 0.45  # probability that a move is done in two sub-moves (stop-and-go) ...
    split_share: tuple[float, float] = (0.35, 0.75)  # ... the first covering this share of the way ...
    split_pause: tuple[float, float] = (0.1, 0.5)  # ... with this pause, s, before the second
    overshoot: tuple[float, float] = (-0.1, 0.35)  # the last sub-move ends this share beyond the target (< 0: short)
    settle_pause: tuple[float, float] = (0.1, 0.5)  # s of stillness after it, before the correction
    correction_duration: tuple[float, float] = (0.15, 0.35)  # s of the correction back onto the target
    aside: float = 0.25  # each pulse strays sideways by ~this share of the sub-move's length (sd; they cancel out)
    zoom_bursts: tuple[int, int] = (1, 3)  # a zoom move is pushed in this many bursts (inclusive) ...
    zoom_burst_pause: tuple[float, float] = (0.1, 0.4)  # ... separated by pauses of this many s
    # -- small corrective moves of an idle hand (Poisson), not triggered by the instruments
    fidget_rate: float = 0.3  # per second while the camera is idle and the tip near the centre
    fidget_size: tuple[float, float] = (0.03, 0.12)  # length of one, half-diagonals
    fidget_duration: tuple[float, float] = (0.3, 0.8)  # s of one
    # -- continuous perturbations, added to the pose (not seen by the assistant's decisions as moves)
    tremor: float = 0.0025  # rms of the hand tremor, half-diagonals (band-limited noise) ...
    tremor_hz: tuple[float, float] = (3.0, 9.0)  # ... in this band, Hz
    drift: float = 0.012  # rms of the slow drift of the hand (Ornstein-Uhlenbeck), half-diagonals ...
    drift_time: float = 3.0  # ... with this correlation time, s
    breathing: tuple[float, float] = (0.008, 0.02)  # breathing: amplitude of the camera's motion over the tissue
    breathing_hz: tuple[float, float] = (0.2, 0.33)  # ventilator rate, Hz (12-20 breaths per minute)
    breathing_zoom: float = 0.006  # relative magnification change of a breath (the abdominal wall lifts the scope)
    heartbeat: tuple[float, float] = (0.0015, 0.004)  # heartbeat (pulsation): amplitude, half-diagonals
    heartbeat_hz: tuple[float, float] = (1.0, 1.5)  # heart rate, Hz (60-90 beats per minute)


FLAP_FIELDS = ("flap", "flap_px", "flap_deg", "flap_hz")
HAND_FIELDS = ("hand",)
"""Fields of :class:`SynthConfig` left out of `SynthConfig.to_dict()` unless ``camera == "human"``."""
CUE_FIELDS = ("cue",)
"""Fields of :class:`CameraPolicy` left out of `SynthConfig.to_dict()` while ``cue == 0`` (as the flap fields)."""
CAMERA_MODES = ("policy", "still", "smooth", "human")
"""Values of `SynthConfig.camera`: the simulated assistant moves the camera smoothly (``"policy"``, also called
``"smooth"``: the same simulation, draw for draw), the camera never moves (``"still"``), or the assistant moves it
as a person's hand does, with breathing and heartbeat (``"human"``, :class:`HandMotion`)."""


@dataclass
class SynthConfig:
    """Everything a synthetic video depends on besides its seed. Plain types only (YAML/JSON friendly)."""

    size: tuple[int, int] = (720, 1280)  # frame (H, W) in pixels
    fps: float = 25.0  # frame rate
    seconds: float = 10.0  # duration of a video
    step: int = 5  # dn of the ground-truth motion table (pairs (t, t+step))
    camera: str = "policy"  # "policy"/"smooth" (camera assistant), "still" (never moves), "human" (a hand's motion)
    n_tools: int | None = None  # instruments 0, 1 or 2; None draws 1 or 2 per video
    overlay: bool = True  # burnt-in timestamp and a grey box in the black border
    deformation: bool = True  # breathing-like tissue deformation (object motion)
    deformation_px: float = 3.0  # peak tissue displacement in px at 1280 width
    noise: float = 2.0  # gaussian noise sigma in grey levels (0 = off)
    blur: float = 0.6  # gaussian blur sigma in px at 1280 width (0 = off)
    vignette: float = 0.35  # relative darkening at the rim of the field of view (0 = off)
    flicker: float = 0.02  # brightness flicker amplitude (0 = off)
    texture: list[str] = field(default_factory=list)  # images/videos/.npy to build the world from; [] = procedural
    world_scale: float = 3.0  # world plane size in frame sizes
    circle_radius: tuple[float, float] = (0.46, 0.92)  # field-of-view radius range, in frame heights
    circle_jitter: float = 0.02  # field-of-view centre jitter, in frame widths
    crf: int = 18  # H.264 quality
    # one independently moving tissue flap (object motion, not in the ground truth): fraction of the crop
    # region's area it covers (0 = off; flap fields are left out of to_dict() then, so older sidecars still match)
    flap: float = 0.0
    flap_px: float = 60.0  # peak flap displacement over the background in px at 1280 width
    flap_deg: float = 8.0  # peak flap rotation over the background, degrees
    flap_hz: tuple[float, float] = (0.15, 0.5)  # frequency range of the flap's slow sinusoidal motions, Hz
    store_camera: bool = True  # also write {video}.camera.npy
    policy: CameraPolicy = field(default_factory=CameraPolicy)  # camera assistant parameters
    tool_motion: ToolMotion = field(default_factory=ToolMotion)  # instrument parameters
    hand: HandMotion = field(default_factory=HandMotion)  # camera="human": the hand's motion (else not in to_dict())

    def __post_init__(self) -> None:
        if isinstance(self.policy, dict):
            self.policy = from_dict(CameraPolicy, self.policy, where="policy")
        if isinstance(self.tool_motion, dict):
            self.tool_motion = from_dict(ToolMotion, self.tool_motion, where="tool_motion")
        if isinstance(self.hand, dict):
            self.hand = from_dict(HandMotion, self.hand, where="hand")
        self.size = (int(self.size[0]), int(self.size[1]))
        self.texture = [str(p) for p in (self.texture or [])]
        if self.size[0] < 64 or self.size[1] < 64:
            raise ConfigError(f"synth size must be at least 64x64, got {self.size[1]}x{self.size[0]}")
        if self.camera not in CAMERA_MODES:
            raise ConfigError(f"synth camera must be one of {', '.join(CAMERA_MODES)}, got {self.camera!r}")
        if self.n_tools is not None and self.n_tools not in (0, 1, 2):
            raise ConfigError(f"synth n_tools must be 0, 1, 2 or null, got {self.n_tools!r}")
        if not self.fps > 0 or not self.seconds > 0:
            raise ConfigError("synth fps and seconds must be positive")
        if int(self.step) < 1:
            raise ConfigError(f"synth step must be >= 1, got {self.step}")
        if self.world_scale < 2.0:
            raise ConfigError(f"synth world_scale must be >= 2, got {self.world_scale}")
        if not 0.0 <= self.flap <= 0.8:
            raise ConfigError(f"synth flap must be in [0, 0.8] (a fraction of the crop area), got {self.flap}")
        if self.flap_px < 0 or self.flap_deg < 0:
            raise ConfigError("synth flap_px and flap_deg must be >= 0")
        if not 0 < self.flap_hz[0] <= self.flap_hz[1]:
            raise ConfigError(f"synth flap_hz must be an increasing positive range, got {self.flap_hz}")
        lo, hi = self.policy.zoom_range
        if not 0.5 <= lo <= 1.0 <= hi <= 3.0:
            raise ConfigError(f"synth policy.zoom_range must contain 1 within [0.5, 3], got {self.policy.zoom_range}")
        lo, hi = self.policy.reaction_delay
        if not 0.0 <= lo <= hi:
            raise ConfigError(f"synth policy.reaction_delay must be an increasing range >= 0, got {(lo, hi)}")
        self._check_hand()
        if not 0.0 <= self.policy.cue <= 1.0:
            raise ConfigError(f"synth policy.cue must be in [0, 1] (the cue's opacity; 0 = off), got {self.policy.cue}")

    def _check_hand(self) -> None:
        h = self.hand
        for k in ("sub_duration", "pulse_duration", "pulse_spacing", "split_share", "split_pause", "overshoot",
                  "settle_pause", "correction_duration", "zoom_bursts", "zoom_burst_pause", "fidget_size",
                  "fidget_duration", "tremor_hz", "breathing", "breathing_hz", "heartbeat", "heartbeat_hz"):
            lo, hi = getattr(h, k)
            if not lo <= hi:
                raise ConfigError(f"synth hand.{k} must be an increasing range, got {(lo, hi)}")
        if h.pulse_duration[0] <= 0 or h.pulse_spacing[0] <= 0 or h.zoom_bursts[0] < 1:
            raise ConfigError("synth hand.pulse_duration, hand.pulse_spacing must be positive, hand.zoom_bursts >= 1")
        if not 0.0 <= h.split_prob <= 1.0 or h.fidget_rate < 0 or h.tremor < 0 or h.drift < 0 or h.drift_time <= 0:
            raise ConfigError("synth hand: split_prob in [0, 1], fidget_rate, tremor, drift >= 0, drift_time > 0")
        if h.tremor_hz[1] > self.fps / 2:
            raise ConfigError(f"synth hand.tremor_hz {h.tremor_hz} must lie below the Nyquist rate {self.fps / 2:g} Hz")

    @property
    def n_frames(self) -> int:
        return max(1, int(round(self.seconds * self.fps)))

    def to_dict(self) -> dict[str, Any]:
        """Plain nested dict (lists instead of tuples), ``from_dict(to_dict())`` round-trips.

        Without a flap (``flap == 0``) the ``flap*`` fields are left out, and without the anticipation cue
        (``policy.cue == 0``) ``policy.cue`` is, so such a video's sidecar is the one written before these
        options existed (and :func:`~.files.is_complete` still accepts it); the same holds for ``hand`` unless
        ``camera == "human"``."""
        d = to_dict(self)
        if not self.flap:
            for k in FLAP_FIELDS:
                d.pop(k, None)
        if not self.policy.cue:
            for k in CUE_FIELDS:
                d["policy"].pop(k, None)
        if self.camera != "human":
            for k in HAND_FIELDS:
                d.pop(k, None)
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any] | None) -> SynthConfig:
        """Build from a plain (YAML/JSON) dict; unknown keys raise :class:`ConfigError`."""
        return from_dict(cls, d or {}, where="synth")


def _streams(seed: int | np.random.SeedSequence) -> list[np.random.Generator]:
    """The video's five independent generators: ``[layout, camera policy, tools, world texture, rendering]``."""
    ss = seed if isinstance(seed, np.random.SeedSequence) else np.random.SeedSequence(int(seed))
    # 0 layout, 1 camera policy, 2 tools, 3 world texture, 4 rendering
    return [np.random.default_rng(s) for s in ss.spawn(5)]


def _flap_stream(seed: int | np.random.SeedSequence) -> np.random.Generator:
    """The tissue flap's generator: a sixth child of the seed (spawn key ``(..., 5)``), made directly so that it
    neither shifts the five streams of :func:`_streams` nor depends on how often ``seed`` was spawned."""
    ss = seed if isinstance(seed, np.random.SeedSequence) else np.random.SeedSequence(int(seed))
    return np.random.default_rng(np.random.SeedSequence(ss.entropy, spawn_key=(*ss.spawn_key, 5)))


def _hand_stream(seed: int | np.random.SeedSequence) -> np.random.Generator:
    """The hand's generator (``camera="human"``: tremor, drift, breathing, heartbeat, how moves are executed): a
    seventh child of the seed (spawn key ``(..., 6)``), made directly as :func:`_flap_stream`, so that the other
    streams' draws are those of every other camera mode."""
    ss = seed if isinstance(seed, np.random.SeedSequence) else np.random.SeedSequence(int(seed))
    return np.random.default_rng(np.random.SeedSequence(ss.entropy, spawn_key=(*ss.spawn_key, 6)))
