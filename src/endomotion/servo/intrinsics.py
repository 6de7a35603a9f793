"""Pinhole intrinsics of a pixel frame, and their conversion between the 240x320 crop and its source.

Pixel frame (the one of ``docs/conventions.md``): points are ``(x, y)`` pixels, ``x`` to the right, ``y``
down, **pixel centres at integers**, ``(0, 0)`` the centre of the top-left pixel; an image of size ``(H, W)``
spans ``x in [-0.5, W - 0.5]``. The intrinsics ``K = [[fx, 0, cx], [0, fy, cy], [0, 0, 1]]`` map a point
``(X, Y, Z)`` of the camera frame (x right, y down, z forward along the optical axis) to the pixel
``(fx X/Z + cx, fy Y/Z + cy)`` of that frame.

The motions we predict are in the 240x320 **crop frame** that ``prepare`` cuts from the source video
(``endomotion.fov.CropBox``), so the servo needs the intrinsics of the crop frame. Two conversions:

* :meth:`Intrinsics.to_crop` / :meth:`Intrinsics.from_crop`: source frame <-> crop frame for the crop rectangle
  ``(x0, y0, w, h)`` of the source resized to ``out_size``, with the affine ``A`` of
  ``CropBox.source_to_crop()`` (``x' = (x - x0 + 0.5) W'/w - 0.5``, the pixel-centre convention of
  ``cv2.resize``, which is how ``prepare`` makes the crop): ``K_crop = A K_src``.
* :meth:`Intrinsics.rescaled`: the same camera at another resolution of the same frame. By default with the
  motion convention's scaling (``x' = x (W'-1)/(W-1)``, :func:`endomotion.geometry.rescale_homography`), so
  that the Euclidean homography ``K^-1 G K`` of a motion is the same at both resolutions; with
  ``align_corners=False`` with the pixel-centre scaling of ``cv2.resize`` (``x' = (x + 0.5) W'/W - 0.5``).
  The two differ by well under a pixel (see the conventions' note on resizing).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["Intrinsics", "crop_affine"]


def crop_affine(box: tuple[int, int, int, int], out_size: tuple[int, int] = (240, 320)) -> np.ndarray:
    """3x3 affine ``A`` with ``x_crop ~ A @ x_src`` for the crop rectangle ``box = (x0, y0, w, h)``.

    The same map as ``endomotion.fov.CropBox(x0, y0, w, h, out_size).source_to_crop()`` (pixel centres,
    ``x' = (x - x0 + 0.5) W'/w - 0.5``), written here so the servo needs numpy only.
    """
    x0, y0, w, h = (float(v) for v in box)
    if w <= 0 or h <= 0:
        raise ValueError(f"crop box must have w, h > 0, got {box}")
    sx, sy = out_size[1] / w, out_size[0] / h
    return np.array([[sx, 0.0, (0.5 - x0) * sx - 0.5], [0.0, sy, (0.5 - y0) * sy - 0.5], [0.0, 0.0, 1.0]])


@dataclass(frozen=True)
class Intrinsics:
    """Pinhole intrinsics of a pixel frame of ``size = (H, W)`` (see the module docstring for the frame).

    Attributes:
        fx, fy: focal lengths in pixels of this frame.
        cx, cy: principal point in pixels of this frame (pixel centres at integers).
        size: ``(H, W)`` of the frame, default the 240x320 crop frame of our predictions.

    Example:
        >>> k = Intrinsics.from_hfov(90.0, (240, 320))
        >>> round(k.fx, 3), k.cx, k.cy
        (160.0, 159.5, 119.5)
        >>> round(k.hfov_deg, 6)
        90.0
    """

    fx: float
    fy: float
    cx: float
    cy: float
    size: tuple[int, int] = (240, 320)

    def __post_init__(self) -> None:
        if not (math.isfinite(self.fx) and math.isfinite(self.fy) and self.fx > 0 and self.fy > 0):
            raise ValueError(f"fx, fy must be finite and positive, got {self.fx}, {self.fy}")
        if not (math.isfinite(self.cx) and math.isfinite(self.cy)):
            raise ValueError(f"cx, cy must be finite, got {self.cx}, {self.cy}")
        if len(self.size) != 2 or int(self.size[0]) < 2 or int(self.size[1]) < 2:
            raise ValueError(f"size must be (H, W) with H, W >= 2, got {self.size}")
        object.__setattr__(self, "size", (int(self.size[0]), int(self.size[1])))

    @classmethod
    def from_hfov(cls, hfov_deg: float, size: tuple[int, int] = (240, 320)) -> Intrinsics:
        """Square pixels, principal point at the image centre ``((W-1)/2, (H-1)/2)``.

        ``hfov_deg`` is the horizontal field of view across the full image width, from the left edge of the
        first pixel column (``x = -0.5``) to the right edge of the last (``x = W - 0.5``):
        ``fx = fy = (W/2) / tan(hfov/2)``.
        """
        if not 0.0 < hfov_deg < 180.0:
            raise ValueError(f"hfov_deg must be in (0, 180), got {hfov_deg}")
        h, w = int(size[0]), int(size[1])
        f = (w / 2.0) / math.tan(math.radians(hfov_deg) / 2.0)
        return cls(f, f, (w - 1) / 2.0, (h - 1) / 2.0, (h, w))

    @classmethod
    def from_matrix(cls, K: np.ndarray, size: tuple[int, int]) -> Intrinsics:
        """From a 3x3 ``K`` (zero skew, ``K[2] == (0, 0, 1)``)."""
        K = np.asarray(K, dtype=np.float64)
        if K.shape != (3, 3) or abs(K[0, 1]) > 1e-9 * abs(K[0, 0]) or not np.allclose(K[2], [0, 0, 1]):
            raise ValueError("K must be 3x3 with zero skew and last row (0, 0, 1)")
        return cls(float(K[0, 0]), float(K[1, 1]), float(K[0, 2]), float(K[1, 2]), size)

    @property
    def K(self) -> np.ndarray:
        """The 3x3 intrinsic matrix."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    @property
    def K_inv(self) -> np.ndarray:
        """``K^-1`` (pixels -> normalised coordinates ``(X/Z, Y/Z, 1)``)."""
        return np.array([[1.0 / self.fx, 0.0, -self.cx / self.fx], [0.0, 1.0 / self.fy, -self.cy / self.fy],
                         [0.0, 0.0, 1.0]])

    @property
    def hfov_deg(self) -> float:
        """Horizontal field of view across the full width (see :meth:`from_hfov`)."""
        return math.degrees(2.0 * math.atan((self.size[1] / 2.0) / self.fx))

    @property
    def center_px(self) -> tuple[float, float]:
        """The image centre ``((W-1)/2, (H-1)/2)`` in pixels (the servo's default control point)."""
        return (self.size[1] - 1) / 2.0, (self.size[0] - 1) / 2.0

    def _mapped(self, A: np.ndarray, size: tuple[int, int]) -> Intrinsics:
        """Intrinsics after the affine pixel map ``x' ~ A x`` (diagonal plus translation)."""
        return Intrinsics.from_matrix(A @ self.K, size)

    def rescaled(self, to_size: tuple[int, int], *, align_corners: bool = True) -> Intrinsics:
        """The same camera in the same frame resized to ``to_size`` ``(H', W')``.

        ``align_corners=True`` (default): ``x' = x (W'-1)/(W-1)``, the scaling of
        :func:`endomotion.geometry.rescale_duv` / ``rescale_homography``, under which ``K^-1 G K`` is unchanged
        when ``G`` is rescaled with ``rescale_homography``. ``False``: ``x' = (x + 0.5) W'/W - 0.5``, the
        pixel-centre scaling of ``cv2.resize``.
        """
        h, w = self.size
        h2, w2 = int(to_size[0]), int(to_size[1])
        if align_corners:
            sx, sy = (w2 - 1) / (w - 1), (h2 - 1) / (h - 1)
            A = np.diag([sx, sy, 1.0])
        else:
            sx, sy = w2 / w, h2 / h
            A = np.array([[sx, 0.0, 0.5 * sx - 0.5], [0.0, sy, 0.5 * sy - 0.5], [0.0, 0.0, 1.0]])
        return self._mapped(A, (h2, w2))

    def to_crop(self, box: tuple[int, int, int, int], out_size: tuple[int, int] = (240, 320)) -> Intrinsics:
        """Intrinsics of the crop frame, given these are of the **source** frame and the crop rectangle
        ``box = (x0, y0, w, h)`` in source pixels (``[x0, x0+w) x [y0, y0+h)``) resized to ``out_size``.

        Example:
            >>> src = Intrinsics.from_hfov(80.0, (720, 1280))
            >>> crop = src.to_crop((160, 0, 960, 720))        # a 4:3 crop of the middle, to 240x320
            >>> round(crop.fx / src.fx, 6), crop.size
            (0.333333, (240, 320))
        """
        return self._mapped(crop_affine(box, out_size), out_size)

    def from_crop(self, box: tuple[int, int, int, int], source_size: tuple[int, int]) -> Intrinsics:
        """Intrinsics of the **source** frame of ``source_size`` ``(H, W)``, given these are of the crop
        frame (of size ``self.size``) cut from it at ``box = (x0, y0, w, h)``: the inverse of :meth:`to_crop`."""
        return self._mapped(np.linalg.inv(crop_affine(box, self.size)), source_size)

    def euclidean(self, G: np.ndarray) -> np.ndarray:
        """``K^-1 G K``: a pixel homography of this frame in normalised coordinates (scale left as ``G``'s)."""
        return self.K_inv @ np.asarray(G, dtype=np.float64) @ self.K
