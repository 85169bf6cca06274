"""The pieces behind the nodes' input checks, without ROS: the time guard, the quaternion and
JointState checks, the bounded per-step summaries, the reference rate limit (the nodes' own
behaviour is tested over DDS in test_faults_robust*.py)."""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest

from slip_ukf_ros.core.angles import yaw_of
from slip_ukf_ros.core.reference_limit import ReferenceLimiter
from slip_ukf_ros.nodes.summaries import RING, Cadence, RunningMean, StepTimes
from slip_ukf_ros.nodes.validation import TimeGuard, joint_state_problem, yaw_checked

MS = 1_000_000


def test_time_guard_rejects_an_outlier_and_follows_a_clock_that_jumped():
    g = TimeGuard(500 * MS, 100 * MS)
    assert [g.check(k * 10 * MS, clock_ns=k * 10 * MS) for k in range(100)] == ["ok"] * 100
    assert g.check(3_600_000 * MS, clock_ns=990 * MS) == "future"
    assert g.check(1000 * MS, clock_ns=1000 * MS) == "ok"  # the outlier is forgotten
    assert g.check(0) == "zero"
    back = [g.check(s, clock_ns=None) for s in range(300 * MS, 420 * MS, 10 * MS)]
    assert back[:10] == ["past"] * 10 and back[10] == "jump" and g.jump_ns == -700 * MS
    assert g.check(410 * MS) == "ok"


def test_zero_stamps_are_never_a_time():
    g = TimeGuard(500 * MS, 100 * MS)
    g.check(5000 * MS)
    assert {g.check(0) for _ in range(1000)} == {"zero"}


def test_quaternions_outside_the_tolerance_are_rejected_inside_normalised():
    q = SimpleNamespace(x=0.0, y=0.0, z=math.sin(0.3), w=math.cos(0.3))
    assert yaw_checked(q, 0.01) == yaw_of(q.x, q.y, q.z, q.w)  # a unit one as it is, bit for bit
    for scale in (0.0, 10.0, 0.98):
        assert yaw_checked(SimpleNamespace(x=0.0, y=0.0, z=q.z * scale, w=q.w * scale), 0.01) is None
    assert yaw_checked(SimpleNamespace(x=0.0, y=0.0, z=q.z * 1.004, w=q.w * 1.004), 0.01) == pytest.approx(0.6)


def test_joint_state_problems_are_named():
    ok = SimpleNamespace(name=["a", "b"], position=[], velocity=[1.0, 2.0], effort=[])
    assert joint_state_problem(ok) is None
    assert joint_state_problem(SimpleNamespace(**{**vars(ok), "name": ["a", "a"]})) == "rejected_duplicate_joint"
    assert joint_state_problem(SimpleNamespace(**{**vars(ok), "velocity": [1.0]})) == "rejected_length"


def test_step_summaries_are_bounded_and_exact_while_they_can_be():
    times, nis = StepTimes(), RunningMean()
    rng = np.random.default_rng(0)
    samples = rng.lognormal(-9, 0.3, 3 * RING)
    for k, s in enumerate(samples[:1000]):
        times.append(float(s))
        nis.append(float(s) if k % 3 else math.nan)
    assert times.median() == float(np.median(samples[:1000])) and times.last == samples[999]
    assert nis.mean() == pytest.approx(np.mean([s for k, s in enumerate(samples[:1000]) if k % 3]), rel=1e-12)
    for s in samples[1000:]:
        times.append(float(s))
    assert times.nbytes == StepTimes().nbytes >= RING * 8 and len(times) == 3 * RING  # nothing grows with the run
    assert times.median() == pytest.approx(float(np.median(samples)), rel=0.006)  # a bin: 0.6 %
    np.testing.assert_array_equal(times.since(len(times) - 5), samples[-5:])


def test_cadence_tells_a_gap_from_a_slow_rate():
    c = Cadence()
    assert not any(c.gap(k * 20 * MS) for k in range(50))  # 50 Hz: no gap
    assert c.gap(49 * 20 * MS + 70 * MS)


def test_reference_limiter_leaves_a_smooth_reference_and_bounds_a_jump():
    lim = ReferenceLimiter(1.0, 2.0)
    for k in range(100):
        t = k * 0.01
        q = np.array([0.3 * t, 0.0, 0.0])
        assert np.array_equal(lim(k * 10 * MS, q, 0.3, 0.0), q)
    out = lim(100 * 10 * MS, np.array([10.3, 0.0, 0.0]), 0.3, 0.0)
    assert out[0] == pytest.approx(0.297 + 0.003 + 0.01) and lim.limited == 1
