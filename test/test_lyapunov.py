"""The stability argument of docs/theory.md §3.1 against the controller's own code.

With z = e2 + k3·e3, V = ½e1² + ½z² + c(1 − cos e3) and c = 2/k3 − 1/k2, theory.md states
V̇ = −k1·e1² − (v_r/2)(k3²·z² + (c/k2)·sin²e3) along the closed loop in which the robot moves
with the (v, ω) the controller asks for. Here the robot and the reference move on their exact
arcs (constant v, ω and v_r, ω_r over ±4h), the tracking error is the project's
``tracking_error`` of the poses, (v, ω) is what ``BacksteppingController.compute`` (the compiled
step the loops run) returns, and dV/dt is a 4th-order central difference of V along that motion.
"""

from __future__ import annotations

import numpy as np
import pytest

from slip_ukf_ros.core.control import BacksteppingController, Gains, tracking_error
from slip_ukf_ros.core.model import RobotParams

PARAMS = RobotParams(r=0.0985, b=0.4044, m=62.758, I=1.64335)
H = 1e-3  # s


def arc(q: np.ndarray, v: float, w: float, t: float) -> np.ndarray:
    """Unicycle pose after t seconds at constant (v, ω) from q (exact)."""
    x, y, th = q
    if abs(w) < 1e-12:
        return np.array([x + v * t * np.cos(th), y + v * t * np.sin(th), th])
    return np.array(
        [x + v / w * (np.sin(th + w * t) - np.sin(th)), y - v / w * (np.cos(th + w * t) - np.cos(th)), th + w * t]
    )


def lyapunov(e: np.ndarray, g: Gains) -> float:
    c = 2.0 / g.k3 - 1.0 / g.k2
    z = e[1] + g.k3 * e[2]
    return 0.5 * e[0] ** 2 + 0.5 * z**2 + c * (1.0 - np.cos(e[2]))


def lyapunov_rate(e: np.ndarray, v_r: float, g: Gains) -> float:
    """theory.md §3.1: V̇ = −k1·e1² − (v_r/2)(k3²z² + (c/k2) sin²e3)."""
    c = 2.0 / g.k3 - 1.0 / g.k2
    z = e[1] + g.k3 * e[2]
    return -g.k1 * e[0] ** 2 - 0.5 * v_r * (g.k3**2 * z**2 + c / g.k2 * np.sin(e[2]) ** 2)


def commanded(g: Gains, q: np.ndarray, q_r: np.ndarray, v_r: float, w_r: float) -> tuple[float, float, np.ndarray]:
    ctrl = BacksteppingController(g, law="report", dt=0.01)
    out = ctrl.compute(PARAMS, q, np.zeros(2), np.zeros(2), q_r, v_r, w_r)
    return float(out.eta[0]), float(out.eta[1]), out.e


@pytest.mark.parametrize("gains", [Gains(1.0, 15.0, 1.0, 10.0, 10.0), Gains(1.0, 8.0, 2.0, 3.0, 3.0)])
def test_lyapunov_derivative_matches_the_closed_loop_at_random_states(gains: Gains) -> None:
    rng = np.random.default_rng(42)
    for _ in range(200):
        q = np.array([*rng.uniform(-2, 2, 2), rng.uniform(-np.pi, np.pi)])
        e_body = np.array([rng.uniform(-1, 1), rng.uniform(-1, 1), rng.uniform(-2.5, 2.5)])
        c, s = np.cos(q[2]), np.sin(q[2])
        q_r = np.array([q[0] + c * e_body[0] - s * e_body[1], q[1] + s * e_body[0] + c * e_body[1], q[2] + e_body[2]])
        v_r, w_r = rng.uniform(-0.5, 1.0), rng.uniform(-0.5, 0.5)
        v, w, e = commanded(gains, q, q_r, v_r, w_r)
        np.testing.assert_allclose(e, tracking_error(q, q_r), atol=1e-12)
        V = [lyapunov(tracking_error(arc(q, v, w, k * H), arc(q_r, v_r, w_r, k * H)), gains) for k in (-2, -1, 1, 2)]
        dV = (V[0] - 8 * V[1] + 8 * V[2] - V[3]) / (12 * H)
        expect = lyapunov_rate(e, v_r, gains)
        assert abs(dV - expect) <= 1e-9 * max(1.0, abs(expect)), (dV, expect)
        if v_r > 0:
            assert expect <= 0.0


def test_spurious_equilibrium_is_one_of_the_closed_loop() -> None:
    """e = (0, −k3·π, π) does not move under the law (theory.md §3.1: V = 2c there, V̇ = 0)."""
    g = Gains(1.0, 8.0, 2.0, 3.0, 3.0)
    q = np.zeros(3)
    e_body = np.array([0.0, -g.k3 * np.pi, np.pi])
    q_r = np.array([e_body[0], e_body[1], e_body[2]])
    v_r, w_r = 0.5, 0.1
    v, w, e = commanded(g, q, q_r, v_r, w_r)
    np.testing.assert_allclose(e, e_body, atol=1e-12)
    for t in (H, 2 * H):
        moved = tracking_error(arc(q, v, w, t), arc(q_r, v_r, w_r, t))
        d3 = np.angle(np.exp(1j * (moved[2] - e_body[2])))
        assert np.abs(moved[:2] - e_body[:2]).max() < 1e-9 and abs(d3) < 1e-9
    assert lyapunov(e, g) == pytest.approx(2 * (2.0 / g.k3 - 1.0 / g.k2))
