"""estimator.adaptive: innovation (core/adaptive.py) and the running NIS check wired into the
simulator, re-estimation and the node's health module, on real filters and real plants.

Default suite: a mistuned filter (R 100× too small) on the ODE plant brought back into its band;
the safeguards on a real filter fed wild measurements; the simulator's run re-estimated from its
run.mcap with the same numbers; the report's E8 filter on the PyBullet creep plant at μ = 0.15
(one row of the must-hold table); the node's health module on real engine steps. Slow: the whole
E8 table (creep and coulomb at μ = 1, 0.15, 0.05).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from slip_ukf_ros.app.sim import run_experiment
from slip_ukf_ros.base.config import load_config
from slip_ukf_ros.core.adaptive import AdaptiveSettings, InnovationAdaptive
from slip_ukf_ros.core.engine import ALL_ROWS, Measurement, StepEngine
from slip_ukf_ros.core.kalman import FilterSettings
from slip_ukf_ros.core.model import RobotParams
from slip_ukf_ros.core.ukf import SlipUKF

PARAMS = Path(__file__).resolve().parents[1] / "params"
KNOWN = PARAMS / "tune_ode_known_noise.yaml"
E8_LOW = PARAMS / "e8_bullet_low_friction.yaml"
#: the sensor noise variances of tune_ode_known_noise.yaml (its measurement_noise_std squared)
KNOWN_VARIANCES = np.array([0.005, 0.005, 0.002, 0.02, 0.02]) ** 2


def e8(contact: str, mu: float, adaptive: str, duration: float) -> tuple:
    """The report's E8 filter (Q = 1e-5·I, R = 1e-4·I, step start, v = 0.8 m/s) on PyBullet."""
    sets = [
        f"duration={duration}",
        f"plant.contact_model={contact}",
        f"plant.mu={mu}",
        f"plant.mu2={mu / 2}",
        f"estimator.adaptive={adaptive}",
    ]
    if contact == "creep":
        sets.append("plant.physics_rate=0")  # the creep plant's own rate (500 Hz)
    return run_experiment(load_config(E8_LOW, sets))


def holds_circle_figures(log, metrics: dict) -> dict:
    """The must-hold figures of an E8 run: final ‖e‖, and over the second half of the run the
    mean true slip (where defined) and the mean estimate, per wheel."""
    half = log.t >= log.t[-1] / 2
    truth = np.where(log.slip_valid, log.slip, np.nan)[half]
    return {
        "final": metrics["tracking_error"]["final"],
        "true": np.nanmean(truth, axis=0),
        "estimate": log.x_hat[half, 5:7].mean(axis=0),
        "traction": metrics["traction"],
        "nis_check": metrics["nis_check"],
    }


def _run_keeping_engine(config) -> tuple:
    """An in-process run and the step engine its estimator used (to read the adapted Q and R)."""
    engines = []
    orig = StepEngine.reset

    def keep(self, filt):
        orig(self, filt)
        engines.append(self)

    StepEngine.reset = keep
    try:
        log, metrics = run_experiment(config)
    finally:
        StepEngine.reset = orig
    return log, metrics, engines[-1]


def test_r_too_small_is_brought_back_into_its_band():
    """R 100× too small (ODE, slip steps at 10 and 20 s): without adaptation the NIS check stays
    high; with it the pose rows of R come out at the sensor's noise (measured at 25 s: 1.12, 1.05,
    0.97 of it) and the last window is inside its band (NIS/dof 1.006). The wheel-speed rows are
    not (0.01 of it): ω is measured directly, so its Q and R trade off one for one, and Q takes it."""
    _, fixed = run_experiment(load_config(KNOWN, ["duration=25.0"]))
    assert fixed["nis_check"]["final_status"] == "high" and fixed["nis_check"]["final_nis_per_dof"] > 10
    _, metrics, engine = _run_keeping_engine(load_config(KNOWN, ["duration=25.0", "estimator.adaptive=innovation"]))
    check = metrics["nis_check"]
    assert check["final_status"] == "ok", check
    lo, hi = check["final_band_per_dof"]
    assert lo <= check["final_nis_per_dof"] <= hi
    R = np.diagonal(np.asarray(engine.filter.R), axis1=-2, axis2=-1).reshape(-1, 5)[0]
    ratio = R[:3] / KNOWN_VARIANCES[:3]
    assert np.all((ratio > 1 / 1.3) & (ratio < 1.3)), ratio


def test_safeguards_hold_on_wild_measurements():
    """Huge innovations, a gated update and a NaN NIS: Q and R stay symmetric positive definite,
    never below their floors, the slips' Q stays the file's, and a non-updated step changes nothing."""
    params = RobotParams(r=0.0985, b=0.4044, m=62.758, I=1.64335)
    Q0, R0 = np.eye(7) * 1e-5, np.eye(5) * 1e-4
    settings = FilterSettings(Q=Q0, R=R0, adaptive=AdaptiveSettings(window_s=0.2, floor=0.01))
    ukf = SlipUKF(params, settings, np.zeros(7), np.eye(7) * 0.01)
    engine = StepEngine(ukf.batch, 0.01)
    rng = np.random.default_rng(2)
    for k in range(300):
        stamp = k * 10_000_000
        engine.add_torque(stamp, rng.normal(0.0, 3.0, 2))
        y = rng.normal(0.0, 5.0 if k % 7 else 1e-6, 5)  # wild, with near-zero innovations between
        engine.apply(stamp, [Measurement(stamp, ALL_ROWS, y)])
        Q = np.asarray(ukf.batch.Q).reshape(-1, 7, 7)[0]
        R = np.asarray(ukf.batch.R).reshape(-1, 5, 5)[0]
        for M, floor in ((Q, 0.01 * np.diag(Q0)), (R, 0.01 * np.diag(R0))):
            assert np.allclose(M, M.T)
            assert np.linalg.eigvalsh(M).min() > 0
            assert np.all(np.diag(M) >= floor * (1 - 1e-12))
        np.testing.assert_array_equal(Q[5:, :], Q0[5:, :])
    assert np.diag(np.asarray(ukf.batch.Q).reshape(-1, 7, 7)[0])[3] > 1e-3  # the wheel speeds' Q did adapt
    before = (np.array(ukf.batch.Q), np.array(ukf.batch.R))
    adapt = InnovationAdaptive(settings.adaptive, Q0, R0)
    adapt(ukf.batch, ALL_ROWS, np.array([np.nan]), 0.01, 1)  # a gated update: nothing learnt
    np.testing.assert_array_equal(ukf.batch.Q, before[0])
    np.testing.assert_array_equal(ukf.batch.R, before[1])


def test_reestimation_reproduces_the_simulators_adaptive_run(tmp_path):
    """The same numbers in the simulator and in re-estimation from its run.mcap (one engine)."""
    from slip_ukf_ros.analysis.reestimate import main as reestimate_main
    from slip_ukf_ros.app.sim import main as sim_main

    sets = ["--set", "duration=6.0", "--set", "estimator.adaptive=innovation"]
    assert sim_main([str(KNOWN), "--out", str(tmp_path / "run"), *sets]) == 0
    assert (
        reestimate_main(
            [str(tmp_path / "run"), str(KNOWN), "--out", str(tmp_path / "re"), "--quiet", "--no-mcap", *sets]
        )
        == 0
    )
    m = json.loads((tmp_path / "re" / "metrics.json").read_text())
    assert m["recorded_max_abs_diff"]["steps"] == 601
    assert m["recorded_max_abs_diff"]["x"] < 1e-9, m["recorded_max_abs_diff"]
    sim_check = json.loads((tmp_path / "run" / "metrics.json").read_text())["nis_check"]
    assert m["nis_check"]["final_nis_per_dof"] == pytest.approx(sim_check["final_nis_per_dof"], rel=1e-6)


def test_e8_creep_low_mu_adaptive_reads_the_slip():
    """One row of the must-hold table (the rest: test_e8_table, slow): the report's E8 filter on
    the creep plant at μ = 0.15 reads ~0.8 against a true slip near 0 and the NIS check says so;
    with ``adaptive: innovation`` the estimate is within 0.05 of the truth and the robot on its
    circle; its last window is no longer overconfident (NIS/dof 0.91 measured, against a band of
    [0.93, 1.07]: slightly cautious, the pose's Q of the file is not adapted)."""
    log, metrics = e8("creep", 0.15, "none", 8.0)
    fixed = holds_circle_figures(log, metrics)
    assert np.all(np.abs(fixed["estimate"] - fixed["true"]) > 0.3), fixed
    assert fixed["nis_check"]["final_status"] == "high"
    log, metrics = e8("creep", 0.15, "innovation", 20.0)
    got = holds_circle_figures(log, metrics)
    assert np.all(np.abs(got["estimate"] - got["true"]) <= 0.05), got
    assert got["final"] <= 0.3, got
    check = got["nis_check"]
    assert check["final_status"] != "high" and 0.8 < check["final_nis_per_dof"] <= check["final_band_per_dof"][1], check
    assert not got["traction"]["traction_limited"]


E8_TABLE = [(c, mu) for c in ("creep", "coulomb") for mu in (1.0, 0.15, 0.05)]


@pytest.mark.slow
@pytest.mark.parametrize(("contact", "mu"), E8_TABLE)
def test_e8_table(contact, mu):
    """The must-hold table, 30 s a run: where the robot holds its circle (final ‖e‖ ≤ 0.3 m) the
    estimate is within 0.05 of the true mean slip; where it does not, the run says the ground
    could not carry the requested acceleration (metrics traction.traction_limited)."""
    log, metrics = e8(contact, mu, "innovation", 30.0)
    got = holds_circle_figures(log, metrics)
    if got["final"] <= 0.3:
        assert np.all(np.abs(got["estimate"] - got["true"]) <= 0.05), got
    else:
        assert got["traction"]["traction_limited"], got
    if not got["traction"]["traction_limited"]:
        assert got["final"] <= 0.3, got


def test_a_late_measurement_rewinds_the_adapted_noise_too():
    """The engine's rewind (a pose that comes after a newer wheel reading) restores Q and R with
    the state, so the late-arrival sequence ends where the in-order one does."""
    params = RobotParams(r=0.0985, b=0.4044, m=62.758, I=1.64335)
    settings = FilterSettings(Q=np.eye(7) * 1e-5, R=np.eye(5) * 1e-4, adaptive=AdaptiveSettings(window_s=0.5))
    rng = np.random.default_rng(7)
    stamps = [k * 10_000_000 for k in range(60)]
    pose = [rng.normal([0.01 * k, 0.0, 0.0], 0.01) for k in range(60)]
    wheels = [rng.normal([1.0, 1.2], 0.05) for _ in range(60)]
    torques = [rng.normal(1.0, 0.5, 2) for _ in range(60)]
    results = []
    for late in (None, 40):
        ukf = SlipUKF(params, settings, np.zeros(7), np.eye(7) * 0.01)
        engine = StepEngine(ukf.batch, 0.01, history_ns=200_000_000)
        for k, stamp in enumerate(stamps):
            engine.add_torque(stamp, torques[k])
            engine.add(Measurement(stamp, (3, 4), wheels[k]))
            if k != late:
                engine.add(Measurement(stamp, (0, 1, 2), pose[k]))
            if late is not None and k == late + 3:
                engine.add(Measurement(stamps[late], (0, 1, 2), pose[late]))  # three steps late
            engine.process()
        assert engine.count["rewinds"] == (0 if late is None else 1)
        results.append((np.array(ukf.batch.x), np.array(ukf.batch.Q), np.array(ukf.batch.R)))
    for a, b in zip(*results, strict=True):
        np.testing.assert_allclose(a, b, rtol=1e-9, atol=1e-15)
    assert not np.allclose(results[0][1].reshape(-1, 7, 7)[0], np.eye(7) * 1e-5)  # Q did adapt
