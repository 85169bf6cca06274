"""Read a recorded run (rosbag2 directory or bare ``.mcap``) into messages or numpy series.

- :func:`open_messages` yields ``(topic, t_ns, msg)`` with messages deserialised by the rosbags
  typestore (attribute access as on rclpy messages, so :mod:`slip_ukf_ros.wire.msgs` readers apply).
  A complete file is read with rosbags' ``AnyReader`` (it opens a rosbag2 directory and a bare
  ``.mcap`` alike, checks the embedded type hashes and merges by log time).
- :func:`iter_raw` yields ``(topic, t_ns, cdr_bytes)`` without deserialising, by a linear scan of
  the MCAP records (faster than either library: see ``benchmarks/bench_bag.py``).
- A truncated file (writer killed: no footer, no metadata.yaml) is read by the same linear scan up
  to its last complete record/chunk, with one warning.
- :func:`read_series` turns a run into :class:`BagSeries`: per topic, numpy arrays of header
  stamps (s) and values; :func:`require_topics` raises :class:`BagError` naming missing topics.

Why these readers: the measured speeds of every candidate are in docs/bag_reading.md.

rclpy's ``serialize_message`` pads a JointState with empty float64[] fields with up to 8 trailing
bytes, which rosbags' ``deserialize_cdr`` rejects; :func:`deserialize_cdr` here accepts them (and
:class:`~slip_ukf_ros.bag.writer.BagWriter` trims them on writing).
"""

from __future__ import annotations

import logging
import struct
import warnings
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from slip_ukf_ros.bag.mcap_scan import (
    BagError,
    Scan,
    TruncatedBagWarning,
    check_type,
    is_complete,
    scan_records,
)
from slip_ukf_ros.core.angles import quaternion_yaws
from slip_ukf_ros.wire import msgs

log = logging.getLogger(__name__)

# --------------------------------------------------------------------------- deserialising


def decode_cdr(store: Any, raw: bytes | memoryview, typename: str) -> tuple[Any, int]:
    """(message, end) of CDR ``raw`` with rosbags' generated deserialiser; ``end`` is the byte
    length the message really uses (encapsulation header included).

    Unlike ``typestore.deserialize_cdr`` it accepts trailing bytes: rclpy's
    ``serialize_message`` (Fast CDR's estimated size) leaves up to 4 bytes per empty float64[]
    after a JointState, which rosbags rejects as "CDR message size mismatch".
    """
    view = memoryview(raw)
    if len(view) < 4 or view[0] != 0 or view[1] not in (0, 1):
        raise BagError(f"{typename}: invalid or unsupported CDR encapsulation")
    msgdef = store.get_msgdef(typename)
    func = msgdef.deserialize_cdr_le if view[1] else msgdef.deserialize_cdr_be
    try:
        msg, pos = func(view[4:], 0, msgdef.cls, store)
    except (struct.error, UnicodeDecodeError, ValueError, IndexError) as err:
        raise BagError(f"could not deserialise {typename}: {err}") from err
    if pos + 4 > len(view):
        raise BagError(f"{typename}: CDR data shorter than the message")
    return msg, pos + 4


def deserialize_cdr(store: Any, raw: bytes | memoryview, typename: str) -> Any:
    """The message of CDR ``raw`` (trailing padding tolerated, see :func:`decode_cdr`)."""
    return decode_cdr(store, raw, typename)[0]


def typestore_from_schemas(schemas: Iterable[tuple[str, str, str]]) -> Any:
    """A typestore with the embedded definitions (the Jazzy store when none are embedded)."""
    from rosbags.typesys import Stores, get_types_from_idl, get_types_from_msg, get_typestore

    typs: dict[str, Any] = {}
    for name, enc, text in schemas:
        if enc == "ros2msg":
            typs.update(get_types_from_msg(text, name))
        elif enc == "ros2idl":
            typs.update(get_types_from_idl(text))
    if not typs:
        return msgs.rosbags_resolver().typestore
    store = get_typestore(Stores.EMPTY)
    store.register(typs)
    return store


def open_messages(
    path: str | Path, topics: Iterable[str] | None = None, reader: str = "auto"
) -> Iterator[tuple[str, int, Any]]:
    """(topic, log time ns, deserialised message) of a rosbag2 directory or bare ``.mcap``.

    ``topics`` restricts the topics (None: all). ``reader``: ``'rosbags'`` reads through rosbags'
    ``AnyReader`` (log-time order, type hashes checked); ``'scan'`` through the linear scan (file
    order, which is log-time order for our writers; ~30% faster) with a typestore built from the
    embedded definitions; ``'auto'`` is rosbags for a complete file, the scan for a truncated one
    (after one warning). Either way rosbags' ``deserialize_cdr`` makes the messages.
    """
    path = Path(path)
    wanted = None if topics is None else set(topics)
    if reader not in ("auto", "rosbags", "scan"):
        raise ValueError(f"reader must be 'auto', 'rosbags' or 'scan', not {reader!r}")
    if reader == "rosbags" or (reader == "auto" and is_complete(path)):
        from rosbags.highlevel import AnyReader, AnyReaderError

        any_reader = AnyReader([path])
        try:
            any_reader.open()
        except AnyReaderError as err:
            if reader == "rosbags":
                raise BagError(f"{path}: {err}") from err
            log.warning("%s: rosbags could not open it (%s); scanning the records", path, err)
        else:
            try:
                for c in any_reader.connections:
                    check_type(path, c.topic, c.msgtype)
                conns = [c for c in any_reader.connections if wanted is None or c.topic in wanted]
                store = any_reader.typestore
                for conn, t_ns, raw in any_reader.messages(connections=conns) if conns else ():
                    yield conn.topic, t_ns, deserialize_cdr(store, raw, conn.msgtype)
            finally:
                any_reader.close()
            return
    scan = Scan(path)
    store: Any = None
    types: dict[int, tuple[str, str] | None] = {}
    for cid, t_ns, raw in scan_records(path, scan):
        info = types.get(cid, ())
        if info == ():
            topic = scan.channels[cid][0]
            info = types[cid] = (topic, scan.typename(cid)) if wanted is None or topic in wanted else None
            if info is not None and (store is None or info[1] not in store.types):
                store = typestore_from_schemas(scan.schemas.values())
        if info is not None:
            yield info[0], t_ns, deserialize_cdr(store, raw, info[1])


# --------------------------------------------------------------------------- numpy series


@dataclass
class BagSeries:
    """Numpy time series of a run: ``series[topic]`` is a dict of arrays; ``counts[topic]`` the
    messages read; ``path`` the source; ``truncated`` whether the file ended early.

    Every topic has ``t_log`` (log time, s) and ``t`` (header stamp, s; the log time for topics
    without a header); stamped topics also ``stamp_ns`` (int64, exact). Per topic (N messages):

    - ``/odom``, ``/reference``, ``/slip_ukf/odom``, ``/ground_truth/odom``: ``pose`` (N, 3)
      (x, y, θ), ``twist`` (N, 2) (v, ω), ``pose_cov`` (N, 3, 3), ``twist_cov`` (N, 2, 2)
    - ``/joint_states``: ``omega`` (N, 2) measured wheel speeds, ``torso`` (N,) (NaN if absent)
    - ``/wheel_left/torque``, ``/wheel_right/torque``: ``tau`` (N,)
    - ``/slip_ukf/applied_torque``: ``tau`` (N, 2) the axle torques the plant integrated (effort)
    - ``/slip_ukf/slip``: ``i`` (N, 2), ``var`` (N, 2)
    - ``/slip_ukf/joint_states``: ``omega`` (N, 2)
    - ``/slip_ukf/covariance``: ``P`` (N, 7, 7) (no header: ``t`` is the log time)
    - ``/ground_truth/slip``: ``i`` (N, 2), NaN where the wheel was not listed (masked); NaN is
      allowed only in this offline array, never on the wire
    - ``/ground_truth/joint_states``: ``omega`` (N, 2), ``slip_velocity`` (N, 2)
    - ``/clock``: ``t`` = the clock value
    - ``/reference_path``: ``poses`` (M, 3) of the last path message
    - ``/diagnostics``, ``/slip_ukf/run_control``, ``/slip_ukf/step_status``: ``level`` (N,) (max over
      the statuses), ``status`` list of dicts (see
      :func:`slip_ukf_ros.wire.msgs.diagnostics_to_dict`)
    - ``/slip_ukf/nis``: ``nis`` (N,), ``rows`` (N,) measured rows, ``gated`` (N,) bool
    """

    path: Path
    series: dict[str, dict[str, Any]]
    counts: dict[str, int]
    truncated: bool = False

    def __getitem__(self, topic: str) -> dict[str, Any]:
        return self.series[topic]

    def __contains__(self, topic: object) -> bool:
        return self.counts.get(topic, 0) > 0  # type: ignore[call-overload]

    @property
    def topics(self) -> list[str]:
        """Topics with at least one message."""
        return [k for k, n in self.counts.items() if n]


class _Collector:
    """Gathers plain numbers per message; ``arrays()`` vectorises them once at the end."""

    def __init__(self) -> None:
        self.stamps: list[tuple[int, int]] = []

    def add(self, msg: Any) -> None:
        st = msg.header.stamp
        self.stamps.append((st.sec, st.nanosec))

    def arrays(self) -> dict[str, np.ndarray]:
        st = np.array(self.stamps, dtype=np.int64).reshape(-1, 2)
        ns = st[:, 0] * 1_000_000_000 + st[:, 1]
        return {"t": st[:, 0] + st[:, 1] * 1e-9, "stamp_ns": ns}


class _Clock(_Collector):
    def add(self, msg: Any) -> None:
        self.stamps.append((msg.clock.sec, msg.clock.nanosec))


class _Odometry(_Collector):
    def __init__(self) -> None:
        super().__init__()
        self.rows: list[tuple[float, ...]] = []
        self.pcov: list[Any] = []
        self.tcov: list[Any] = []

    def add(self, msg: Any) -> None:
        super().add(msg)
        p = msg.pose.pose
        q = p.orientation
        tw = msg.twist.twist
        self.rows.append((p.position.x, p.position.y, q.x, q.y, q.z, q.w, tw.linear.x, tw.angular.z))
        self.pcov.append(msg.pose.covariance)
        self.tcov.append(msg.twist.covariance)

    def arrays(self) -> dict[str, np.ndarray]:
        out = super().arrays()
        A = np.array(self.rows, dtype=np.float64).reshape(-1, 8)
        yaw = quaternion_yaws(A[:, 2:6])
        out["pose"] = np.column_stack([A[:, 0], A[:, 1], yaw])
        out["twist"] = A[:, 6:8].copy()
        i, j = msgs.POSE_COV_INDEX, msgs.TWIST_COV_INDEX
        pc = np.array(self.pcov, dtype=np.float64).reshape(-1, 6, 6)
        tc = np.array(self.tcov, dtype=np.float64).reshape(-1, 6, 6)
        out["pose_cov"] = pc[:, i][:, :, i]
        out["twist_cov"] = tc[:, j][:, :, j]
        return out


class _Joints(_Collector):
    """JointState -> (N, len(names)) arrays of the chosen fields; NaN where a name is absent."""

    FIELDS = ("position", "velocity", "effort")

    def __init__(
        self,
        fields: dict[str, str],
        names: tuple[str, ...] = msgs.WHEEL_JOINTS,
        extra: dict[str, tuple[str, str]] | None = None,
    ) -> None:
        super().__init__()
        self.fields = fields  # output key -> JointState field
        self.names = list(names)
        self.extra = extra or {}  # output key -> (joint name, field)
        self.rows: dict[str, list[Any]] = {k: [] for k in (*fields, *self.extra)}

    def add(self, msg: Any) -> None:
        super().add(msg)
        n = len(self.names)
        names = list(msg.name)
        if names == self.names and not self.extra:  # the common case: no dict
            for key, f in self.fields.items():
                a = getattr(msg, f)
                self.rows[key].append(a if len(a) == n else np.full(n, np.nan))
            return
        d = msgs.joint_state_to_dict(msg)
        nan3 = (np.nan, np.nan, np.nan)
        for key, f in self.fields.items():
            k = self.FIELDS.index(f)
            self.rows[key].append([d.get(name, nan3)[k] for name in self.names])
        for key, (name, f) in self.extra.items():
            self.rows[key].append(d.get(name, nan3)[self.FIELDS.index(f)])

    def arrays(self) -> dict[str, np.ndarray]:
        out = super().arrays()
        for key, rows in self.rows.items():
            shape = (-1,) if key in self.extra else (-1, len(self.names))
            out[key] = np.array(rows, dtype=np.float64).reshape(shape)
        return out


class _Wrench(_Collector):
    def __init__(self) -> None:
        super().__init__()
        self.tau: list[float] = []

    def add(self, msg: Any) -> None:
        super().add(msg)
        self.tau.append(msg.wrench.torque.y)

    def arrays(self) -> dict[str, np.ndarray]:
        return {**super().arrays(), "tau": np.array(self.tau, dtype=np.float64)}


class _Covariance:
    def __init__(self) -> None:
        self.P: list[np.ndarray] = []

    def add(self, msg: Any) -> None:
        self.P.append(msgs.covariance_from_array(msg))

    def arrays(self) -> dict[str, np.ndarray]:
        if not self.P:
            return {"P": np.zeros((0, len(msgs.STATE_NAMES), len(msgs.STATE_NAMES)))}
        return {"P": np.stack(self.P)}


class _Diagnostics(_Collector):
    def __init__(self) -> None:
        super().__init__()
        self.status: list[dict[str, Any]] = []

    def add(self, msg: Any) -> None:
        super().add(msg)
        self.status.append(msgs.diagnostics_to_dict(msg))

    def arrays(self) -> dict[str, Any]:
        level = [max((s["level"] for s in d.values()), default=0) for d in self.status]
        return {**super().arrays(), "level": np.array(level, dtype=np.int64), "status": self.status}


class _Nis(_Collector):
    def __init__(self) -> None:
        super().__init__()
        self.rows: list[tuple[float, float, float]] = []

    def add(self, msg: Any) -> None:
        super().add(msg)
        self.rows.append((msg.vector.x, msg.vector.y, msg.vector.z))

    def arrays(self) -> dict[str, np.ndarray]:
        a = np.array(self.rows, dtype=np.float64).reshape(-1, 3)
        return {**super().arrays(), "nis": a[:, 0], "rows": a[:, 1].astype(np.int64), "gated": a[:, 2] > 0}


class _Path:
    def __init__(self) -> None:
        self.poses = np.zeros((0, 3))

    def add(self, msg: Any) -> None:
        self.poses = msgs.path_to_array(msg)

    def arrays(self) -> dict[str, np.ndarray]:
        return {"poses": self.poses}


class _LogOnly:
    def add(self, msg: Any) -> None:
        pass

    def arrays(self) -> dict[str, np.ndarray]:
        return {}


_COLLECTORS: dict[str, Any] = {
    "/clock": _Clock,
    "/odom": _Odometry,
    "/reference": _Odometry,
    "/slip_ukf/odom": _Odometry,
    "/ground_truth/odom": _Odometry,
    "/joint_states": lambda: _Joints({"omega": "velocity"}, extra={"torso": (msgs.TORSO_JOINT, "position")}),
    "/wheel_left/torque": _Wrench,
    "/wheel_right/torque": _Wrench,
    "/slip_ukf/applied_torque": lambda: _Joints({"tau": "effort"}),  # the plant's (robot_msgs.applied_torque)
    "/reference_path": _Path,
    "/slip_ukf/slip": lambda: _Joints({"i": "position", "var": "velocity"}),
    "/slip_ukf/joint_states": lambda: _Joints({"omega": "velocity"}),
    "/slip_ukf/covariance": _Covariance,
    "/ground_truth/slip": lambda: _Joints({"i": "position"}),
    "/ground_truth/joint_states": lambda: _Joints({"omega": "velocity", "slip_velocity": "effort"}),
    "/diagnostics": _Diagnostics,
    msgs.RUN_CONTROL: _Diagnostics,
    "/slip_ukf/step_status": _Diagnostics,
    "/slip_ukf/nis": _Nis,
}


def read_series(path: str | Path, topics: Iterable[str] | None = None, reader: str = "scan") -> BagSeries:
    """Numpy time series of a run (see :class:`BagSeries` for the arrays per topic).

    Topics of :data:`slip_ukf_ros.wire.msgs.TOPICS` absent from the file are present with zero-length
    arrays and count 0 (so :func:`require_topics` can name them). ``reader`` as in
    :func:`open_messages` (default the faster scan). A truncated file gives one
    :class:`TruncatedBagWarning` and ``truncated=True``.
    """
    path = Path(path)
    wanted = None if topics is None else set(topics)
    cols: dict[str, Any] = {}
    log_t: dict[str, list[int]] = {}
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", TruncatedBagWarning)
        for topic, t_ns, msg in open_messages(path, wanted, reader=reader):
            col = cols.get(topic)
            if col is None:
                col = cols[topic] = _COLLECTORS.get(topic, _LogOnly)()
                log_t[topic] = []
            col.add(msg)
            log_t[topic].append(t_ns)
    truncated = False
    for w in caught:  # re-issue: the truncation warning once, from here
        if issubclass(w.category, TruncatedBagWarning):
            truncated = True
            warnings.warn(str(w.message), TruncatedBagWarning, stacklevel=2)
        else:
            warnings.warn_explicit(w.message, w.category, w.filename, w.lineno)

    names = set(msgs.TOPICS) | set(cols)
    if wanted is not None:
        names &= wanted
    series: dict[str, dict[str, Any]] = {}
    counts: dict[str, int] = {}
    for topic in sorted(names):
        col = cols.get(topic) or _COLLECTORS.get(topic, _LogOnly)()
        t_log = np.array(log_t.get(topic, []), dtype=np.int64) * 1e-9
        out = {"t_log": t_log, **col.arrays()}
        out.setdefault("t", t_log)
        series[topic] = out
        counts[topic] = len(t_log)
    return BagSeries(path, series, counts, truncated)


def require_topics(series: BagSeries, topics: Iterable[str]) -> None:
    """Raise :class:`BagError` naming every topic of ``topics`` with no message in ``series``."""
    missing = [t for t in topics if series.counts.get(t, 0) == 0]
    if missing:
        raise BagError(f"{series.path}: missing required topics: {', '.join(missing)}")


def collector(topic: str) -> Any:
    """A fresh collector of ``topic``'s messages (``add(msg)``, then ``arrays()``; topics we do not
    decode collect nothing)."""
    return _COLLECTORS.get(topic, _LogOnly)()
