"""The deep homography estimator of Huber et al. (2022): a ResNet regressing the four-point motion ``duv``.

"Deep homography estimation in dynamic surgical scenes for laparoscopic camera motion extraction"
(Huber, Ourselin, Bergeles, Vercauteren; CMBBE: Imaging & Visualization 10(3), 2022). Two RGB frames are
stacked into six channels and a ResNet (34 layers in the paper) with an 8-unit last layer regresses the
displacement of the four image corners.

Everything here speaks the convention of ``docs/conventions.md`` (:mod:`endomotion.geometry`):
:class:`HomographyNet` maps ``(img_t, img_tn)`` to ``duv`` ``(B, 4, 2)``, ``(x, y)`` pixels at the size it
sees, the corners of frame ``t+dn`` in frame ``t``'s coordinates minus the corners.

Contents:

* :class:`HomographyNet` and :func:`homography_net` (builders :func:`homography_net18`, ``34``, ``50``);
* :class:`DeepEstimator`, the :class:`~endomotion.estimation.base.Estimator` around a net: resizing to the
  net's input size, batching, device, optional autocast, ``duv`` rescaled to the caller's resolution;
* the checkpoint format: :func:`save_estimator` / :func:`load_estimator` (no pickled objects; loadable with
  ``torch.load(weights_only=True)``), also reading Lightning checkpoints of
  :mod:`endomotion.estimation.train`;
* :func:`load_authors_torchscript`: the authors' released TorchScript files ``h_est_48_resnet_34_{cpu,cuda}.pt``
  converted to our convention at the boundary (:func:`authors_duv_to_duv`).
"""

from __future__ import annotations

import functools
import os
import time
import zipfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

import torch
import torchvision
from kornia.geometry.linalg import transform_points
from kornia.geometry.transform import get_perspective_transform
from torch import Tensor, nn

from .. import WORK_SIZE, __version__
from ..errors import EndomotionError
from ..geometry import resize_images as resize_for_net
from ..geometry import Size, compose_duv, duv_to_homography, homography_to_duv, rescale_duv, warp_to_reference
from ..io.atomic import atomic_path
from .base import EstimatorOutput, check_pair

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

BACKBONES = ("resnet18", "resnet34", "resnet50")
"""torchvision ResNets a :class:`HomographyNet` can be built on."""

CONVENTION = "endomotion-duv-xy-v1"
"""The motion convention tag stored in checkpoints and motion tables (``docs/conventions.md``)."""

CHECKPOINT_FORMAT = "endomotion-estimator"
CHECKPOINT_VERSION = 1

AUTHORS_SIZE: Size = (240, 320)
"""Input size ``(H, W)`` of the authors' released estimator."""

# Per-channel normalisation of the six input channels (ImageNet statistics, repeated for both frames).
_MEAN = (0.485, 0.456, 0.406)
_STD = (0.229, 0.224, 0.225)


# ------------------------------------------------------------------------------------------------ the network
class HomographyNet(nn.Module):
    """ResNet regressing the four-point motion between two frames.

    Args:
        backbone: ``resnet18``, ``resnet34`` (the paper's) or ``resnet50`` (torchvision, random weights).
        fc_init_std: standard deviation of the last layer's weights (bias zero): the initial prediction is
            ``duv`` close to 0 (identity).

    ``forward(img_t, img_tn)`` takes two ``(B, 3, H, W)`` float RGB batches in [0, 1] (any ``H, W`` >= 32) and
    returns ``duv`` ``(B, 4, 2)`` in ``(x, y)`` pixels at ``(H, W)``: where the corners of ``img_tn`` lie in
    ``img_t``'s pixel coordinates, minus the corners. The first convolution takes the six channels
    ``[img_t, img_tn]``; inputs are normalised inside the module (per-channel ImageNet mean/std constants,
    not part of the ``state_dict``). State-dict keys are ``backbone.<torchvision resnet keys>``. Under
    autocast the last layer runs in float32 (bf16 would round outputs of ~30 px to 0.125 px).
    """

    def __init__(self, backbone: str = "resnet34", *, fc_init_std: float = 1e-3):
        super().__init__()
        if backbone not in BACKBONES:
            raise ValueError(f"unknown backbone {backbone!r} (choose from {', '.join(BACKBONES)})")
        net = getattr(torchvision.models, backbone)(weights=None)
        old = net.conv1
        net.conv1 = nn.Conv2d(6, old.out_channels, kernel_size=old.kernel_size, stride=old.stride,
                              padding=old.padding, bias=False)
        nn.init.kaiming_normal_(net.conv1.weight, mode="fan_out", nonlinearity="relu")
        net.fc = nn.Linear(net.fc.in_features, 8)
        nn.init.normal_(net.fc.weight, std=fc_init_std)
        nn.init.zeros_(net.fc.bias)
        self.backbone_name = backbone
        self.backbone = net
        self.register_buffer("mean", torch.tensor(_MEAN * 2).view(1, 6, 1, 1), persistent=False)
        self.register_buffer("std", torch.tensor(_STD * 2).view(1, 6, 1, 1), persistent=False)

    def forward(self, img_t: Tensor, img_tn: Tensor) -> Tensor:
        x = torch.cat((img_t, img_tn), dim=1)
        x = (x - self.mean.to(x.dtype)) / self.std.to(x.dtype)
        n = self.backbone
        x = n.maxpool(n.relu(n.bn1(n.conv1(x))))
        x = torch.flatten(n.avgpool(n.layer4(n.layer3(n.layer2(n.layer1(x))))), 1)
        with torch.autocast(x.device.type, enabled=False):  # the regression head in float32 under autocast
            return n.fc(x.float()).view(-1, 4, 2)


def homography_net(backbone: str = "resnet34", **kwargs: Any) -> HomographyNet:
    """A :class:`HomographyNet` on ``backbone`` (random weights; never downloads anything)."""
    return HomographyNet(backbone, **kwargs)


def homography_net18(**kwargs: Any) -> HomographyNet:
    """:class:`HomographyNet` on ResNet-18."""
    return HomographyNet("resnet18", **kwargs)


def homography_net34(**kwargs: Any) -> HomographyNet:
    """:class:`HomographyNet` on ResNet-34 (the paper's)."""
    return HomographyNet("resnet34", **kwargs)


def homography_net50(**kwargs: Any) -> HomographyNet:
    """:class:`HomographyNet` on ResNet-50."""
    return HomographyNet("resnet50", **kwargs)


# ------------------------------------------------------------------------------------------------ estimator
AMP_CHOICES = ("auto", "bf16", "fp16", "none")
"""Values of the estimators' ``amp`` option (``None`` = ``"none"``: float32)."""


@functools.cache
def cpu_has_native_bf16() -> bool:
    """Whether this CPU computes bfloat16 natively (AVX512-BF16 or AMX-BF16; Linux ``/proc/cpuinfo`` flags).

    Without it, bf16 autocast on a CPU is emulated and slower than float32.
    """
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("flags"):
                    flags = set(line.split(":", 1)[1].split())
                    return bool(flags & {"avx512_bf16", "amx_bf16"})
    except OSError:
        pass
    return False


def _autocast_dtype(amp: str | None, device: torch.device) -> torch.dtype | None:
    """The autocast dtype of ``amp`` on ``device`` (``None``: float32).

    ``auto``: bf16 on a CUDA device with bf16 and on a CPU with native bf16 (:func:`cpu_has_native_bf16`),
    else float32. ``fp16`` applies on CUDA only (float32 elsewhere).
    """
    if amp in (None, "", "none", "32", "fp32"):
        return None
    if amp == "auto":
        if device.type == "cuda":
            return torch.bfloat16 if torch.cuda.is_bf16_supported() else torch.float16
        return torch.bfloat16 if device.type == "cpu" and cpu_has_native_bf16() else None
    if amp in ("bf16", "bfloat16"):
        return torch.bfloat16 if device.type in ("cuda", "cpu") else None
    if amp in ("fp16", "16", "float16", "half"):
        return torch.float16 if device.type == "cuda" else None
    raise ValueError(f"amp must be one of {', '.join(AMP_CHOICES)} or None, got {amp!r}")


class _NetRunner:
    """Shared machinery: device, resizing, chunking, autocast, iterative refinement, rescaling of ``duv``."""

    name: str = "deep"

    def __init__(self, *, input_size: Size, device: str | torch.device, batch_size: int, amp: str | None,
                 channels_last: bool, refine: int = 0):
        if batch_size < 1:
            raise ValueError(f"batch_size must be >= 1, got {batch_size}")
        if int(refine) < 0:
            raise ValueError(f"refine must be >= 0, got {refine}")
        self.input_size: Size = (int(input_size[0]), int(input_size[1]))
        self.device = torch.device(device)
        self.batch_size = int(batch_size)
        self.amp = amp
        self.amp_dtype = _autocast_dtype(amp, self.device)
        self.channels_last = bool(channels_last)
        self.refine = int(refine)

    def _run(self, a: Tensor, b: Tensor) -> Tensor:  # (n, 3, h, w) at input_size on device -> (n, 4, 2)
        raise NotImplementedError

    def to(self, device: str | torch.device) -> "_NetRunner":
        """Move the network to ``device`` (e.g. where Lightning placed a module that holds this estimator)."""
        self.device = torch.device(device)
        self.amp_dtype = _autocast_dtype(self.amp, self.device)
        for attr in ("model", "module"):
            net = getattr(self, attr, None)
            if isinstance(net, (nn.Module, torch.jit.ScriptModule)):
                net.to(self.device)
        return self

    def _to_ours(self, out: Tensor) -> Tensor:  # net output -> our duv at input_size
        return out

    def _pass(self, a: Tensor, b: Tensor) -> Tensor:  # one network pass -> our duv (n, 4, 2) float32 at input_size
        if self.channels_last:
            a = a.contiguous(memory_format=torch.channels_last)
            b = b.contiguous(memory_format=torch.channels_last)
        if self.amp_dtype is not None:
            with torch.autocast(self.device.type, dtype=self.amp_dtype):
                out = self._run(a, b)
        else:
            out = self._run(a, b)
        return self._to_ours(out.float())

    def _estimate_at_input_size(self, a: Tensor, b: Tensor) -> Tensor:
        """``duv`` ``(n, 4, 2)`` at ``input_size``: one pass, then ``refine`` residual passes.

        Refinement: frame ``b`` is warped into ``a``'s coordinates with the motion so far (border pixels
        repeated, so no black wedges the network never saw in training), the network measures the residual
        motion ``r`` from ``a`` to the warped frame, and the estimate becomes ``H = H_r @ H``
        (:func:`~endomotion.geometry.compose_duv`). Large motions, beyond the training range ``rho``, are
        then measured as a sum of smaller ones.
        """
        duv = self._pass(a, b)
        for _ in range(self.refine):
            ok = torch.isfinite(duv).flatten(1).all(dim=1)
            d = torch.where(ok[:, None, None], duv, torch.zeros_like(duv))
            b_w = warp_to_reference(b, d, padding_mode="border")
            duv = torch.where(ok[:, None, None], compose_duv(self._pass(a, b_w), d, self.input_size), duv)
        return duv

    def estimate(self, img_t: Tensor, img_tn: Tensor) -> EstimatorOutput:
        """Motion from ``img_t`` to ``img_tn`` (``(B, 3, H, W)`` float in [0, 1]), ``duv`` at ``(H, W)``."""
        check_pair(img_t, img_tn)
        size = (int(img_t.shape[-2]), int(img_t.shape[-1]))
        outs = []
        with torch.inference_mode():
            for s in range(0, img_t.shape[0], self.batch_size):
                a = img_t[s : s + self.batch_size].to(self.device, torch.float32, non_blocking=True)
                b = img_tn[s : s + self.batch_size].to(self.device, torch.float32, non_blocking=True)
                a, b = resize_for_net(a, self.input_size), resize_for_net(b, self.input_size)
                duv = self._estimate_at_input_size(a, b)
                outs.append(rescale_duv(duv, self.input_size, size))
        duv = torch.cat(outs).to(img_t.device) if outs else img_t.new_zeros((0, 4, 2))
        duv = duv.to(torch.float32)
        valid = torch.isfinite(duv).flatten(1).all(dim=1)
        duv = torch.where(valid[:, None, None], duv, torch.full_like(duv, float("nan")))
        return EstimatorOutput(duv=duv, valid=valid)


class DeepEstimator(_NetRunner):
    """:class:`~endomotion.estimation.base.Estimator` around a :class:`HomographyNet`.

    Args:
        model: the network (moved to ``device``, put in eval mode).
        input_size: ``(H, W)`` the network runs at (``(240, 320)`` as in the paper; e.g. ``(120, 160)`` for
            speed on a CPU). Inputs of another size are resized (:func:`resize_for_net`) and ``duv`` is
            rescaled back to the caller's size with :func:`~endomotion.geometry.rescale_duv`.
        device: ``cpu``, ``cuda``, ``cuda:1``...
        batch_size: pairs per forward pass (larger inputs are processed in chunks).
        amp: ``None`` (float32), ``"bf16"`` (CUDA or CPU autocast), ``"fp16"`` (CUDA only) or ``"auto"``
            (bf16 on CUDA with bf16 and on CPUs with native bf16, :func:`cpu_has_native_bf16`; else float32).
        channels_last: run in the channels-last memory format.
        refine: residual passes after the first (0: one pass, the paper's); each warps frame ``t+dn`` with the
            motion so far and adds the measured residual (see ``_estimate_at_input_size``); each costs one pass.
        meta: checkpoint metadata (kept as ``.meta``).

    ``estimate`` returns ``duv`` in float32 on the inputs' device and ``valid`` (``False`` only where the net
    produced a non-finite value; ``duv`` is NaN there).
    """

    def __init__(self, model: HomographyNet, *, input_size: Size = WORK_SIZE, device: str | torch.device = "cpu",
                 batch_size: int = 32, amp: str | None = None, channels_last: bool = True, refine: int = 0,
                 meta: dict | None = None, name: str | None = None):
        super().__init__(input_size=input_size, device=device, batch_size=batch_size, amp=amp,
                         channels_last=channels_last, refine=refine)
        self.model = model.to(self.device).eval()
        if self.channels_last:
            self.model = self.model.to(memory_format=torch.channels_last)
        self.meta = dict(meta or {})
        self.name = name or f"deep-{getattr(model, 'backbone_name', 'resnet')}"

    def _run(self, a: Tensor, b: Tensor) -> Tensor:
        return self.model(a, b)


# ------------------------------------------------------------------------------------------------ checkpoints
def _plain(v: Any) -> Any:
    """Metadata as plain types accepted by ``torch.load(weights_only=True)`` (tuples become lists)."""
    if isinstance(v, dict):
        return {str(k): _plain(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_plain(x) for x in v]
    if isinstance(v, Path):
        return str(v)
    if isinstance(v, Tensor):
        return v.item() if v.numel() == 1 else v.tolist()
    if v is None or isinstance(v, (bool, int, float, str)):
        return v
    return str(v)


def save_estimator(path: str | os.PathLike, model: HomographyNet, meta: dict | None = None, *,
                   half: bool = False) -> Path:
    """Write an estimator checkpoint atomically.

    The file is a ``torch.save`` of plain containers and tensors only (no pickled classes)::

        {"format": "endomotion-estimator", "version": 1,
         "state_dict": {...},            # HomographyNet.state_dict(), fp16 floats if half
         "meta": {"backbone", "input_size", "rho", "convention": "endomotion-duv-xy-v1",
                  "trained_on", "command", "metrics", "dtype", "library_version", "created", ...}}

    Args:
        path: output file (``.pt``).
        model: the network.
        meta: metadata; ``backbone`` and ``convention`` are filled in, ``input_size`` defaults to 240x320.
        half: store floating-point tensors in float16 (half the size: ~22 MB for ResNet-18); they are loaded
            back into a float32 model.

    Returns:
        ``path``.
    """
    m = dict(meta or {})
    backbone = getattr(model, "backbone_name", None)
    if m.get("backbone") not in (None, backbone):
        raise ValueError(f"meta backbone {m['backbone']!r} differs from the model's {backbone!r}")
    m["backbone"] = backbone
    m.setdefault("input_size", list(WORK_SIZE))
    m["convention"] = CONVENTION
    m["dtype"] = "float16" if half else "float32"
    m.setdefault("library_version", __version__)
    m.setdefault("created", time.strftime("%Y-%m-%dT%H:%M:%S%z"))
    sd = {}
    for k, v in model.state_dict().items():
        v = v.detach().to("cpu")
        if half and v.is_floating_point():
            v = v.to(torch.float16)
        sd[k] = v.contiguous().clone()
    obj = {"format": CHECKPOINT_FORMAT, "version": CHECKPOINT_VERSION, "state_dict": sd, "meta": _plain(m)}
    path = Path(path)
    with atomic_path(path) as tmp:
        torch.save(obj, tmp)
    return path


def is_torchscript_file(path: str | os.PathLike) -> bool:
    """Whether ``path`` is a TorchScript archive (e.g. the authors' estimator) rather than a checkpoint."""
    try:
        with zipfile.ZipFile(path) as z:
            return any(n.endswith("constants.pkl") or "/code/" in n for n in z.namelist())
    except (zipfile.BadZipFile, OSError):
        return False


def _infer_backbone(sd: dict[str, Tensor]) -> str | None:
    if "backbone.layer1.0.conv3.weight" in sd:
        return "resnet50"
    if "backbone.layer1.2.conv1.weight" in sd:
        return "resnet34"
    if "backbone.layer1.1.conv1.weight" in sd:
        return "resnet18"
    return None


def read_checkpoint(path: str | os.PathLike) -> tuple[dict[str, Tensor], dict]:
    """``(state_dict, meta)`` of an estimator checkpoint or a Lightning checkpoint of ``train-estimator``.

    Reads with ``torch.load(weights_only=True)``. Lightning checkpoints (keys prefixed ``model.``) get their
    metadata from the saved hyper-parameters (``config``).

    Raises:
        EndomotionError: missing file, not a PyTorch file, unknown layout or format, unsupported version.
    """
    p = Path(path)
    if not p.is_file():
        raise EndomotionError(f"{p}: no such estimator checkpoint")
    if is_torchscript_file(p):
        raise EndomotionError(f"{p}: is a TorchScript file, not an endomotion estimator checkpoint "
                              "(load it with load_authors_torchscript)")
    try:
        obj = torch.load(p, map_location="cpu", weights_only=True)
    except Exception as e:  # noqa: BLE001 - any failure to unpickle means "not a checkpoint we can read"
        first = (str(e).strip().splitlines() or [type(e).__name__])[0]
        raise EndomotionError(f"{p}: not a PyTorch estimator checkpoint ({first[:160]})") from None
    if not isinstance(obj, dict):
        raise EndomotionError(f"{p}: not an endomotion estimator checkpoint (a {type(obj).__name__}, not a dict)")
    if "format" in obj:
        if obj["format"] != CHECKPOINT_FORMAT:
            raise EndomotionError(f"{p}: unknown checkpoint format {obj['format']!r} (expected {CHECKPOINT_FORMAT!r})")
        if obj.get("version") != CHECKPOINT_VERSION:
            raise EndomotionError(f"{p}: unsupported estimator checkpoint version {obj.get('version')!r} "
                                  f"(this library reads version {CHECKPOINT_VERSION})")
        sd, meta = obj.get("state_dict"), obj.get("meta") or {}
        if not isinstance(sd, dict) or not isinstance(meta, dict):
            raise EndomotionError(f"{p}: corrupt estimator checkpoint (state_dict or meta missing)")
        if meta.get("convention", CONVENTION) != CONVENTION:
            raise EndomotionError(f"{p}: motion convention {meta.get('convention')!r} is not {CONVENTION!r}")
        return sd, dict(meta)
    if isinstance(obj.get("state_dict"), dict) and any(str(k).startswith("model.") for k in obj["state_dict"]):
        sd = {k[len("model."):]: v for k, v in obj["state_dict"].items() if str(k).startswith("model.")}
        hp = obj.get("hyper_parameters") or {}
        cfg = hp.get("config", hp) if isinstance(hp, dict) else {}
        meta = {k: cfg[k] for k in ("backbone", "input_size", "rho") if isinstance(cfg, dict) and k in cfg}
        meta.update(convention=CONVENTION, source="lightning", epoch=obj.get("epoch"),
                    global_step=obj.get("global_step"))
        return sd, meta
    raise EndomotionError(f"{p}: not an endomotion estimator checkpoint (no {CHECKPOINT_FORMAT!r} format key)")


def _checkpoint_backbone(sd: dict[str, Tensor], meta: dict, p: Path) -> str:
    """The backbone named in ``meta``, else inferred from the state dict's keys; one-line error if unknown."""
    backbone = meta.get("backbone") or _infer_backbone(sd)
    if backbone not in BACKBONES:
        raise EndomotionError(f"{p}: unknown backbone {backbone!r} (expected one of {', '.join(BACKBONES)})")
    return backbone


def _load_checked(model: HomographyNet, sd: dict[str, Tensor], p: Path) -> None:
    """Load ``sd`` into ``model`` (cast to its dtypes) after checking keys and shapes (one-line errors)."""
    backbone = model.backbone_name
    own = model.state_dict()
    missing = sorted(set(own) - set(sd))
    unexpected = sorted(set(sd) - set(own))
    if missing or unexpected:
        what = f"missing {missing[0]}" if missing else f"unexpected {unexpected[0]}"
        raise EndomotionError(f"{p}: state dict does not fit HomographyNet({backbone}) "
                              f"({len(missing)} missing, {len(unexpected)} unexpected keys; {what})")
    for k, v in own.items():
        if not isinstance(sd[k], Tensor) or tuple(sd[k].shape) != tuple(v.shape):
            got = tuple(sd[k].shape) if isinstance(sd[k], Tensor) else type(sd[k]).__name__
            raise EndomotionError(f"{p}: wrong shape for {k}: {got}, HomographyNet({backbone}) needs {tuple(v.shape)}")
    model.load_state_dict({k: v.to(own[k].dtype) for k, v in sd.items()})


def load_weights_into(model: HomographyNet, path: str | os.PathLike) -> dict:
    """Initialise ``model`` from an estimator checkpoint (fine-tuning); returns the checkpoint's metadata.

    Raises:
        EndomotionError: unreadable checkpoint, a backbone other than ``model``'s, keys or shapes that differ.
    """
    p = Path(path)
    sd, meta = read_checkpoint(p)
    backbone = _checkpoint_backbone(sd, meta, p)
    if backbone != model.backbone_name:
        raise EndomotionError(f"{p}: is a {backbone} estimator, the network to initialise is a {model.backbone_name}")
    _load_checked(model, sd, p)
    return meta


def load_estimator(path: str | os.PathLike, device: str | torch.device = "cpu", *,
                   input_size: Size | None = None, batch_size: int = 32, amp: str | None = "default",
                   channels_last: bool = True, refine: int | None = None) -> DeepEstimator:
    """Load a :class:`DeepEstimator` from :func:`save_estimator`'s file or a Lightning checkpoint.

    Args:
        path: checkpoint file.
        device: where the network runs.
        input_size: override the checkpoint's ``input_size`` (the size the net was trained at).
        amp, refine: see :class:`DeepEstimator`; by default the checkpoint's recommended inference settings
            (``meta["inference"]``: ``{"amp", "refine"}``, chosen on the benchmark when it was shipped), else
            float32 and one pass.
        batch_size, channels_last: see :class:`DeepEstimator`.

    Raises:
        EndomotionError: missing or unreadable file, wrong format, a state dict that does not fit the network
            (one line naming the first problem).
    """
    p = Path(path)
    sd, meta = read_checkpoint(p)
    model = HomographyNet(_checkpoint_backbone(sd, meta, p))
    _load_checked(model, sd, p)
    size = input_size or tuple(meta.get("input_size") or WORK_SIZE)
    if len(size) != 2:
        raise EndomotionError(f"{p}: bad input_size {size!r} in checkpoint metadata")
    meta.setdefault("path", str(p))
    inference = meta.get("inference") if isinstance(meta.get("inference"), dict) else {}
    if amp == "default":
        amp = inference.get("amp")
    if refine is None:
        refine = int(inference.get("refine") or 0)
    try:
        return DeepEstimator(model, input_size=(int(size[0]), int(size[1])), device=device, batch_size=batch_size,
                             amp=amp, channels_last=channels_last, refine=refine, meta=meta)
    except ValueError as e:
        raise EndomotionError(f"{p}: {e}") from None


# ------------------------------------------------------------------------------------------------ authors' model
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
        EndomotionError: missing file or not a TorchScript file.
    """
    p = Path(path)
    if not p.is_file():
        raise EndomotionError(f"{p}: no such TorchScript file")
    try:
        module = torch.jit.load(str(p), map_location=torch.device(device))
    except Exception as e:  # noqa: BLE001
        first = (str(e).strip().splitlines() or [type(e).__name__])[0]
        raise EndomotionError(f"{p}: not a TorchScript model ({first[:160]})") from None
    module.eval()
    return AuthorsTorchScriptEstimator(module, device=device, batch_size=batch_size, path=str(p), refine=refine)
