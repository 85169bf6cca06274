"""Controller node on a robot that runs for days: stamps an hour ahead, a clock stepped back,
quaternions that are not unit ones, a reference that jumps 10 m with the default torque limit,
a missing reference named as such.

Each test starts one real ``controller`` process (test_faults_controller's :class:`Rig`) and plays
estimator and trajectory over real DDS, robot-style: no /clock. Time bounds are on stamps.
"""

from __future__ import annotations

import numpy as np
import ros_helpers as rh
import test_faults_controller
from test_faults_controller import DT, POSE, Rig, t_ns

from slip_ukf_ros.wire import msgs

rig = test_faults_controller.rig  # the fixture: one controller process per call
HOUR_NS = 3_600_000_000_000
BACK_NS = 1_005_000_000


OMEGA, SLIP = np.array([3.0, 3.0]), np.zeros(2)


def reference(k: int) -> tuple[np.ndarray, float, float]:
    return np.array([0.3 * k * DT + 0.05, 0.0, 0.0]), 0.3, 0.0


def send(r: Rig, stamp: int, q_r=None, scale: float = 1.0) -> None:
    """The four inputs of a step stamped ``stamp`` (ns); ``scale`` multiplies the reference's quaternion."""
    T, t = r.T, msgs.Nanoseconds(stamp)
    k = stamp // t_ns(1)
    q, v, w = reference(k) if q_r is None else (q_r, 0.3, 0.0)
    ref = msgs.odometry(T, t, q, (v, w))
    o = ref.pose.pose.orientation
    o.x, o.y, o.z, o.w = o.x * scale, o.y * scale, o.z * scale, o.w * scale
    r.peer.send("/reference", ref)
    r.peer.send("/slip_ukf/odom", msgs.odometry(T, t, POSE, (0.0, 0.0)))
    r.peer.send("/slip_ukf/joint_states", msgs.measured_joint_states(T, t, OMEGA))
    r.peer.send("/slip_ukf/slip", msgs.slip_estimate(T, t, SLIP, (0.0, 0.0)))


def torques_at(r: Rig, stamp: int) -> np.ndarray:
    r.peer.wait(lambda: all(stamp in r.peer.stamps(t) for t in msgs.TORQUE_TOPICS), rh.HANG_GUARD, f"torques {stamp}")
    return np.array([msgs.wrench_axle_torque(r.peer.got[t][r.peer.stamps(t).index(stamp)]) for t in msgs.TORQUE_TOPICS])


def controller_events(r: Rig, level: int, needle: str) -> list[tuple[int, dict]]:
    out = []
    for m in r.peer.got["/diagnostics"]:
        s = msgs.diagnostics_to_dict(m).get("slip_ukf/controller")
        if s is not None and s["level"] == level and needle in s["message"]:
            out.append((msgs.stamp_to_ns(m.header.stamp), s))
    return out


def counters(r: Rig, ready) -> dict[str, str]:
    """The values of the newest 1 Hz summary for which ``ready(values)`` holds (waits for it)."""

    def found() -> list[dict]:
        return [s["values"] for s in r.statuses() if "period_s" in s["values"] and ready(s["values"])]

    r.peer.wait(lambda: bool(found()), rh.HANG_GUARD, "a summary with the counters")
    return found()[-1]


def test_an_hour_ahead_input_set_is_rejected_and_a_clock_stepped_back_is_followed(rig):
    """One input set stamped +1 h: rejected (ERROR naming the jump), the next steps answered as
    before. A clock stepped back 1.005 s for good: torques again from 0.1 s of the new stamps on
    (within 1 s), with an ERROR saying the clock jumped back."""
    # no watchdog zeros however slow the test is between two steps; E2's torque limit, as the core below
    r = rig(estimate_timeout=30.0, torque_limit=1e6)
    for k in range(20):
        send(r, t_ns(k))
        np.testing.assert_allclose(torques_at(r, t_ns(k)), r.expected(POSE, OMEGA, SLIP, *reference(k)), atol=1e-12)
    send(r, t_ns(20) + HOUR_NS)
    for k in range(20, 120):
        send(r, t_ns(k))
        np.testing.assert_allclose(torques_at(r, t_ns(k)), r.expected(POSE, OMEGA, SLIP, *reference(k)), atol=1e-9)
    assert max(r.peer.stamps(msgs.TORQUE_TOPICS[0])) == t_ns(119)
    r.peer.wait(lambda: bool(controller_events(r, 2, "time jump")), rh.HANG_GUARD, "the time-jump ERROR")
    assert "3600.010 s ahead of the stream" in controller_events(r, 2, "time jump")[0][1]["message"]
    for k in range(120, 160):
        send(r, t_ns(k) - BACK_NS)
    torques_at(r, t_ns(159) - BACK_NS)
    after = sorted(s for s in r.peer.stamps(msgs.TORQUE_TOPICS[0]) if s < t_ns(120) and s % t_ns(1))
    assert after[0] - (t_ns(120) - BACK_NS) <= 1_000_000_000
    assert after == [t_ns(k) - BACK_NS for k in range(130, 160)]
    r.peer.wait(lambda: bool(controller_events(r, 2, "clock jumped back by 0.995 s")), rh.HANG_GUARD, "jump back")
    values = counters(r, lambda v: int(v["time_jumps"]) == 1)
    assert int(values["rejected_future_stamp"]) == 4
    assert int(values["rejected_past_stamp"]) == 40  # 4 inputs × 10 steps before the jump is followed


def test_reference_quaternion_not_unit_is_rejected_and_never_changes_the_yaw(rig):
    """A reference with a zero or ×10 quaternion is not used (``rejected_quaternion``; no torque
    for that stamp), ×1.004 is normalised: its torque equals the unit one's. Sustained, a WARN
    names the cause within 1 s of stamps."""
    r = rig(estimate_timeout=30.0, torque_limit=1e6)
    q_r = np.array([0.2, 0.1, 0.4])
    for k in range(40):
        scale = 0.0 if k == 5 or 10 <= k < 30 else (10.0 if k == 7 else (1.004 if k == 9 else 1.0))
        send(r, t_ns(k), q_r, scale)
        if scale in (0.0, 10.0):
            continue
        np.testing.assert_allclose(torques_at(r, t_ns(k)), r.expected(POSE, OMEGA, SLIP, q_r, 0.3, 0.0), atol=1e-9)
    assert not {t_ns(k) for k in (5, 7, *range(10, 30))} & set(r.peer.stamps(msgs.TORQUE_TOPICS[0]))
    r.peer.wait(
        lambda: bool(controller_events(r, 1, "rejecting input: rejected_quaternion on /reference")),
        rh.HANG_GUARD,
        "the WARN",
    )
    stamp = controller_events(r, 1, "rejected_quaternion")[0][0]
    assert stamp <= t_ns(10) + 1_000_000_000
    assert int(counters(r, lambda v: int(v["rejected_quaternion"]) == 22)["rejected_length"]) == 0


def test_a_10_m_reference_jump_never_commands_more_than_the_default_torque_limit(rig):
    """Default ``torque_limit`` (0: a node on its own takes the URDF's wheel effort limit, 6 N m):
    closed loop with an ODE robot in the test, the reference jumps 10 m ahead at t = 1 s. The
    tracked reference approaches it at ``reference_jump_speed`` (counted in ``reference_limited``)
    and no torque ever exceeds 6 N m (the issue saw −752 N m)."""
    from slip_ukf_ros.core.profiles import PiecewiseLinear
    from slip_ukf_ros.nodes.parameters import default_torque_limit
    from slip_ukf_ros.plants.ode import OdePlant

    r = rig(estimate_timeout=30.0)
    limit = default_torque_limit(
        dict(urdf="", left_wheel_joint=msgs.WHEEL_JOINTS[0], right_wheel_joint=msgs.WHEEL_JOINTS[1])
    )
    assert limit == 6.0
    zero = PiecewiseLinear((0.0,), (0.0,))
    plant = OdePlant(r.params, DT, zero, zero, np.zeros(5), np.random.default_rng(0), np.zeros(3), 1e6)
    sample = plant.reset()
    peak = 0.0
    for k in range(300):
        t = k * DT
        q_r = np.array([0.3 * t + (10.0 if t >= 1.0 else 0.0), 0.0, 0.0])
        r.send(k, sample.pose, sample.wheel_speed, np.zeros(2), q_r, 0.3, 0.0, clock=False)
        tau = r.torques(k)
        peak = max(peak, float(np.abs(tau).max()))
        sample = plant.step(tau)
    assert 0.0 < peak <= limit
    r.peer.wait(
        lambda: any(int(s["values"].get("reference_limited", 0)) > 0 for s in r.statuses()),
        rh.HANG_GUARD,
        "reference_limited counted",
    )


def test_the_watchdog_names_the_reference_when_it_is_the_input_missing(rig):
    """Estimates keep coming, the reference stops: the watchdog's zero torques and its ERROR say
    ``no reference``, not ``no estimate``."""
    r = rig(estimate_timeout=0.05)
    for k in range(10):
        r.send(k, POSE, OMEGA, SLIP, *reference(k))
        r.torques(k)
    for k in range(10, 30):  # the trajectory node is gone; estimates and /clock go on
        T, t = r.T, k * DT
        r.peer.send("/slip_ukf/odom", msgs.odometry(T, t, POSE, (0.0, 0.0)))
        r.peer.send("/slip_ukf/joint_states", msgs.measured_joint_states(T, t, OMEGA))
        r.peer.send("/slip_ukf/slip", msgs.slip_estimate(T, t, SLIP, (0.0, 0.0)))
        r.clock(k)
    r.peer.wait(lambda: bool(controller_events(r, 2, "no reference")), rh.HANG_GUARD, "'no reference'")
    assert not controller_events(r, 2, "no estimate")
    assert "no reference for" in (r.log.read_text())
