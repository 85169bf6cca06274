"""Fused inputs and the load states in the node suite (slow: one 3 s launch, five real processes).

E11 S1 (wheels and a gyro at 200 Hz, no pose; params/e11_creep_towing_circle_s1.yaml) with the load
settings of the fused runs (``estimator.model: load``, ``controller.load_compensation: true``:
test_load_scenarios.LOAD_SETS), 3 s, through ``slip-ukf-launch`` and ``slip-ukf-sim``; the estimator
node reads the suite plant's IMU topic (``estimator.imu0: /imu``; the file names TIAGo's
``base_imu``, which the suite's plant does not publish). Both bags are read back by mcap +
mcap_ros2.

- the node used every IMU reading the plant published, and its F̂ reaches the 80 N tow (measured:
  −79.67 N at 3 s, in both runs);
- node = sim within tolerance, not to 1e-6 as the 7-state suite (test_load_nodes.py): the node
  steps its filter at every input's stamp in arrival order, merging a reading that comes after a
  later one by rewinding (measured: 117 rewinds, 190 merged), and the controller answers the
  estimates it has. Measured: mean / max ‖e‖ 0.5 % / 0.7 % apart, slip RMSE 1.5 % / 2.5 %, F̂ at
  the stamps both carry RMS 0.28 N apart (max 1.5 N while it rises), 0.005 N at the end.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import ros_helpers as rh
from test_load_nodes import decoded, rel_diff, stamp_ns
from test_load_scenarios import LOAD_SETS

from slip_ukf_ros.wire import LOAD_TOPIC

pytestmark = pytest.mark.slow

E11_S1 = rh.PARAMS / "e11_creep_towing_circle_s1.yaml"
SETS = (*LOAD_SETS, "duration=3.0", "estimator.imu0=/imu")
TOW = 80.0  # N, the file's plant.tow_force (pulls against the heading)


def final_values(out: Path, node: str) -> dict:
    """The node's ``final values`` log line of a launch."""
    marker = "final values "
    line = next(x for x in (out / "logs" / f"{node}.log").read_text().splitlines() if marker in x)
    return json.loads(line.split(marker, 1)[1])


def load_by_stamp(bag: Path) -> dict[int, float]:
    return {stamp_ns(m): m.wrench.force.x for m in decoded(bag, (LOAD_TOPIC,))[LOAD_TOPIC]}


@pytest.fixture(scope="module")
def fused_load_run(tmp_path_factory) -> dict:
    base = tmp_path_factory.mktemp("load_fusion_nodes")
    launch, sim = rh.launch_and_sim(E11_S1, base, *SETS)
    return {"launch": launch, "sim": sim, "launch_dir": base / "launch", "sim_dir": base / "sim"}


def test_the_fused_node_estimates_the_tow(fused_load_run) -> None:
    out = fused_load_run["launch_dir"]
    est, plant = final_values(out, "estimator"), final_values(out, "plant")
    assert int(est["imu0_used"]) == int(plant["published:/imu"]) > 0, (est["imu0_used"], plant["published:/imu"])
    node, sim = load_by_stamp(out / "bag"), load_by_stamp(fused_load_run["sim_dir"])
    for F in (node, sim):
        assert F[max(F)] == pytest.approx(-TOW, abs=2.0)  # measured: −79.67 N
    common = sorted(set(node) & set(sim))
    assert len(common) == len(sim) == fused_load_run["sim"]["steps"] + 1  # every step of the simulator's
    miss = np.array([node[k] - sim[k] for k in common])
    assert abs(miss[-1]) < 0.5 and np.sqrt(np.mean(miss**2)) < 1.0, (miss[-1], np.sqrt(np.mean(miss**2)))


def test_the_fused_node_run_is_the_simulators_within_tolerance(fused_load_run) -> None:
    launch, sim = fused_load_run["launch"], fused_load_run["sim"]
    assert launch["status"] == "completed" and launch["missed_steps"] == 0 and launch["messages_complete"]
    assert launch["steps"] == sim["steps"] == 300
    for key in ("mean", "max"):  # measured: 0.5 %, 0.7 %
        assert rel_diff(launch["tracking_error"][key], sim["tracking_error"][key]) < 0.03, key
    for side in ("left", "right"):  # measured: 1.5 %, 2.5 %
        assert rel_diff(launch["slip_rmse"][side], sim["slip_rmse"][side]) < 0.06, side
