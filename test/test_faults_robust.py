"""Estimator node on a robot that runs for days: clocks that jump, bad stamps, quaternions that
are not unit ones, malformed JointStates, a second writer on /odom, 50 Hz input.

Each test starts one real ``estimator`` process (test_faults_estimator's :class:`Rig`) and feeds
it over real DDS. "Robot" steps send what a robot's drivers send: /odom and /joint_states sharing
a stamp, no /clock, and a controller's zero torques stamped like each measurement. Every time
bound is on message stamps (never the wall clock); what the node estimates is compared with the
core filter run in the test (:class:`Replica`) wherever the input is known.
"""

from __future__ import annotations

import faults_peer as fp
import numpy as np
import ros_helpers as rh
import test_faults_estimator
from faults_peer import Peer
from test_faults_estimator import DT, Replica, Rig, _close, _number, t_ns

from slip_ukf_ros.wire import msgs

rig = test_faults_estimator.rig  # the fixture: one estimator process per call
HOUR_NS = 3_600_000_000_000
BACK_NS = 1_005_000_000  # the clock steps back 1.005 s (off the old stamps: every stamp is new)


def send(r: Rig, stamp: int, y: np.ndarray, odom=None, joints=None) -> None:
    """One robot measurement stamped ``stamp`` (ns), then the controller's zero torques of it."""
    t = msgs.Nanoseconds(stamp)
    r.peer.send("/odom", odom if odom is not None else msgs.odometry(r.T, t, y[:3], (0.0, 0.0)))
    r.peer.send("/joint_states", joints if joints is not None else msgs.measured_joint_states(r.T, t, y[3:5]))
    left, right = msgs.wheel_torques(r.T, t, np.zeros(2))
    r.peer.send(msgs.TORQUE_TOPICS[0], left)
    r.peer.send(msgs.TORQUE_TOPICS[1], right)


def estimate_at(r: Rig, stamp: int) -> np.ndarray:
    """Wait for the (newest) estimate stamped ``stamp``; the 7-state."""
    parts = ("/slip_ukf/odom", "/slip_ukf/joint_states", "/slip_ukf/slip")
    r.peer.wait(lambda: all(stamp in r.peer.stamps(p) for p in parts), rh.HANG_GUARD, f"estimate at {stamp} ns")

    def last(topic: str):
        stamps = r.peer.stamps(topic)
        return r.peer.got[topic][len(stamps) - 1 - stamps[::-1].index(stamp)]

    pose = msgs.odometry_to_arrays(last("/slip_ukf/odom"))[1]
    omega = msgs.wheel_arrays(last("/slip_ukf/joint_states"), "velocity")
    return np.concatenate([pose, omega, msgs.wheel_arrays(last("/slip_ukf/slip"), "position")])


def robot_step(r: Rig, stamp: int, y: np.ndarray) -> np.ndarray:
    send(r, stamp, y)
    return estimate_at(r, stamp)


def last_values(r: Rig) -> dict[str, float]:
    statuses = r.peer.statuses("estimator", "step")
    return {k: float(v) for k, v in statuses[-1]["values"].items() if _number(v)}


def events(r: Rig, level: int, needle: str) -> list[tuple[int, dict]]:
    """(stamp ns, status) of the estimator's /diagnostics statuses of ``level`` whose message has ``needle``."""
    out = []
    for m in r.peer.got["/diagnostics"]:
        s = msgs.diagnostics_to_dict(m).get("slip_ukf/estimator")
        if s is not None and s["level"] == level and needle in s["message"]:
            out.append((msgs.stamp_to_ns(m.header.stamp), s))
    return out


def wait_event(r: Rig, level: int, needle: str) -> tuple[int, dict]:
    r.peer.wait(lambda: bool(events(r, level, needle)), rh.HANG_GUARD, f"a level-{level} status '{needle}'")
    return events(r, level, needle)[0]


# --------------------------------------------------------------------------- tests


def test_an_hour_ahead_stamp_is_rejected_and_a_clock_stepped_back_is_followed(rig):
    """One measurement stamped +1 h is rejected (counted, an ERROR status naming the jump) and
    the next good measurements are estimated as if it had not come; a clock that steps back
    1.005 s and stays there is followed: the filter is re-anchored on the new time within
    ``time_jump_confirm`` (0.1 s of its stamps), far inside 1 s, its state kept (the robot moved
    on, only its clock jumped): the first measurement there is an update without a prediction."""
    r, rep = rig(), Replica()
    for k in range(30):
        y = r.truth(k)
        _close(robot_step(r, t_ns(k), y), rep.step(y))
    send(r, t_ns(30) + HOUR_NS, r.truth(30))  # one driver's bad stamp
    for k in range(30, 150):
        y = r.truth(k)
        _close(robot_step(r, t_ns(k), y), rep.step(y))  # the outlier changed nothing
    stamp, status = wait_event(r, 2, "time jump")
    assert "3600.010 s ahead of the stream on /odom" in status["message"] and stamp <= t_ns(31)
    v = last_values(r)
    assert v["rejected_future_stamp"] == 4 and v["time_jumps"] == 0 and v["resets"] == 0
    assert max(r.peer.stamps("/slip_ukf/slip")) == t_ns(149)  # nothing published an hour ahead
    # the clock steps back 1.005 s for good (an NTP step): from step 150 on every stamp is 1.005 s earlier
    sent = {k: r.truth(k) for k in range(150, 190)}
    for k in range(150, 190):
        send(r, t_ns(k) - BACK_NS, sent[k])
    x = estimate_at(r, t_ns(189) - BACK_NS)
    after = sorted(s for s in r.peer.stamps("/slip_ukf/slip") if t_ns(150) - BACK_NS <= s < t_ns(150) and s % t_ns(1))
    assert after[0] - (t_ns(150) - BACK_NS) <= 1_000_000_000  # resumed within 1 s of the new time
    assert after == [t_ns(k) - BACK_NS for k in range(160, 190)]  # after time_jump_confirm: 0.1 s
    for k in range(160, 190):  # the same filter, its time re-anchored: no prediction into the first stamp
        ref = rep.step(sent[k], predictions=0 if k == 160 else 1)
    _close(x, ref)
    ((_, status),) = events(r, 2, "clock jumped back by 0.995 s")
    assert "re-anchored" in status["message"]
    assert events(r, 2, "past stamp 0.995 s behind the stream")
    v = last_values(r)
    assert v["time_jumps"] == 1 and v["rejected_past_stamp"] == 20 and v["resets"] == 0


def test_reset_service_works_after_an_hour_ahead_stamp_was_followed(rig):
    """``~/reset`` always restarts the filter from the next measurement, whatever came before:
    here a whole stream an hour ahead was followed (re-anchored), then the robot's clock is
    right again and ``~/reset`` brings the estimator back on it at once."""
    from test_faults_estimator import _reset

    r = rig()
    for k in range(10):
        robot_step(r, t_ns(k), r.truth(k))
    for k in range(10, 40):  # the stream an hour ahead for 0.3 s: followed after 0.1 s
        send(r, t_ns(k) + HOUR_NS, r.truth(k))
    estimate_at(r, t_ns(39) + HOUR_NS)
    _reset(r)
    rep = Replica()
    for k in range(40, 60):
        y = r.truth(k)
        _close(robot_step(r, t_ns(k), y), rep.step(y))  # a first step again: update only
    assert last_values(r)["resets"] == 1  # the service's (the stream an hour ahead re-anchored the filter)


def test_zero_stamps_for_a_second_warn_and_the_filter_predicts_through(rig):
    """A driver that stamps 0 for 1 s: every message is counted in ``rejected_zero_stamp``, a
    WARN names the cause within 1 s of stamps, and the good measurements after it are estimated
    as the replica predicting through the gap. (``time_jump_threshold`` 2 s: the test feeds the
    node faster than real time, so the 1.01 s gap in stamps takes less wall time than it would.)"""
    r, rep = rig(time_jump_threshold=2.0), Replica()
    for k in range(30):
        y = r.truth(k)
        _close(robot_step(r, t_ns(k), y), rep.step(y))
    for k in range(30, 130):
        send(r, 0, r.truth(k))
    stamp, status = wait_event(r, 1, "rejecting input: rejected_zero_stamp")
    assert stamp <= t_ns(30) + 1_000_000_000
    y = r.truth(130)
    _close(robot_step(r, t_ns(130), y), rep.step(y, predictions=101))
    for k in range(131, 140):
        y = r.truth(k)
        _close(robot_step(r, t_ns(k), y), rep.step(y))
    assert last_values(r)["rejected_zero_stamp"] == 200


def _quaternion_scaled(msg, factor: float):
    q = msg.pose.pose.orientation
    q.x, q.y, q.z, q.w = q.x * factor, q.y * factor, q.z * factor, q.w * factor
    return msg


def test_quaternions_that_are_not_unit_and_malformed_joint_states_are_rejected_by_cause(rig):
    """(0, 0, 0, 0) and a quaternion ×10 are rejected (``rejected_quaternion``): the step is a
    prediction, exactly as the replica without that measurement, so the yaw used never changes;
    ×1.004 is inside ``quaternion_tolerance`` and normalised. A JointState naming a wheel twice
    is ``rejected_duplicate_joint``, one with a short velocity array ``rejected_length`` (not
    ``rejected_nonfinite``). Sustained zero quaternions give a WARN naming the cause within 1 s."""
    r, rep = rig(), Replica()
    left, right = msgs.WHEEL_JOINTS
    for k in range(120):
        y = r.truth(k)
        odom, joints = r.odom(k, y), r.joints(k, y)
        bad = False
        if k == 10 or 40 <= k < 60:
            odom, bad = _quaternion_scaled(odom, 0.0), True
        elif k == 12:
            odom, bad = _quaternion_scaled(odom, 10.0), True
        elif k == 14:
            odom = _quaternion_scaled(odom, 1.004)
        elif k == 16:
            joints.name = [left, left, right]
            joints.velocity = np.array([y[3], 99.0, y[4]])
            bad = True
        elif k == 18:
            joints.velocity = np.array([y[3]])
            bad = True
        r.send_measurement(k, y, odom, joints)
        _close(r.finish(k), rep.step(None if bad else y))
    v = r.values(119)
    assert v["rejected_quaternion"] == 22 and v["rejected_duplicate_joint"] == 1 and v["rejected_length"] == 1
    assert v["rejected_nonfinite"] == 0 and v["predicted_only"] == 24
    stamp, _ = wait_event(r, 1, "rejecting input: rejected_quaternion on /odom")
    assert t_ns(40) <= stamp <= t_ns(40) + 1_000_000_000
    assert np.abs(r.estimate(119)[:3] - r.truth(119)[:3]).max() < 0.01  # right again after 0.6 s


def test_a_second_odom_writer_is_named_and_not_fused(rig, tmp_path):
    """A second node publishing /odom with its own stamps and poses: while it is matched every
    /odom is rejected (``rejected_conflicting_publisher``: two streams cannot be told apart), a
    WARN names the writers within 1 s of stamps; once it is gone the estimates are right again
    within 3 s. (``measurement_timeout`` 0.5 s: a step whose /odom was rejected is predicted
    once /clock says so, one whose /odom is taken is never cut short by the wall clock.)"""
    r = rig(measurement_timeout=0.5)

    def step(k: int) -> np.ndarray:
        r.send_measurement(k, r.truth(k))
        r.clock(k)
        x = r.estimate(k)
        r.torques(k)
        return x

    for k in range(20):
        r.step(k)
    rogue = Peer(fp.domain(0), "rogue_odom")
    try:
        rogue.publisher("/odom")
        rogue.wait(lambda: rogue.pubs["/odom"][0].get_subscription_count() > 0, rh.HANG_GUARD, "rogue matched")
        for k in range(20, 60):
            rogue.send("/odom", msgs.odometry(r.T, k * DT + 0.003, r.truth(k)[:3] + 0.5, (0.0, 0.0)))
            step(k)
        stamp, status = wait_event(r, 1, "rejecting input: rejected_conflicting_publisher on /odom")
        assert "rogue_odom" in status["message"] and "faults_peer" in status["message"]
        assert stamp <= t_ns(20) + 1_000_000_000
        assert r.values(59)["rejected_conflicting_publisher"] >= 30
    finally:
        rogue.close()
    for k in range(60, 361):
        x = step(k)
    assert r.values(360)["updated"] == 1
    assert np.abs(x[:2] - r.truth(360)[:2]).max() < 0.01 and np.abs(x[5:7]).max() < 0.1


def test_clean_50hz_input_with_the_default_dt_gives_no_warn(rig):
    """/odom and /joint_states at 50 Hz with ``dt`` 0.01: each interval is predicted in two
    sub-steps, which is normal operation: every step status is OK, and so is /diagnostics."""
    r, rep = rig(), Replica()
    for k in range(0, 400, 2):
        y = r.truth(k)
        _close(robot_step(r, t_ns(k), y), rep.step(y, predictions=2 if k else 1))
    r.peer.wait(lambda: len(r.peer.statuses("estimator", "step")) == 200, rh.HANG_GUARD, "200 step statuses")
    assert max(s["level"] for s in r.peer.statuses("estimator", "step")) == 0
    r.peer.spin(0.1)
    assert all(s["level"] == 0 for s in r.peer.statuses("estimator") if s["message"] != "ready"), [
        s["message"] for s in r.peer.statuses("estimator") if s["level"]
    ]
