"""The servo loop's safety wrapper: deadband, watchdog and velocity saturation around :class:`HomographyServo`.

Use: call :meth:`ServoController.update` with each new prediction (``duv`` from frame ``t`` to the predicted
view, in px of the law's frame, and optionally the estimator's ``err_px``) and its arrival time, and
:meth:`ServoController.command` at the robot's rate with the current time; it returns the twist to send.

* **Deadband**: the twist is zero when the prediction's AutoLaparo-style label
  (:func:`endomotion.evaluation.stats.classify_motion` with the given ``sigma``) is ``static``, or when its
  ``err_px`` exceeds ``max_err_px`` (an ``err_px`` of NaN, unknown, counts as exceeding: fail safe).
* **Watchdog**: :meth:`~ServoController.command` returns zero when no prediction arrived within ``timeout_s``
  (or none ever did). Times are seconds on any monotonic clock (``time.monotonic()``), the same for both calls.
* **Saturation**: the twist is scaled down uniformly, ``min(1, max_v/|v|, max_w/|w|)``, so its direction (the
  servo's path) is kept while ``|v| <= max_v`` (m/s) and ``|w| <= max_w`` (rad/s).

A non-finite ``duv`` gives a zero twist (reason ``"invalid"``), never an exception in the loop.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .law import HomographyServo, Twist

__all__ = ["ServoController", "saturate"]


def saturate(tw: Twist, max_v: float | None, max_w: float | None) -> Twist:
    """Scale ``tw`` uniformly so that ``|v| <= max_v`` and ``|w| <= max_w`` (``None``: no limit)."""
    k = 1.0
    nv, nw = float(np.linalg.norm(tw.v)), float(np.linalg.norm(tw.w))
    if max_v is not None and nv > max_v:
        k = min(k, max_v / nv)
    if max_w is not None and nw > max_w:
        k = min(k, max_w / nw)
    return tw if k == 1.0 else Twist(tw.v * k, tw.w * k)


@dataclass
class ServoController:
    """Deadband, watchdog and saturation around a :class:`HomographyServo` (module docstring).

    Attributes:
        law: the servo law (its intrinsics' size is the size of the ``duv`` it is fed).
        sigma: the static threshold of :func:`~endomotion.evaluation.stats.classify_motion`, px.
        max_err_px: largest ``err_px`` acted on; ``None`` ignores ``err_px``.
        timeout_s: the watchdog's limit on a prediction's age, s.
        max_v: m/s, ``max_w``: rad/s; ``None``: no limit.
        dominance: passed to ``classify_motion``.

    Example:
        >>> from endomotion.servo import HomographyServo, Intrinsics
        >>> ctl = ServoController(HomographyServo(Intrinsics.from_hfov(70.0), depth=0.08), sigma=1.0,
        ...                       timeout_s=0.5, max_v=0.01, max_w=0.2)
        >>> duv = np.zeros((4, 2)); duv[:, 0] = 12.0                   # pan right by 12 px
        >>> ctl.update(duv, now=10.0).is_zero(), ctl.reason
        (False, 'ok')
        >>> ctl.command(now=10.2).is_zero(), ctl.command(now=10.6).is_zero(), ctl.reason
        (False, True, 'timeout')
    """

    law: HomographyServo
    sigma: float
    max_err_px: float | None = None
    timeout_s: float = 0.5
    max_v: float | None = None
    max_w: float | None = None
    dominance: float = 0.6
    label: str | None = field(default=None, init=False)
    reason: str = field(default="no_prediction", init=False)
    _twist: Twist = field(default_factory=Twist.zero, init=False, repr=False)
    _stamp: float | None = field(default=None, init=False, repr=False)
    _update_reason: str = field(default="no_prediction", init=False, repr=False)

    def __post_init__(self) -> None:
        if not (math.isfinite(self.sigma) and self.sigma >= 0):
            raise ValueError(f"sigma must be finite and >= 0, got {self.sigma}")
        if not (math.isfinite(self.timeout_s) and self.timeout_s > 0):
            raise ValueError(f"timeout_s must be finite and > 0, got {self.timeout_s}")
        for name in ("max_err_px", "max_v", "max_w"):
            val = getattr(self, name)
            if val is not None and not (math.isfinite(val) and val >= 0):
                raise ValueError(f"{name} must be None or finite and >= 0, got {val}")

    def update(self, duv, now: float, err_px: float | None = None, *, static: bool | None = None,
               homography: np.ndarray | None = None) -> Twist:
        """Feed one prediction (``duv`` ``(4, 2)`` px, current frame -> predicted view) received at ``now`` (s).

        Returns the (deadbanded, saturated) twist it asks for; :attr:`reason` says why it is zero, if it is
        (``"static"``, ``"low_confidence"``, ``"invalid"``), else ``"ok"``; :attr:`label` is its motion class.
        A caller that has classified the motion already (the live loop) passes ``static`` (then :attr:`label` is
        ``"static"`` or ``None``) and may pass the ``homography`` of ``duv`` (``H_t_from_tn``, 3x3), which the law
        would otherwise recompute: each saves a few ms per prediction.
        """
        from ..evaluation.stats import classify_motion  # lazy: keeps `import endomotion.servo` light

        d = np.asarray(duv.detach().cpu().numpy() if hasattr(duv, "detach") else duv, dtype=np.float64)
        self._stamp = float(now)
        self.label = None
        if d.shape not in ((4, 2), (1, 4, 2)) or not np.all(np.isfinite(d)):
            tw, why = Twist.zero(), "invalid"
        else:
            d = d.reshape(1, 4, 2)
            if static is not None:
                self.label = "static" if static else None
            else:
                try:
                    self.label = str(classify_motion(d, self.sigma, size=self.law.intrinsics.size,
                                                     dominance=self.dominance)[0])
                except (ValueError, RuntimeError):
                    self.label = "invalid"
            conf_bad = (self.max_err_px is not None and err_px is not None
                        and not (float(err_px) <= self.max_err_px))  # NaN (unknown) is not <=: rejected
            if self.label == "invalid":
                tw, why = Twist.zero(), "invalid"
            elif self.label == "static":
                tw, why = Twist.zero(), "static"
            elif conf_bad:
                tw, why = Twist.zero(), "low_confidence"
            else:
                try:  # a finite but degenerate motion (singular homography) is invalid, never an exception here
                    raw = self.law.twist(homography) if homography is not None else self.law.twist_from_duv(d[0])
                    tw, why = saturate(raw, self.max_v, self.max_w), "ok"
                except (ValueError, RuntimeError, np.linalg.LinAlgError):
                    tw, why = Twist.zero(), "invalid"
        self._twist, self._update_reason, self.reason = tw, why, why
        return tw

    def command(self, now: float) -> Twist:
        """The twist to send at time ``now`` (s): the last prediction's, or zero when it is older than
        ``timeout_s`` or there was none (then :attr:`reason` is ``"timeout"`` / ``"no_prediction"``)."""
        if self._stamp is None:
            self.reason = "no_prediction"
            return Twist.zero()
        if float(now) - self._stamp > self.timeout_s:
            self.reason = "timeout"
            return Twist.zero()
        self.reason = self._update_reason
        return self._twist

    def reset(self) -> None:
        """Forget the last prediction (the next :meth:`command` is zero)."""
        self._stamp, self._twist, self.label = None, Twist.zero(), None
        self._update_reason = self.reason = "no_prediction"
