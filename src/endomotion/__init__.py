"""endomotion: learn where a laparoscope's camera should move next, from recorded surgery videos.

Implements and extends Huber et al., "Deep Homography Prediction for Endoscopic Camera Motion
Imitation Learning" (MICCAI 2023). The motion convention is documented in ``docs/conventions.md``
and implemented once in :mod:`endomotion.geometry`.
"""

__version__ = "0.1.0"

WORK_SIZE: tuple[int, int] = (240, 320)
"""Working resolution ``(H, W)`` of every stage after ``prepare``."""
