"""The authors' released TorchScript estimator ``h_est_48_resnet_34_{cpu,cuda}.pt``, answering in our convention.

Their four-point motion is ``(row, col)`` at corners ``(0,0), (0,W), (H,W), (H,0)``; :func:`authors_duv_to_duv`
and :func:`duv_to_authors_duv` convert at the boundary (``docs/conventions.md``), so nothing else in the
library sees their format.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from pathlib import Path

import torch
from kornia.geometry.linalg import transform_points
from kornia.geometry.transform import get_perspective_transform
from torch import Tensor

from ...errors import CheckpointError, EndomotionError, first_line
from ...geometry import Size, duv_to_homography, homography_to_duv
from ...models.checkpoint import CONVENTION
from .runner import _NetRunner

__all__ = ["AUTHORS_SIZE", "AuthorsTorchScriptEstimator", "authors_duv_to_duv", "duv_to_authors_duv",
           "load_authors_torchscript"]

AUTHORS_SIZE: Size = (240, 320)
"""Input size ``(H, W)`` of the authors' released estimator."""


def _authors_corners_xy(size: Size, *, dtype=torch.float64, device=None) -> Tensor:
    h, w = int(size[0]), int(size[1])
    return torch.tensor([[0, 0], [w, 0], [w, h], [0, h]], dtype=dtype, device=device)


def authors_duv_to_duv(duv_rc: Tensor, size: Size = AUTHORS_SIZE) -> Tensor:
    """Convert the authors' four-point motion to ours (same motion, same direction).

    The authors store ``(row, col)`` and put the corners at ``(0,0), (0,W), (H,W), (H,0)`` (``(row, col)``;
    TL, TR, BR, BL); their ``duv`` is where the second frame's corners lie in the first frame, minus those
    corners, like ours. So: flip to ``(x, y)``, solve ``H`` from their corners ``(0,0),(W,0),(W,H),(0,H)`` to
    those plus ``duv`` (float64), and evaluate ``H`` at our corners (``W-1``/``H-1``).

    Args:
        duv_rc: ``(..., 4, 2)`` in their format at ``size``.
        size: ``(H, W)``.

    Returns:
        ``(..., 4, 2)`` in ``endomotion-duv-xy-v1`` at ``size`` (dtype of the input).
    """
    lead = duv_rc.shape[:-2]
    d = duv_rc.reshape(-1, 4, 2).to(torch.float64).flip(-1)
    src = _authors_corners_xy(size, device=d.device).expand_as(d)
    H = get_perspective_transform(src, src + d)
    return homography_to_duv(H, size).reshape(*lead, 4, 2).to(duv_rc.dtype)


def duv_to_authors_duv(duv: Tensor, size: Size = AUTHORS_SIZE) -> Tensor:
    """Inverse of :func:`authors_duv_to_duv`: our ``duv`` in the authors' ``(row, col)``, ``W``/``H``-corner form."""
    lead = duv.shape[:-2]
    H = duv_to_homography(duv.reshape(-1, 4, 2).to(torch.float64), size)
    src = _authors_corners_xy(size, device=duv.device).expand(H.shape[0], 4, 2)
    return (transform_points(H, src) - src).flip(-1).reshape(*lead, 4, 2).to(duv.dtype)


class AuthorsTorchScriptEstimator(_NetRunner):
    """The authors' released TorchScript estimator, answering in our convention.

    Calling convention (established from the authors' code, see :func:`load_authors_torchscript`):
    ``module(img, wrp)`` with two ``(B, 3, 240, 320)`` float RGB tensors in [0, 1] (no normalisation; the
    network concatenates them itself), ``img`` = frame ``t``, ``wrp`` = frame ``t+dn``; output ``(B, 4, 2)``
    ``(row, col)`` displacements of the corners TL, TR, BR, BL placed at ``(0,0),(0,W),(H,W),(H,0)``.
    """

    def __init__(self, module: Callable[[Tensor, Tensor], Tensor], *, device: str | torch.device = "cpu",
                 batch_size: int = 32, name: str = "deep-authors", path: str | None = None, refine: int = 0):
        super().__init__(input_size=AUTHORS_SIZE, device=device, batch_size=batch_size, amp=None,
                         channels_last=False, refine=refine)
        self.module = module
        self.name = name
        self.meta = {"source": "authors-torchscript", "path": path, "input_size": list(AUTHORS_SIZE),
                     "convention": CONVENTION}

    def _run(self, a: Tensor, b: Tensor) -> Tensor:
        out = self.module(a, b)
        if not isinstance(out, Tensor):
            raise EndomotionError(f"authors' estimator returned {type(out).__name__}, expected a tensor")
        return out.reshape(-1, 4, 2)

    def _to_ours(self, out: Tensor) -> Tensor:
        return authors_duv_to_duv(out, AUTHORS_SIZE)


def load_authors_torchscript(path: str | os.PathLike, device: str | torch.device = "cpu", *,
                             batch_size: int = 32, refine: int = 0) -> AuthorsTorchScriptEstimator:
    """The authors' released estimator ``h_est_48_resnet_34_{cpu,cuda}.pt`` as an Estimator in our convention.

    What the authors' code says (RViMLab/endoscopy and RViMLab/MICCAI2023-Camera-Motion-Prediction on GitHub):

    * Calling: ``endoscopy/homography_estimator.py`` (``HomographyEstimator.__call__(img, wrp)``) resizes both
      images to 240x320 with ``kornia.geometry.resize`` and calls ``self.model(img, wrp)`` -- **two arguments**,
      float RGB in [0, 1], no normalisation. The model's ``forward(img, wrp)`` is
      ``self.model(torch.cat((img, wrp), dim=1)).view(-1, 4, 2)`` (a torchvision ResNet-34 with a 6-channel
      ``conv1`` and an 8-unit ``fc``; ``lightning_modules/homography_regression/
      deep_image_homography_estimation_module_backbone.py``).
    * Corners: ``endoscopy/utils/helpers.py::image_edges`` gives ``[[0,0],[0,W],[H,W],[H,0]]`` in ``(row, col)``
      (TL, TR, BR, BL), i.e. corners at ``W``/``H``; ``four_point_homography_to_matrix(uv_img, duv)`` is
      ``get_perspective_transform(uv_img.flip(-1), (uv_img + duv).flip(-1))``: ``duv`` is ``(row, col)``.
    * Direction: in training (``utils/transforms/random_edge_homography.py`` with
      ``datasets/image_pair_homography_dataset.py``) ``img_crp`` is the crop at corners ``uv`` of the first
      frame, ``H = getPerspectiveTransform(uv, uv + duv)`` and ``wrp_crp`` is the same crop of the second frame
      after ``warpPerspective(img, inv(H))`` (``wrp(x) = img(H x)``). So the second frame's corners lie at
      ``uv + duv`` in the first frame: the same direction as ours (frame ``t`` first, ``t+dn`` second), no
      inversion. ``h_est_main.py`` agrees: ``warp_perspective(img, h.inverse())`` renders ``wrp`` from ``img``.

    We therefore flip to ``(x, y)``, build ``H`` from their corners ``(0,0),(W,0),(W,H),(0,H)`` plus their
    ``duv`` and evaluate it at our corners (:func:`authors_duv_to_duv`); inputs of another size are resized to
    240x320 and ``duv`` is rescaled back.

    Raises:
        CheckpointError: missing file or not a TorchScript file.
    """
    p = Path(path)
    if not p.is_file():
        raise CheckpointError(f"{p}: no such TorchScript file")
    try:
        module = torch.jit.load(str(p), map_location=torch.device(device))
    except Exception as e:  # noqa: BLE001
        raise CheckpointError(f"{p}: not a TorchScript model ({first_line(e)})") from None
    module.eval()
    return AuthorsTorchScriptEstimator(module, device=device, batch_size=batch_size, path=str(p), refine=refine)
