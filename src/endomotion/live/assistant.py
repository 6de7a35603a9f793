"""The live camera assistant: frames in, one predicted camera motion and servo command every ``every`` frames out.

:class:`Assistant` is the loop of ``endomotion live`` as a library (``docs/live.md``). Per frame pushed:

1. **Rate.** A frame's stream time ``t`` (s) maps to the predictor's frame index ``floor((t - t0) * fps)`` at
   the rate it was trained at (``fps`` from its checkpoint; 25 when the checkpoint predates it). A stream at a
   higher rate (50/60 fps) is resampled by keeping the first frame of each index; frames a slow consumer lost
   leave a gap that is filled by holding the last frame (what a video player shows); a gap longer than a
   sequence restarts the buffer.
2. **Field of view.** ``crop="auto"`` detects the circular field of view on the first ``fov_warmup`` frames
   (:func:`~endomotion.fov.detect.detect_circle`, combined as ``prepare`` does) and crops the largest 4:3
   rectangle inside it (``prepare``'s crop and resampling); no circle: the whole frame. Every ``fov_every``
   frames one more detection (~7 ms at 1280x720) checks the view: a circle that moved or changed size by more
   than ``fov_tolerance`` of its radius twice in a row (a scope swap, a zoom), or a new frame size, re-crops
   and restarts the buffer. ``crop="none"``: the whole frame resized to 240x320, as ``prepare --crop none``.
3. **Motion.** Each consecutive pair ``dn`` frames apart that a coming prediction needs is estimated once, when
   its second frame arrives (:meth:`needs_pair`), so a prediction frame costs one pair and one predictor pass.
4. **Prediction.** Once ``(N - 1) * dn + 1`` frames are buffered, every ``every`` frames (default the
   checkpoint's ``dc``: the grid of offline ``evaluate``) the predictor sees the ``N`` recall frames (and, with
   history, their ``N - 1`` motions) and predicts the motion from the current frame ``t`` to ``t + dn``
   (``docs/conventions.md``, px at 240x320): the same inputs, resampling and code as ``evaluate``.
5. **Servo.** The prediction's AutoLaparo label, the Benhimane–Malis twist of its homography in the camera
   frame (:class:`~endomotion.servo.ServoController`: deadband when ``static`` or when the estimator's
   confidence ``err_px`` is poor, saturation, watchdog) and the joint rates of a laparoscope about its trocar
   (:class:`~endomotion.servo.TrocarScope`).
"""

from __future__ import annotations

import math
import time
from collections import deque
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field

import numpy as np
import torch

from .. import WORK_SIZE
from ..errors import UsageError
from ..fov.crop import Circle, CropBox, apply_crop, crop_box_for_circle, full_frame_box
from ..io.frames import frames_to_tensor

__all__ = ["Assistant", "LiveConfig", "Prediction", "ServoConfig", "LABELS", "CROP_MODES", "DEFAULT_FPS",
           "intrinsics_for"]

LABELS = ("static", "up", "down", "left", "right", "zoom_in", "zoom_out")
"""AutoLaparo's motion classes, the ``label`` of a prediction."""
CROP_MODES = ("auto", "circle", "none")
TIMINGS_KEPT = 10_000
"""How many of the latest per-component timings :attr:`Assistant.timings` keeps (~7 min of frames at 25 fps)."""
DEFAULT_FPS = 25.0
"""The frame rate assumed for a checkpoint that does not record its training videos' rate."""


@dataclass
class ServoConfig:
    """The servo of a prediction (``docs/live.md``, ``docs/servo.md``).

    Attributes:
        gain: ``λ`` (1/s) of the Benhimane–Malis law. depth: ``d*`` (m), the distance to the tissue: ``v``
            scales with it (the law knows translation only up to ``1/d*``).
        rotation_gain: ``λ`` of the rotation (None: ``gain``).
        max_err_px: deadband on the estimator's confidence: a zero twist when the largest ``err_px`` of the
            last three recall motions exceeds it (None: off).
        timeout_s: the watchdog: :meth:`Assistant.command` is zero when the last prediction is older.
        max_v: m/s, max_w: rad/s: saturation (None: off).
        view_angle_deg: the scope's viewing angle (0 or 30). T_scope_cam: 4x4 camera-to-scope transform (None:
            identity). insertion_m: the scope's insertion depth (m) at which the twist is projected onto the
            trocar's four degrees of freedom (a robot passes its own joint state to
            :meth:`~endomotion.servo.TrocarScope.project`).
    """

    gain: float = 0.5
    depth: float = 0.1
    rotation_gain: float | None = None
    max_err_px: float | None = 2.0
    timeout_s: float = 0.5
    max_v: float | None = 0.02
    max_w: float | None = 0.3
    view_angle_deg: float = 0.0
    T_scope_cam: list[list[float]] | None = None
    insertion_m: float = 0.1


@dataclass
class LiveConfig:
    """Options of :class:`Assistant`.

    Attributes:
        crop: ``auto`` (the field-of-view circle if found, else the whole frame), ``circle`` (wait for one),
            ``none`` (the whole frame).
        every: frames (at the predictor's rate) between predictions; None: the checkpoint's ``dc``.
        fov_warmup: frames the first detection combines. fov_every: frames between view checks (0: never).
        fov_tolerance: a circle whose centre or radius moved by more than this share of the radius is a new view.
        intrinsics: ``(fx, fy, cx, cy)`` in pixels of the **source** frame (None: from ``hfov_deg``).
        hfov_deg: horizontal field of view across the circle's diameter (the whole frame width without a circle).
        parallel: run the predictor's image branch in a worker thread while the estimator measures the newest
            pair (the same result; on 2 cores the latency is about the larger of the two instead of their sum).
        servo: the servo options.
    """

    crop: str = "auto"
    every: int | None = None
    fov_warmup: int = 5
    fov_every: int = 50
    fov_tolerance: float = 0.05
    intrinsics: tuple[float, float, float, float] | None = None
    hfov_deg: float = 70.0
    parallel: bool = True
    servo: ServoConfig = field(default_factory=ServoConfig)

    def __post_init__(self) -> None:
        if self.crop not in CROP_MODES:
            raise UsageError(f"crop must be one of {', '.join(CROP_MODES)}, got {self.crop!r}")
        if self.every is not None and int(self.every) < 1:
            raise UsageError(f"every must be >= 1 frame, got {self.every}")
        if int(self.fov_warmup) < 1 or int(self.fov_every) < 0:
            raise UsageError("fov_warmup must be >= 1 and fov_every >= 0")
        if self.intrinsics is not None:
            vals = tuple(float(v) for v in self.intrinsics)
            if len(vals) != 4 or not all(math.isfinite(v) for v in vals) or vals[0] <= 0 or vals[1] <= 0:
                raise UsageError(f"intrinsics must be fx,fy,cx,cy (finite, fx, fy > 0), got {self.intrinsics}")
            self.intrinsics = vals
        if not 0.0 < float(self.hfov_deg) < 180.0:
            raise UsageError(f"hfov must be in (0, 180) degrees, got {self.hfov_deg}")


@dataclass
class Prediction:
    """One prediction of :class:`Assistant` (one line of ``endomotion live``'s JSONL, :meth:`to_json`).

    Attributes:
        frame: source frame index of the current frame ``t`` (the last recall frame). time: its stream time (s).
        duv: ``(4, 2)`` float32, px at 240x320: the predicted motion from ``t`` to ``t + dn``
            (``docs/conventions.md``: where the corners of the predicted view lie in frame ``t``, minus the corners).
        homography: ``(3, 3)`` float64 ``H_t_from_tn`` of ``duv`` at 240x320.
        label: one of :data:`LABELS`.
        twist: the servo's camera twist (:class:`~endomotion.servo.Twist`, camera frame, m/s and rad/s), zero in
            the deadband. servo: why it is what it is (``ok``, ``static``, ``low_confidence``, ``invalid``).
        joints: ``(4,)`` pan, tilt, roll (rad/s) and insertion (m/s) rates about the trocar.
        err_px: the largest ``err_px`` of the last three recall motions (None: the estimator gives none).
        horizon_s: how far ahead the prediction looks, ``dn / fps``.
        latency_ms: from the arrival of the current frame's encoded frame (before its decoding:
            :attr:`~endomotion.live.sources.Frame.arrived_at`; a frame pushed without it: from its push) to this
            prediction, made (``docs/live.md``).
        decode_ms: the share of ``latency_ms`` spent decoding that frame (its ``decoded_at - arrived_at``; 0 for a
            frame pushed without them).
    """

    frame: int
    time: float
    duv: np.ndarray
    homography: np.ndarray
    label: str
    twist: object
    servo: str
    joints: np.ndarray
    err_px: float | None
    horizon_s: float
    latency_ms: float
    decode_ms: float = 0.0

    def to_json(self) -> dict:
        """The JSONL record (schema in ``docs/live.md``)."""
        r = lambda a, n=4: np.round(np.asarray(a, dtype=np.float64), n).tolist()
        return {"frame": int(self.frame), "time": round(float(self.time), 6), "duv": r(self.duv),
                "homography": r(self.homography, 8), "label": self.label,
                "twist": {"v": r(self.twist.v, 6), "w": r(self.twist.w, 6)}, "servo": self.servo,
                "joints": dict(zip(("pan", "tilt", "roll", "insertion"), r(self.joints, 6))),
                "err_px": None if self.err_px is None or not math.isfinite(self.err_px) else round(self.err_px, 3),
                "horizon_s": round(float(self.horizon_s), 4), "latency_ms": round(float(self.latency_ms), 3),
                "decode_ms": round(float(self.decode_ms), 3)}


def gray_of(crop: np.ndarray) -> np.ndarray:
    """``(H, W)`` uint8 gray of a uint8 RGB crop: :func:`~endomotion.estimation.guided.gray_uint8` of its float
    image (what the estimator computes from the images offline, byte for byte)."""
    from ..estimation.guided import gray_uint8

    return gray_uint8(frames_to_tensor(crop[None]))[0]


def intrinsics_for(box: CropBox, source_size: tuple[int, int], circle: Circle | None, cfg: LiveConfig):
    """:class:`~endomotion.servo.Intrinsics` of the 240x320 crop frame for the crop ``box`` of a source frame of
    ``source_size`` ``(H, W)``: from ``cfg.intrinsics`` (source pixels), else from ``cfg.hfov_deg`` across the
    circle's diameter centred on it (without a circle: across the source width, centred on the frame)."""
    from ..servo import Intrinsics

    if cfg.intrinsics is not None:
        fx, fy, cx, cy = cfg.intrinsics
        src = Intrinsics(fx, fy, cx, cy, source_size)
    elif circle is not None:
        f = circle.radius / math.tan(math.radians(cfg.hfov_deg) / 2.0)
        src = Intrinsics(f, f, circle.center_x, circle.center_y, source_size)
    else:
        src = Intrinsics.from_hfov(cfg.hfov_deg, source_size)
    return src.to_crop((box.x0, box.y0, box.w, box.h), box.out_size)


def _circle_changed(a: Circle, b: Circle, tol: float) -> bool:
    shift = math.hypot(a.center_x - b.center_x, a.center_y - b.center_y)
    return shift > tol * a.radius or abs(a.radius - b.radius) > tol * a.radius


class Assistant:
    """The live loop (module docstring): ``push(frame, t)`` per decoded frame, a :class:`Prediction` every
    ``every`` frames once enough are buffered.

    Args:
        predictor: a :class:`~endomotion.prediction.model.MotionPredictor` (eval mode) or an exported runner with
            the same call (``endomotion.deploy``).
        estimator: an :class:`~endomotion.estimation.base.Estimator` (the one the predictor's history was trained
            with, normally the default ``guided``).
        meta: the predictor's checkpoint metadata: ``dn``, ``dc``, ``input_size``, ``sigma`` and, when recorded,
            ``fps`` (the training videos' rate).
        config: :class:`LiveConfig`.
        clock: seconds, for latencies and the watchdog (``time.perf_counter``).

    Example:
        >>> assistant = Assistant.from_checkpoint("runs/predictor/predictor.pt")    # doctest: +SKIP
        >>> for p in assistant.run("case.mp4"):                                      # doctest: +SKIP
        ...     print(p.frame, p.label, p.twist.w)
    """

    def __init__(self, predictor, estimator, meta: dict, config: LiveConfig | None = None, *,
                 clock: Callable[[], float] = time.perf_counter):
        from ..evaluation.stats import classify_labels  # noqa: F401  (imported here, not in the first frame's time)
        from ..servo import ServoController, TrocarScope

        self.predictor, self.estimator, self.meta = predictor, estimator, dict(meta)
        self.config = cfg = config or LiveConfig()
        self.clock = clock
        self.recall = int(predictor.recall)
        self.history = bool(predictor.history)
        self.dn = int(self.meta.get("dn", 5))
        self.every = int(cfg.every or self.meta.get("dc", self.dn))
        self.input_size = tuple(int(v) for v in self.meta.get("input_size", WORK_SIZE))
        fps = self.meta.get("fps")
        self.fps_recorded = fps is not None
        self.fps = float(fps) if fps else DEFAULT_FPS
        self.sigma = float(self.meta.get("sigma") or 0.0)
        self.span = (self.recall - 1) * self.dn + 1
        self._controller_cls, self._scope = ServoController, TrocarScope(
            view_angle_deg=cfg.servo.view_angle_deg,
            T_scope_cam=None if cfg.servo.T_scope_cam is None else np.asarray(cfg.servo.T_scope_cam, float))
        self.controller = None
        self.intrinsics = None
        self._pool = None  # one worker thread for the predictor's image branch (config.parallel)
        # a guided estimator works on gray levels: each frame's is computed once, a first frame's corners ahead
        self._by_gray = hasattr(estimator, "estimate_gray") and hasattr(estimator, "corners")
        # counters a caller can read (run summaries, benchmarks)
        self.frames_in = 0          # frames pushed
        self.frames_used = 0        # frames that entered the buffer (after resampling)
        self.frames_held = 0        # frames repeated to fill a gap
        self.resets = 0             # buffer restarts (view change, long gap)
        self.skipped = 0            # predictions due but not made (an invalid motion in the recall)
        self.network_pairs = 0      # pairs for which the guided estimator needed its network
        # the latest seconds per component (bounded: a live run lasts hours)
        self.timings: dict[str, deque[float]] = {k: deque(maxlen=TIMINGS_KEPT)
                                                 for k in ("fov", "crop", "estimator", "predictor", "servo")}
        self.box: CropBox | None = None
        self.circle: Circle | None = None
        self.source_size: tuple[int, int] | None = None
        self._t0: float | None = None
        self._base = 0  # the predictor-rate frame index (since the first frame) of buffer frame 0
        self._warm: list[tuple[np.ndarray, int, float, float]] = []
        self._fits: list[Circle | None] = []
        self._changed = 0
        self._new_circle: Circle | None = None
        self._reset_buffer()

    # ------------------------------------------------------------------------------------------------------
    @classmethod
    def from_checkpoint(cls, checkpoint, *, estimator="guided_fast", weights=None, backend: str = "onnxruntime",
                        config: LiveConfig | None = None, device: str = "cpu", **kw) -> Assistant:
        """An assistant from a predictor checkpoint (``.pt``, or an exported ``.onnx`` / TorchScript file with
        ``backend`` ``onnxruntime`` / ``torchscript``) and an estimator name (or object)."""
        from ..estimation.registry import make_estimator

        predictor, meta = load_live_predictor(checkpoint, backend=backend, device=device)
        est = make_estimator(estimator, weights=weights, device=device) if isinstance(estimator, str) else estimator
        assistant = cls(predictor, est, meta, config, **kw)
        assistant.warmup()
        return assistant

    def warmup(self) -> None:
        """One predictor pass and one estimator pair on blank frames, so that the first prediction of a stream
        does not pay for the first-call allocations (~0.1-0.3 s on a CPU)."""
        h, w = self.input_size
        hist = torch.zeros(1, self.recall - 1, 4, 2) if self.history else None
        from ..prediction.model import predict

        clip = torch.zeros(1, self.recall, 3, h, w)
        feats = self._features_async(clip)  # also starts the worker thread
        blank = torch.full((1, 3, *WORK_SIZE), 0.5)
        self.estimator.estimate(blank, blank)
        with torch.inference_mode():
            predict(self.predictor, clip, hist, self.input_size,
                    features=None if feats is None else feats.result()[0])

    # ------------------------------------------------------------------------------------------------------
    def _reset_buffer(self) -> None:
        self._crops: dict[int, np.ndarray] = {}
        self._small: dict[int, np.ndarray] = {}
        self._motions: dict[int, tuple[np.ndarray, bool, float]] = {}
        self._gray: dict[int, np.ndarray] = {}            # the frames' gray levels (a guided estimator's input)
        self._tracked: dict[int, np.ndarray | None] = {}  # corners of a pair's first frame, computed ahead
        self._pending: list[int] = []                     # first frames whose corners are still to compute
        self._stamp: dict[int, tuple[int, float]] = {}  # model index -> (source frame, stream time)
        self._last_m: int | None = None

    def reset(self) -> None:
        """Forget the buffer, the view and the servo state (a new stream)."""
        self._reset_buffer()
        self.box = self.circle = self.source_size = None
        self._t0, self._warm, self._fits, self._changed = None, [], [], 0
        self._base = 0
        if self.controller is not None:
            self.controller.reset()

    def needs_pair(self, a: int) -> bool:
        """Whether the pair ``a -> a + dn`` (buffer indices) is a recall motion of some prediction."""
        if not self.history and a < 0:
            return False
        for i in range(self.recall - 1):
            s = a - i * self.dn
            if s >= 0 and s % self.every == 0:
                return True
        return False

    def due(self, m: int) -> bool:
        """Whether a prediction is due when buffer frame ``m`` (0-based since the last reset) arrives."""
        s = m - (self.span - 1)
        return s >= 0 and s % self.every == 0

    # ------------------------------------------------------------------------------------------------------
    def _set_view(self, frame_size: tuple[int, int], circle: Circle | None) -> None:
        from ..servo import HomographyServo

        s = self.config.servo
        self.source_size, self.circle = frame_size, circle
        self.box = (crop_box_for_circle(circle, frame_size, out_size=WORK_SIZE) if circle is not None
                    else full_frame_box(frame_size, WORK_SIZE))
        self.intrinsics = intrinsics_for(self.box, frame_size, circle, self.config)
        law = HomographyServo(self.intrinsics, gain=s.gain, depth=s.depth, rotation_gain=s.rotation_gain)
        self.controller = self._controller_cls(law, sigma=self.sigma, max_err_px=s.max_err_px,
                                               timeout_s=s.timeout_s, max_v=s.max_v, max_w=s.max_w)

    def _detect(self, frame: np.ndarray) -> Circle | None:
        from ..fov.detect import detect_circle

        t = self.clock()
        c = detect_circle(frame)
        self.timings["fov"].append(self.clock() - t)
        return c

    def _view(self, frame: np.ndarray, index: int, t: float, arrival: tuple[float, float]) -> list:
        """Frames ready to enter the buffer (the warm-up's, once the view is known)."""
        size = tuple(frame.shape[:2])
        if self.source_size is not None and size != self.source_size:  # a new source: new view, new buffer
            self._reset_buffer()
            self.box = self.circle = self.source_size = None
            self._warm, self._fits, self._t0, self._base = [], [], None, 0
            self.resets += 1
        if self.box is not None:
            return [(frame, index, t, arrival)]
        if self.config.crop == "none":
            self._set_view(size, None)
            return [(frame, index, t, arrival)]
        from ..fov.detect import combine_fits

        self._fits.append(self._detect(frame))
        self._warm.append((frame, index, t, arrival))
        if len(self._warm) < self.config.fov_warmup:
            return []
        circle = combine_fits(self._fits)
        if circle is None and self.config.crop == "circle":  # keep looking on the newest frames
            self._warm, self._fits = self._warm[1:], self._fits[1:]
            return []
        self._set_view(size, circle)
        ready, self._warm, self._fits = self._warm, [], []
        return ready

    def _check_view(self, frame: np.ndarray) -> bool:
        """One view check; True when the view changed (twice in a row) and was re-cropped."""
        if self.config.crop == "none":
            return False
        c = self._detect(frame)
        if c is None:  # a dark or smoky frame is no evidence of a new view
            return False
        if self.circle is not None and not _circle_changed(self.circle, c, self.config.fov_tolerance):
            self._changed = 0
            return False
        self._changed += 1
        if self._changed < 2:
            return False
        self._changed = 0
        self._set_view(self.source_size, c)
        self._reset_buffer()
        self.resets += 1
        return True

    # ------------------------------------------------------------------------------------------------------
    def push(self, frame: np.ndarray, t: float | None = None, *, index: int | None = None,
             arrived_at: float | None = None, decoded_at: float | None = None) -> Prediction | None:
        """Feed one decoded frame.

        Args:
            frame: uint8 RGB ``(H, W, 3)`` of the source (any size; cropped as ``config.crop`` says).
            t: its stream time in s (None: ``index / fps``, a stream at the predictor's rate).
            index: its source frame index (None: the count of frames pushed so far).
            arrived_at: ``clock()`` when its encoded frame was received, before decoding (a source
                :class:`~endomotion.live.sources.Frame`'s): the start of a prediction's ``latency_ms`` (None:
                ``decoded_at``).
            decoded_at: ``clock()`` when it was decoded (None: now); ``decoded_at - arrived_at`` is a
                prediction's ``decode_ms``.

        Returns:
            The :class:`Prediction` made at this frame, or None (not due, still buffering, resampled away).
        """
        decoded = self.clock() if decoded_at is None else float(decoded_at)
        start = decoded if arrived_at is None else float(arrived_at)
        arrival = (start, decoded - start)
        if frame.dtype != np.uint8 or frame.ndim != 3 or frame.shape[2] != 3:
            raise ValueError(f"frame must be uint8 RGB (H, W, 3), got {frame.dtype} {frame.shape}")
        index = self.frames_in if index is None else int(index)
        self.frames_in += 1
        t = index / self.fps if t is None else float(t)
        out = None
        for f, i, ti, st in self._view(frame, index, t, arrival):
            p = self._enter(f, i, ti, st)
            out = p or out
        return out

    def _enter(self, frame: np.ndarray, index: int, t: float, arrival: tuple[float, float]) -> Prediction | None:
        if self._t0 is None:
            self._t0 = t
        m = math.floor((t - self._t0) * self.fps + 1e-6) - self._base
        last = self._last_m
        if last is not None and m <= last:
            return None  # resampled away: this model frame is already buffered
        if last is not None and m - last > self.span:  # a long gap (stall, seek): start over from here
            self._base += m
            self._reset_buffer()
            self.resets += 1
            m, last = 0, None
        if self.config.fov_every and last is not None and m % self.config.fov_every == self.dn // 2 + 1:
            if self._check_view(frame):  # re-cropped: start over from here
                self._base += m
                m, last = 0, None
        t1 = self.clock()
        crop = apply_crop(frame, self.box)
        self.timings["crop"].append(self.clock() - t1)
        out = None
        if last is not None:
            for g in range(last + 1, m):  # frames a slow consumer lost: hold the last one
                self.frames_held += 1
                self._add(g, self._crops[last], *self._stamp[last], arrival, predict=False)
        return self._add(m, crop, index, t, arrival) or out

    def _add(self, m: int, crop: np.ndarray, index: int, t: float, arrival: tuple[float, float], *,
             predict: bool = True) -> Prediction | None:
        self.frames_used += 1
        self._crops[m], self._stamp[m], self._last_m = crop, (index, t), m
        for k in [k for k in self._crops if k < m - self.span]:
            del self._crops[k]
            self._stamp.pop(k, None)
            self._small.pop(k, None)
        for d in (self._motions, self._gray, self._tracked):
            for k in [k for k in d if k < m - self.span]:
                del d[k]
        due = predict and self.due(m)
        if not due:  # off a prediction's path: what the next predictions need of the frames so far
            self._track_pending()
            if self.in_recall(m):
                self._resized(m)
        # the predictor's image branch needs only the frames: it runs beside the newest pair's estimate
        recall = self._recall(m) if due else None
        features = self._features_async(recall) if due else None
        a = m - self.dn
        pair = a >= 0 and a in self._crops and self.needs_pair(a)
        first = self._by_gray and self.needs_pair(m)  # m is a coming pair's first frame
        if self._by_gray and (pair or first):
            self._gray[m] = gray_of(crop)
        if pair:
            self._estimate(a, m)
        if first:
            self._pending.append(m)
        if due:
            return self._predict(m, arrival, recall, features)
        return None

    def _track_pending(self) -> None:
        for k in self._pending:
            if k in self._gray and k not in self._tracked:
                self._tracked[k] = self.estimator.corners(self._gray[k])
        self._pending = []

    def _recall(self, m: int) -> torch.Tensor:
        """The recall frames of the prediction at buffer frame ``m`` at the predictor's input size, ``(1, N, 3, h,
        w)`` float in [0, 1] (resized as ``evaluate`` does)."""
        s = m - (self.span - 1)
        return frames_to_tensor(np.stack([self._resized(f) for f in range(s, m + 1, self.dn)]))[None]

    def _resized(self, f: int) -> np.ndarray:
        """Buffer frame ``f`` at the predictor's input size (resized once, as ``evaluate`` does)."""
        from ..data.sequences import resize_frames

        if f not in self._small:
            self._small[f] = resize_frames(self._crops[f][None], self.input_size)[0]
        return self._small[f]

    def may_predict(self, t: float) -> bool:
        """Whether a frame at stream time ``t`` (s), pushed next, could be a prediction's (False while the view or
        the rate's origin is still unknown)."""
        if self._t0 is None or self.box is None:
            return False
        m = math.floor((t - self._t0) * self.fps + 1e-6) - self._base
        return self.due(m) or (self._last_m is not None and m - self._last_m > self.span)

    def in_recall(self, m: int) -> bool:
        """Whether buffer frame ``m`` is a recall frame of some prediction (now or to come)."""
        return any(self.due(m + i * self.dn) for i in range(self.recall))

    def _features_async(self, recall: torch.Tensor):
        """A future of the predictor's image branch (None: the predictor has no separate one, e.g. an exported
        graph, or ``config.parallel`` is off: it runs whole after the estimate)."""
        if not (self.config.parallel and hasattr(self.predictor, "image_features")):
            return None
        if self._pool is None:
            from concurrent.futures import ThreadPoolExecutor

            self._pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="predictor")

        def run():
            t = self.clock()
            with torch.inference_mode():
                out = self.predictor.image_features(recall)
            return out, self.clock() - t

        return self._pool.submit(run)

    def _estimate(self, a: int, b: int) -> None:
        t = self.clock()
        images = lambda: tuple(frames_to_tensor(np.stack([self._crops[a], self._crops[b]]))[:, None])
        if self._by_gray and a in self._gray and b in self._gray:  # the same answer as on the images
            if a not in self._tracked:
                self._tracked[a] = self.estimator.corners(self._gray[a])
            out = self.estimator.estimate_gray(self._gray[a][None], self._gray[b][None],
                                               corners=[self._tracked[a]], images=images)
        else:
            out = self.estimator.estimate(*images())  # float in [0, 1], as offline
        duv = out.duv.detach().float().cpu().numpy().reshape(4, 2)
        ok = bool(out.valid.reshape(-1)[0]) and bool(np.isfinite(duv).all())
        err = float(out.err_px.reshape(-1)[0]) if getattr(out, "err_px", None) is not None else math.nan
        self._motions[a] = (duv, ok, err)
        self.timings["estimator"].append(self.clock() - t)
        self.network_pairs += int(any(getattr(self.estimator, "last_network", None) or [False]))

    def _predict(self, m: int, arrival: tuple[float, float], recall: torch.Tensor,
                 features=None) -> Prediction | None:
        from ..geometry import duv_to_homography
        from ..prediction.model import predict

        s = m - (self.span - 1)
        frames = [s + i * self.dn for i in range(self.recall)]
        pairs = [self._motions.get(f) for f in frames[:-1]]
        feats, spent = features.result() if features is not None else (None, 0.0)
        if self.history and any(p is None or not p[1] for p in pairs):
            self.skipped += 1
            return None
        t = self.clock()
        hist = torch.from_numpy(np.stack([p[0] for p in pairs]))[None] if self.history else None
        with torch.inference_mode():
            duv = predict(self.predictor, recall, hist, self.input_size, features=feats)[0, 0].float().cpu()
        self.timings["predictor"].append(self.clock() - t + spent)  # its image branch ran beside the estimator
        t = self.clock()
        duv_np = duv.numpy().astype(np.float32)
        H = duv_to_homography(duv.double()[None], WORK_SIZE)[0].numpy()
        errs = [p[2] for p in pairs[-3:] if p is not None] if self.history else []
        err = max(errs) if errs and all(math.isfinite(e) for e in errs) else None
        label = self._label(duv_np, H)
        now = self.clock()
        twist = self.controller.update(duv_np, now, err, static=label == "static", homography=H)
        reason = self.controller.reason
        joints = self._scope.project(twist, (0.0, 0.0, 0.0, self.config.servo.insertion_m)).rates
        self.timings["servo"].append(self.clock() - t)
        index, time_s = self._stamp[m]
        return Prediction(frame=index, time=time_s, duv=duv_np, homography=H, label=label, twist=twist,
                          servo=reason, joints=joints, err_px=err, horizon_s=self.dn / self.fps,
                          latency_ms=(self.clock() - arrival[0]) * 1e3, decode_ms=arrival[1] * 1e3)

    def _label(self, duv: np.ndarray, H: np.ndarray | None = None) -> str:
        from ..evaluation.stats import classify_labels

        if not np.isfinite(duv).all() or (H is not None and not np.isfinite(H).all()):
            return "static"
        return LABELS[int(classify_labels(duv[None].astype(np.float64), self.sigma,
                                          homography=None if H is None else H[None])[0])]

    # ------------------------------------------------------------------------------------------------------
    def command(self, now: float | None = None):
        """The twist to send now (:meth:`ServoController.command`: the last prediction's, zero when it is older
        than ``timeout_s``)."""
        from ..servo import Twist

        if self.controller is None:
            return Twist.zero()
        return self.controller.command(self.clock() if now is None else now)

    @property
    def current_crop(self) -> np.ndarray | None:
        """The newest buffered 240x320 frame (for overlays)."""
        return None if self._last_m is None else self._crops.get(self._last_m)

    def run(self, source, *, on_frame: Callable | None = None, max_frames: int | None = None,
            **source_kw) -> Iterator[Prediction]:
        """Predictions of a whole source: a path/URL (:func:`endomotion.live.sources.open_source`, with
        ``source_kw``) or an iterable of ``(frame, t)`` / source frames. ``on_frame(assistant, prediction or
        None)`` runs after every frame (overlays); ``max_frames``: stop after that many frames."""
        from .sources import open_source

        frames: Iterable = open_source(str(source), **source_kw) if isinstance(source, (str, bytes)) or hasattr(
            source, "__fspath__") else source
        try:
            # latency_ms runs from a frame's arrival (FrameSource: before its decoding). A paced source (realtime, a
            # device, a stream) hands a frame over when it is due: a frame that waits for the loop waits in its
            # latency. A file, folder or bag read as fast as the loop goes has every frame there at any time: one
            # decoded before the loop asked for it (prefetched, read ahead) was not waiting to be used, and counts
            # as decoded at the loop's request (its decoding, and the time since that request)
            paced = bool(getattr(frames, "realtime", False) or getattr(frames, "live", getattr(
                frames, "kind", None) in ("device", "url")))
            prefetch = getattr(frames, "prefetch", None)
            it = iter(frames)
            n = 0
            while max_frames is None or n < max_frames:
                asked = time.perf_counter()  # the sources' clock
                try:
                    item = next(it)
                except StopIteration:
                    break
                n += 1
                if prefetch is not None and hasattr(item, "time") and not self.may_predict(item.time):
                    prefetch()  # decode the next frame beside this one's work, never beside a prediction's
                if hasattr(item, "image"):
                    arrived, decoded = getattr(item, "arrived_at", None), getattr(item, "decoded_at", None)
                    if not paced and arrived is not None and decoded is not None and decoded < asked:
                        arrived, decoded = arrived + (asked - decoded), asked
                    p = self.push(item.image, item.time, index=item.index, arrived_at=arrived, decoded_at=decoded)
                else:
                    img, t = item
                    p = self.push(img, t)
                if on_frame is not None:
                    on_frame(self, p)
                if p is not None:
                    yield p
        finally:
            close = getattr(frames, "close", None)
            if close is not None and frames is not source:
                close()


def _onnx_suffix(path) -> bool:
    return str(path).lower().endswith(".onnx")


def load_live_predictor(checkpoint, *, backend: str = "torch", device: str = "cpu"):
    """``(predictor, meta)`` for :class:`Assistant`: a ``.pt`` checkpoint in torch, or with
    ``backend="onnxruntime"`` an exported ``.onnx`` file (one graph) or a ``.pt`` whose image branch and head are
    exported on the first start and cached (:class:`~endomotion.live.split.OnnxImageBranchPredictor`: the branch
    runs beside the estimator)."""
    from ..prediction.checkpoint import load_predictor

    if backend == "torch":
        if _onnx_suffix(checkpoint):
            raise UsageError(f"{checkpoint}: an ONNX file runs with --backend onnxruntime")
        return load_predictor(checkpoint, device)
    if backend == "onnxruntime":
        from ..deploy import load_exported

        if _onnx_suffix(checkpoint):  # one graph: it runs after the newest motion is measured
            return load_exported(checkpoint, kind="predictor")
        from .split import OnnxImageBranchPredictor  # a .pt: its image branch beside the estimator

        # one onnxruntime thread: the branch has a core of its own beside the estimator's
        return OnnxImageBranchPredictor.from_checkpoint(checkpoint, threads=1, device=device)
    raise UsageError(f"backend must be torch or onnxruntime, got {backend!r}")
