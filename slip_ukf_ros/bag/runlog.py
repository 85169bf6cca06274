"""Write an in-process run (``core.loop.RunLog``) as ``run.mcap`` with the node suite's topics.

Every step k produces the messages the nodes would publish for t_k (msgs.TOPICS): no running ROS
graph is needed, and ``slip-ukf-analyze`` reads the file exactly like a bag recorded from the
nodes.

Two writers make the same file, byte for byte (tested):

- :func:`write_run_mcap` (used): each topic's messages have one fixed CDR layout for the whole run,
  so they are serialised together from a byte template (:class:`slip_ukf_ros.wire.Template`), one
  numpy fill per field; ``/ground_truth/slip``, whose name list carries the mask, gets one template
  per mask pattern. The ~100 ``/diagnostics`` messages and the one ``/reference_path`` go through
  rosbags. About 5× faster than the reference (benchmarks/bench_bag.py).
- :func:`write_run_mcap_reference`: one rosbags dataclass and ``serialize_cdr`` per message, the
  msgs builders' own code path; kept as the reference the tests hold the fast writer to.

Extra messages (another module's topics, e.g. /tf for a viewer) are passed pre-serialised as
:class:`ExtraMessage` ``(topic, typename, stamp_ns, data)`` through ``extra=``: their channels are
registered after the standard ones and each is written after the step messages logged at or
before its stamp (stable order otherwise). The base's sensor readings (plants/sensors.py) are
passed as ``readings=`` (or carried by the log as ``log.readings``) and go in the same way on the
suite's sensor topics (``/wheel_odom``, ``/imu``, ``/localization_pose``, each logged at its stamp,
as the recorder logs a message); without any the file is what it was before they existed.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from pathlib import Path
from typing import NamedTuple

import numpy as np

from slip_ukf_ros.bag import viewer
from slip_ukf_ros.bag.load_topic import covariance, load_messages
from slip_ukf_ros.bag.track import run_log_track
from slip_ukf_ros.bag.writer import McapFileWriter
from slip_ukf_ros.base.config import Config
from slip_ukf_ros.core.kalman import N_MEAS
from slip_ukf_ros.core.loop import RunLog
from slip_ukf_ros.core.model import RobotParams, body_velocity
from slip_ukf_ros.core.twist import twist_covariances
from slip_ukf_ros.wire import Template, diagnostic_array_cdr, msgs, robot_msgs

DIAGNOSTICS_PERIOD = 1.0  # s between /diagnostics messages of the in-process run
#: topics of one step in the order the nodes publish them (step_messages' order)
STEP_TOPICS: tuple[str, ...] = (
    "/clock",
    "/odom",
    "/joint_states",
    "/ground_truth/odom",
    "/ground_truth/slip",
    "/ground_truth/joint_states",
    "/reference",
    "/slip_ukf/odom",
    "/slip_ukf/slip",
    "/slip_ukf/joint_states",
    "/slip_ukf/covariance",
    "/slip_ukf/nis",
    "/wheel_left/torque",
    "/wheel_right/torque",
)


class ExtraMessage(NamedTuple):
    """A pre-serialised message to add to run.mcap: CDR ``data`` of ``typename`` at ``stamp_ns``."""

    topic: str
    typename: str
    stamp_ns: int
    data: bytes


def sensor_messages(readings: Iterable[object] | None) -> list[ExtraMessage]:
    """The suite-interface messages of sensor readings (``encoder_odom``, ``imu``, ``loc_pose``;
    the mocap pose and wheel speeds are ``/odom`` and ``/joint_states`` already), serialised."""
    if not readings:
        return []
    resolve = msgs.rosbags_resolver()
    topics = robot_msgs.SENSOR_TOPICS["suite"]
    out = []
    for r in readings:
        topic = topics.get(r.kind)
        if topic is None:
            continue
        typename = robot_msgs.SENSOR_TYPES[r.kind]
        data = bytes(resolve.typestore.serialize_cdr(robot_msgs.reading_message(resolve, r), typename))
        out.append(ExtraMessage(topic, typename, int(r.stamp_ns), data))
    return out


def _run_readings(log: RunLog, readings: Iterable[object] | None) -> Iterable[object] | None:
    """The readings given, else those the log carries (``log.readings``), else none."""
    return readings if readings is not None else getattr(log, "readings", None)


def step_messages(
    resolve: msgs.Resolver,
    log: RunLog,
    k: int,
    noise_var: np.ndarray,
    twist_hat: np.ndarray,
    twist_cov: np.ndarray | None = None,
) -> list[tuple[str, object]]:
    """(topic, message) pairs of step k, in the order the nodes publish them (:data:`STEP_TOPICS`).

    ``twist_hat`` is the estimated body twist (v̂, ω̂) of step k, from the slip kinematics, and
    ``twist_cov`` its (2, 2) covariance (:mod:`slip_ukf_ros.core.twist`, as the estimator node sends it).
    """
    t = float(log.t[k])
    x, P = log.x_hat[k], log.P[k]
    out: list[tuple[str, object]] = [
        ("/clock", msgs.clock(resolve, t)),
        ("/odom", msgs.odometry(resolve, t, log.measurement[k, :3], pose_cov3x3=np.diag(noise_var[:3]))),
        ("/joint_states", msgs.measured_joint_states(resolve, t, log.measurement[k, 3:5])),
        ("/ground_truth/odom", msgs.odometry(resolve, t, log.pose[k], log.twist[k])),
        ("/ground_truth/slip", msgs.true_slip(resolve, t, log.slip[k], log.slip_valid[k])),
        (
            "/ground_truth/joint_states",
            msgs.joint_state(resolve, t, msgs.WHEEL_JOINTS, velocity=log.wheel_speed[k], effort=log.slip_velocity[k]),
        ),
        ("/reference", msgs.odometry(resolve, t, log.reference[k, :3], log.reference[k, 3:5])),
        ("/slip_ukf/odom", msgs.odometry(resolve, t, x[:3], twist_hat, P[:3, :3], twist_cov)),
        ("/slip_ukf/slip", msgs.slip_estimate(resolve, t, x[5:7], np.diag(P)[5:7])),
        ("/slip_ukf/joint_states", msgs.joint_state(resolve, t, msgs.WHEEL_JOINTS, velocity=x[3:5])),
        ("/slip_ukf/covariance", msgs.covariance_array(resolve, covariance(log)[k])),  # full P with the load
        ("/slip_ukf/nis", msgs.nis(resolve, t, float(log.nis[k]), N_MEAS, bool(log.gated[k]))),  # every row
    ]
    left, right = msgs.wheel_torques(resolve, t, log.axle[k])
    out += [("/wheel_left/torque", left), ("/wheel_right/torque", right)]
    return out


def _estimated_twist(log: RunLog, params: RobotParams) -> tuple[np.ndarray, np.ndarray]:
    """(N, 2) estimated body twists (v̂, ω̂) and their (N, 2, 2) covariances."""
    v, w = body_velocity(params, log.x_hat[:, 3:5], log.x_hat[:, 5:7])
    return np.stack([v, w], axis=1), twist_covariances(params, log.x_hat, log.P)


def _diagnostics(resolve: msgs.Resolver, log: RunLog, k: int) -> object:
    values = {"nis": float(log.nis[k]), "repairs": log.repairs, "step": k}
    return msgs.diagnostics(resolve, log.t[k], "slip_ukf_sim", 0, "ok", values)


def _diagnostic_rows(t: np.ndarray) -> list[int]:
    """Steps that also log /diagnostics: the first at or after each DIAGNOSTICS_PERIOD tick."""
    rows, next_diag = [], 0.0
    for k, tk in enumerate(t.tolist()):
        if tk >= next_diag:
            next_diag += DIAGNOSTICS_PERIOD
            rows.append(k)
    return rows


def write_run_mcap_reference(
    log: RunLog,
    path: str | Path,
    config: Config,
    params: RobotParams,
    extra: Iterable[ExtraMessage] = (),
    readings: Iterable[object] | None = None,
) -> dict[str, int]:
    """The whole run as one bare MCAP file, message by message through rosbags (the reference)."""
    resolve = msgs.rosbags_resolver()
    noise_var = np.asarray(config.node("plant")["measurement_noise_std"]) ** 2
    twist_hat, twist_cov = _estimated_twist(log, params)
    diag = set(_diagnostic_rows(log.t))
    extra = (
        viewer_extra(log, config)
        + list(extra)
        + sensor_messages(_run_readings(log, readings))
        + [ExtraMessage(*m) for m in load_messages(log, config.shared["base_frame_id"])]
    )  # with the load states
    pending = _extra_by_step(extra, np.array([msgs.to_ns(t) for t in log.t], dtype=np.int64))
    with McapFileWriter(path) as bag:
        _add_topics(bag, extra)
        bag.write("/reference_path", msgs.to_ns(log.t[0]), msgs.path(resolve, log.t[0], log.reference[::100, :3]))
        for k in range(len(log.t)):
            t_ns = msgs.to_ns(log.t[k])
            for topic, msg in step_messages(resolve, log, k, noise_var, twist_hat[k], twist_cov[k]):
                bag.write(topic, t_ns, msg)
            if k in diag:
                bag.write("/diagnostics", t_ns, _diagnostics(resolve, log, k))
            for msg in pending.get(k, ()):
                bag.write(msg.topic, msg.stamp_ns, msg.data, trusted=True)
        return bag.message_counts()


# --------------------------------------------------------------------------- the fast writer


def _fill_pose(tpl: Template, pose3: np.ndarray) -> None:
    """Odometry pose (x, y, θ) as msgs.planar_pose writes it (quaternion with math.sin/cos of θ/2)."""
    half = [0.5 * float(a) for a in pose3[:, 2].tolist()]
    tpl.fill("pose.pose.position.x", pose3[:, 0])
    tpl.fill("pose.pose.position.y", pose3[:, 1])
    tpl.fill("pose.pose.orientation.z", [math.sin(a) for a in half])
    tpl.fill("pose.pose.orientation.w", [math.cos(a) for a in half])


def _fill_twist(tpl: Template, twist2: np.ndarray) -> None:
    tpl.fill("twist.twist.linear.x", twist2[:, 0])
    tpl.fill("twist.twist.angular.z", twist2[:, 1])


def _cov6(block: np.ndarray, index: tuple[int, ...]) -> np.ndarray:
    """(N, 36) covariances as msgs.cov6 makes them from the (N, n, n) ``block`` at ``index``."""
    cov = np.zeros((len(block), 6, 6))
    idx = np.asarray(index)
    for k in sorted(set(range(6)) - set(index)):
        cov[:, k, k] = msgs.UNOBSERVED_VARIANCE
    cov[:, idx[:, None], idx[None, :]] = block
    return cov.reshape(len(block), 36)


def template_rows(
    resolve: msgs.Resolver,
    topic: str,
    example: object,
    t_ns: np.ndarray,
    pose: np.ndarray | None = None,
    twist: np.ndarray | None = None,
    columns: list[tuple[str, np.ndarray]] = (),
) -> list[bytes]:
    """CDR bytes of N messages of ``topic`` shaped like ``example`` (its row-0 message): stamps
    ``t_ns``, an Odometry's ``pose`` (N, ≥3) and ``twist`` (N, 2), and other numeric ``columns``.
    Row 0 is checked against rosbags' serialisation of ``example``."""
    store = resolve.typestore
    tpl = Template(store, msgs.TOPICS[topic], example, len(t_ns))
    if "clock.sec" in tpl.slots:
        tpl.fill_stamp("clock", t_ns)
    elif "header.stamp.sec" in tpl.slots:
        tpl.fill_stamp("header.stamp", t_ns)
    if pose is not None:
        _fill_pose(tpl, pose[:, :3])
    if twist is not None:
        _fill_twist(tpl, twist)
    for field_path, values in columns:
        tpl.fill(field_path, values)
    tpl.check(store, 0, example)
    return tpl.rows_bytes()


def estimate_columns(
    x_hat: np.ndarray, P: np.ndarray, twist_cov: np.ndarray
) -> dict[str, list[tuple[str, np.ndarray]]]:
    """Numeric fields of the estimator's topics (besides stamps, pose and twist) per step."""
    diagP = np.diagonal(P, axis1=1, axis2=2)
    return {
        "/slip_ukf/odom": [
            ("pose.covariance", _cov6(P[:, :3, :3], tuple(msgs.POSE_COV_INDEX))),
            ("twist.covariance", _cov6(twist_cov, tuple(msgs.TWIST_COV_INDEX))),
        ],
        "/slip_ukf/slip": [("position", x_hat[:, 5:7]), ("velocity", diagP[:, 5:7])],
        "/slip_ukf/joint_states": [("velocity", x_hat[:, 3:5])],
        "/slip_ukf/covariance": [("data", P.reshape(len(P), -1))],
    }


#: the estimator's topics, in the order an estimator step publishes them
ESTIMATE_TOPICS: tuple[str, ...] = (
    "/slip_ukf/odom",
    "/slip_ukf/joint_states",
    "/slip_ukf/slip",
    "/slip_ukf/covariance",
)


def estimate_rows(
    resolve: msgs.Resolver,
    t_ns: np.ndarray,
    x_hat: np.ndarray,
    P: np.ndarray,
    twist_hat: np.ndarray,
    twist_cov: np.ndarray,
) -> dict[str, list[bytes]]:
    """CDR bytes of :data:`ESTIMATE_TOPICS` for every step: estimates ``x_hat`` (N, 7), ``P``
    (N, 7, 7), body twist (v̂, ω̂) ``twist_hat`` (N, 2) and its covariance ``twist_cov`` (N, 2, 2)
    at stamps ``t_ns`` (the msgs builders' messages, byte for byte)."""
    t0 = float(t_ns[0]) * 1e-9
    example = {
        "/slip_ukf/odom": msgs.odometry(resolve, t0, x_hat[0, :3], twist_hat[0], P[0, :3, :3], twist_cov[0]),
        "/slip_ukf/joint_states": msgs.joint_state(resolve, t0, msgs.WHEEL_JOINTS, velocity=x_hat[0, 3:5]),
        "/slip_ukf/slip": msgs.slip_estimate(resolve, t0, x_hat[0, 5:7], np.diag(P[0])[5:7]),
        "/slip_ukf/covariance": msgs.covariance_array(resolve, P[0]),
    }
    columns = estimate_columns(x_hat, P, twist_cov)
    return {
        topic: template_rows(
            resolve,
            topic,
            example[topic],
            t_ns,
            *((x_hat, twist_hat) if topic.endswith("odom") else (None, None)),
            columns[topic],
        )
        for topic in ESTIMATE_TOPICS
    }


def diagnostics_rows(
    resolve: msgs.Resolver, t_ns: np.ndarray, name: str, message: str, values: list[dict[str, float | int | str]]
) -> list[bytes]:
    """CDR bytes of one /diagnostics status (level OK) per step, as msgs.diagnostics makes it."""
    hw = msgs.HARDWARE_ID
    rows = [
        diagnostic_array_cdr(t, "", [(0, name, message, hw, [(k, msgs.value_str(v)) for k, v in vals.items()])])
        for t, vals in zip(t_ns.tolist(), values, strict=True)
    ]
    if rows:
        ref = msgs.diagnostics(resolve, float(t_ns[0]) * 1e-9, name, 0, message, values[0])
        if bytes(resolve.typestore.serialize_cdr(ref, msgs.TOPICS["/diagnostics"])) != rows[0]:
            raise AssertionError("diagnostic_array_cdr differs from serialize_cdr")
    return rows


def _topic_rows(
    resolve: msgs.Resolver,
    log: RunLog,
    noise_var: np.ndarray,
    twist: tuple[np.ndarray, np.ndarray],
    t_ns: np.ndarray,
) -> dict[str, list[bytes]]:
    """{topic: CDR bytes of every step's message} for :data:`STEP_TOPICS`; ``twist``: the
    estimated body twists and their covariances (:func:`_estimated_twist`)."""
    twist_hat, twist_cov = twist
    example = dict(step_messages(resolve, log, 0, noise_var, twist_hat[0], twist_cov[0]))
    odometry = {
        "/odom": (log.measurement, None),
        "/ground_truth/odom": (log.pose, log.twist),
        "/reference": (log.reference, log.reference[:, 3:5]),
        "/slip_ukf/odom": (log.x_hat, twist_hat),
    }
    columns = {
        "/joint_states": [("velocity", log.measurement[:, 3:5])],
        "/ground_truth/joint_states": [("velocity", log.wheel_speed), ("effort", log.slip_velocity)],
        "/wheel_left/torque": [("wrench.torque.y", log.axle[:, 0])],
        "/wheel_right/torque": [("wrench.torque.y", log.axle[:, 1])],
        **estimate_columns(log.x_hat, log.P, twist_cov),
        "/slip_ukf/covariance": [("data", covariance(log).reshape(len(log.t), -1))],  # full P with the load
        "/slip_ukf/nis": [
            ("vector.x", np.asarray(log.nis, dtype=float)),  # y = N_MEAS rows: as row 0
            ("vector.z", np.asarray(log.gated, dtype=float)),
        ],  # 1: the NIS gate rejected it
    }
    out = {
        topic: template_rows(
            resolve, topic, example[topic], t_ns, *odometry.get(topic, (None, None)), columns.get(topic, [])
        )
        for topic in STEP_TOPICS
        if topic != "/ground_truth/slip"
    }
    out["/ground_truth/slip"] = _true_slip_rows(resolve, log, t_ns)
    return out


def _true_slip_rows(resolve: msgs.Resolver, log: RunLog, t_ns: np.ndarray) -> list[bytes]:
    """/ground_truth/slip: one template per mask pattern (the name list is the mask)."""
    rows: list[bytes] = [b""] * len(t_ns)
    valid = np.asarray(log.slip_valid, dtype=bool)
    code = valid[:, 0].astype(int) + 2 * valid[:, 1].astype(int)
    for c in np.unique(code):
        (idx,) = np.nonzero(code == c)
        keep = [j for j in range(2) if valid[idx[0], j]]
        first = msgs.true_slip(resolve, float(log.t[idx[0]]), log.slip[idx[0]], valid[idx[0]])
        tpl = Template(resolve.typestore, msgs.TOPICS["/ground_truth/slip"], first, len(idx))
        tpl.fill_stamp("header.stamp", t_ns[idx])
        if keep:
            tpl.fill("position", log.slip[idx][:, keep])
        tpl.check(resolve.typestore, 0, first)
        for k, data in zip(idx.tolist(), tpl.rows_bytes(), strict=True):
            rows[k] = data
    return rows


def viewer_extra(log: RunLog, config: Config) -> list[ExtraMessage]:
    """The viewer topics of the run (:mod:`slip_ukf_ros.bag.viewer`: /tf, /tf_static, paths, URDF)."""
    urdf = viewer.urdf_text(config.shared.get("urdf") or "")
    return [ExtraMessage(*m) for m in viewer.viewer_messages(run_log_track(log), urdf)]


def _extra_by_step(extra: list[ExtraMessage], t_ns: np.ndarray) -> dict[int, list[ExtraMessage]]:
    """{step k: extra messages to write after step k}, in stamp order (stable); a stamp before the
    first step goes after step 0, one after the last step after the last."""
    order = sorted(range(len(extra)), key=lambda j: extra[j].stamp_ns)
    after = np.searchsorted(t_ns, [extra[j].stamp_ns for j in order], side="right") - 1
    after = np.clip(after, 0, len(t_ns) - 1)
    groups: dict[int, list[ExtraMessage]] = {}
    for j, k in zip(order, after.tolist(), strict=True):
        groups.setdefault(k, []).append(extra[j])
    return groups


def _add_topics(bag: McapFileWriter, extra: list[ExtraMessage]) -> None:
    """The run's channels in a fixed order: the node suite's topics, then the extra ones."""
    for topic, typename in msgs.TOPICS.items():
        bag.add_topic(topic, typename)
    for m in extra:
        bag.add_topic(m.topic, m.typename)


def _sequence(
    columns: list[list[bytes]],
    t_ns: np.ndarray,
    diag: list[int],
    pending: dict[int, list[ExtraMessage]],
    resolve: msgs.Resolver,
    log: RunLog,
) -> tuple[list[str], np.ndarray, np.ndarray, list[bytes]]:
    """The step messages (``columns`` per :data:`STEP_TOPICS`), then after step k its /diagnostics
    (steps ``diag``) and its extra messages, in the order of the message-by-message writer, as
    ``McapFileWriter.write_many`` takes them: (topics, topic index, stamps, CDR bytes)."""
    n, K = len(STEP_TOPICS), len(t_ns)
    names = list(dict.fromkeys([*STEP_TOPICS, "/diagnostics", *(m.topic for ms in pending.values() for m in ms)]))
    slot = {t: i for i, t in enumerate(names)}
    datas: list[bytes] = [b""] * (n * K)
    for j, column in enumerate(columns):  # step by step, each step's messages in STEP_TOPICS' order
        datas[j::n] = column
    store, typename = resolve.typestore, msgs.TOPICS["/diagnostics"]
    after = list(diag)  # (after step, rank after it, topic, stamp, data) of the inserted messages
    rank, which, times = [0] * len(diag), [n] * len(diag), [int(t_ns[k]) for k in diag]
    datas += [bytes(store.serialize_cdr(_diagnostics(resolve, log, k), typename)) for k in diag]
    for k, ms in pending.items():
        for i, m in enumerate(ms):
            after.append(k)
            rank.append(1 + i)
            which.append(slot[m.topic])
            times.append(m.stamp_ns)
            datas.append(m.data)
    order = np.lexsort(
        (
            np.concatenate([np.tile(np.arange(n), K), np.zeros(len(after), dtype=np.int64)]),
            np.concatenate([np.full(n * K, -1), rank]),
            np.concatenate([np.repeat(np.arange(K), n), after]),
        )
    )
    which_all = np.concatenate([np.tile(np.arange(n), K), np.asarray(which, dtype=np.int64)])[order]
    times_all = np.concatenate([np.repeat(t_ns, n), np.asarray(times, dtype=np.int64)])[order]
    return names, which_all, times_all, [datas[i] for i in order.tolist()]


def write_run_mcap(
    log: RunLog,
    path: str | Path,
    config: Config,
    params: RobotParams,
    extra: Iterable[ExtraMessage] = (),
    overwrite: bool = False,
    readings: Iterable[object] | None = None,
) -> dict[str, int]:
    """Write the whole run to one bare MCAP file; return the message count per topic.

    ``extra``: pre-serialised messages of other topics (see :class:`ExtraMessage`);
    ``overwrite``: replace an existing file; ``readings``: the run's sensor readings
    (:func:`sensor_messages`; default ``log.readings`` if the log has them).
    """
    resolve = msgs.rosbags_resolver()
    noise_var = np.asarray(config.node("plant")["measurement_noise_std"]) ** 2
    t_ns = np.rint(np.asarray(log.t, dtype=np.float64) * 1e9).astype(np.int64)  # = msgs.to_ns
    rows = _topic_rows(resolve, log, noise_var, _estimated_twist(log, params), t_ns)
    columns = [rows[topic] for topic in STEP_TOPICS]
    diag = _diagnostic_rows(log.t)
    extra = (
        viewer_extra(log, config)
        + list(extra)
        + sensor_messages(_run_readings(log, readings))
        + [ExtraMessage(*m) for m in load_messages(log, config.shared["base_frame_id"])]
    )  # with the load states
    pending = _extra_by_step(extra, t_ns)
    names, which, times, datas = _sequence(columns, t_ns, diag, pending, resolve, log)
    with McapFileWriter(path, overwrite=overwrite) as bag:
        _add_topics(bag, extra)
        bag.write("/reference_path", msgs.to_ns(log.t[0]), msgs.path(resolve, log.t[0], log.reference[::100, :3]))
        bag.write_many(names, which, times, datas)
        return bag.message_counts()
