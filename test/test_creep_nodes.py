"""The node suite on the creep plant: ``slip-ukf-launch`` reproduces ``slip-ukf-sim`` on
E11 (towing, creep contact, payload-free), 4 s, to 1e-6 relative."""

from __future__ import annotations

import pytest
import ros_helpers as rh


def test_launch_reproduces_sim_on_the_creep_plant(tmp_path) -> None:
    pytest.importorskip("pybullet")
    got, ref = rh.launch_and_sim(rh.PARAMS / "e11_creep_towing_circle.yaml", tmp_path, "duration=4.0")
    assert got["params"]["plant"]["contact_model"] == "creep"
    assert ref["true_slip_mean"]["left"] > 0.02  # the wheels really slip in these 4 s
    rh.assert_suite_reproduces_sim(got, ref)
