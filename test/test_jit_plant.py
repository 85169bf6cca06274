"""The compiled RK4 plant step (core/jit/plant.py) against the numpy reference rk4_step.

Different operation order (scalar loops against numpy's vector calls): compared with a
relative tolerance of 1e-12 over a whole 100 s E2 torque sequence replayed open loop.
"""

from __future__ import annotations

import numpy as np
import pytest
from conftest import PARAMS

from slip_ukf_ros.base.config import load_config
from slip_ukf_ros.compose.factory import make_plant, random_streams, robot_params
from slip_ukf_ros.core import jit

pytestmark = pytest.mark.skipif(not jit.HAVE_NUMBA, reason="numba not installed")


def _plants():
    config = load_config(PARAMS / "e2_ode_alpha0001_bezier.yaml")
    params = robot_params(config.shared)
    ref, fast = (make_plant(config, params, random_streams(config.shared["seed"])[0]) for _ in range(2))
    ref.compiled = False
    assert fast.compiled
    return ref, fast


def test_compiled_rk4_matches_reference_over_a_whole_run():
    ref, fast = _plants()
    rng = np.random.default_rng(2)
    torques = np.cumsum(0.05 * rng.standard_normal((10_000, 2)), axis=0).clip(-6, 6) + 1.0
    worst = 0.0
    for axle in torques:
        a, b = ref.step(axle), fast.step(axle)
        worst = max(worst, np.linalg.norm(fast.state - ref.state) / np.linalg.norm(ref.state))
    assert np.linalg.norm(ref.state[:2]) > 1.0  # it went somewhere
    print(f"worst relative state deviation {worst:.3g}")
    assert worst < 1e-12, worst
    np.testing.assert_allclose(b.twist, a.twist, rtol=1e-10, atol=1e-13)


def test_slip_and_saturation_are_the_plants():
    """Slip profile, effort limit and the non-finite check act on the compiled path too."""
    ref, fast = _plants()
    fast.effort_limit = ref.effort_limit = 0.5
    for _ in range(300):
        a, b = ref.step(np.array([5.0, -5.0])), fast.step(np.array([5.0, -5.0]))
    np.testing.assert_allclose(fast.state, ref.state, rtol=1e-12, atol=1e-15)
    np.testing.assert_array_equal(b.slip, a.slip)
    fast.state = fast.state * np.nan
    with pytest.raises(FloatingPointError):
        fast.step(np.zeros(2))
