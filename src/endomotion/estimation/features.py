"""Feature-based motion baselines: SIFT / ORB keypoints or LoFTR matches, then a robust homography.

Every estimator here follows :mod:`endomotion.estimation.base`: it takes two batches of frames ``img_t``,
``img_tn`` (``(B, 3, H, W)`` float RGB in [0, 1]) and returns ``duv`` ``(B, 4, 2)`` and ``valid`` ``(B,)`` in
the convention of ``docs/conventions.md``. Keypoints of frame ``t+dn`` (``p_tn``) are matched to frame ``t``
(``p_t``) and ``cv2.findHomography(p_tn, p_t, ...)`` gives ``H_t_from_tn`` (``x_t ~ H x_tn``), turned into
``duv`` by :func:`endomotion.geometry.homography_to_duv`. Nothing here re-derives the convention.

Robust fitting: ``robust="ransac"`` is ``cv2.RANSAC``, ``robust="magsac"`` is ``cv2.USAC_MAGSAC`` (MAGSAC++).

Keypoints are restricted to the image content: by default (``mask="auto"``) a mask that excludes near-black
pixels (gray < 10, the black border and field-of-view remnants of laparoscopic frames), eroded by a few pixels
so that the edge of the field of view does not produce corners, and a margin along the image border. An
explicit ``(H, W)`` bool array may be passed instead (``True`` = usable; the margin still applies);
``mask=None`` uses the whole image.

A pair for which the estimator cannot tell -- too few matches or inliers, no homography, or a degenerate one
(non-finite, orientation-reversing or extremely scaled 2x2 part, corners mapped behind the camera or absurdly
far) -- gets ``valid=False`` and a NaN ``duv``, never a made-up identity.

SURF, the detector the paper's baseline names, is patented and absent from the OpenCV wheels
(``opencv-python-headless`` builds without the non-free ``xfeatures2d`` module); SIFT (patent expired, in the
main OpenCV module since 4.4) is its substitute here, as the documentation names it.

:class:`LoFTREstimator` uses :class:`kornia.feature.LoFTR` with weights read from a local file only; downloads
are never attempted (see its docstring).
"""

from __future__ import annotations

import os
import pickle
import zipfile
from pathlib import Path

import cv2
import numpy as np
import torch
from torch import Tensor

from ..errors import EndomotionError, first_line
from ..geometry import homography_to_duv
from ..io.frames import GRAY_WEIGHTS, gray_uint8
from .base import EstimatorOutput, check_pair

__all__ = [
    "FeatureEstimator",
    "LoFTREstimator",
    "make_feature_estimator",
    "content_mask",
    "FEATURE_ESTIMATORS",
    "LOFTR_VARIANTS",
]

FEATURE_ESTIMATORS = ("sift", "magsac", "orb")
"""Names understood by :func:`make_feature_estimator`."""

LOFTR_VARIANTS = ("outdoor", "indoor", "indoor_new")
"""kornia's LoFTR checkpoints; ``loftr_<variant>.ckpt``."""

_ROBUST = {"ransac": cv2.RANSAC, "magsac": cv2.USAC_MAGSAC}


# ----------------------------------------------------------------------------------------------- helpers
def content_mask(gray: np.ndarray, *, black_level: int = 10, erode: int = 5, margin: int = 8) -> np.ndarray:
    """Pixels where keypoints may lie: not near-black (after an erosion) and not within ``margin`` of the edge.

    Args:
        gray: ``(H, W)`` uint8.
        black_level: pixels with gray below this are background (black border, outside the field of view).
        erode: the content region is eroded by this many pixels (square kernel of ``2*erode+1``), so that the
            sharp edge between content and black does not produce keypoints.
        margin: pixels along the image border that are excluded.

    Returns:
        ``(H, W)`` bool, ``True`` where usable.
    """
    m = (gray >= black_level).astype(np.uint8)
    if erode > 0:
        m = cv2.erode(m, np.ones((2 * erode + 1, 2 * erode + 1), np.uint8), borderType=cv2.BORDER_CONSTANT,
                      borderValue=0)
    out = m.astype(bool)
    _apply_margin(out, margin)
    return out


def _apply_margin(m: np.ndarray, margin: int) -> None:
    if margin > 0:
        m[:margin] = False
        m[-margin:] = False
        m[:, :margin] = False
        m[:, -margin:] = False


def _nan_duv() -> Tensor:
    return torch.full((4, 2), float("nan"), dtype=torch.float32)


def _homography_duv(H: np.ndarray | None, size: tuple[int, int], *, max_scale: float) -> Tensor | None:
    """``duv`` of ``H_t_from_tn``, or ``None`` when ``H`` is missing or degenerate."""
    if H is None or H.shape != (3, 3) or not np.isfinite(H).all() or abs(H[2, 2]) < 1e-12:
        return None
    H = H / H[2, 2]
    det = float(np.linalg.det(H[:2, :2]))
    if not np.isfinite(det) or det <= 1.0 / max_scale**2 or det >= max_scale**2:
        return None
    h, w = size
    corners = np.array([[0, 0, 1], [w - 1, 0, 1], [w - 1, h - 1, 1], [0, h - 1, 1]], dtype=np.float64)
    if (corners @ H[2]).min() <= 1e-6:  # a corner maps to or behind the line at infinity
        return None
    duv = homography_to_duv(torch.from_numpy(H), size)
    if not torch.isfinite(duv).all() or duv.abs().max() > 2.0 * max(h, w):
        return None
    return duv.to(torch.float32)


def _fit_homography(p_tn: np.ndarray, p_t: np.ndarray, size: tuple[int, int], *, robust: str, threshold: float,
                    min_matches: int, min_inliers: int, max_scale: float, max_iters: int,
                    confidence: float) -> tuple[Tensor, bool, int]:
    """Robust ``H_t_from_tn`` from matched points; returns ``(duv (4, 2), valid, n_inliers)``."""
    n = len(p_tn)
    if n < max(min_matches, 4):
        return _nan_duv(), False, 0
    H, inl = cv2.findHomography(p_tn.astype(np.float32).reshape(-1, 1, 2), p_t.astype(np.float32).reshape(-1, 1, 2),
                                _ROBUST[robust], threshold, maxIters=max_iters, confidence=confidence)
    n_inl = int(inl.sum()) if inl is not None else 0
    if H is None or n_inl < min_inliers:
        return _nan_duv(), False, n_inl
    duv = _homography_duv(H, size, max_scale=max_scale)
    if duv is None:
        return _nan_duv(), False, n_inl
    return duv, True, n_inl


def _check_robust(robust: str) -> str:
    r = str(robust).lower()
    if r not in _ROBUST:
        raise ValueError(f"robust must be one of {sorted(_ROBUST)}, got {robust!r}")
    return r


# --------------------------------------------------------------------------------------- SIFT / ORB
class FeatureEstimator:
    """Keypoints + descriptors (SIFT or ORB), Lowe's ratio test, robust homography (RANSAC or MAGSAC++).

    Args:
        method: ``"sift"`` or ``"orb"``.
        robust: ``"ransac"`` (``cv2.RANSAC``) or ``"magsac"`` (``cv2.USAC_MAGSAC``).
        max_features: keypoints kept per image (strongest first).
        ratio: Lowe's ratio test: a match is kept if its distance is below ``ratio`` x the second best.
        ransac_threshold: inlier reprojection threshold in pixels (for MAGSAC, the maximum threshold).
        min_matches: fewer ratio-test matches than this ⇒ invalid.
        min_inliers: fewer inliers of the robust fit than this ⇒ invalid.
        mask: ``"auto"`` (content mask of each frame, see :func:`content_mask`), an explicit ``(H, W)`` bool array
            applied to both frames (the ``margin`` still applies), or ``None`` (the whole image).
        margin: image-border margin in pixels excluded from keypoints (with ``"auto"`` or an explicit mask).
        max_scale: a homography whose 2x2 part has ``det`` outside ``(1/max_scale², max_scale²)`` is degenerate.
        max_iters, confidence: of the robust fit.

    Attributes:
        name: ``"<method>_<robust>"``, e.g. ``"sift_ransac"``.
        last_inliers: inlier counts of the last :meth:`estimate` call (diagnostics), one per pair.
    """

    def __init__(self, method: str = "sift", robust: str = "ransac", *, max_features: int = 2000,
                 ratio: float = 0.75, ransac_threshold: float = 3.0, min_matches: int = 12, min_inliers: int = 10,
                 mask: str | np.ndarray | None = "auto", margin: int = 8, max_scale: float = 4.0,
                 max_iters: int = 2000, confidence: float = 0.995) -> None:
        self.method = str(method).lower()
        if self.method not in ("sift", "orb"):
            raise ValueError(f"method must be 'sift' or 'orb', got {method!r}")
        self.robust = _check_robust(robust)
        if not 0.0 < ratio <= 1.0:
            raise ValueError(f"ratio must be in (0, 1], got {ratio}")
        if max_features < 4:
            raise ValueError(f"max_features must be >= 4, got {max_features}")
        if isinstance(mask, str):
            if mask != "auto":
                raise ValueError(f"mask must be 'auto', None or an (H, W) bool array, got {mask!r}")
        elif mask is not None:
            mask = np.asarray(mask)
            if mask.ndim != 2:
                raise ValueError(f"mask must be an (H, W) bool array, got shape {mask.shape}")
            mask = mask.astype(bool)
        self.mask = mask
        self.max_features = int(max_features)
        self.ratio = float(ratio)
        self.ransac_threshold = float(ransac_threshold)
        self.min_matches = int(min_matches)
        self.min_inliers = int(min_inliers)
        self.margin = int(margin)
        self.max_scale = float(max_scale)
        self.max_iters = int(max_iters)
        self.confidence = float(confidence)
        self.name = f"{self.method}_{self.robust}"
        self.last_inliers: list[int] = []
        if self.method == "sift":
            self._detector = cv2.SIFT_create(nfeatures=self.max_features)
            self._norm = cv2.NORM_L2
        else:
            # small images: smaller patch / edge threshold than ORB's 31 so keypoints reach closer to the edge,
            # and a lower FAST threshold for the smooth tissue of laparoscopic frames
            self._detector = cv2.ORB_create(nfeatures=self.max_features, scaleFactor=1.2, nlevels=8,
                                            edgeThreshold=15, patchSize=15, fastThreshold=10)
            self._norm = cv2.NORM_HAMMING
        self._matcher = cv2.BFMatcher(self._norm, crossCheck=False)

    def __repr__(self) -> str:
        return f"FeatureEstimator({self.method!r}, {self.robust!r}, max_features={self.max_features})"

    def _mask_for(self, gray: np.ndarray) -> np.ndarray | None:
        if self.mask is None:
            return None
        if isinstance(self.mask, str):
            m = content_mask(gray, margin=self.margin)
        else:
            if self.mask.shape != gray.shape:
                raise ValueError(f"mask has shape {self.mask.shape}, images are {gray.shape}")
            m = self.mask.copy()
            _apply_margin(m, self.margin)
        return m.astype(np.uint8) * 255

    def _detect(self, gray: np.ndarray) -> tuple[np.ndarray, np.ndarray | None]:
        kps, desc = self._detector.detectAndCompute(gray, self._mask_for(gray))
        pts = np.array([k.pt for k in kps], dtype=np.float32).reshape(-1, 2)
        return pts, desc

    def _match(self, desc_tn: np.ndarray | None, desc_t: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
        """Indices ``(i_tn, i_t)`` of ratio-test matches from frame ``t+dn`` (query) to frame ``t`` (train)."""
        if desc_tn is None or desc_t is None or len(desc_tn) < 2 or len(desc_t) < 2:
            return np.zeros(0, int), np.zeros(0, int)
        knn = self._matcher.knnMatch(desc_tn, desc_t, k=2)
        q, t = [], []
        for pair in knn:
            if len(pair) == 2 and pair[0].distance < self.ratio * pair[1].distance:
                q.append(pair[0].queryIdx)
                t.append(pair[0].trainIdx)
        return np.asarray(q, int), np.asarray(t, int)

    def estimate_gray(self, gray_t: np.ndarray, gray_tn: np.ndarray) -> tuple[Tensor, bool]:
        """Motion of one pair of ``(H, W)`` uint8 gray images: ``(duv (4, 2) float32, valid)``."""
        size = (int(gray_t.shape[0]), int(gray_t.shape[1]))
        pts_t, desc_t = self._detect(gray_t)
        pts_tn, desc_tn = self._detect(gray_tn)
        i_tn, i_t = self._match(desc_tn, desc_t)
        duv, ok, n_inl = _fit_homography(pts_tn[i_tn], pts_t[i_t], size, robust=self.robust,
                                         threshold=self.ransac_threshold, min_matches=self.min_matches,
                                         min_inliers=self.min_inliers, max_scale=self.max_scale,
                                         max_iters=self.max_iters, confidence=self.confidence)
        self.last_inliers.append(n_inl)
        return duv, ok

    def estimate(self, img_t: Tensor, img_tn: Tensor) -> EstimatorOutput:
        """Motion from ``img_t`` to ``img_tn`` (``(B, 3, H, W)`` float in [0, 1]); see the module docstring."""
        check_pair(img_t, img_tn)
        self.last_inliers = []
        duvs, valid = [], []
        for b in range(img_t.shape[0]):
            d, ok = self.estimate_gray(gray_uint8(img_t[b], opencv=True), gray_uint8(img_tn[b], opencv=True))
            duvs.append(d)
            valid.append(ok)
        return EstimatorOutput(duv=torch.stack(duvs).reshape(-1, 4, 2), valid=torch.tensor(valid, dtype=torch.bool))


def make_feature_estimator(name: str, **kwargs) -> FeatureEstimator:
    """The feature baselines by name: ``"sift"`` (SIFT + RANSAC), ``"magsac"`` (SIFT + MAGSAC++), ``"orb"``
    (ORB + RANSAC). Keyword arguments go to :class:`FeatureEstimator`.

    Raises:
        ValueError: an unknown name.
    """
    key = str(name).lower()
    table = {"sift": ("sift", "ransac"), "magsac": ("sift", "magsac"), "orb": ("orb", "ransac")}
    if key not in table:
        raise ValueError(f"unknown feature estimator {name!r}; choose one of {', '.join(FEATURE_ESTIMATORS)}")
    method, robust = table[key]
    return FeatureEstimator(method, robust, **kwargs)


# ---------------------------------------------------------------------------------------------- LoFTR
def _hub_checkpoint(variant: str) -> Path:
    """Where kornia's download would have cached ``loftr_<variant>.ckpt`` (read if present, never fetched)."""
    return Path(torch.hub.get_dir()) / "checkpoints" / f"loftr_{variant}.ckpt"


def _load_loftr_state(path: Path) -> dict:
    """The state dict of a LoFTR checkpoint file, or an :class:`EndomotionError` saying why not."""
    if not path.is_file():
        raise EndomotionError(f"LoFTR weights not found at {path}: pass --weights PATH to kornia's "
                              "loftr_outdoor.ckpt (downloads are not attempted)")
    with open(path, "rb") as f:
        head = f.read(4)
    if not (zipfile.is_zipfile(path) or head[:1] == b"\x80"):  # torch's zip format, or a legacy pickle
        raise EndomotionError(f"{path}: not a torch checkpoint of LoFTR weights (neither a torch zip archive nor a "
                              "pickle); pass --weights PATH to kornia's loftr_outdoor.ckpt")
    try:
        obj = torch.load(path, map_location="cpu", weights_only=True)
    except (pickle.UnpicklingError, RuntimeError, EOFError, ValueError, OSError, AttributeError, ImportError) as e:
        why = ("it holds objects other than tensors, which torch.load(weights_only=True) refuses"
               if "weights only load failed" in str(e).lower() else first_line(e))
        raise EndomotionError(f"{path}: not a torch checkpoint of LoFTR weights ({why})") from None
    state = obj.get("state_dict", obj) if isinstance(obj, dict) else None
    if not isinstance(state, dict) or not state or not all(isinstance(v, Tensor) for v in state.values()):
        raise EndomotionError(f"{path}: not a LoFTR checkpoint (expected a state dict of tensors, "
                              "as kornia's loftr_outdoor.ckpt {'state_dict': ...})")
    return dict(state)


class LoFTREstimator:
    """LoFTR matches (:class:`kornia.feature.LoFTR`) then a robust homography, like :class:`FeatureEstimator`.

    Weights come from a local file only; nothing is downloaded.

    Args:
        weights: path of a LoFTR checkpoint (kornia's ``loftr_outdoor.ckpt``, ``{"state_dict": ...}``, or a bare
            state dict). ``None``: look for ``pretrained``'s file in the local torch hub cache.
        pretrained: which checkpoint the weights are (``"outdoor"``, ``"indoor"``, ``"indoor_new"``; the last
            switches the positional encoding as kornia does). With ``weights=None`` the file
            ``<torch hub dir>/checkpoints/loftr_<pretrained>.ckpt`` is read if it is there. Default (``None``)
            with a ``weights`` file: treated as ``"outdoor"``.
        device: torch device to run the model on.
        robust: ``"ransac"`` or ``"magsac"``.
        confidence: matches with a coarse confidence above this are used.
        resize: ``(H, W)`` to run the matcher at (keypoints are mapped back, pixel-centre convention of
            ``cv2.resize``); ``None`` runs at the input size.
        mask: ``"auto"`` drops matches that fall on near-black pixels / the margin of either frame
            (:func:`content_mask`), ``None`` keeps all.
        allow_random: test-only: with ``weights=None`` and ``pretrained=None`` build the randomly initialised
            model instead of raising. Its output is meaningless.
        ransac_threshold, min_matches, min_inliers, max_scale: as in :class:`FeatureEstimator`.

    Raises:
        EndomotionError: no weights given, the file is missing, not a torch checkpoint, or its keys/shapes are
            not LoFTR's.

    Notes:
        kornia's ``LoFTR(pretrained=None)`` builds the network without downloading (random weights, training
        mode); this class does that and then ``load_state_dict`` from the file, and switches to ``eval()``.
        LoFTR returns keypoints with pixel centres at ``+0.5``; 0.5 is subtracted to get the integer-centre
        convention of ``docs/conventions.md``.
    """

    def __init__(self, weights: str | os.PathLike | None, *, pretrained: str | None = None,
                 device: str | torch.device = "cpu", robust: str = "ransac", confidence: float = 0.5,
                 resize: tuple[int, int] | None = None, mask: str | None = "auto", allow_random: bool = False,
                 ransac_threshold: float = 3.0, min_matches: int = 12, min_inliers: int = 10,
                 max_scale: float = 4.0) -> None:
        from kornia.feature import LoFTR

        if pretrained is not None and pretrained not in LOFTR_VARIANTS:
            raise ValueError(f"pretrained must be None or one of {', '.join(LOFTR_VARIANTS)}, got {pretrained!r}")
        if mask not in ("auto", None):
            raise ValueError(f"mask must be 'auto' or None, got {mask!r}")
        if resize is not None:
            resize = (int(resize[0]), int(resize[1]))
            if min(resize) < 16:
                raise ValueError(f"resize must be (H, W) with H, W >= 16, got {resize}")
        self.robust = _check_robust(robust)
        self.confidence = float(confidence)
        self.resize = resize
        self.mask = mask
        self.ransac_threshold = float(ransac_threshold)
        self.min_matches = int(min_matches)
        self.min_inliers = int(min_inliers)
        self.max_scale = float(max_scale)
        self.device = torch.device(device)
        self.name = f"loftr_{self.robust}"
        self.last_inliers: list[int] = []

        if weights is None and pretrained is None:
            if not allow_random:
                raise EndomotionError("LoFTR needs local weights: pass --weights PATH to kornia's loftr_outdoor.ckpt "
                                      "(downloads are not attempted)")
            path = None
        else:
            path = Path(weights).expanduser() if weights is not None else _hub_checkpoint(str(pretrained))
        state = _load_loftr_state(path) if path is not None else None  # fail fast, before building the model
        variant = pretrained or "outdoor"
        # LoFTR(pretrained=None) builds the network with random weights and downloads nothing; the indoor_new
        # variant differs in its positional encoding, configured the way kornia's own loader does.
        model = _loftr_indoor_new() if variant == "indoor_new" else LoFTR(pretrained=None)
        if state is not None:
            _check_loftr_state(path, state, model)
            try:
                model.load_state_dict(state, strict=True)
            except RuntimeError as e:  # pragma: no cover - _check_loftr_state catches key and shape mismatches
                raise EndomotionError(f"{path}: not LoFTR weights ({first_line(e)})") from None
        self.weights = path
        self.model = model.eval().to(self.device)

    def __repr__(self) -> str:
        return f"LoFTREstimator(weights={str(self.weights) if self.weights else None!r}, robust={self.robust!r})"

    def _gray(self, img: Tensor) -> Tensor:
        w = img.new_tensor(GRAY_WEIGHTS).view(1, 3, 1, 1)
        g = (img.clamp(0, 1) * w).sum(1, keepdim=True)
        if self.resize is not None and tuple(g.shape[-2:]) != self.resize:
            g = torch.nn.functional.interpolate(g, size=self.resize, mode="bilinear", align_corners=False,
                                                antialias=True)
        return g

    @torch.no_grad()
    def estimate(self, img_t: Tensor, img_tn: Tensor) -> EstimatorOutput:
        """Motion from ``img_t`` to ``img_tn`` (``(B, 3, H, W)`` float in [0, 1])."""
        check_pair(img_t, img_tn)
        B, _, h, w = img_t.shape
        size = (int(h), int(w))
        g_t = self._gray(img_t.to(self.device, torch.float32))
        g_tn = self._gray(img_tn.to(self.device, torch.float32))
        out = self.model({"image0": g_t, "image1": g_tn})
        kp_t = out["keypoints0"].detach().to("cpu", torch.float64).numpy() - 0.5
        kp_tn = out["keypoints1"].detach().to("cpu", torch.float64).numpy() - 0.5
        conf = out["confidence"].detach().to("cpu", torch.float64).numpy()
        bidx = out["batch_indexes"].detach().to("cpu").numpy()
        if self.resize is not None:
            rh, rw = g_t.shape[-2:]
            scale = np.array([w / rw, h / rh])
            kp_t = (kp_t + 0.5) * scale - 0.5
            kp_tn = (kp_tn + 0.5) * scale - 0.5
        masks = None
        if self.mask == "auto":
            gray_t, gray_tn = gray_uint8(img_t, opencv=True), gray_uint8(img_tn, opencv=True)
            masks = [(content_mask(gray_t[b]), content_mask(gray_tn[b])) for b in range(B)]
        self.last_inliers = []
        duvs, valid = [], []
        for b in range(B):
            sel = (bidx == b) & (conf > self.confidence)
            p_t, p_tn = kp_t[sel], kp_tn[sel]
            if masks is not None and len(p_t):
                keep = _inside(masks[b][0], p_t) & _inside(masks[b][1], p_tn)
                p_t, p_tn = p_t[keep], p_tn[keep]
            d, ok, n_inl = _fit_homography(p_tn, p_t, size, robust=self.robust, threshold=self.ransac_threshold,
                                           min_matches=self.min_matches, min_inliers=self.min_inliers,
                                           max_scale=self.max_scale, max_iters=2000, confidence=0.995)
            self.last_inliers.append(n_inl)
            duvs.append(d)
            valid.append(ok)
        return EstimatorOutput(duv=torch.stack(duvs).reshape(-1, 4, 2), valid=torch.tensor(valid, dtype=torch.bool))


def _loftr_indoor_new():
    """kornia's LoFTR with the ``indoor_new`` configuration (``temp_bug_fix=True``), random weights, no download."""
    import copy

    from kornia.feature import LoFTR
    from kornia.feature.loftr.loftr import default_cfg

    cfg = copy.deepcopy(default_cfg)
    cfg["coarse"]["temp_bug_fix"] = True
    return LoFTR(pretrained=None, config=cfg)


def _check_loftr_state(path: Path, state: dict, model: torch.nn.Module) -> None:
    """Raise a one-line :class:`EndomotionError` unless ``state``'s keys and shapes are ``model``'s."""
    have = {(k[len("matcher."):] if k.startswith("matcher.") else k): v for k, v in state.items()}
    want = model.state_dict()
    missing = [k for k in want if k not in have]
    unexpected = [k for k in have if k not in want]
    wrong = [k for k in want if k in have and tuple(have[k].shape) != tuple(want[k].shape)]
    if missing or unexpected or wrong:
        parts = []
        if missing:
            parts.append(f"{len(missing)} missing key(s), e.g. {missing[0]}")
        if unexpected:
            parts.append(f"{len(unexpected)} unexpected key(s), e.g. {unexpected[0]}")
        if wrong:
            parts.append(f"{len(wrong)} tensor(s) of the wrong shape, e.g. {wrong[0]}")
        raise EndomotionError(f"{path}: not LoFTR weights for kornia's LoFTR ({'; '.join(parts)})")


def _inside(mask: np.ndarray, pts: np.ndarray) -> np.ndarray:
    h, w = mask.shape
    xi = np.clip(np.rint(pts[:, 0]).astype(int), 0, w - 1)
    yi = np.clip(np.rint(pts[:, 1]).astype(int), 0, h - 1)
    return mask[yi, xi]
