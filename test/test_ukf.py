"""The slip UKF against FilterPy, its batched form, and its numerical health at α = 0.001."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import PARAMS
from filterpy.kalman import MerweScaledSigmaPoints, UnscentedKalmanFilter

from slip_ukf_ros.app.sim import run_experiment
from slip_ukf_ros.base.config import load_config
from slip_ukf_ros.core import model
from slip_ukf_ros.core.angles import wrap_angle
from slip_ukf_ros.core.kalman import process_model
from slip_ukf_ros.core.model import RobotParams
from slip_ukf_ros.core.ukf import BatchedSlipUKF, SlipUKF, UKFSettings, merwe_weights


@pytest.fixture(scope="module")
def e2_run():
    """One full 100 s E2 closed-loop run: its measurements, torques and model."""
    config = load_config(PARAMS / "e2_ode_alpha0001_bezier.yaml")
    log, metrics = run_experiment(config)
    return config, log, metrics


def filterpy_fx(params: RobotParams):
    """FilterPy's fx: the same process model of SPEC §4 (model equations are tested in test_model.py)."""
    return lambda x, dt, tau: process_model(params, x, tau, dt)


def residual_z(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    d = a - b
    d[2] = wrap_angle(d[2])
    return d


def mean_about_centre(sigmas: np.ndarray, Wm: np.ndarray) -> np.ndarray:
    return sigmas[0] + np.dot(Wm, sigmas - sigmas[0])


def test_weights_match_filterpy() -> None:
    for alpha in (0.001, 0.5, 1.0):
        lam, Wm, Wc = merwe_weights(7, alpha, 2.0, 0.0)
        ref = MerweScaledSigmaPoints(7, alpha, 2.0, 0.0)
        np.testing.assert_allclose(Wm, ref.Wm, rtol=1e-15)
        np.testing.assert_allclose(Wc, ref.Wc, rtol=1e-15)
    assert merwe_weights(7, 0.001, 2.0, 0.0)[1][0] == pytest.approx(-1e6, rel=1e-5)


#: steps of the E2 run the FilterPy comparisons go through: its first 30 s (dt 0.01), from P0 = I
#: through the right wheel's slip step at 10 s and the left's at 20 s to 10 s of both slipping
#: steadily. Measured over the whole 100 s: every worst deviation at α = 1 and 0.1 lies
#: in the first 1.1 s; at α = 0.001 ours-vs-FilterPy x and FilterPy's own spread (x and P) in the
#: first 20.2 s, ours-vs-FilterPy P at 31.7 s (5.2e-9; 4.7e-9 within 30 s). The ramps down
#: (50-90 s) add nothing the comparison does not see before; the batched, covariance and EKF tests
#: below still read the whole run.
FILTERPY_STEPS = 3001


def _run_against_filterpy(config, log, alpha: float, sqrt_method=None) -> tuple[float, float, float, float]:
    """Run our filter and FilterPy's (and FilterPy with another Cholesky) on the run's first
    :data:`FILTERPY_STEPS` steps.

    Returns the worst relative deviations over all steps: ours vs FilterPy (x, P) and FilterPy vs
    FilterPy-with-``numpy.linalg.cholesky`` (x, P), the latter being FilterPy's own rounding spread.
    """
    est = config.node("estimator")
    params = RobotParams(
        config.shared["wheel_radius"],
        config.shared["wheel_separation"],
        config.shared["mass"],
        config.shared["yaw_inertia"],
    )
    dt = config.shared["dt"]
    settings = UKFSettings(
        alpha, est["beta"], est["kappa"], Q=np.diag(est["q_diag"]), R=np.diag(est["r_diag"]), slip_bounds=None
    )
    x0, P0 = np.asarray(est["x0"]), np.diag(est["p0_diag"])
    ours = SlipUKF(params, settings, x0, P0)

    def filterpy(sqrt=None) -> UnscentedKalmanFilter:
        points = MerweScaledSigmaPoints(7, alpha, est["beta"], est["kappa"], **({"sqrt_method": sqrt} if sqrt else {}))
        f = UnscentedKalmanFilter(
            7,
            5,
            dt,
            hx=lambda x: x[:5].copy(),
            fx=filterpy_fx(params),
            points=points,
            x_mean_fn=mean_about_centre,
            z_mean_fn=mean_about_centre,
            residual_z=residual_z,
        )
        f.x, f.P, f.Q, f.R = x0.copy(), P0.copy(), settings.Q.copy(), settings.R.copy()
        f.sigmas_f = points.sigma_points(f.x, f.P)  # what predict() leaves for update(); k = 0 has no predict
        return f

    refs = [filterpy()] + ([filterpy(sqrt_method)] if sqrt_method else [])
    tau = model.model_force(params, log.axle)
    worst = np.zeros(4)
    for k in range(FILTERPY_STEPS):
        for f in [ours, *refs]:
            if k:
                f.predict(tau[k - 1], dt) if f is ours else f.predict(tau=tau[k - 1])
            f.update(log.measurement[k])
        ref = refs[0]
        for j, other in enumerate([ours, *refs[1:]]):
            worst[2 * j] = max(worst[2 * j], np.linalg.norm(other.x - ref.x) / np.linalg.norm(ref.x))
            worst[2 * j + 1] = max(worst[2 * j + 1], np.linalg.norm(other.P - ref.P) / np.linalg.norm(ref.P))
    assert ours.repairs == 0
    return tuple(worst)


@pytest.mark.parametrize("alpha", [1.0, 0.1])
def test_matches_filterpy_step_by_step_through_both_slip_onsets(e2_run, alpha: float) -> None:
    config, log, _ = e2_run
    assert len(log.t) == 10001 and log.t[FILTERPY_STEPS - 1] == pytest.approx(30.0)  # 100 s run, its first 30 s
    worst_x, worst_P, _, _ = _run_against_filterpy(config, log, alpha)
    assert worst_x < 1e-9, worst_x
    assert worst_P < 1e-9, worst_P


#: Rounding floor of the α = 0.001 comparison: the sigma-point weights W0 ≈ −1/α² amplify every
#: rounding of the state by ~1/α² = 10⁶, so two correct implementations of the same filter can
#: differ by ~ε/α² = 2.2e-10 per step, accumulating over the run (the floor was set for 100 s; the
#: comparison now goes through 30 s of it, :data:`FILTERPY_STEPS`). 100·ε/α² = 2.2e-8 sits 4–10× above
#: the spreads measured between FilterPy with scipy's and with numpy's Cholesky where they link
#: different LAPACKs (2e-9 on x, 6e-9 on P), and 10⁶× below the 1e-2 scale of the slip estimates.
TINY_ALPHA = 0.001
ROUNDING_FLOOR = 100 * np.finfo(float).eps / TINY_ALPHA**2


def test_matches_filterpy_at_tiny_alpha_within_filterpys_own_rounding(e2_run) -> None:
    """At α = 0.001 (W0 ≈ −10⁶) rounding is amplified ~1/α²: FilterPy with scipy's Cholesky and
    FilterPy with numpy's differ by 2e-9 (x) and 6e-9 (P) relative (over 100 s, all of it reached
    within the first 30 s that are compared: :data:`FILTERPY_STEPS`) where scipy and numpy
    link different LAPACKs (and by 0 where they link the same one), so the 1e-9 target is below
    what any two implementations can share here. Ours must stay within 2× FilterPy's own spread,
    or within :data:`ROUNDING_FLOOR` when that spread is smaller (measured: 1.2× on x, 0.8× on P
    over 100 s; on the issue-11 machine 0.5× on x, 0.9× on P over the 30 s compared)."""
    config, log, _ = e2_run
    worst_x, worst_P, self_x, self_P = _run_against_filterpy(
        config, log, TINY_ALPHA, sqrt_method=lambda A: np.linalg.cholesky(A).T
    )
    print(
        f"ours-vs-FilterPy x {worst_x:.3g} P {worst_P:.3g}; FilterPy-vs-itself x {self_x:.3g} P {self_P:.3g}; "
        f"floor {ROUNDING_FLOOR:.3g}"
    )
    bound_x, bound_P = max(2 * self_x, ROUNDING_FLOOR), max(2 * self_P, ROUNDING_FLOOR)
    assert worst_x <= bound_x and worst_P <= bound_P, (worst_x, self_x, worst_P, self_P, ROUNDING_FLOOR)


def test_batched_filters_equal_single_filters(e2_run) -> None:
    config, log, _ = e2_run
    params = RobotParams(0.0985, 0.2022, config.shared["mass"], config.shared["yaw_inertia"])
    rng = np.random.default_rng(5)
    n = 6
    x0 = np.asarray(config.node("estimator")["x0"]) + 0.01 * rng.standard_normal((n, 7))
    P0 = np.stack([np.eye(7) * s for s in np.linspace(0.5, 2.0, n)])
    settings = UKFSettings(alpha=0.3)
    batch = BatchedSlipUKF(params, settings, x0, P0)
    singles = [SlipUKF(params, settings, x0[j], P0[j]) for j in range(n)]
    tau = model.model_force(params, log.axle[:400])
    for k in range(400):
        if k:
            batch.predict(tau[k - 1], 0.01)
            for f in singles:
                f.predict(tau[k - 1], 0.01)
        batch.update(np.broadcast_to(log.measurement[k], (n, 5)))
        for f in singles:
            f.update(log.measurement[k])
    for j, f in enumerate(singles):
        np.testing.assert_allclose(batch.x[j], f.x, rtol=1e-12, atol=1e-14)
        np.testing.assert_allclose(batch.P[j], f.P, rtol=1e-10, atol=1e-16)


def test_covariance_stays_healthy_at_tiny_alpha(e2_run) -> None:
    _, log, metrics = e2_run
    assert np.all(np.isfinite(log.P)) and np.all(np.isfinite(log.x_hat))
    asym = np.abs(log.P - np.swapaxes(log.P, 1, 2)).max() / np.abs(log.P).max()
    assert asym < 1e-9
    assert np.linalg.eigvalsh(0.5 * (log.P + np.swapaxes(log.P, 1, 2))).min() > 0
    assert metrics["repairs"] == 0


def test_repair_is_counted_when_covariance_loses_definiteness() -> None:
    params = RobotParams(0.0985, 0.2022, 62.5, 2.0)
    f = SlipUKF(params, UKFSettings(), np.zeros(7), np.eye(7))
    f.batch.P[0] = -np.eye(7)  # not positive definite
    f.predict(np.zeros(2), 0.01)
    assert f.repairs == 1
    assert np.all(np.isfinite(f.P)) and np.linalg.eigvalsh(f.P).min() > 0


def test_slip_estimates_stay_inside_bounds() -> None:
    params = RobotParams(0.0985, 0.2022, 62.5, 2.0)
    f = SlipUKF(params, UKFSettings(slip_bounds=(0.0, 0.5)), np.array([0, 0, 0, 5, 5, 0.4, 0.4]), np.eye(7))
    for _ in range(50):  # measured wheels spin while the robot stands still: slip → 1
        f.predict(np.array([20.0, 20.0]), 0.01)
        f.update(np.array([0, 0, 0, 10.0, 10.0]))
    assert np.all(f.x[5:7] <= 0.5) and np.all(f.x[5:7] >= 0.0)


def test_ekf_jacobian_matches_finite_differences() -> None:
    from slip_ukf_ros.core.ekf import process_jacobian

    params = RobotParams(0.0985, 0.2022, 62.5, 2.0)
    rng = np.random.default_rng(7)
    x = np.concatenate([rng.normal(0, 1, (5, 3)), rng.normal(3, 1, (5, 2)), rng.uniform(0, 0.5, (5, 2))], axis=1)
    tau = rng.normal(0, 30, (5, 2))
    F = process_jacobian(params, x, tau, 0.01)
    h = 1e-6
    for j in range(7):
        dx = np.zeros(7)
        dx[j] = h
        num = (process_model(params, x + dx, tau, 0.01) - process_model(params, x - dx, tau, 0.01)) / (2 * h)
        np.testing.assert_allclose(F[:, :, j], num, rtol=1e-6, atol=1e-9)


def test_ekf_tracks_slip_on_e2_data(e2_run) -> None:
    from slip_ukf_ros.core.ekf import SlipEKF

    config, log, _ = e2_run
    params = RobotParams(0.0985, 0.2022, config.shared["mass"], config.shared["yaw_inertia"])
    ekf = SlipEKF(params, UKFSettings(), np.asarray(config.node("estimator")["x0"]), np.eye(7))
    tau = model.model_force(params, log.axle)
    est = np.zeros((len(log.t), 2))
    for k in range(len(log.t)):
        if k:
            ekf.predict(tau[k - 1], 0.01)
        ekf.update(log.measurement[k])
        est[k] = ekf.x[5:7]
    after = log.t >= 25.0
    rmse = np.sqrt(np.mean((est[after] - log.slip[after]) ** 2, axis=0))
    assert np.all(rmse < 0.05), rmse
