"""Geometry of camera motion: the one implementation of ``docs/conventions.md``.

:mod:`.homography` (four-point motion <-> homography, rescaling, composition, warping) and :mod:`.metrics`
(MPD, corner norm, centre displacement); every public name of both is available from here.
"""

from . import homography, metrics
from .homography import *  # noqa: F403 - the public names are homography.__all__
from .metrics import *  # noqa: F403 - and metrics.__all__

__all__ = [*homography.__all__, *metrics.__all__]
