"""The Benhimane–Malis law: known-answer signs in our pixel convention, and a closed loop on a planar scene.

Frames (``endomotion.servo.law``): current camera = frame ``t``, desired = the predicted view; the pixel
homography ``G`` maps desired pixels to current pixels (our ``H_t_from_tn``). Camera x right, y down, z forward.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from endomotion.evaluation.stats import classify_motion
from endomotion.geometry import homography_to_duv
from endomotion.servo import HomographyServo, Intrinsics, euclidean_homography, rot_x, rot_y, rot_z, skew

K = Intrinsics.from_hfov(70.0, (240, 320))
D = 0.08          # d*: desired camera to the tissue plane, m
LAW = HomographyServo(K, gain=1.0, depth=D)


def duv_of(G: np.ndarray) -> np.ndarray:
    return homography_to_duv(torch.tensor(G)[None], K.size)[0].numpy()


def label_of(G: np.ndarray) -> str:
    return str(classify_motion(duv_of(G)[None], 0.1)[0])


def about_centre(M2: np.ndarray) -> np.ndarray:
    """A 2x2 pixel map applied about the image centre, as a 3x3 pixel homography."""
    c = np.array(K.center_px)
    G = np.eye(3)
    G[:2, :2] = M2
    G[:2, 2] = c - M2 @ c
    return G


def pose_homography(R_wc: np.ndarray, p_wc: np.ndarray, d: float = D) -> tuple[np.ndarray, np.ndarray]:
    """Exact pixel homography (desired -> current) for the current camera at ``(R_wc, p_wc)`` in the desired
    camera's frame, the scene plane ``Z = d`` of the desired frame (normal n* = e_z).

    ``X_cur = R X* + t`` with ``R = R_wc^T``, ``t = -R_wc^T p_wc``, so ``H_e = R + t n*^T / d`` (the brief's
    ``K (R - t n^T/d) K^-1`` with its ``t`` the current camera's position, ``t_brief = p_wc`` expressed by ``R``).
    Returns ``(G, H_e)``.
    """
    R = R_wc.T
    t = -R_wc.T @ p_wc
    H_e = R + np.outer(t, [0.0, 0.0, 1.0]) / d
    return K.K @ H_e @ K.K_inv, H_e


def test_identity_gives_zero():
    tw = LAW.twist(np.eye(3))
    assert np.allclose(tw.vector, 0.0, atol=1e-15)
    assert np.allclose(LAW.twist_from_duv(np.zeros((4, 2))).vector, 0.0, atol=1e-12)


def test_pan_right_turns_about_plus_y():
    # duv_x = +k at every corner: the camera pans right (docs/conventions.md), so the image content moves left
    # and the predicted view lies to the right of the current one. To bring what is now right of the centre
    # onto the optical axis the camera must turn its z axis towards +x: a right-handed rotation about +y
    # (R_y(β) e_z = (sin β, 0, cos β)), i.e. w_y > 0. On a plane the law also translates towards +x
    # (a sideways pixel shift is half rotation, half translation to first order).
    k = 8.0
    G = np.array([[1.0, 0.0, k], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]])
    assert label_of(G) == "right"
    tw = LAW.twist(G)
    assert tw.w[1] == pytest.approx(k / K.fx)                      # λ e_w, e_w = (0, k/f, 0)
    assert tw.v[0] == pytest.approx(D * k / K.fx)                  # λ d* e_v, e_v = (k/f, 0, 0)
    assert np.allclose([tw.w[0], tw.w[2], tw.v[1], tw.v[2]], 0.0, atol=1e-12)


def test_pan_from_a_rotated_desired_camera():
    # the same sign from physics: the desired camera is the current one turned right (about +y) by 5°
    G, _ = pose_homography(rot_y(math.radians(5.0)).T, np.zeros(3))  # R = R_wc^T = R_y(5°): F* in F
    # R_wc is the current camera in the desired frame: turned left relative to the desired
    assert label_of(G) == "right"
    tw = LAW.twist(G)
    assert tw.w[1] > 0 and abs(tw.w[1]) > 10 * max(abs(tw.w[0]), abs(tw.w[2]))


def test_camera_moves_down_turns_about_minus_x():
    # duv_y = +k: the camera moves down; the predicted view lies below (+y). Turning the optical axis
    # towards +y is a rotation about x with a negative angle (R_x(α) e_z = (0, -sin α, cos α)): w_x < 0.
    k = 6.0
    G = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, k], [0.0, 0.0, 1.0]])
    assert label_of(G) == "down"
    tw = LAW.twist(G)
    assert tw.w[0] == pytest.approx(-k / K.fy)
    assert tw.v[1] == pytest.approx(D * k / K.fy)
    assert np.allclose([tw.w[1], tw.w[2], tw.v[0], tw.v[2]], 0.0, atol=1e-12)


def test_zoom_in_moves_forward():
    # the predicted view is magnified: its corners lie inwards in the current frame (x_t = c + s (x_tn - c),
    # s < 1). The camera must advance along its optical axis: v_z > 0, and nothing else.
    s = 0.9
    G = about_centre(s * np.eye(2))
    assert label_of(G) == "zoom_in"
    tw = LAW.twist(G)
    assert tw.v[2] > 0
    assert np.allclose([*tw.v[:2], *tw.w], 0.0, atol=1e-12)
    # exact on a plane: the desired camera 8 mm ahead of the current one, d* = 8 cm: H_e = I + t n^T/d*
    G, H_e = pose_homography(np.eye(3), np.array([0.0, 0.0, -0.008]))
    assert label_of(G) == "zoom_in"
    assert np.allclose(euclidean_homography(G, K), H_e)
    assert LAW.twist(G).v == pytest.approx([0.0, 0.0, 0.008])      # λ d* e_v = λ t


def test_roll_clockwise_rotates_about_plus_z():
    # rotate_right: the corners of the predicted view turn clockwise (as drawn, y down) in the current frame;
    # the camera must roll clockwise as seen on screen, i.e. turn its x axis towards y: w_z > 0.
    phi = math.radians(4.0)
    G = about_centre(np.array([[math.cos(phi), -math.sin(phi)], [math.sin(phi), math.cos(phi)]]))
    assert label_of(G) == "rotate_right"
    tw = LAW.twist(G)
    assert tw.w[2] == pytest.approx(2 * math.sin(phi))
    assert np.allclose([*tw.v, tw.w[0], tw.w[1]], 0.0, atol=1e-12)


def test_euclidean_normalisation_recovers_the_pose_homography():
    R_wc = rot_z(0.2) @ rot_x(-0.1) @ rot_y(0.15)
    G, H_e = pose_homography(R_wc, np.array([0.01, -0.005, -0.012]))
    for scale in (1.0, -3.0, 0.01):
        assert np.allclose(euclidean_homography(scale * G, K), H_e, atol=1e-12)
    H_sl3 = euclidean_homography(G, K, normalization="sl3")
    assert np.linalg.det(H_sl3) == pytest.approx(1.0)
    with pytest.raises(ValueError):
        euclidean_homography(G, K, normalization="nope")


def test_simulator_homography_maps_desired_pixels_to_current():
    R_wc = rot_y(0.1) @ rot_x(0.05)
    p_wc = np.array([0.004, 0.002, -0.01])
    G, _ = pose_homography(R_wc, p_wc)
    rng = np.random.default_rng(1)
    Xw = np.c_[rng.uniform(-0.03, 0.03, (10, 2)), np.full(10, D)]      # points on the plane Z = d*
    pd = (K.K @ Xw.T).T
    Xc = (R_wc.T @ (Xw - p_wc).T).T
    pc = (K.K @ Xc.T).T
    q = (G @ pd.T).T
    assert np.allclose(q[:, :2] / q[:, 2:], pc[:, :2] / pc[:, 2:])


def _expm_so3(w: np.ndarray) -> np.ndarray:
    th = np.linalg.norm(w)
    if th < 1e-12:
        return np.eye(3) + skew(w)
    A = skew(w / th)
    return np.eye(3) + math.sin(th) * A + (1 - math.cos(th)) * A @ A


@pytest.mark.parametrize("normalization", ["euclidean", "sl3"])
def test_closed_loop_converges(normalization):
    law = HomographyServo(K, gain=1.0, depth=D, normalization=normalization)
    # start: 1 cm right, 8 mm up, 1.5 cm back; turned 0.1 / -0.15 / 0.2 rad (about 6-11°)
    R_wc = rot_z(0.2) @ rot_y(-0.15) @ rot_x(0.1)
    p_wc = np.array([0.01, -0.008, -0.015])
    R0, p0 = R_wc, p_wc
    dt = 0.02

    def err(R, p):
        return float(np.linalg.norm(duv_of(pose_homography(R, p)[0]), axis=-1).mean())

    e0 = err(R_wc, p_wc)
    assert e0 > 30.0                                     # a large start, tens of pixels per corner
    errs = [e0]
    for _ in range(400):
        G, _ = pose_homography(R_wc, p_wc)               # current view vs the fixed desired (target) view
        tw = law.twist(G)
        p_wc = p_wc + R_wc @ tw.v * dt                   # integrate the body twist for dt
        R_wc = R_wc @ _expm_so3(tw.w * dt)
        errs.append(err(R_wc, p_wc))
    assert errs[-1] < 0.01 * e0
    # the pose converges too, more slowly: on a plane a sideways translation and the rotation that turns the
    # same way nearly cancel at the control point, a mode of the linearised loop with rate (3 - sqrt 5)/2 λ
    assert np.linalg.norm(p_wc) < 0.05 * np.linalg.norm(p0)
    assert np.linalg.norm(R_wc - np.eye(3)) < 0.05 * np.linalg.norm(R0 - np.eye(3))
    # and it gets there without blowing up on the way
    assert max(errs) < 1.5 * e0
