"""A predictor run on onnxruntime as two graphs, its image branch and its history head, for the live loop.

The image branch (the ResNet on the N stacked frames) is most of a prediction's cost and needs only the frames,
so the live loop runs it while the estimator measures the newest motion, which the head needs
(:meth:`~endomotion.prediction.model.MotionPredictor.image_features` / ``from_features``). Exported as one graph
(``endomotion export``) the predictor must wait for that motion; exported as two it need not.

``live --backend onnxruntime`` with a ``.pt`` checkpoint exports both on its first start, checks them against torch
and caches them (:func:`cache_paths`); a later start reads them and builds no torch model at all (no torchvision
import, ~3 s of a start on 2 cores).
"""

from __future__ import annotations

import os
from pathlib import Path

import torch
from torch import Tensor, nn

__all__ = ["OnnxImageBranchPredictor", "cache_paths"]


def cache_paths(checkpoint: str | os.PathLike, input_size: tuple[int, int], opset: int = 17) -> tuple[Path, Path]:
    """Where the image branch and the head of ``checkpoint`` are cached: ``$XDG_CACHE_HOME/endomotion/live``
    (default ``~/.cache``), named by the checkpoint's sha256, the input size, the opset and the torch version."""
    from ..deploy.export import file_sha256

    root = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "endomotion" / "live"
    tag = f"{file_sha256(checkpoint)[:16]}-{input_size[0]}x{input_size[1]}-op{opset}-torch{torch.__version__}"
    tag = tag.replace("+", "_")
    return root / f"predictor-{tag}-branch.onnx", root / f"predictor-{tag}-head.onnx"


class _ImageBranch(nn.Module):
    def __init__(self, model):
        super().__init__()
        self.model = model

    def forward(self, clip: Tensor) -> Tensor:
        return self.model.image_features(clip)


class _Head(nn.Module):
    def __init__(self, model, size: tuple[int, int]):
        super().__init__()
        self.model, self.size = model, size

    def forward(self, features: Tensor, history: Tensor) -> Tensor:
        return self.model.from_features(features, history, self.size)


class OnnxImageBranchPredictor:
    """A predictor as two onnxruntime sessions; calls like :class:`~endomotion.prediction.model.MotionPredictor`
    (``(clip, history) -> (B, M, 4, 2)`` at the input size, and ``image_features`` / ``from_features``).

    Build it with :meth:`from_checkpoint`.

    Attributes:
        recall, preview, history, residual, backbone_name: the predictor's (from its checkpoint's metadata).
        input_size: ``(H, W)`` the graphs run at.
        cached: the graphs were read from the cache (no torch model was built).
    """

    def __init__(self, branch, head, meta: dict, input_size: tuple[int, int], *, cached: bool = False):
        self.branch, self.head = branch, head
        self.recall, self.preview = int(meta["recall"]), int(meta["preview"])
        self.history, self.residual = bool(meta["history"]), meta.get("residual")
        self.backbone_name = meta["backbone"]
        self.input_size = tuple(int(v) for v in input_size)
        self.cached = cached

    @classmethod
    def from_checkpoint(cls, checkpoint: str | os.PathLike, input_size: tuple[int, int] | None = None, *,
                        threads: int | None = None, opset: int = 17, cache: bool = True,
                        device: str = "cpu") -> tuple[OnnxImageBranchPredictor, dict]:
        """``(predictor, meta)`` of a ``.pt`` checkpoint.

        Args:
            input_size: ``(H, W)`` (default the checkpoint's ``input_size``).
            threads: onnxruntime intra-op threads per session (default
                :func:`endomotion.deploy.runtime.default_threads`).
            cache: read the graphs from :func:`cache_paths` when both are there; else export them (``onnx`` import
                and a trace, ~3-5 s on 2 cores), check them against torch and write them there (best effort).

        Raises:
            CheckpointError: not a predictor checkpoint. EndomotionError: an export that differs from torch by more
                than 1e-3 (relative) on a test input.
        """
        from .. import WORK_SIZE
        from ..deploy.runtime import _check_cpu, _onnx_session
        from ..prediction.checkpoint import build_predictor, read_predictor

        _check_cpu(device, "predictor")
        sd, meta = read_predictor(checkpoint)
        size = tuple(int(v) for v in (input_size or meta.get("input_size", WORK_SIZE)))
        paths = cache_paths(checkpoint, size, opset) if cache else None
        history = bool(meta["history"])
        if paths is not None and paths[0].is_file() and (paths[1].is_file() or not history):
            head = _onnx_session(paths[1], 1) if history else None
            return cls(_onnx_session(paths[0], threads), head, meta, size, cached=True), meta
        graphs = _export_checked(build_predictor(sd, meta, checkpoint).eval(), size, opset, threads)
        if paths is not None:
            from ..io.atomic import atomic_write_bytes

            try:  # checked: kept for the next start
                for path, graph in zip(paths, graphs):
                    if graph is not None:
                        atomic_write_bytes(path, graph)
            except OSError:
                pass
        branch = _onnx_session(graphs[0], threads)
        head = _onnx_session(graphs[1], 1) if history else None
        return cls(branch, head, meta, size), meta

    def image_features(self, clip: Tensor) -> Tensor:
        """``(B, N, 3, H, W)`` -> ``(B, F)`` on onnxruntime (releases the GIL while it runs)."""
        out = self.branch.run(["features"], {"clip": clip.detach().to("cpu", torch.float32).contiguous().numpy()})
        return torch.from_numpy(out[0])

    def from_features(self, features: Tensor, history: Tensor | None, size: tuple[int, int]) -> Tensor:
        """The head: ``(B, F)`` and the history ``(B, N - 1, 4, 2)`` (px at the input size) -> ``(B, M, 4, 2)``."""
        b = features.shape[0]
        if tuple(size) != self.input_size:
            raise ValueError(f"this predictor's graphs run at {self.input_size}, got {tuple(size)}")
        if not self.history:
            if history is not None:
                raise ValueError("this predictor takes no motion history (it was built with history=False)")
            return features.view(b, self.preview, 4, 2)
        if history is None or tuple(history.shape) != (b, self.recall - 1, 4, 2):
            got = None if history is None else tuple(history.shape)
            raise ValueError(f"history must be (B, {self.recall - 1}, 4, 2) recall motions, got {got}")
        feed = {"features": features.detach().to("cpu", torch.float32).contiguous().numpy(),
                "history": history.detach().to("cpu", torch.float32).contiguous().numpy()}
        return torch.from_numpy(self.head.run(["duv"], feed)[0])

    def __call__(self, clip: Tensor, history: Tensor | None = None) -> Tensor:
        return self.from_features(self.image_features(clip), history, (clip.shape[-2], clip.shape[-1]))


def _relative_error(got: Tensor, want: Tensor, what: str) -> None:
    from ..errors import EndomotionError

    err = float((got - want).abs().max() / want.abs().max().clamp(min=1e-6))
    if not err <= 1e-3:
        raise EndomotionError(f"the onnxruntime {what} differs from torch by {err:.3g} (relative)")


def _export_checked(model, size: tuple[int, int], opset: int, threads: int | None) -> tuple[bytes, bytes | None]:
    """``model``'s branch and head as ONNX graphs (the head None without history), each checked against torch."""
    from ..deploy.export import _onnx_bytes
    from ..deploy.runtime import _onnx_session

    g = torch.Generator().manual_seed(0)
    clip = torch.rand(1, model.recall, 3, *size, generator=g)
    branch = _onnx_bytes(_ImageBranch(model).eval(), (clip,), ["clip"], "predictor", opset, output="features")
    check = torch.rand(2, model.recall, 3, *size, generator=g)
    with torch.no_grad():
        want = model.image_features(check)
    got = torch.from_numpy(_onnx_session(branch, threads).run(["features"], {"clip": check.numpy()})[0])
    _relative_error(got, want, "image branch")
    if not model.history:
        return branch, None
    hist = torch.randn(1, model.recall - 1, 4, 2, generator=g) * 3
    head = _onnx_bytes(_Head(model, size).eval(), (want[:1], hist), ["features", "history"], "predictor", opset)
    hist2 = torch.randn(2, model.recall - 1, 4, 2, generator=g) * 3
    with torch.no_grad():
        want2 = model.from_features(want, hist2, size)
    got2 = _onnx_session(head, 1).run(["duv"], {"features": want.numpy(), "history": hist2.numpy()})[0]
    _relative_error(torch.from_numpy(got2), want2, "predictor head")
    return branch, head
