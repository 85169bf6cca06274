"""The compiled controller step (core/jit/control.py) and the whole compiled closed loop against
the numpy reference. Different operation order: relative tolerances, stated per comparison."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import PARAMS

from slip_ukf_ros.base.config import load_config
from slip_ukf_ros.core import jit
from slip_ukf_ros.core.control import LAWS, BacksteppingController, Gains
from slip_ukf_ros.core.model import RobotParams

pytestmark = pytest.mark.skipif(not jit.HAVE_NUMBA, reason="numba not installed")


@pytest.mark.parametrize("law", LAWS)
def test_compiled_controller_matches_reference(law):
    params = RobotParams(0.0985, 0.4044, 62.5, 2.0)
    rng = np.random.default_rng(LAWS.index(law))
    ref = BacksteppingController(Gains(), law, dt=0.01, slip_clamp=0.5, torque_limit=4.0)
    fast = BacksteppingController(Gains(), law, dt=0.01, slip_clamp=0.5, torque_limit=4.0)
    ref.compiled = False
    assert fast.compiled
    saturated = 0
    for k in range(500):
        q = rng.normal(0, 1, 3) * [1, 1, 3]
        q_r = q + rng.normal(0, 0.2, 3)
        xi, slip = rng.normal(0, 5, 2), rng.uniform(-0.2, 0.8, 2)
        v_r, w_r = (0.0, 0.0) if k % 50 == 0 else (rng.normal(0.5, 0.3), rng.normal(0, 0.5))
        a = ref.compute(params, q, xi, slip, q_r, v_r, w_r)
        b = fast.compute(params, q, xi, slip, q_r, v_r, w_r)
        for name in ("axle", "e", "eta", "xi_d", "xi_d_dot"):
            # 1e-12 relative to the vector's size: e.g. ξ̇_d is a difference of large terms
            got, want = getattr(b, name), getattr(a, name)
            assert np.linalg.norm(got - want) <= 1e-12 * max(np.linalg.norm(want), 1e-300), (k, name, got, want)
        assert b.saturated == a.saturated
        saturated += a.saturated
    assert 0 < saturated < 500


def test_whole_compiled_loop_matches_reference(monkeypatch):
    """E2 at α = 1, 20 s: filter, plant and controller compiled against all numpy
    (SLIP_UKF_JIT=0), 1e-12 relative on the logged arrays (Frobenius norm over the run) and the
    metrics. (At E2's own α = 0.001 the two differ by ~1e-9, FilterPy's own spread there.)"""
    from slip_ukf_ros.app.sim import run_experiment

    config = load_config(PARAMS / "e2_ode_alpha0001_bezier.yaml", ["duration=20.0", "estimator.alpha=1.0"])
    monkeypatch.setenv(jit.ENV, "0")
    ref_log, ref_m = run_experiment(config)
    monkeypatch.setenv(jit.ENV, "1")
    log, m = run_experiment(config)
    for name in ("x_hat", "axle", "pose", "P"):
        want, got = getattr(ref_log, name), getattr(log, name)
        rel = np.linalg.norm(got - want) / np.linalg.norm(want)
        assert rel <= 1e-12, (name, rel)
    assert m["tracking_error"]["mean"] == pytest.approx(ref_m["tracking_error"]["mean"], rel=1e-12)
    assert m["saturated_steps"] == ref_m["saturated_steps"] and m["repairs"] == ref_m["repairs"]
