"""Running a network as an :class:`~endomotion.estimation.base.Estimator`: device, resizing to the net's input
size, batching, optional autocast (:mod:`.precision`), iterative refinement, ``duv`` rescaled to the caller's
resolution. :class:`DeepEstimator` runs a :class:`~.net.HomographyNet`; the authors' TorchScript adapter
(:mod:`.authors`) shares the machinery (:class:`_NetRunner`).
"""

from __future__ import annotations

import torch
from torch import Tensor, nn

from ... import WORK_SIZE
from ...geometry import Size, compose_duv, rescale_duv, warp_to_reference
from ...geometry import resize_images as resize_for_net
from ..base import EstimatorOutput, check_pair
from .net import HomographyNet
from .precision import autocast_dtype

__all__ = ["DeepEstimator", "resize_for_net"]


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
        self.amp_dtype = autocast_dtype(amp, self.device)
        self.channels_last = bool(channels_last)
        self.refine = int(refine)

    def _run(self, a: Tensor, b: Tensor) -> Tensor:  # (n, 3, h, w) at input_size on device -> (n, 4, 2)
        raise NotImplementedError

    def to(self, device: str | torch.device) -> _NetRunner:
        """Move the network to ``device`` (e.g. where Lightning placed a module that holds this estimator)."""
        self.device = torch.device(device)
        self.amp_dtype = autocast_dtype(self.amp, self.device)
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
            (bf16 on CUDA with bf16 and on CPUs with native bf16, :func:`~.precision.cpu_has_native_bf16`;
            else float32).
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
