"""The real-robot case: the node suite pointed at a TIAGo-shaped plant.

``plant.interface: tiago`` publishes as a TIAGo's drivers do (odometry on
``mobile_base_controller/odom`` at 50 Hz, ``joint_states`` with every movable joint at 100 Hz 3 ms
later with the wheels' efforts, stamps jittered, the wall clock, no ``/clock``); estimator and
trajectory are remapped onto it (``-r odom:=mobile_base_controller/odom``), the estimator takes
its torques from the efforts (``torque_source: joint_states``). Real processes over real DDS;
a test peer listens (:func:`ros_helpers.run_tiago_rig`). The same scenario through
``slip-ukf-launch`` (lock-step) is the reference.

Slip RMSE of both: the true slip (piecewise constant steps here, from the plant's
``/ground_truth/slip``) taken at each estimate's stamp (the newest truth at or before it), from
1 s on (the first second is the filter's start from x0 = 0, the same in both runs).
"""

from __future__ import annotations

import json

import faults_peer as fp
import numpy as np
import pytest
import ros_helpers as rh

from slip_ukf_ros.bag.reader import read_series
from slip_ukf_ros.wire import msgs

SETS = (
    "duration=12.0",
    "plant.slip_right.times=[0.0,3.0,3.0,12.0]",
    "plant.slip_right.values=[0.0,0.0,0.3,0.3]",
    "plant.slip_left.times=[0.0,5.0,5.0,12.0]",
    "plant.slip_left.values=[0.0,0.0,0.2,0.2]",
)
#: what the peer takes: what a recorder of the run would (the estimator waits for a reader of each)
LISTEN = (
    "/slip_ukf/odom",
    "/slip_ukf/joint_states",
    "/slip_ukf/slip",
    "/slip_ukf/covariance",
    "/slip_ukf/nis",
    "/slip_ukf/step_status",
    "/reference",
    "/reference_path",
    "/ground_truth/odom",
    "/ground_truth/slip",
    "/ground_truth/joint_states",
    *msgs.TORQUE_TOPICS,
    "/mobile_base_controller/odom",
    "/joint_states",
)


def slip_rmse(t_est: np.ndarray, i_est: np.ndarray, t_true: np.ndarray, i_true: np.ndarray, t0: float) -> float:
    """RMSE over both wheels of the estimate against the newest truth at or before each stamp."""
    j = np.searchsorted(t_true, t_est, side="right") - 1
    ok = (j >= 0) & (t_est - t_est[0] >= t0)
    truth = np.nan_to_num(i_true[np.maximum(j, 0)])
    return float(np.sqrt(np.mean((i_est[ok] - truth[ok]) ** 2)))


def series(peer, topic: str) -> tuple[np.ndarray, np.ndarray]:
    """Stamps (s) and wheel positions (the slip pair) of a JointState topic the peer took."""
    t = np.array([msgs.stamp_to_sec(m.header.stamp) for m in peer.got[topic]])
    return t, np.array([msgs.wheel_arrays(m, "position") for m in peer.got[topic]])


def lockstep_slip_rmse(tmp_path) -> float:
    """The reference: the same scenario through ``slip-ukf-launch`` (lock-step, today's pose sensor)."""
    out = tmp_path / "lockstep"
    run = rh.launch(rh.E2, out, *SETS, env=fp.env(0))
    assert run.returncode == 0, run.stderr
    bag = read_series(out / "bag")
    return slip_rmse(
        bag["/slip_ukf/slip"]["t"],
        bag["/slip_ukf/slip"]["i"],
        bag["/ground_truth/slip"]["t"],
        bag["/ground_truth/slip"]["i"],
        1.0,
    )


@pytest.mark.slow
def test_estimator_on_a_tiago_shaped_plant(tmp_path) -> None:
    params, _ = rh.tiago_param_file(tmp_path / "tiago.yaml", SETS)
    peer, final = rh.run_tiago_rig(tmp_path, params, LISTEN)
    sent = sum(int(final["plant"][f"published:{t}"]) for t in ("/mobile_base_controller/odom", "/joint_states"))
    est = final["estimator"]
    estimates = len(peer.got["/slip_ukf/slip"])
    # an estimate for every measurement; one delivered after a newer one (two DDS topics) is in
    # the estimate by rewinding instead, counted; none rejected
    assert estimates + int(est["merged_late"]) == sent, est
    assert est["rejected"] == "0" and est["rejected_torques"] == "0" and int(est["partial_updates"]) == estimates
    stamps = [msgs.stamp_to_ns(m.header.stamp) for m in peer.got["/slip_ukf/slip"]]
    assert stamps == sorted(stamps) and stamps[0] > 1.5e18  # the wall clock's stamps, echoed
    tiago = slip_rmse(*series(peer, "/slip_ukf/slip"), *series(peer, "/ground_truth/slip"), 1.0)
    lock = lockstep_slip_rmse(tmp_path)
    print(
        json.dumps(
            {
                "slip_rmse_tiago": tiago,
                "slip_rmse_lockstep": lock,
                "ratio": tiago / lock,
                "estimates": estimates,
                "measurements": sent,
                "merged_late": est["merged_late"],
            }
        )
    )
    assert tiago <= 1.5 * lock, (tiago, lock)
