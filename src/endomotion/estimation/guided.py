"""The default estimator: the deep network's motion as a prior for guided point tracking and a robust fit.

:class:`GuidedEstimator` runs in three steps per pair (``img_t``, ``img_tn``; convention of
``docs/conventions.md``, ``x_t ~ H x_tn``):

1. **Guided tracking**: corners of frame ``t`` (``cv2.goodFeaturesToTrack`` inside the content mask of
   :func:`~endomotion.estimation.features.content_mask`) are predicted into frame ``t+dn`` through a prior
   motion and refined there with pyramidal Lucas-Kanade started at that prediction (``OPTFLOW_USE_INITIAL_FLOW``);
   a track is kept if the backward track returns within ``fb_max`` px. Starting at the prior removes the
   matching ambiguity of descriptors on smooth or repetitive tissue.
2. **Robust fit**: a homography by ``cv2.USAC_ACCURATE`` on the tracks, refitted by least squares on its
   inliers (the robust estimator's own model is ~25 % less accurate). Where the inliers leave many tracks
   unexplained (an independently moving tissue flap, a large instrument), a second model is fitted on the rest.
3. **The network and more priors where the tracks are ambiguous**: the first prior is the translation of a
   phase correlation (~1 ms). A pair whose corners mostly track and whose main model explains nearly all tracks,
   with no second model, is answered from the tracks alone (``network="auto"``). Every other pair -- too few
   tracks or inliers, two models, a poor fit -- is tracked again from the deep estimator's motion
   (:class:`~endomotion.estimation.deep.DeepEstimator`, batched) and from no motion (the phase correlation may
   have followed a large moving object), and of all candidates the one whose inliers span the widest part of
   the view is taken (:meth:`GuidedEstimator.choose`): the camera moves the whole view, a flap or an instrument
   a compact part of it. No candidate (a featureless frame): the network's motion itself is returned; it never
   fails but errs ~2 px. ``network="always"`` runs the network on every pair.

Every pair gets an estimate (``valid`` is ``False`` only if the prior is not finite) and an ``err_px``
(:attr:`~endomotion.estimation.base.EstimatorOutput.err_px`): the expected mean corner error in px. For a
fitted model it propagates the inliers' residual spread through the least-squares fit to the image corners
(:func:`corner_error`) and adds the model error that residuals cannot show in quadrature (``err_floor``);
for the prior it is ``prior_err_px``.
"""

from __future__ import annotations

import functools
import math
from concurrent.futures import ThreadPoolExecutor

import cv2
import numpy as np
import torch
from torch import Tensor

from ..geometry import duv_to_homography, homography_to_duv
from ..io.frames import gray_uint8
from .base import EstimatorOutput, check_pair, network_of
from .features import content_mask

__all__ = ["GuidedEstimator", "corner_error", "gray_uint8", "translation_prior", "SOURCES", "NETWORK_MODES"]

NETWORK_MODES = ("auto", "always", "never")
"""``GuidedEstimator(network=...)``: the network only for pairs the tracks leave ambiguous, on every pair, or never
(an ambiguous pair takes the best candidate of the tracks whatever its area, a pair without one the phase
correlation's translation: a bounded cost per pair, for live use)."""

SOURCES = ("tracks", "second", "prior")
"""Where a pair's estimate came from (:attr:`GuidedEstimator.last_source`): the main model of the tracks, the
second model (fitted on the tracks the first left unexplained), or the network's motion itself."""


def _apply(H: np.ndarray, p: np.ndarray) -> np.ndarray:
    """``(n, 2)`` points through the homography ``H`` (float32)."""
    q = np.c_[p, np.ones(len(p))] @ H.T
    return (q[:, :2] / q[:, 2:3]).astype(np.float32)


def corner_error(points: np.ndarray, sigma: float, size: tuple[int, int]) -> float:
    """Expected mean corner error (px) of a least-squares fit to ``points`` with residual spread ``sigma``.

    The fit is linearised as an affine one (design matrix ``[x, y, 1]``): the standard error of the fitted
    position at corner ``c`` is ``sigma * sqrt(c^T (X^T X)^-1 c)`` per axis, so its expected 2-D error is about
    ``sqrt(pi / 2) * sigma * sqrt(c^T (X^T X)^-1 c)`` (Rayleigh mean). Few points, points bunched in one place or
    far from the corners give large errors.

    Args:
        points: ``(n, 2)`` inlier positions (px) in frame ``t``.
        sigma: residual standard deviation per axis (px).
        size: image size ``(H, W)``.
    """
    n = len(points)
    if n < 4:
        return math.inf
    h, w = size
    s = float(max(h, w))
    X = np.c_[points / s, np.ones(n)]
    try:
        cov = np.linalg.inv(X.T @ X)
    except np.linalg.LinAlgError:
        return math.inf
    corners = np.array([[0, 0, 1], [(w - 1) / s, 0, 1], [(w - 1) / s, (h - 1) / s, 1], [0, (h - 1) / s, 1]])
    lev = np.einsum("ij,jk,ik->i", corners, cov, corners).clip(min=0)
    return float(math.sqrt(math.pi / 2) * sigma * np.sqrt(lev).mean())


class GuidedEstimator:
    """Guided Lucas-Kanade tracks, robust homography, the deep network where the tracks are ambiguous (module
    docstring).

    Args:
        prior: the deep estimator (``make_estimator("deep")``): the prior of ambiguous pairs and the fallback.
        network: ``"auto"`` (the network only for pairs the tracks leave ambiguous) or ``"always"``.
        max_corners, quality, min_distance, block_size: of ``cv2.goodFeaturesToTrack`` in frame ``t``.
        window, levels: Lucas-Kanade window (px) and pyramid levels above the image.
        fb_max: forward-backward tolerance (px): tracks that do not return this close are dropped.
        threshold: inlier threshold of the robust fit (px).
        min_tracks: fewer kept tracks than this: no model from the tracks.
        min_inliers: a model needs at least this many inliers (and ``min_inlier_share`` of the tracks for the
            main one) to be a candidate.
        second_share: a second model is tried when at least this share of the tracks is left unexplained.
        accept_share, accept_kept_share, accept_inliers, accept_err: without the network, a pair is answered
            from the tracks when at least ``accept_kept_share`` of its corners were tracked, its main model has at
            least ``accept_share`` and ``accept_inliers`` of the tracks as inliers, an ``err_px`` at most
            ``accept_err``, and there is no second model.
        area_tie: candidates whose inlier hulls differ by less than this share of the image are tied
            (:meth:`choose`).
        identity_min_shift: an ambiguous pair is also tracked from no motion when the phase correlation moved
            by more than this (px).
        network_area: an ambiguous pair needs the network unless its best candidate's inliers span at least this
            share of the view.
        err_floor: model error (px) added in quadrature to the propagated residuals (tissue deformation,
            shading, lens effects: what the residuals of one pair cannot show).
        prior_err_px: ``err_px`` of a pair answered by the network alone.
        threads: pairs tracked in parallel (OpenCV releases the GIL); default ``torch.get_num_threads()``.

    Attributes:
        name: ``"guided"``.
        last_source: per pair of the last :meth:`estimate`, one of :data:`SOURCES`.
        last_inliers: per pair of the last :meth:`estimate`, the inliers of the chosen model (0 for the prior).
        last_network: per pair of the last :meth:`estimate`, whether the network ran for it.
    """

    name = "guided"

    def __init__(self, prior, *, network: str = "auto", max_corners: int = 400, quality: float = 0.001,
                 min_distance: int = 8, block_size: int = 7, window: int = 21, levels: int = 3, fb_max: float = 0.2,
                 threshold: float = 1.0, min_tracks: int = 16, min_inliers: int = 12,
                 min_inlier_share: float = 0.3, second_share: float = 0.25, accept_share: float = 0.7,
                 accept_kept_share: float = 0.6, accept_inliers: int = 40, accept_err: float = 1.0,
                 area_tie: float = 0.02, identity_min_shift: float = 2.0, network_area: float = 0.3,
                 err_floor: float = 0.3,
                 prior_err_px: float = 2.5, threads: int | None = None) -> None:
        if prior is None or not hasattr(prior, "estimate"):
            raise ValueError("GuidedEstimator needs a prior estimator (the deep one)")
        if network not in NETWORK_MODES:
            raise ValueError(f"network must be one of {', '.join(NETWORK_MODES)}, got {network!r}")
        self.prior = prior
        self.network = network
        self.max_corners = int(max_corners)
        self.quality = float(quality)
        self.min_distance = int(min_distance)
        self.block_size = int(block_size)
        self.window = int(window)
        self.levels = int(levels)
        self.fb_max = float(fb_max)
        self.threshold = float(threshold)
        self.min_tracks = int(min_tracks)
        self.min_inliers = int(min_inliers)
        self.min_inlier_share = float(min_inlier_share)
        self.second_share = float(second_share)
        self.accept_share = float(accept_share)
        self.accept_kept_share = float(accept_kept_share)
        self.accept_inliers = int(accept_inliers)
        self.accept_err = float(accept_err)
        self.area_tie = float(area_tie)
        self.identity_min_shift = float(identity_min_shift)
        self.network_area = float(network_area)
        self.err_floor = float(err_floor)
        self.prior_err_px = float(prior_err_px)
        if self.max_corners < 4 or self.window < 3 or self.levels < 0 or self.fb_max <= 0 or self.threshold <= 0:
            raise ValueError("max_corners >= 4, window >= 3, levels >= 0, fb_max > 0 and threshold > 0 are needed")
        self._threads = threads
        self._pool: ThreadPoolExecutor | None = None
        self.last_source: list[str] = []
        self.last_inliers: list[int] = []
        self.last_network: list[bool] = []

    # the prior's network is this estimator's network: Lightning moves it, fingerprints hash it
    @property
    def model(self) -> torch.nn.Module | None:
        return network_of(self.prior)  # .model of the deep estimator, .module of the authors' TorchScript

    @property
    def meta(self) -> dict:
        return dict(getattr(self.prior, "meta", {}) or {})

    @property
    def prior_settings(self) -> dict:
        """The prior's settings that change its output (part of this estimator's fingerprint)."""
        out = {"name": getattr(self.prior, "name", type(self.prior).__name__)}
        for k in ("amp", "refine", "input_size"):
            v = getattr(self.prior, k, None)
            out[k] = list(v) if isinstance(v, tuple) else v
        return out

    def to(self, device) -> GuidedEstimator:
        if hasattr(self.prior, "to"):
            self.prior.to(device)
        return self

    def __repr__(self) -> str:
        return f"GuidedEstimator(prior={getattr(self.prior, 'name', self.prior)!r}, network={self.network!r})"

    def __getstate__(self) -> dict:
        state = dict(self.__dict__)
        state["_pool"] = None  # threads do not travel
        return state

    # ------------------------------------------------------------------------------------------------
    def _track(self, ga: np.ndarray, gb: np.ndarray, p0: np.ndarray,
               p1_init: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Lucas-Kanade from ``ga`` to ``gb`` started at ``p1_init``, checked backwards: ``(p1, kept)``."""
        crit = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 30, 0.01)
        win = (self.window, self.window)
        flags = cv2.OPTFLOW_USE_INITIAL_FLOW
        p1, st, _ = cv2.calcOpticalFlowPyrLK(ga, gb, p0, p1_init.copy(), winSize=win, maxLevel=self.levels,
                                             criteria=crit, flags=flags)
        p0b, st2, _ = cv2.calcOpticalFlowPyrLK(gb, ga, p1, p0.copy(), winSize=win, maxLevel=self.levels,
                                               criteria=crit, flags=flags)
        h, w = ga.shape
        kept = ((st[:, 0] == 1) & (st2[:, 0] == 1) & (np.linalg.norm(p0b - p0, axis=1) < self.fb_max)
                & (p1[:, 0] >= 0) & (p1[:, 0] <= w - 1) & (p1[:, 1] >= 0) & (p1[:, 1] <= h - 1))
        return p1, kept

    def _fit(self, p1: np.ndarray, p0: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
        """``H_t_from_tn`` from tracks ``p1 -> p0``: robust fit, then least squares on its inliers."""
        if len(p0) < max(4, self.min_inliers):
            return None
        H, inl = cv2.findHomography(p1, p0, cv2.USAC_ACCURATE, self.threshold, maxIters=2000, confidence=0.999)
        if H is None or inl is None:
            return None
        inl = inl[:, 0].astype(bool)
        if inl.sum() < self.min_inliers:
            return None
        H2, _ = cv2.findHomography(p1[inl], p0[inl], 0)
        H = H2 if H2 is not None and np.isfinite(H2).all() else H
        if not np.isfinite(H).all() or abs(H[2, 2]) < 1e-12:
            return None
        H = H / H[2, 2]
        det = float(np.linalg.det(H[:2, :2]))
        if not 1 / 16 < det < 16:
            return None
        return H, inl

    def _candidates(self, ga: np.ndarray, gb: np.ndarray, p0: np.ndarray, H_init: np.ndarray) -> dict:
        """Track ``p0`` from the prior ``H_init`` (``H_t_from_tn``) and fit: ``{"n": kept tracks, "cands":
        [{"source", "H", "duv", "inliers", "err"}, ...]}`` (main model first)."""
        size = (int(ga.shape[0]), int(ga.shape[1]))
        p1, kept = self._track(ga, gb, p0, _apply(np.linalg.inv(H_init), p0))
        n = int(kept.sum())
        out = {"n": n, "corners": len(p0), "cands": []}
        if n < self.min_tracks:
            return out
        p0, p1 = p0[kept], p1[kept]
        fits = []
        first = self._fit(p1, p0)
        if first is not None and first[1].sum() >= self.min_inlier_share * n:
            fits.append(("tracks", *first))
        rest = np.ones(n, bool) if first is None else ~first[1]
        if rest.sum() >= max(self.min_inliers, self.second_share * n):
            second = self._fit(p1[rest], p0[rest])
            if second is not None:
                inl = np.zeros(n, bool)
                inl[np.flatnonzero(rest)[second[1]]] = True
                fits.append(("second", second[0], inl))
        for source, H, inl in fits:
            duv = homography_to_duv(torch.from_numpy(H), size).numpy()
            if not np.isfinite(duv).all() or np.abs(duv).max() > 2 * max(size):
                continue
            res = p0[inl] - _apply(H, p1[inl])
            sigma = float(np.sqrt((res**2).sum() / (2 * max(1, int(inl.sum()) - 4))))
            err = math.hypot(corner_error(p0[inl], sigma, size), self.err_floor)
            hull = cv2.convexHull(p0[inl].astype(np.float32))
            area = float(cv2.contourArea(hull)) / float(size[0] * size[1])
            out["cands"].append({"source": source, "H": H, "duv": duv, "inliers": int(inl.sum()), "err": err,
                                 "area": area})
        return out

    def _unambiguous(self, found: dict) -> dict | None:
        """The main model when the tracks alone decide (see ``accept_*``), else None."""
        c = found["cands"]
        if len(c) != 1 or c[0]["source"] != "tracks" or found["n"] < self.accept_kept_share * found["corners"]:
            return None
        c = c[0]
        if c["inliers"] < max(self.accept_inliers, self.accept_share * found["n"]) or c["err"] > self.accept_err:
            return None
        return c

    def choose(self, candidates: list[dict], duv_prior: np.ndarray | None = None) -> dict | None:
        """The candidate to report, or None (report the network's motion).

        Each candidate has ``duv`` (4, 2), ``inliers`` and ``area``: the convex hull of its inliers as a share of
        the image. The camera's motion is the one that moves the widest part of the view: a tissue flap or an
        instrument, however textured, covers a compact part of it, the background surrounds them. So the
        candidate with the largest hull wins (ties within ``area_tie``: the one nearer the network's motion
        ``duv_prior``, then the one with more inliers). On the hold-out flap videos this picks what an oracle
        would on all but a few pairs, while the most inliers or the nearest to the network pick the flap on
        many (docs/estimator.md).
        """
        ok = [c for c in candidates if c["inliers"] >= self.min_inliers]
        if not ok:
            return None
        top = max(c["area"] for c in ok)
        near = [c for c in ok if c["area"] >= top - self.area_tie]
        if duv_prior is not None and len(near) > 1:
            return min(near, key=lambda c: (float(np.linalg.norm(c["duv"] - duv_prior, axis=1).mean()),
                                            -c["inliers"]))
        return max(near, key=lambda c: c["inliers"])

    def _corners(self, ga: np.ndarray) -> np.ndarray | None:
        mask = content_mask(ga).astype(np.uint8) * 255
        p0 = cv2.goodFeaturesToTrack(ga, maxCorners=self.max_corners, qualityLevel=self.quality,
                                     minDistance=self.min_distance, mask=mask, blockSize=self.block_size)
        return None if p0 is None else p0.reshape(-1, 2).astype(np.float32)

    def corners(self, gray: np.ndarray) -> np.ndarray | None:
        """The corners this estimator tracks from a frame ``t`` (``(H, W)`` uint8 gray, :func:`gray_uint8`):
        ``(n, 2)`` float32 px, or None. A stream computes them when the frame arrives and passes them to
        :meth:`estimate_gray` when its pair is due (the live loop)."""
        return self._corners(gray)

    def _first(self, ga: np.ndarray, gb: np.ndarray, p0=False) -> tuple[np.ndarray | None, dict | None]:
        """Corners of ``ga`` (``p0``: given) and the candidates from the phase-correlation prior (None: too few
        corners)."""
        p0 = self._corners(ga) if p0 is False else p0
        if p0 is None or len(p0) < self.min_tracks:
            return p0, None
        H = translation_prior(ga, gb)
        found = self._candidates(ga, gb, p0, H)
        found["shift"] = H[:2, 2].copy()
        return p0, found

    def _translation_answer(self, ga: np.ndarray, gb: np.ndarray) -> tuple[Tensor, float, str, int]:
        """``network="never"`` without a candidate: the phase correlation's translation, with ``prior_err_px``."""
        size = (int(ga.shape[0]), int(ga.shape[1]))
        duv = homography_to_duv(torch.from_numpy(translation_prior(ga, gb)), size).to(torch.float32)
        return duv, self.prior_err_px, "prior", 0

    def _without_network(self, ga: np.ndarray, gb: np.ndarray, p0: np.ndarray | None,
                         first: dict | None, any_area: bool = False) -> tuple[list[dict], dict | None]:
        """An ambiguous pair, before the network: the phase-correlation candidates plus those tracked from no
        motion (where the correlation moved), and the choice among them if its inliers span at least
        ``network_area`` of the view (else None: the network is needed; ``any_area``: whatever they span)."""
        if p0 is None or len(p0) < self.min_tracks or first is None:
            return [], None
        cands = list(first["cands"])
        if abs(first["shift"]).max() > self.identity_min_shift:
            # the phase correlation may have followed a large moving object: also track from no motion
            cands += self._candidates(ga, gb, p0, np.eye(3))["cands"]
        c = self.choose(cands)
        return cands, (c if c is not None and (any_area or c["area"] >= self.network_area) else None)

    def _with_network(self, ga: np.ndarray, gb: np.ndarray, p0: np.ndarray | None, cands: list[dict],
                      duv_net: Tensor) -> tuple[Tensor, float, str, int]:
        """The answer of a pair given the network's motion: the best candidate with those tracked from it, or
        the network's own motion."""
        if not torch.isfinite(duv_net).all():
            return duv_net.to(torch.float32), math.nan, "prior", 0
        fallback = (duv_net.to(torch.float32), self.prior_err_px, "prior", 0)
        if p0 is None or len(p0) < self.min_tracks:
            return fallback
        size = (int(ga.shape[0]), int(ga.shape[1]))
        d = duv_net.double()
        cands = cands + self._candidates(ga, gb, p0, duv_to_homography(d[None], size)[0].numpy())["cands"]
        c = self.choose(cands, d.numpy())
        if c is None:
            return fallback
        return _answer(c)

    def _map(self, fn, *iterables) -> list:
        n = self._threads if self._threads is not None else torch.get_num_threads()
        if n <= 1:
            return list(map(fn, *iterables))
        if self._pool is None:
            self._pool = ThreadPoolExecutor(max_workers=n, thread_name_prefix="guided")
        return list(self._pool.map(fn, *iterables))

    def estimate(self, img_t: Tensor, img_tn: Tensor) -> EstimatorOutput:
        """Motion from ``img_t`` to ``img_tn`` (``(B, 3, H, W)`` float in [0, 1]), with ``err_px`` ``(B,)``."""
        check_pair(img_t, img_tn)
        return self.estimate_gray(gray_uint8(img_t), gray_uint8(img_tn), images=lambda: (img_t, img_tn),
                                  device=img_t.device)

    def estimate_gray(self, ga: np.ndarray, gb: np.ndarray, *, corners: list | None = None,
                      images=None, device: torch.device | str = "cpu") -> EstimatorOutput:
        """:meth:`estimate` from the frames' gray levels: ``(B, H, W)`` uint8 (:func:`gray_uint8` of the
        images, so the same answer).

        Args:
            corners: per pair, frame ``t``'s :meth:`corners` (computed ahead; None: here).
            images: ``() -> (img_t, img_tn)``, the ``(B, 3, H, W)`` float images for the network (called only for
                the pairs that need it; None with ``network="never"``).
            device: where the output goes (the images' device).

        Returns:
            :class:`~endomotion.estimation.base.EstimatorOutput` on ``device``.
        """
        B = int(ga.shape[0])
        if ga.shape != gb.shape or ga.ndim != 3 or ga.dtype != np.uint8 or gb.dtype != np.uint8:
            raise ValueError(f"expected two (B, H, W) uint8 arrays of one shape, got {ga.shape} {gb.shape}")
        p0s = [False] * B if corners is None else list(corners)
        if len(p0s) != B:
            raise ValueError(f"corners: one per pair expected, got {len(p0s)} for {B}")
        if self.network == "always":
            firsts = [(self._corners(ga[b]) if p0s[b] is False else p0s[b], None) for b in range(B)]
        else:
            firsts = self._map(self._first, list(ga), list(gb), p0s)
        answers: list = [None] * B
        ambiguous = []
        for b, (_, found) in enumerate(firsts):
            c = self._unambiguous(found) if found is not None else None
            if c is None:
                ambiguous.append(b)
            else:
                answers[b] = _answer(c)
        cands: dict[int, list] = {b: [] for b in ambiguous}
        need = ambiguous
        if ambiguous and self.network == "never":
            second = self._map(lambda b: self._without_network(ga[b], gb[b], *firsts[b], any_area=True), ambiguous)
            for b, (_, c) in zip(ambiguous, second):
                answers[b] = _answer(c) if c is not None else self._translation_answer(ga[b], gb[b])
            ambiguous, need = [], []
        if ambiguous and self.network == "auto":
            second = self._map(lambda b: self._without_network(ga[b], gb[b], *firsts[b]), ambiguous)
            need = []
            for b, (cs, c) in zip(ambiguous, second):
                cands[b] = cs
                if c is None:
                    need.append(b)
                else:
                    answers[b] = _answer(c)
        device = torch.device(device)
        if need:
            if images is None:
                raise ValueError(f"network={self.network!r} needs the images of the pairs the tracks leave ambiguous")
            img_t, img_tn = images()
            idx = torch.tensor(need, device=device)
            net = self.prior.estimate(img_t.index_select(0, idx), img_tn.index_select(0, idx))
            duv_net = net.duv.detach().to("cpu", torch.float32)
            res = self._map(lambda k: self._with_network(ga[need[k]], gb[need[k]], firsts[need[k]][0],
                                                         cands[need[k]], duv_net[k]), range(len(need)))
            for k, b in enumerate(need):
                answers[b] = res[k]
        self.last_source = [a[2] for a in answers]
        self.last_inliers = [a[3] for a in answers]
        net_set = set(need)
        self.last_network = [b in net_set for b in range(B)]
        if B == 0:
            z = torch.zeros((0, 4, 2), device=device)
            return EstimatorOutput(duv=z, valid=torch.zeros(0, dtype=torch.bool, device=device),
                                   err_px=torch.zeros(0, device=device))
        duv = torch.stack([a[0] for a in answers]).reshape(-1, 4, 2)
        valid = torch.isfinite(duv).flatten(1).all(dim=1)
        err = torch.tensor([a[1] for a in answers], dtype=torch.float32)
        err = torch.where(valid, err, torch.full_like(err, float("nan")))
        duv = torch.where(valid[:, None, None], duv, torch.full_like(duv, float("nan")))
        return EstimatorOutput(duv=duv.to(device), valid=valid.to(device), err_px=err.to(device))


def _answer(c: dict) -> tuple[Tensor, float, str, int]:
    """``(duv, err_px, source, inliers)`` of a chosen candidate."""
    return torch.from_numpy(c["duv"]).to(torch.float32), c["err"], c["source"], c["inliers"]


@functools.lru_cache(maxsize=8)
def _hann(h: int, w: int) -> np.ndarray:
    """The phase correlation's Hann window of an ``(h, w)`` image (made once per size: it is read only)."""
    return cv2.createHanningWindow((w, h), cv2.CV_32F)


def translation_prior(ga: np.ndarray, gb: np.ndarray) -> np.ndarray:
    """``H_t_from_tn`` (3x3) of the translation that a phase correlation of the two gray frames (at half size,
    Hann window) finds: content at ``x`` in ``ga`` appears at ``x + s`` in ``gb``."""
    a, b = cv2.pyrDown(ga).astype(np.float32), cv2.pyrDown(gb).astype(np.float32)
    win = _hann(a.shape[0], a.shape[1])
    (sx, sy), _ = cv2.phaseCorrelate(a, b, win)
    sx, sy = 2.0 * sx, 2.0 * sy
    if not (math.isfinite(sx) and math.isfinite(sy)):
        sx = sy = 0.0
    return np.array([[1.0, 0.0, -sx], [0.0, 1.0, -sy], [0.0, 0.0, 1.0]])
