"""The time guards of several inputs of one node (nodes/validation.py ``TimeGuards``), in process.

What the hour-long chaos run (benchmarks/bench_soak.py) found: two inputs a clock step apart
threw each other back and forth for good (the controller's /reference stepped back while the
estimates, a backlog on the old clock, went on; each confirmed jump moved the other stream, whose
own stamps then looked like a jump back), and an input that paused while a second writer was
rejected came back "in the future" of its own stale time and restarted the estimator. Stamps
here come microseconds of wall time apart, so the guards' "now" is their newest stamps.
"""

from __future__ import annotations

from slip_ukf_ros.nodes.validation import TimeGuards

MS = 1_000_000
STEP = 10 * MS
BACK = 1_005 * MS


def guards() -> TimeGuards:
    return TimeGuards(500 * MS, 100 * MS)  # the defaults: time_jump_threshold 0.5 s, confirm 0.1 s


def test_a_lagging_input_after_a_clock_step_is_no_second_jump_and_no_ping_pong():
    g = guards()
    for k in range(100):
        assert g.check("/reference", k * STEP) == g.check("/slip_ukf/odom", k * STEP) == "ok"
    ref, est = [], []
    for k in range(100, 400):
        ref.append(g.check("/reference", k * STEP - BACK))  # its driver's clock stepped back 1.005 s
        lagging = k < 160  # the estimates: 0.6 s more on the old clock (its backlog), then the new one
        est.append(g.check("/slip_ukf/odom", k * STEP if lagging else k * STEP - BACK))
    assert ref[:10] == ["past"] * 10 and ref[10] == "jump" and set(ref[11:]) == {"ok"}
    assert "rejoin" in est[:60]  # moved by the reference's jump, its own stamps went on: taken back
    assert est.count("jump") <= 1 and ref.count("jump") == 1  # once each at most: no back and forth
    assert set(est[-200:]) == {"ok"} and set(ref[-200:]) == {"ok"}


def test_an_input_that_paused_comes_back_on_the_others_time_without_a_jump():
    g = guards()
    for k in range(100):
        g.check("/odom", k * STEP)
        g.check("/joint_states", k * STEP)
    kinds = [g.check("/joint_states", k * STEP) for k in range(100, 220)]  # /odom rejected meanwhile
    assert set(kinds) == {"ok"}
    assert g.check("/odom", 220 * STEP) == "ok"  # 1.2 s after its newest, on the other input's time
    assert g.check("/odom", 220 * STEP + 3_600_000 * MS) == "future"  # an outlier an hour ahead: still
    assert g.check("/odom", 221 * STEP) == "ok"


def test_a_clock_step_of_every_input_is_one_jump_that_moves_the_others():
    g = guards()
    for k in range(100):
        g.check("/odom", k * STEP)
        g.check("/joint_states", k * STEP)
    odom, joints = [], []
    for k in range(100, 150):
        odom.append(g.check("/odom", k * STEP - BACK))
        joints.append(g.check("/joint_states", k * STEP - BACK))
    assert odom[:10] == ["past"] * 10 and odom[10] == "jump" and set(odom[11:]) == {"ok"}
    assert joints[:10] == ["past"] * 10 and set(joints[10:]) == {"ok"}  # moved by /odom's jump: taken at once


def test_a_backlog_taken_before_the_newest_clock_is_on_time_but_an_outlier_is_not():
    """The executor does not order callbacks across topics: after a 2 s stall a backlog of applied
    torques may be taken before the /clock that moved on. Their stamps are ahead of the /clock
    known by at most the stall's wall time: on time. A stamp an hour ahead stays rejected."""
    wall = [0.0]
    g = TimeGuards(500 * MS, 100 * MS, wall=lambda: wall[0])
    for k in range(100):  # lock-step: /clock and the torques move together
        wall[0] = k * 0.01
        assert g.check("/slip_ukf/applied_torque", k * STEP, clock_ns=k * STEP) == "ok"
    clock = 99 * STEP
    wall[0] += 2.0  # the node stalled; /clock's newest value is still queued
    backlog = [g.future_offset(k * STEP, clock) for k in range(100, 290)]  # up to 1.9 s ahead of it
    assert backlog == [0] * len(backlog)
    assert g.future_offset(clock + 3_600_000 * MS, clock) > 0
    g.reset()  # forgets the clock's wall time with the streams
    assert g.check("/slip_ukf/applied_torque", 0, clock_ns=0) == "ok"
    assert g.future_offset(2_000 * MS, 0) > 0  # 2 s ahead of a clock just seen: rejected


def test_a_torque_backlog_taken_before_the_clock_backlog_is_on_its_own_time():
    """What the free-run stall of test_applied_torque met: after a 3 s stall the executor took the
    whole backlog of applied torques (one event of ~300 messages) while /clock's own backlog, one
    stale value after the other, was still queued: "now" was the old clock plus microseconds, and
    255 torques were rejected as future stamps that the bag had (re-estimation then differed by
    0.015 in slip). A stream's own newest stamp is a time too: its backlog, 10 ms a step, is on
    time; an outlier an hour ahead stays rejected, and it does not move the stream's time."""
    wall = [0.0]
    g = TimeGuards(500 * MS, 100 * MS, wall=lambda: wall[0])
    topic = "/slip_ukf/applied_torque"
    for k in range(200):  # free-run: /clock, a measurement and the torque of each step together
        wall[0] = k * 0.01
        assert g.check("/odom", k * STEP, clock_ns=k * STEP) == "ok"
        assert g.future(topic, k * STEP, k * STEP) == 0
    wall[0] += 3.0  # stopped for 3 s; then /clock's backlog starts with the value after the stop
    clock = 200 * STEP
    assert g.check("/odom", clock, clock_ns=clock) == "ok"
    backlog = [g.future(topic, k * STEP, clock) for k in range(200, 500)]  # up to 3 s ahead of it
    assert backlog == [0] * len(backlog)
    assert g.future(topic, 499 * STEP + 3_600_000 * MS, clock) > 0  # an outlier: still rejected
    assert g.future(topic, 500 * STEP, clock) == 0  # ... and the stream's time is where it was
