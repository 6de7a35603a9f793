"""A predictor whose image branch runs on onnxruntime and whose history head stays in torch, for the live loop.

The image branch (the ResNet on the N stacked frames) is most of a prediction's cost and needs only the frames,
so the live loop runs it while the estimator measures the newest motion, which the head needs
(:meth:`~endomotion.prediction.model.MotionPredictor.image_features` / ``from_features``). Exported as one graph
(``endomotion export``) the predictor must wait for that motion; exported as its image branch alone it need not.
``live --backend onnxruntime`` with a ``.pt`` checkpoint builds this in memory (nothing is written).
"""

from __future__ import annotations

import os
from pathlib import Path

import torch
from torch import Tensor, nn

from ..prediction.model import MotionPredictor

__all__ = ["OnnxImageBranchPredictor", "cache_path"]


def cache_path(checkpoint: str | os.PathLike, input_size: tuple[int, int], opset: int = 17) -> Path:
    """Where the image branch of ``checkpoint`` is cached: ``$XDG_CACHE_HOME/endomotion/live`` (default
    ``~/.cache``), named by the checkpoint's sha256, the input size, the opset and the torch version."""
    from ..deploy.export import file_sha256

    root = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "endomotion" / "live"
    tag = f"{file_sha256(checkpoint)[:16]}-{input_size[0]}x{input_size[1]}-op{opset}-torch{torch.__version__}"
    return root / f"image_branch-{tag.replace('+', '_')}.onnx"


class _ImageBranch(nn.Module):
    def __init__(self, model: MotionPredictor):
        super().__init__()
        self.model = model

    def forward(self, clip: Tensor) -> Tensor:
        return self.model.image_features(clip)


class OnnxImageBranchPredictor:
    """``model``'s image branch as an onnxruntime session (exported here, batch axis dynamic, checked against
    torch) and the rest of it in torch; calls like :class:`MotionPredictor` (``(clip, history) -> (B, M, 4, 2)``).

    Args:
        model: the torch predictor (eval mode). input_size: ``(H, W)`` it runs at. threads: onnxruntime
            intra-op threads (default :func:`endomotion.deploy.default_threads`).
        cache: a file for the exported graph: read if present (it is checked against torch all the same), else
            written after the check. The export imports ``onnx`` and traces the model (~5 s on 2 cores).

    Raises:
        EndomotionError: the exported branch differs from torch by more than 1e-3 (relative) on a test input.
    """

    def __init__(self, model: MotionPredictor, input_size: tuple[int, int], *, threads: int | None = None,
                 opset: int = 17, cache: str | os.PathLike | None = None):
        from ..deploy.runtime import _onnx_session
        from ..errors import EndomotionError

        self.model = model.eval()
        self.recall, self.preview, self.history = model.recall, model.preview, model.history
        self.residual, self.backbone_name = model.residual, model.backbone_name
        self.input_size = tuple(int(v) for v in input_size)
        g = torch.Generator().manual_seed(0)
        graph = Path(cache).read_bytes() if cache is not None and Path(cache).is_file() else None
        if graph is None:
            graph = self._export(torch.rand(1, self.recall, 3, *self.input_size, generator=g), opset)
        self.session = _onnx_session(graph, threads)
        check = torch.rand(2, self.recall, 3, *self.input_size, generator=g)
        with torch.no_grad():
            want = self.model.image_features(check)
        got = self.image_features(check)
        err = float((got - want).abs().max() / want.abs().max().clamp(min=1e-6))
        if not err <= 1e-3:
            raise EndomotionError(f"the onnxruntime image branch differs from torch by {err:.3g} (relative)")
        if cache is not None and not Path(cache).is_file():  # checked: keep it for the next start (best effort)
            try:
                from ..io.atomic import atomic_write_bytes

                atomic_write_bytes(cache, graph)
            except OSError:
                pass

    def _export(self, example: Tensor, opset: int) -> bytes:
        from ..deploy.export import _onnx_bytes

        return _onnx_bytes(_ImageBranch(self.model).eval(), (example,), ["clip"], "predictor", opset,
                           output="features")

    def image_features(self, clip: Tensor) -> Tensor:
        """``(B, N, 3, H, W)`` -> ``(B, F)`` on onnxruntime (releases the GIL while it runs)."""
        out = self.session.run(["features"], {"clip": clip.detach().to("cpu", torch.float32).contiguous().numpy()})
        return torch.from_numpy(out[0])

    def from_features(self, features: Tensor, history: Tensor | None, size: tuple[int, int]) -> Tensor:
        with torch.inference_mode():
            return self.model.from_features(features, history, size)

    def __call__(self, clip: Tensor, history: Tensor | None = None) -> Tensor:
        return self.from_features(self.image_features(clip), history, (clip.shape[-2], clip.shape[-1]))
