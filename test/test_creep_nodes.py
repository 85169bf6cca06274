"""The node suite on the creep plant (issue 12): ``slip-ukf-launch`` reproduces ``slip-ukf-sim`` on
E11 (towing, creep contact, payload-free), 4 s, to 1e-6 relative."""

from __future__ import annotations

import json

import pytest
import ros_helpers as rh


def test_launch_reproduces_sim_on_the_creep_plant(tmp_path) -> None:
    pytest.importorskip("pybullet")
    params = rh.PARAMS / "e11_creep_towing_circle.yaml"
    sets = ["duration=4.0"]
    run = rh.launch(params, tmp_path / "launch", *sets)
    assert run.returncode == 0, f"{run.stdout}\n{run.stderr}"
    sim = rh.sim(params, tmp_path / "sim", *sets)
    assert sim.returncode == 0, sim.stderr
    got = json.loads((tmp_path / "launch" / "metrics.json").read_text())
    ref = json.loads((tmp_path / "sim" / "metrics.json").read_text())
    assert got["params"]["plant"]["contact_model"] == "creep" and got["missed_steps"] == 0
    assert got["steps"] == ref["steps"]
    assert ref["true_slip_mean"]["left"] > 0.02  # the wheels really slip in these 4 s
    assert got["tracking_error"]["mean"] == pytest.approx(ref["tracking_error"]["mean"], rel=1e-6)
    for side in ("left", "right"):
        assert got["slip_estimate_mean"][side] == pytest.approx(ref["slip_estimate_mean"][side], rel=1e-6, abs=1e-9)
        assert got["true_slip_mean"][side] == pytest.approx(ref["true_slip_mean"][side], rel=1e-6, abs=1e-9)
