"""The fused compiled closed loop (core/jit/closed_loop.py) against the per-step loop it replaces
in ``slip-ukf-sim`` (core/loop.run_closed_loop with the compiled plant, filter and controller):
1e-12 relative on every logged array, the same counts and metrics; and the fall-backs."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import PARAMS

from slip_ukf_ros.app import sim
from slip_ukf_ros.base.config import load_config
from slip_ukf_ros.compose.factory import make_plant, make_steps, random_streams, robot_params, step_count
from slip_ukf_ros.core import jit
from slip_ukf_ros.core.loop import run_closed_loop
from slip_ukf_ros.core.profiles import PiecewiseLinear

pytestmark = pytest.mark.skipif(not jit.HAVE_NUMBA, reason="numba not installed")

FIELDS = (
    "t",
    "measurement",
    "x_hat",
    "P",
    "nis",
    "reference",
    "error",
    "axle",
    "applied",
    "pose",
    "twist",
    "wheel_speed",
    "slip",
    "slip_velocity",
    "mass",
    "yaw_inertia",
)

CASES = {
    "E2 alpha 0.001": ("e2_ode_alpha0001_bezier", []),
    "no compensation": ("e1_ode_no_compensation", []),
    "oracle low-pass": ("e2_ode_truth_oracle", ["controller.oracle_filter_tau=0.2"]),
    "EKF, nonlinear law": ("e3_ode_alpha1_step", ["estimator.method=ekf", "controller.law=nonlinear"]),
    "linearized, measurement feedback, knee": (
        "e7_ode_line",
        ["controller.law=linearized", "controller.feedback=measurement", "controller.compensation_knee=0.1"],
    ),
    "saturating": ("own_small_robot_figure8", ["plant.effort_limit=0.05", "controller.torque_limit=0.1"]),
}


def _build(config):
    plant_rng, filter_rng = random_streams(config.shared["seed"])
    params = robot_params(config.shared)
    plant = make_plant(config, params, plant_rng)
    estimator, control = make_steps(config, params, filter_rng)
    return plant, estimator, control


@pytest.mark.parametrize("case", CASES)
def test_fused_equals_per_step_loop(case):
    """20 s of each case, both loops from the same seed."""
    name, sets = CASES[case]
    config = load_config(PARAMS / f"{name}.yaml", ["duration=20.0", *sets])
    steps = step_count(config)
    ref = run_closed_loop(*_build(config), steps, wire=True)
    fused = sim.fused_loop(*_build(config), steps)
    assert fused is not None, "the fused loop covers this case"
    for name in FIELDS:
        want, got = getattr(ref, name), getattr(fused, name)
        assert got.shape == want.shape, name
        scale = np.linalg.norm(want)
        rel = np.linalg.norm(got - want) / scale if scale else np.linalg.norm(got)
        assert rel <= 1e-12, (name, rel)
    assert np.array_equal(fused.slip_valid, ref.slip_valid)
    assert (fused.saturated_steps, fused.repairs) == (ref.saturated_steps, ref.repairs)
    if case == "saturating":
        assert ref.saturated_steps > 0


def _flat(d: dict, prefix: str = "") -> dict:
    out = {}
    for k, v in d.items():
        out.update(_flat(v, f"{prefix}{k}.") if isinstance(v, dict) else {prefix + k: v})
    return out


def test_metrics_equal(monkeypatch):
    """run_experiment's metrics with and without the fused loop (timing apart)."""
    config = load_config(PARAMS / "e2_ode_alpha0001_bezier.yaml", ["duration=20.0"])
    _, fused = sim.run_experiment(config)
    monkeypatch.setattr(sim, "fused_loop", lambda *a: None)
    _, ref = sim.run_experiment(config)
    fused, ref = _flat({**fused, "timing": None}), _flat({**ref, "timing": None})
    assert fused.keys() == ref.keys()
    for key, want in ref.items():
        if isinstance(want, float):
            assert fused[key] == pytest.approx(want, rel=1e-12, abs=1e-300), key
        else:
            assert fused[key] == want, key


def test_declined_step_falls_back():
    """A covariance the compiled predict cannot factor: the fused loop returns None and leaves the
    plant's noise stream where it was, so the per-step loop (which repairs) draws the same noise."""
    config = load_config(PARAMS / "e2_ode_alpha0001_bezier.yaml", ["duration=1.0"])
    plant, estimator, control = _build(config)
    estimator.filter.batch.P = -np.eye(7)[None]
    before = plant.rng.bit_generator.state
    assert sim.fused_loop(plant, estimator, control, step_count(config)) is None
    assert plant.rng.bit_generator.state == before
    log = run_closed_loop(plant, estimator, control, step_count(config), wire=True)
    assert log.repairs > 0
    fresh, _, _ = _build(config)
    ref = run_closed_loop(fresh, *_build(config)[1:], step_count(config), wire=True)
    np.testing.assert_allclose(
        log.measurement[:, :2] - log.pose[:, :2], ref.measurement[:, :2] - ref.pose[:, :2], rtol=1e-12, atol=0
    )


def test_not_covered(monkeypatch):
    """SLIP_UKF_JIT=0, the NIS gate and PyBullet run the per-step loop (fused_loop: None)."""
    config = load_config(PARAMS / "e2_ode_alpha0001_bezier.yaml", ["duration=1.0"])
    assert sim.fused_loop(*_build(config), 100) is not None
    gated = load_config(PARAMS / "e2_ode_alpha0001_bezier.yaml", ["duration=1.0", "estimator.nis_gate=0.01"])
    assert sim.fused_loop(*_build(gated), 100) is None
    monkeypatch.setenv(jit.ENV, "0")
    assert sim.fused_loop(*_build(config), 100) is None


def test_profile_values_as_value():
    """The vectorised PiecewiseLinear.value: before, between, on and after the breakpoints, steps."""
    from slip_ukf_ros.core.jit.closed_loop import profile_values

    p = PiecewiseLinear((0.5, 20.0, 20.0, 60.0, 90.0), (0.1, 0.0, 0.2, -0.3, 0.05))
    t = np.concatenate([np.arange(0, 10001) * 0.01, [-1.0, 0.5, 20.0, 60.0, 90.0, 200.0]])
    np.testing.assert_allclose(profile_values(p, t), [p.value(float(x)) for x in t], rtol=1e-12, atol=0)
