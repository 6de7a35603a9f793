"""Visual servo for a live camera assistant: intrinsics, the Benhimane–Malis homography law, a safety
controller (deadband, watchdog, saturation) and the projection of a camera twist onto a laparoscope held at
its trocar. Frames, units and equations: ``docs/servo.md``.
"""

from .controller import ServoController, saturate
from .intrinsics import Intrinsics, crop_affine
from .law import HomographyServo, Twist, euclidean_homography, skew, unskew
from .trocar import TrocarProjection, TrocarScope, rot_x, rot_y, rot_z

__all__ = [
    "HomographyServo",
    "Intrinsics",
    "ServoController",
    "TrocarProjection",
    "TrocarScope",
    "Twist",
    "crop_affine",
    "euclidean_homography",
    "rot_x",
    "rot_y",
    "rot_z",
    "saturate",
    "skew",
    "unskew",
]
