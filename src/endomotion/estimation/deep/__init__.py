"""The deep homography estimator of Huber et al. (2022): a ResNet regressing the four-point motion ``duv``.

"Deep homography estimation in dynamic surgical scenes for laparoscopic camera motion extraction"
(Huber, Ourselin, Bergeles, Vercauteren; CMBBE: Imaging & Visualization 10(3), 2022). Two RGB frames are
stacked into six channels and a ResNet (34 layers in the paper) with an 8-unit last layer regresses the
displacement of the four image corners.

Everything here speaks the convention of ``docs/conventions.md`` (:mod:`endomotion.geometry`). One job a
module:

* :mod:`.net`: :class:`HomographyNet` and its builders (on :func:`endomotion.models.resnet.resnet_backbone`);
* :mod:`.precision`: the autocast policy of the ``amp`` option (:data:`AMP_CHOICES`);
* :mod:`.runner`: :class:`DeepEstimator`, the :class:`~endomotion.estimation.base.Estimator` around a net
  (resizing, batching, device, autocast, refinement, ``duv`` rescaled to the caller's resolution);
* :mod:`.checkpoint`: :func:`save_estimator` / :func:`load_estimator` / :func:`load_weights_into` on the shared
  format of :mod:`endomotion.models.checkpoint`;
* :mod:`.authors`: the authors' released TorchScript files ``h_est_48_resnet_34_{cpu,cuda}.pt`` converted to
  our convention at the boundary (:func:`load_authors_torchscript`, :func:`authors_duv_to_duv`).
"""

from __future__ import annotations

from ...models.checkpoint import is_torchscript_file
from .authors import (
    AUTHORS_SIZE,
    AuthorsTorchScriptEstimator,
    authors_duv_to_duv,
    duv_to_authors_duv,
    load_authors_torchscript,
)
from .checkpoint import (
    CHECKPOINT_FORMAT,
    CHECKPOINT_VERSION,
    CONVENTION,
    load_estimator,
    load_weights_into,
    read_checkpoint,
    save_estimator,
)
from .net import BACKBONES, HomographyNet, homography_net, homography_net18, homography_net34, homography_net50
from .precision import AMP_CHOICES, cpu_has_native_bf16
from .runner import DeepEstimator, resize_for_net

__all__ = [
    "BACKBONES",
    "CONVENTION",
    "CHECKPOINT_FORMAT",
    "CHECKPOINT_VERSION",
    "HomographyNet",
    "homography_net",
    "homography_net18",
    "homography_net34",
    "homography_net50",
    "DeepEstimator",
    "resize_for_net",
    "save_estimator",
    "load_estimator",
    "load_weights_into",
    "read_checkpoint",
    "AuthorsTorchScriptEstimator",
    "load_authors_torchscript",
    "authors_duv_to_duv",
    "duv_to_authors_duv",
    "AUTHORS_SIZE",
    "AMP_CHOICES",
    "cpu_has_native_bf16",
    "is_torchscript_file",
]
