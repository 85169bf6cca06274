"""The load states in ``run.mcap``: ``/slip_ukf/load`` and the full covariance, as the node publishes them.

With ``estimator.model: load`` the estimator node publishes, every step, the estimated load on
:data:`~slip_ukf_ros.wire.robot_msgs.LOAD_TOPIC` (geometry_msgs/WrenchStamped in the base frame:
``force.x`` = F̂ in N along the heading, ``torque.z`` = M̂ in N·m about z, all else 0, stamped as the
step) and the filter's whole P on ``/slip_ukf/covariance`` (9 × 9; with fused inputs their states
before the load's). The in-process run logs both (``RunLog.load``, ``RunLog.P_full``:
:func:`slip_ukf_ros.core.load_filter.log_load_states`); this module turns them into the same
messages for :mod:`slip_ukf_ros.bag.runlog`. A run without load states has neither: its file is
what it was before the load existed.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from slip_ukf_ros.wire import Template, msgs, robot_msgs


def has_load(log: Any) -> bool:
    """The run's filter had load states (its log carries them)."""
    return getattr(log, "load", None) is not None and getattr(log, "P_full", None) is not None


def covariance(log: Any) -> np.ndarray:
    """(N, n, n) covariances ``/slip_ukf/covariance`` carries: the filter's full P with load
    states (as the estimator node publishes it), else the seven states' ``log.P``."""
    return log.P_full if has_load(log) else log.P


def load_rows(resolve: msgs.Resolver, t_ns: np.ndarray, load: np.ndarray, frame: str) -> list[bytes]:
    """CDR bytes of one :func:`~slip_ukf_ros.wire.robot_msgs.load_wrench` per step: stamps ``t_ns``
    (N,), ``load`` (N, 2) = (F in N, M in N·m), in ``frame``; row 0 checked against rosbags."""
    typename = robot_msgs.LOAD_TOPICS[robot_msgs.LOAD_TOPIC]
    example = robot_msgs.load_wrench(resolve, float(t_ns[0]) * 1e-9, load[0], frame)
    tpl = Template(resolve.typestore, typename, example, len(t_ns))
    tpl.fill_stamp("header.stamp", t_ns)
    tpl.fill("wrench.force.x", load[:, 0])
    tpl.fill("wrench.torque.z", load[:, 1])
    tpl.check(resolve.typestore, 0, example)
    return tpl.rows_bytes()


def load_messages(log: Any, frame: str = msgs.BASE_FRAME) -> list[tuple[str, str, int, bytes]]:
    """``/slip_ukf/load`` of every step of ``log`` as ``(topic, typename, stamp_ns, CDR bytes)``
    (bag/runlog.py's ExtraMessage fields: written after the step's messages at its stamp); none
    for a run without load states."""
    if not has_load(log) or not len(log.t):
        return []
    t_ns = np.rint(np.asarray(log.t, dtype=np.float64) * 1e9).astype(np.int64)  # = msgs.to_ns
    rows = load_rows(msgs.rosbags_resolver(), t_ns, np.asarray(log.load, dtype=float), frame)
    typename = robot_msgs.LOAD_TOPICS[robot_msgs.LOAD_TOPIC]
    return [(robot_msgs.LOAD_TOPIC, typename, int(t), data) for t, data in zip(t_ns, rows, strict=True)]
