"""Explicit geometry wins over the URDF: with ``urdf`` set, ``wheel_radius`` and
``wheel_separation`` given beside it change the filter's predictions in the simulator, in the
estimator node and in re-estimation, and metrics.json records the model actually used.

Worn tyres (a radius below the URDF's) and the report's wheel-separation misprint are the two
uses; the overridden values here are 0.09 m and 0.2022 m against the URDF's 0.0985 m and 0.4044 m.
"""

from __future__ import annotations

import json

import faults_peer as fp
import numpy as np
import pytest
import ros_helpers as rh
from test_faults_estimator import Replica, Rig, _close

from slip_ukf_ros.base.config import load_config
from slip_ukf_ros.compose.factory import robot_params

URDF = str(rh.ROOT / "urdf" / "tiago_like.urdf")
OVERRIDES = ("wheel_radius=0.09", "wheel_separation=0.3")
SHORT = "duration=2.0"


def _config(*sets: str):
    return load_config(rh.E2, [f"urdf={URDF}", SHORT, *sets])


def test_the_model_takes_the_overrides_and_the_urdf_for_the_rest():
    base, worn = robot_params(_config().shared), robot_params(_config(*OVERRIDES).shared)
    assert (base.r, base.b) == pytest.approx((0.0985, 0.4044))
    assert (worn.r, worn.b) == (0.09, 0.3) and (worn.m, worn.I) == (base.m, base.I)


def test_simulator_predictions_and_metrics_follow_the_overrides():
    from slip_ukf_ros.app.sim import run_experiment

    log_urdf, m_urdf = run_experiment(_config())
    log_worn, m_worn = run_experiment(_config(*OVERRIDES))
    assert m_worn["model"]["wheel_radius"] == 0.09 and m_worn["model"]["source"]["wheel_radius"] == "override"
    assert m_worn["model"]["source"]["mass"] == "urdf" and m_urdf["model"]["wheel_separation"] == pytest.approx(0.4044)
    assert np.abs(log_worn.x_hat - log_urdf.x_hat).max() > 1e-3  # another model, other estimates


def test_reestimation_follows_the_overrides(tmp_path):
    from slip_ukf_ros.analysis.inputs import load_inputs
    from slip_ukf_ros.analysis.reestimate import reestimate

    sim = fp.sim(rh.E2, tmp_path / "sim", SHORT, f"urdf={URDF}")
    assert sim.returncode == 0, sim.stderr
    inputs, _ = load_inputs(tmp_path / "sim" / "run.mcap")
    a, b = reestimate(inputs, [_config(), _config(*OVERRIDES)])
    assert np.abs(a.x - b.x).max() > 1e-3
    (again,) = reestimate(inputs, [_config()])
    np.testing.assert_allclose(again.x, a.x, rtol=0, atol=1e-12)  # nothing else differs
    metrics = json.loads((tmp_path / "sim" / "metrics.json").read_text())
    assert metrics["model"]["source"]["wheel_radius"] == "urdf"


def test_estimator_node_predictions_follow_the_overrides(tmp_path):
    """The node with ``urdf`` and both overrides predicts exactly as the core filter with
    r = 0.09 m, b = 0.3 m (and the URDF's mass and inertia), not as with the URDF's geometry."""
    rig = Rig(tmp_path, 0, urdf=URDF, wheel_radius=0.09, wheel_separation=0.3)
    try:
        worn, urdf = Replica(), Replica()
        worn.params, urdf.params = robot_params(_config(*OVERRIDES).shared), robot_params(_config().shared)
        worn.reset()
        urdf.reset()
        tau = (0.4, -0.2)
        far = 0.0
        for k in range(30):
            y = rig.truth(k)
            x = rig.step(k, y, tau)
            _close(x, worn.step(y, tau=tau))
            far = max(far, float(np.abs(x - urdf.step(y, tau=tau)).max()))
        assert far > 1e-4
    finally:
        rig.close()
