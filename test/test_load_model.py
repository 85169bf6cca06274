"""The load states (``estimator.model: load``) and their feed-forward (``controller.load_compensation``):
docs/theory.md §3.3 and §4.2 against the code, and one short physics run (E11's 80 N tow on the
PyBullet creep plant). The full E9–E11 runs are in test_load_scenarios.py (slow)."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import PARAMS

from slip_ukf_ros.app.sim import run_experiment
from slip_ukf_ros.base.config import load_config
from slip_ukf_ros.base.param_file import ConfigError
from slip_ukf_ros.core.constraints import project_one
from slip_ukf_ros.core.control import BacksteppingController, Gains
from slip_ukf_ros.core.load_model import load_force
from slip_ukf_ros.core.model import RobotParams, S_matrix, model_force, wheel_acceleration
from slip_ukf_ros.core.model import inertia_matrices as _inertia_matrices

PARAMS_TIAGO = RobotParams(r=0.0985, b=0.4044, m=62.758, I=1.64335)


def test_the_load_force_is_the_projection_of_a_body_force_and_moment() -> None:
    """``Sᵀ f_ext = r·D·τ_load`` with ``f_ext = (F cos θ, F sin θ, M)`` (theory §4.2)."""
    rng = np.random.default_rng(3)
    for _ in range(50):
        theta, slip = rng.uniform(-np.pi, np.pi), rng.uniform(-0.5, 0.9, 2)
        F, M = rng.uniform(-100, 100), rng.uniform(-10, 10)
        S = S_matrix(PARAMS_TIAGO, theta, slip)
        projected = S.T @ np.array([F * np.cos(theta), F * np.sin(theta), M])
        expect = PARAMS_TIAGO.r * (1.0 - slip) * load_force(PARAMS_TIAGO, np.array([F, M]))
        np.testing.assert_allclose(projected, expect, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("compiled", [True, False])
def test_the_wheel_loop_with_the_feedforward_decays_at_random_states(compiled: bool) -> None:
    """theory §3.3: with the computed torque and the load fed forward, the wheel-speed error
    ``e_ξ = ξ − ξ_d`` obeys ``ė_ξ = −K e_ξ + r D⁻¹ M̄₀⁻¹ τ_load(L − L̂)`` when the slip estimate is
    the truth, so ``V_ξ = ½|e_ξ|²`` has ``V̇_ξ = −e_ξᵀK e_ξ`` for an exact load estimate. The plant's
    acceleration is the model's under motors' force plus the true load; ξ̇_d and τ are the
    controller's own (compiled step or numpy)."""
    rng = np.random.default_rng(7)
    g = Gains(1.0, 8.0, 2.0, 3.0, 3.0)
    K = np.array([g.k4, g.k5])
    Minv = _inertia_matrices(PARAMS_TIAGO)[1]
    for k in range(100):
        ctrl = BacksteppingController(g, dt=0.01, slip_floor=-0.5)
        ctrl.compiled = compiled
        q = np.array([*rng.uniform(-2, 2, 2), rng.uniform(-np.pi, np.pi)])
        q_r = q + rng.uniform(-0.3, 0.3, 3)
        xi, slip = rng.uniform(-5, 5, 2), rng.uniform(-0.4, 0.8, 2)
        true = np.array([rng.uniform(-100, 100), rng.uniform(-10, 10)])
        est = true + (0.0 if k % 2 else 1.0) * rng.uniform(-20, 20, 2) * np.array([1.0, 0.1])
        out = ctrl.compute(PARAMS_TIAGO, q, xi, slip, q_r, rng.uniform(0, 1), rng.uniform(-0.5, 0.5), est)
        tau = model_force(PARAMS_TIAGO, out.axle) + load_force(PARAMS_TIAGO, true)
        e_dot = wheel_acceleration(PARAMS_TIAGO, q[2], slip, tau) - out.xi_d_dot
        e = xi - out.xi_d
        miss = PARAMS_TIAGO.r / (1.0 - slip) * (load_force(PARAMS_TIAGO, true - est) @ Minv)
        np.testing.assert_allclose(e_dot, -K * e + miss, rtol=1e-9, atol=1e-9)
        if k % 2:  # exact load estimate: V̇_ξ = −e_ξᵀ K e_ξ ≤ 0
            assert float(e @ e_dot) == pytest.approx(-float(e @ (K * e)), rel=1e-9, abs=1e-9)
        without = BacksteppingController(g, dt=0.01, slip_floor=-0.5)
        plain = without.compute(PARAMS_TIAGO, q, xi, slip, q_r, 0.5, 0.1)
        fed = BacksteppingController(g, dt=0.01, slip_floor=-0.5)
        with_ = fed.compute(PARAMS_TIAGO, q, xi, slip, q_r, 0.5, 0.1, est)
        np.testing.assert_allclose(
            with_.axle - plain.axle, -PARAMS_TIAGO.r * load_force(PARAMS_TIAGO, est), rtol=1e-9, atol=1e-12
        )


def test_a_slip_bound_moves_the_load_states_with_the_slip() -> None:
    """The truncation of theory §4.1 on the nine states: the seven move as in the 7-state filter,
    the load by its correlation with the slip, P stays symmetric and no larger."""
    rng = np.random.default_rng(11)
    A = rng.standard_normal((9, 9))
    P = A @ A.T * 1e-2 + np.eye(9) * 1e-3
    x = rng.standard_normal(9)
    x[5], x[6] = -0.2, 0.3
    x9, P9, x7, P7 = x.copy(), P.copy(), x[:7].copy(), P[:7, :7].copy()
    project_one(x9, P9, 0.0, 0.95)
    project_one(x7, P7, 0.0, 0.95)
    np.testing.assert_allclose(x9[:7], x7, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(P9[:7, :7], P7, rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(P9, P9.T, atol=1e-15)
    assert x9[5] == 0.0 and not np.allclose(x9[7:], x[7:])
    assert np.all(np.linalg.eigvalsh(P - P9) >= -1e-12)


@pytest.mark.parametrize(
    "sets, needle",
    [
        (["controller.load_compensation=true"], "needs estimator.model: load"),
        (["estimator.model=load", "estimator.method=ekf"], "needs estimator.method: ukf"),
        (["estimator.model=weight"], "one of report, slip, load"),
    ],
)
def test_load_settings_that_cannot_work_are_refused_in_one_line(sets: list[str], needle: str) -> None:
    with pytest.raises(ConfigError) as err:
        load_config(PARAMS / "e11_creep_towing_circle.yaml", sets)
    assert needle in str(err.value) and "\n" not in str(err.value)


def test_the_tow_is_estimated_and_cancelled_on_the_creep_plant() -> None:
    """E11's 80 N tow (PyBullet creep, 8 s): the load estimate reads the tow and the compensated
    robot tracks within the E11 target (today's filter and law: 0.435 m over 60 s)."""
    from slip_ukf_ros.core import loop

    seen: list[np.ndarray] = []
    original = loop.load_estimate

    def spy(filt):
        value = original(filt)
        seen.append(value)
        return value

    loop.load_estimate = spy
    try:
        log, metrics = run_experiment(load_config(PARAMS / "e11_creep_towing_circle_load.yaml", ["duration=8.0"]))
    finally:
        loop.load_estimate = original
    load = np.array(seen)
    later = load[300:]  # from 3 s on
    assert np.all(np.abs(later[:, 0] + 80.0) <= 4.0), (later[:, 0].min(), later[:, 0].max())
    assert np.all(np.abs(later[:, 1]) <= 1.0)
    te = metrics["tracking_error"]
    assert te["mean"] <= 0.03 and te["max"] <= 0.08, te


def test_e2_with_the_best_shipped_settings_tracks_within_15_mm() -> None:
    """Part 4: the ODE E2 with params/e2_ode_best.yaml (the report's E2 with a better Q)."""
    _, best = run_experiment(load_config(PARAMS / "e2_ode_best.yaml"))
    assert best["tracking_error"]["mean"] <= 0.015, best["tracking_error"]
    sr = best["slip_rmse"]
    assert max(sr["left_after_onset"], sr["right_after_onset"]) <= 0.0174, sr  # no worse than E2's


def test_the_fusion_filter_moves_its_load_states_by_the_same_equation() -> None:
    """The fusion layout's load states (core/fusion_model.py) enter its process model as the 9-state
    filter's do (core/load_filter.py): one equation, :func:`load_force`."""
    from slip_ukf_ros.core.fusion_model import FusionLayout, process
    from slip_ukf_ros.core.load_filter import load_process

    layout = FusionLayout(gyro_bias=True, map_offset=True, load=True)
    assert layout.n == 13 and layout.load_states == slice(11, 13)
    assert layout.names[-2:] == ("load_force", "load_moment") and layout.offset == slice(8, 11)
    rng = np.random.default_rng(5)
    X = rng.standard_normal((4, 13))
    X[:, 5:7] = rng.uniform(0.0, 0.5, (4, 2))
    X[:, 11] *= 50.0
    tau = rng.standard_normal((4, 2)) * 20.0
    fused = process(PARAMS_TIAGO, X, tau, 0.01, True, layout.load_states)
    nine = load_process(PARAMS_TIAGO, np.concatenate([X[:, :7], X[:, 11:]], axis=1), tau, 0.01)
    np.testing.assert_allclose(fused[:, :7], nine[:, :7], rtol=1e-13, atol=1e-13)
    np.testing.assert_array_equal(fused[:, 7:], X[:, 7:])  # random walks
    assert not np.allclose(fused[:, 3:5], process(PARAMS_TIAGO, X, tau, 0.01, True)[:, 3:5])


def test_reestimation_with_the_load_model_reproduces_the_run(tmp_path) -> None:
    """``slip-ukf-reestimate`` with the load model on a ``slip-ukf-sim`` run of it: the same slip
    estimate (the engine, the filter and the torques are the run's)."""
    import json

    from slip_ukf_ros.analysis.reestimate import main as reestimate_main
    from slip_ukf_ros.app.sim import main as sim_main

    params = str(PARAMS / "e11_creep_towing_circle_load.yaml")
    assert sim_main([params, "--set", "duration=3.0", "--out", str(tmp_path / "run"), "--quiet"]) == 0
    assert (
        reestimate_main(
            [str(tmp_path / "run" / "run.mcap"), params, "--set", "duration=3.0", "--out", str(tmp_path / "again")]
        )
        == 0
    )
    ran = json.loads((tmp_path / "run" / "metrics.json").read_text())["slip_rmse"]
    again = json.loads((tmp_path / "again" / "metrics.json").read_text())["slip_rmse"]
    for key in ("left", "right"):
        assert again[key] == pytest.approx(ran[key], rel=1e-6)
