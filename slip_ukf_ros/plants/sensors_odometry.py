"""Encoder odometry as ros2_controllers' ``diff_drive_controller`` computes it (blind to slip).

The controller's ``Odometry`` class (``diff_drive_controller/src/odometry.cpp``), with velocity
feedback (``position_feedback: false``): every controller update of period δt it takes the measured
wheel speeds, turns them into distances with the NOMINAL radius r, ``d_L = ω_L·r·δt``,
``d_R = ω_R·r·δt``, and

- ``updateFromVelocity``: ``linear = (d_L + d_R)/2``, ``angular = (d_R − d_L)/b`` (nominal b);
- ``integrateExact``: for ``|angular| < 1e-6`` the second-order Runge–Kutta step
  ``x += linear·cos(θ + angular/2)``, ``y += linear·sin(θ + angular/2)``, ``θ += angular``; otherwise
  the exact arc ``θ' = θ + angular``, ``x += (linear/angular)(sin θ' − sin θ)``,
  ``y −= (linear/angular)(cos θ' − cos θ)``;
- the published twist is the rolling mean (window ``velocity_rolling_window_size``, default 10) of
  ``linear/δt`` and ``angular/δt`` (``RollingMeanAccumulator``: a running sum over a ring buffer,
  divided by the number of values in it);
- the message carries the static ``pose_covariance_diagonal`` and ``twist_covariance_diagonal``
  (6 numbers each: x, y, z, roll, pitch, yaw) on the 6×6 diagonals.

The first update after start only sets the time (``dt < 0.0001`` s: nothing integrated). The
controller's odometry starts at (0, 0, 0); ours starts at the plant's initial pose so that the
ground truth, the mocap-like pose and this odometry share one ``odom`` frame. Because the pose is
the integral of the wheel speeds, a slipping wheel moves it exactly as a gripping one: this is the
odometry a real TIAGo publishes on ``mobile_base_controller/odom``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from slip_ukf_ros.core.readings import SensorReading
from slip_ukf_ros.plants.sensors_clock import Schedule

ODOM_FRAME = "odom"
MIN_PERIOD_S = 0.0001  # diff_drive_controller: an update closer than this to the last is skipped


class RollingMean:
    """Mean of the last ``window`` values: a running sum over a ring buffer (as the controller's
    ``RollingMeanAccumulator``), divided by the number of values held."""

    def __init__(self, window: int) -> None:
        if window < 1:
            raise ValueError(f"rolling window must be at least 1, got {window}")
        self.buffer = [0.0] * int(window)
        self.next = 0
        self.total = 0.0
        self.filled = False

    def add(self, value: float) -> None:
        self.total -= self.buffer[self.next]
        self.total += value
        self.buffer[self.next] = value
        self.next += 1
        self.filled |= self.next >= len(self.buffer)
        self.next %= len(self.buffer)

    def mean(self) -> float:
        count = len(self.buffer) if self.filled else self.next
        return self.total / count if count else 0.0


class DiffDriveOdometry:
    """The controller's odometry state: pose (x, y, heading) in ``odom`` (m, m, rad, heading not
    wrapped) and the rolling-mean twist (linear m/s, angular rad/s)."""

    def __init__(
        self, wheel_radius: float, wheel_separation: float, window: int = 10, pose0: Sequence[float] = (0.0, 0.0, 0.0)
    ) -> None:
        self.r, self.b = float(wheel_radius), float(wheel_separation)
        self.x, self.y, self.heading = (float(v) for v in pose0)
        self.linear = self.angular = 0.0
        self._linear_mean, self._angular_mean = RollingMean(window), RollingMean(window)
        self.t: float | None = None

    def start(self, t: float) -> None:
        """``Odometry::init``: the time of the first update."""
        self.t = float(t)

    def update_from_wheel_speeds(self, omega_left: float, omega_right: float, t: float) -> bool:
        """One controller update at time ``t`` (s) with the measured wheel speeds (rad/s): the
        distances ω·r·δt of the period since the last update; False if the period is too short."""
        if self.t is None:
            self.start(t)
            return False
        dt = t - self.t
        if dt < MIN_PERIOD_S:
            return False
        left, right = omega_left * self.r * dt, omega_right * self.r * dt
        linear = (left + right) * 0.5
        angular = (right - left) / self.b
        self.integrate_exact(linear, angular)
        self.t = float(t)
        self._linear_mean.add(linear / dt)
        self._angular_mean.add(angular / dt)
        self.linear, self.angular = self._linear_mean.mean(), self._angular_mean.mean()
        return True

    def integrate_exact(self, linear: float, angular: float) -> None:
        """Advance the pose by a distance ``linear`` (m) and a turn ``angular`` (rad)."""
        if abs(angular) < 1e-6:
            direction = self.heading + angular * 0.5
            self.x += linear * math.cos(direction)
            self.y += linear * math.sin(direction)
            self.heading += angular
            return
        heading_old = self.heading
        radius = linear / angular
        self.heading += angular
        self.x += radius * (math.sin(self.heading) - math.sin(heading_old))
        self.y += -radius * (math.cos(self.heading) - math.cos(heading_old))


class EncoderOdometry:
    """The odometry of a ``diff_drive_controller`` updated every control step, published at ``rate``
    (Hz; the controller's ``publish_rate``, 50 by default): a reading whenever a publish period has
    passed (stamps on the integer-nanosecond schedule j/rate, taken at the first step at or past it)."""

    def __init__(
        self,
        wheel_radius: float,
        wheel_separation: float,
        rate: float,
        window: int,
        pose_cov_diagonal: Sequence[float],
        twist_cov_diagonal: Sequence[float],
        pose0: Sequence[float],
    ) -> None:
        self.odometry = DiffDriveOdometry(wheel_radius, wheel_separation, window, pose0)
        self.schedule = Schedule(rate, "encoder odometry")
        self.pose_cov = np.diag(np.asarray(pose_cov_diagonal, dtype=float))
        self.twist_cov = np.diag(np.asarray(twist_cov_diagonal, dtype=float))

    def step(self, t_ns: int, wheel_speeds: np.ndarray) -> list[SensorReading]:
        """Update with the measured wheel speeds (rad/s) of the control step at ``t_ns``; the
        reading to publish now, if a publish period has passed."""
        o = self.odometry
        o.update_from_wheel_speeds(float(wheel_speeds[0]), float(wheel_speeds[1]), t_ns * 1e-9)
        if not self.schedule.due(t_ns):
            return []
        values = np.array([o.x, o.y, o.heading, o.linear, o.angular])
        return [
            SensorReading("encoder_odom", t_ns, t_ns, ODOM_FRAME, values, self.pose_cov.copy(), self.twist_cov.copy())
        ]
