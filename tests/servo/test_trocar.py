"""TrocarScope: the 4-DoF Jacobian about the trocar, least-squares joint rates, and what a 30° scope changes."""

from __future__ import annotations

import numpy as np
import pytest

from endomotion.servo import TrocarScope, Twist, rot_z, unskew

Q0 = (0.0, 0.0, 0.0, 0.1)                      # home, 10 cm inserted


def numeric_jacobian(scope: TrocarScope, q, h: float = 1e-6) -> np.ndarray:
    """Body twist columns by central differences of the camera pose."""
    q = np.asarray(q, dtype=np.float64)
    T = scope.pose(q)
    cols = []
    for i in range(4):
        dq = np.zeros(4)
        dq[i] = h
        Tp = np.linalg.inv(T) @ scope.pose(q + dq)
        Tm = np.linalg.inv(T) @ scope.pose(q - dq)
        v = (Tp[:3, 3] - Tm[:3, 3]) / (2 * h)
        w = unskew(Tp[:3, :3] - Tm[:3, :3]) / (2 * h)
        cols.append(np.r_[v, w])
    return np.stack(cols, axis=1)


def offset_cam() -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = rot_z(0.4)
    T[:3, 3] = (0.001, -0.002, 0.003)
    return T


@pytest.mark.parametrize("angle", [0.0, 30.0])
@pytest.mark.parametrize("q", [Q0, (0.2, -0.3, 0.7, 0.12)])
def test_jacobian_matches_finite_differences(angle, q):
    for T in (None, offset_cam()):
        scope = TrocarScope(view_angle_deg=angle, T_scope_cam=T)
        assert np.allclose(scope.jacobian(q), numeric_jacobian(scope, q), atol=1e-7)


def test_zero_degree_home_columns():
    J = TrocarScope().jacobian(Q0)
    # pan about the trocar's y: the camera turns about its y and sweeps sideways by insertion * rate
    assert np.allclose(J[:, 0], [0.1, 0, 0, 0, 1, 0])
    assert np.allclose(J[:, 1], [0, -0.1, 0, 1, 0, 0])      # tilt about x: the tip swings to -y
    assert np.allclose(J[:, 2], [0, 0, 0, 0, 0, 1])         # roll about the shaft = the optical axis
    assert np.allclose(J[:, 3], [0, 0, 1, 0, 0, 0])         # insertion = forward


def test_zero_degree_rotation_about_y_is_pan():
    p = TrocarScope().project(Twist([0, 0, 0], [0, 0.2, 0]), Q0)
    assert p.rates[0] > 0
    assert np.allclose(p.rates[1:], 0.0, atol=1e-12)
    # not exactly achievable (a pan also moves the camera sideways), so the achieved twist is the closest one
    assert p.residual > 0 and p.twist.w[1] > 0


def test_zero_degree_forward_is_insertion():
    p = TrocarScope().project(Twist([0, 0, 0.01], [0, 0, 0]), Q0)
    assert np.allclose(p.rates, [0, 0, 0, 0.01], atol=1e-12)
    assert p.residual == pytest.approx(0.0, abs=1e-12)
    assert np.allclose(p.twist.vector, [0, 0, 0.01, 0, 0, 0])


@pytest.mark.parametrize("angle", [0.0, 30.0])
@pytest.mark.parametrize("q", [Q0, (0.2, -0.3, 0.7, 0.12)])
def test_achievable_twist_round_trips(angle, q):
    scope = TrocarScope(view_angle_deg=angle, T_scope_cam=offset_cam(), length_scale=0.05)
    rates = np.array([0.05, -0.02, 0.1, 0.004])
    want = scope.twist_of(rates, q)
    p = scope.project(want, q)
    assert np.allclose(p.rates, rates)
    assert np.allclose(p.twist.vector, want.vector)
    assert p.residual == pytest.approx(0.0, abs=1e-10)


def test_thirty_degree_forward_is_not_pure_insertion():
    scope = TrocarScope(view_angle_deg=30.0)
    p = scope.project(Twist([0, 0, 0.01], [0, 0, 0]), Q0)
    # the optical axis is tilted 30° from the shaft: moving along it needs the tip to move sideways too
    assert p.rates[3] < 0.01
    assert abs(p.rates[1]) > 1e-4                         # tilt helps with the sideways part
    assert p.residual > 1e-4                              # and it is not exactly achievable
    # insertion alone moves the 30° camera along the shaft, which in the camera frame is R_x(30°)^T e_z:
    # forward by cos 30° and down (+y) by sin 30°
    J = scope.jacobian(Q0)
    assert np.allclose(J[:, 3], [0, np.sin(np.radians(30)), np.cos(np.radians(30)), 0, 0, 0])


def test_bad_transform():
    with pytest.raises(ValueError):
        TrocarScope(T_scope_cam=np.diag([2.0, 1, 1, 1]))
    with pytest.raises(ValueError):
        TrocarScope(length_scale=0.0)


@pytest.mark.parametrize("angle", [0.0, 30.0])
def test_closed_loop_through_the_trocar(angle):
    # the whole chain: exact pixel homography of the current vs a reachable target view (a plane 8 cm in front
    # of the target camera), the law, the least-squares joint rates, integrated in joint space for 20 ms
    from endomotion.servo import HomographyServo
    from tests.servo.test_law import K, duv_of, pose_homography

    scope = TrocarScope(view_angle_deg=angle, length_scale=0.05)
    law = HomographyServo(K, gain=1.0, depth=0.08)
    q_goal = np.array([0.05, -0.04, 0.1, 0.10])
    q = np.array([-0.05, 0.06, -0.1, 0.085])
    T_goal_inv = np.linalg.inv(scope.pose(q_goal))

    def G_of(q):
        T = T_goal_inv @ scope.pose(q)                  # the current camera in the target camera's frame
        return pose_homography(T[:3, :3], T[:3, 3], 0.08)[0]

    def err(q):
        return float(np.linalg.norm(duv_of(G_of(q)), axis=-1).mean())

    e0 = err(q)
    assert e0 > 50.0
    for _ in range(400):
        q = q + scope.project(law.twist(G_of(q)), q).rates * 0.02
    assert err(q) < 0.01 * e0
    assert np.abs(q - q_goal).max() < 1e-3
