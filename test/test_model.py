"""The slip model of SPEC §2 against a direct derivation, and its closed forms against the products."""

from __future__ import annotations

import numpy as np
import pytest

from slip_ukf_ros.core import angles, model
from slip_ukf_ros.core.model import RobotParams

P = RobotParams(r=0.0985, b=0.2022, m=62.5, I=2.06)


def direct_S(theta: float, iL: float, iR: float, p: RobotParams = P) -> np.ndarray:
    """Report eq. (1) written out entry by entry: (1/2b)[[br(1−iL)c, br(1−iR)c], [.., s], [−2r(1−iL), 2r(1−iR)]]."""
    c, s = np.cos(theta), np.sin(theta)
    return np.array(
        [
            [p.b * p.r * (1 - iL) * c, p.b * p.r * (1 - iR) * c],
            [p.b * p.r * (1 - iL) * s, p.b * p.r * (1 - iR) * s],
            [-2 * p.r * (1 - iL), 2 * p.r * (1 - iR)],
        ]
    ) / (2 * p.b)


@pytest.mark.parametrize("theta,iL,iR", [(0.0, 0.0, 0.0), (0.7, 0.2, 0.3), (-2.9, 0.05, 0.6), (3.1, 0.9, 0.0)])
def test_matrices_match_direct_derivation(theta: float, iL: float, iR: float) -> None:
    slip = np.array([iL, iR])
    S = direct_S(theta, iL, iR)
    B = np.array([[np.cos(theta)] * 2, [np.sin(theta)] * 2, [-P.b / 2, P.b / 2]])
    M = np.diag([P.m, P.m, P.I])
    np.testing.assert_allclose(model.S_matrix(P, theta, slip), S, rtol=1e-14, atol=1e-15)
    np.testing.assert_allclose(model.B_matrix(P, theta), B, rtol=1e-14)
    np.testing.assert_allclose(model.M_bar(P, theta, slip), S.T @ M @ S, rtol=1e-12)
    np.testing.assert_allclose(model.B_bar(P, theta, slip), S.T @ B, rtol=1e-12, atol=1e-15)
    # B̄ = SᵀB reduces to r·diag(1 − i): the yaw rows cancel the cross terms.
    np.testing.assert_allclose(S.T @ B, P.r * np.diag(1 - slip), atol=1e-15)


def test_closed_forms_equal_matrix_products() -> None:
    rng = np.random.default_rng(3)
    theta = rng.uniform(-np.pi, np.pi, 50)
    slip = rng.uniform(0, 0.9, (50, 2))
    tau = rng.normal(0, 20, (50, 2))
    Mb, Bb = model.M_bar(P, theta, slip), model.B_bar(P, theta, slip)
    expected = np.linalg.solve(Mb, np.einsum("nij,nj->ni", Bb, tau)[..., None])[..., 0]
    np.testing.assert_allclose(model.wheel_acceleration(P, theta, slip, tau), expected, rtol=1e-11)
    u = rng.normal(0, 5, (50, 2))
    expected_tau = np.linalg.solve(Bb, np.einsum("nij,nj->ni", Mb, u)[..., None])[..., 0]
    np.testing.assert_allclose(model.torque_for_acceleration(P, theta, slip, u), expected_tau, rtol=1e-11)


def test_inverse_dynamics_makes_forward_dynamics_return_u() -> None:
    rng = np.random.default_rng(4)
    theta, slip, u = rng.uniform(-3, 3, 20), rng.uniform(0, 0.95, (20, 2)), rng.normal(0, 10, (20, 2))
    tau = model.torque_for_acceleration(P, theta, slip, u)
    np.testing.assert_allclose(model.wheel_acceleration(P, theta, slip, tau), u, rtol=1e-10, atol=1e-12)


def test_zero_slip_is_the_ordinary_differential_drive() -> None:
    xi = np.array([3.0, 5.0])
    v, w = model.body_velocity(P, xi, np.zeros(2))
    assert v == pytest.approx(P.r * (xi[0] + xi[1]) / 2)
    assert w == pytest.approx(P.r * (xi[1] - xi[0]) / P.b)
    # Rigid-body dynamics of a differential drive without slip: m v̇ = (F_L + F_R), I ω̇ = (F_R − F_L) b/2.
    tau = np.array([4.0, 10.0])
    acc = model.wheel_acceleration(P, 0.3, np.zeros(2), tau)
    v_dot = P.r * (acc[0] + acc[1]) / 2
    w_dot = P.r * (acc[1] - acc[0]) / P.b
    assert P.m * v_dot == pytest.approx(tau.sum())
    assert P.I * w_dot == pytest.approx((tau[1] - tau[0]) * P.b / 2)


def test_slip_reduces_ground_speed() -> None:
    xi = np.array([4.0, 4.0])
    v0, _ = model.body_velocity(P, xi, np.zeros(2))
    v, w = model.body_velocity(P, xi, np.array([0.2, 0.2]))
    assert v == pytest.approx(0.8 * v0) and w == pytest.approx(0.0)


def test_wrap_angle_range() -> None:
    a = np.array([-np.pi, np.pi, 3 * np.pi, -3 * np.pi + 1e-9, 0.0, 7.0])
    w = angles.wrap_angle(a)
    assert np.all(w > -np.pi) and np.all(w <= np.pi)
    np.testing.assert_allclose(np.cos(w), np.cos(a), atol=1e-12)


def test_robot_params_reject_nonsense() -> None:
    with pytest.raises(ValueError, match="RobotParams.m"):
        RobotParams(0.1, 0.4, -1.0, 1.0)
