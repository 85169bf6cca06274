"""What every node shares: parameters from the schema, raw (CDR) messaging, readiness, shutdown.

Parameters
    Each node declares every parameter of :func:`slip_ukf_ros.config.schema_for` (its section and
    the shared ``/**`` ones) with a :class:`ParameterDescriptor` (description, allowed range as
    ``additional_constraints``, ``FloatingPointRange``/``IntegerRange`` where a bound is finite,
    read-only). Overrides from ``--params-file`` are checked with :func:`config.check_value`
    *before* they are declared (so ``times: [0, 20]`` written with integers is accepted as for
    ``slip-ukf-sim``) and an unknown parameter in the node's section is an error, as in
    ``slip-ukf-sim``. :func:`node_config` turns the declared values into a validated
    :class:`~slip_ukf_ros.config.Config` (cross-parameter checks included), so the node builds its
    core objects with the same :mod:`slip_ukf_ros.factory` calls as the in-process simulator.

Messages
    Nodes build messages with :mod:`slip_ukf_ros.msgs` using the rosbags resolver, serialise them
    with the rosbags typestore and publish the CDR bytes; subscriptions are ``raw=True`` and are
    deserialised with the same typestore. This is 2-3x cheaper than rclpy message objects here
    (Odometry: 100 µs instead of 250 µs build + publish) and keeps one field mapping.

Run protocol (see the README's node section)
    ready    a node whose publishers and subscriptions all have their peers matched publishes a
             ``/diagnostics`` status (name = node name, message ``ready``) every 0.5 s (wall)
             until its first step input arrives; the plant starts stepping once it has the ready
             status of estimator, controller, trajectory and recorder and its own endpoints are
             matched.
    end      the plant publishes its final status once the torques of the last step arrived;
             every other node running on sim time (``use_sim_time``: the launcher's lock-step suite,
             a replay) does so when it notices that ``/clock`` has no publisher any more; on
             the wall clock (a real robot) losing ``/clock`` ends nothing.
             A final status (message ``final``) carries ``published:<topic>`` = the messages the
             node published on each topic, this final one included. The node then stays until
             the recorder confirms (its status ``recorded``, value ``nodes``) that every one of
             them is in the bag, and exits 0: a DDS reader drops what it has not yet taken when
             the writer leaves, and the recorder may be thousands of messages behind the loop.
             Without a recorder in the graph the node leaves at once.
    stop     SIGINT/SIGTERM: the node stops taking step inputs, publishes its final status (reason
             ``interrupted (SIGINT)``) and waits, as at the end, for the recorder to confirm it
             (at most :data:`INTERRUPT_RECORDED_TIMEOUT`), then exits 0; a second signal leaves at
             once. An exception in a callback (a bug) is logged with its traceback, the final
             status (reason ``error: ...``) is published and confirmed the same way, exit 1. So
             an interrupted or failed run leaves a bag that holds every message published.

Spinning uses :func:`rclpy.experimental.EventsExecutor` with ``spin_once`` in the main thread
(DESIGN.md: shutting it down from another thread hangs); rclpy's own signal handlers are off and
SIGINT/SIGTERM set a flag checked between events; shutdown is ``rclpy.try_shutdown()`` first.
"""

from __future__ import annotations

import copy
import difflib
import json
import math
import signal
import struct
import sys
import time
from collections.abc import Callable
from typing import Any

import numpy as np
import rclpy
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from slip_ukf_ros import config as cfg
from slip_ukf_ros import msgs, robot_msgs
from slip_ukf_ros.analysis.model_tracker import ModelTracker, body_twist  # noqa: F401 - the nodes' names for them
from slip_ukf_ros.config import Config, ConfigError

#: every step topic: reliable, keep-all (nothing dropped, a slow reader slows the writer instead)
STEP_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_ALL, depth=1000, reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
)
#: /reference_path: latched for late joiners
LATCHED_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST, depth=1, reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.TRANSIENT_LOCAL,
)
LATCHED_TOPICS = ("/reference_path",)

READY_PERIOD = 0.5  # s (wall) between repeated 'ready' announcements
POLL_PERIOD = 0.02  # s (wall) between graph/readiness checks
DRAIN_TIME = 0.2  # s (wall) of spinning between 'plant gone' and the final status
ACK_TIMEOUT = 5.0  # s (wall) to wait for subscribers to acknowledge at the end
RECORDED_TIMEOUT = 60.0  # s (wall) to wait for the recorder to confirm a node's messages are in the bag
INTERRUPT_RECORDED_TIMEOUT = 4.0  # s (wall): the same after SIGINT/SIGTERM (shorter than the launcher's STOP_GRACE)
RECORDED_MESSAGE = "recorded"  # the recorder's status message naming the nodes fully recorded
PUBLISH_RETRY_TIME = 30.0  # s (wall) a publish may be retried while a reader is full
RUN_NODES = ("estimator", "controller", "trajectory", "recorder")  # the plant waits for these
UP_LINE = "up: waiting for peers"  # printed once a node spins (tests and the launcher wait for it)
START_LINE = "all nodes matched, stepping"  # printed by the plant when the run starts

_PTYPE = {
    "float": Parameter.Type.DOUBLE,
    "int": Parameter.Type.INTEGER,
    "bool": Parameter.Type.BOOL,
    "str": Parameter.Type.STRING,
    "floats": Parameter.Type.DOUBLE_ARRAY,
    "ints": Parameter.Type.INTEGER_ARRAY,
}
_FMAX = sys.float_info.max
_IMAX = 2**63 - 1


_STAMP_LE, _STAMP_BE = struct.Struct("<iI"), struct.Struct(">iI")


def cdr_stamp_ns(raw: bytes) -> int:
    """Header stamp (or Clock value) of a CDR message whose first field is a Time: ns."""
    sec, nsec = (_STAMP_LE if raw[1] == 1 else _STAMP_BE).unpack_from(raw, 4)
    return sec * 1_000_000_000 + nsec


def qos_for(topic: str) -> QoSProfile:
    return LATCHED_QOS if topic in LATCHED_TOPICS else STEP_QOS


# --------------------------------------------------------------------------- parameters


def descriptor_for(name: str, spec: cfg.Spec) -> ParameterDescriptor:
    """Descriptor of one schema parameter: description, constraints text, range, read-only."""
    d = ParameterDescriptor(
        name=name, type=_PTYPE[spec.kind].value, description=spec.doc, read_only=True,
        additional_constraints=f"allowed: {cfg._range_text(spec)}" + (f", {spec.length} values" if spec.length else ""),
    )
    finite = math.isfinite(spec.lo) or math.isfinite(spec.hi)
    if spec.kind == "float" and finite:
        d.floating_point_range = [FloatingPointRange(
            from_value=spec.lo if math.isfinite(spec.lo) else -_FMAX,
            to_value=spec.hi if math.isfinite(spec.hi) else _FMAX, step=0.0,
        )]
    elif spec.kind == "int" and finite:
        d.integer_range = [IntegerRange(
            from_value=int(spec.lo) if math.isfinite(spec.lo) else -_IMAX,
            to_value=int(spec.hi) if math.isfinite(spec.hi) else _IMAX, step=1,
        )]
    return d


def _plain(value: Any) -> Any:
    """rclpy parameter value → plain Python (arrays as lists)."""
    if isinstance(value, (str, bytes, bool, int, float)) or value is None:
        return value
    return list(value)


def _typed(spec: cfg.Spec, value: Any) -> Any:
    if spec.kind == "floats":
        return [float(v) for v in value]
    if spec.kind == "ints":
        return [int(v) for v in value]
    return value


def declare_schema_parameters(node: Node, kind: str) -> dict[str, Any]:
    """Declare the schema parameters of node ``kind`` (overrides validated first); return their values.

    The schema is that of the node's kind, whatever the node is named at run time (rcl gives it the
    overrides of every matching section: ``NAME:``, ``/NS/NAME:``, ``/**/NAME:``, ``/**:``).
    Raises :class:`ConfigError` (one line, naming ``NODE.PARAM`` with the runtime name) for an
    unknown parameter or a value outside its allowed range.
    """
    name = node.get_name()
    schema = cfg.schema_for(kind)
    overrides: dict[str, Parameter] = node._parameter_overrides  # rclpy: params-file/CLI values
    for key in overrides:
        if key not in schema and key != "use_sim_time" and not key.startswith("qos_overrides."):
            match = difflib.get_close_matches(key, list(schema), n=1, cutoff=0.5)
            hint = f" (did you mean '{match[0]}'?)" if match else ""
            raise ConfigError(f"unknown parameter '{name}.{key}'{hint}")
    values: dict[str, Any] = {}
    for pname, spec in schema.items():
        if pname == "use_sim_time":  # declared by rclpy's Node itself
            continue
        if pname in overrides:
            given = overrides[pname]
            raw = _plain(given.value)
            if given.type_ == Parameter.Type.NOT_SET and spec.kind in ("floats", "ints"):
                raw = []  # an empty YAML list has no type in rcl
            value = _typed(spec, cfg.check_value(f"{name}.{pname}", spec, raw))
            overrides[pname] = Parameter(pname, _PTYPE[spec.kind], value)
        else:
            value = _typed(spec, copy.deepcopy(spec.default))
        default = _PTYPE[spec.kind] if isinstance(value, list) and not value else value
        node.declare_parameter(pname, default, descriptor_for(pname, spec))
        got = node.get_parameter_or(pname, Parameter(pname, value=None)).value
        values[pname] = value if got is None else _typed(spec, _plain(got))
    if "use_sim_time" not in overrides:  # the schema's default (false, as in ROS; the launcher sets true)
        default = bool(cfg.SHARED_SCHEMA["use_sim_time"].default)
        node.set_parameters([Parameter("use_sim_time", Parameter.Type.BOOL, default)])
    values["use_sim_time"] = bool(node.get_parameter("use_sim_time").value)
    return values


def node_config(name: str, values: dict[str, Any]) -> Config:
    """A validated :class:`Config` seen from node ``name``: its values, defaults elsewhere."""
    shared = {k: copy.deepcopy(s.default) for k, s in cfg.SHARED_SCHEMA.items()}
    own = {}
    for k, v in values.items():
        (shared if k in cfg.SHARED_SCHEMA else own)[k] = v
    nodes = {n: {**shared, **{k: copy.deepcopy(s.default) for k, s in cfg.NODE_SCHEMA[n].items()}} for n in cfg.NODES}
    nodes[name].update(own)
    config = Config(shared=shared, nodes=nodes, source=f"node '{name}' parameters")
    cfg.check_consistency(config)
    cfg.check_files(config)
    return config


# --------------------------------------------------------------------------- model parameters


def percentiles_ms(samples_s: list[float]) -> dict[str, float]:
    """median / p99 / max of wall-time samples (s) in ms; NaN when empty."""
    if not samples_s:
        return {"median": math.nan, "p99": math.nan, "max": math.nan}
    a = np.asarray(samples_s) * 1e3
    return {"median": float(np.median(a)), "p99": float(np.percentile(a, 99)), "max": float(a.max())}


# --------------------------------------------------------------------------- the node base


class SlipNode(Node):
    """Base of the five nodes: parameters, raw publishers/subscriptions, readiness, the end."""

    NAME = ""
    #: step inputs are ignored once the node is finishing (its final status counts are final)
    GUARD_INPUTS = True

    def __init__(self) -> None:
        super().__init__(self.NAME)
        self.params = declare_schema_parameters(self, self.NAME)
        self.config = node_config(self.NAME, self.params)
        self.shared = self.config.shared
        self.section = self.config.node(self.NAME)
        self.dt = float(self.shared["dt"])
        self.joints = (str(self.shared["left_wheel_joint"]), str(self.shared["right_wheel_joint"]))
        self.frames = {"frame": str(self.shared["odom_frame_id"]), "child": str(self.shared["base_frame_id"])}
        self.T = msgs.rosbags_resolver()
        self._ser = self.T.typestore.serialize_cdr
        self._deser = self.T.typestore.deserialize_cdr
        self._rclpy_types = msgs.rclpy_resolver()
        self.published: dict[str, int] = {}
        self._pubs: dict[str, Any] = {}
        self._want_subscribers: dict[str, int] = {}
        self._subs: dict[str, Any] = {}
        self._want_publishers: dict[str, int] = {}
        self.done = False
        self.finishing = False
        self._recorded_deadline = math.inf
        self.publish_retries = 0
        self.exit_code = 0
        self.stop_reason: str | None = None  # set by a signal or a failure: step inputs are ignored
        self.ready = False
        self.running = False  # the first step input arrived
        self._ready_sent = -math.inf
        self._next_poll = 0.0
        self._plant_seen = False
        self._finish_at: float | None = None
        self.log = self.get_logger()
        self.clock_topic = self.resolve_topic_name(msgs.relative("/clock"))  # remaps applied
        # recorder and plant read the statuses (the plant only until the run starts)
        self.publisher("/diagnostics", subscribers=2)

    # ---- endpoints
    def publisher(self, topic: str, subscribers: int = 1) -> Any:
        """Raw publisher of ``topic`` (type from msgs.TOPICS); readiness wants ``subscribers``."""
        typename = robot_msgs.topic_type(topic)
        self.T.typestore.get_msgdef(typename)  # generate the serialiser now, not at step 0
        pub = self.create_publisher(self._rclpy_types(typename), msgs.relative(topic), qos_for(topic))
        self._pubs[topic] = pub
        self._want_subscribers[topic] = subscribers
        self.published.setdefault(topic, 0)
        return pub

    def subscribe(
        self, topic: str, callback: Callable[[Any], None], publishers: int = 1, decode: bool = True,
        qos: QoSProfile | None = None,
    ) -> Any:
        """Raw subscription; ``callback`` gets the rosbags-deserialised message (or the bytes)."""
        typename = msgs.TOPICS[topic]
        self.T.typestore.get_msgdef(typename)  # generate the deserialiser now, not at step 0
        guard = self.GUARD_INPUTS and topic != "/diagnostics"
        if decode:
            deser = self._deser

            def handler(raw: bytes) -> None:
                if guard and self.finishing:
                    return  # the final status is out: nothing more is stepped or published
                callback(deser(raw, typename))
        elif guard:
            def handler(raw: bytes) -> None:
                if not self.finishing:
                    callback(raw)
        else:
            handler = callback
        sub = self.create_subscription(
            self._rclpy_types(typename), msgs.relative(topic), handler, qos or qos_for(topic), raw=True
        )
        self._subs[topic] = sub
        self._want_publishers[topic] = publishers
        return sub

    def unsubscribe(self, topic: str) -> None:
        sub = self._subs.pop(topic, None)
        self._want_publishers.pop(topic, None)
        if sub is not None:
            self.destroy_subscription(sub)

    def send(self, topic: str, msg: Any) -> None:
        """Serialise a rosbags-typed message and publish the CDR bytes; count it.

        A keep-all reader that is far behind (10,000 unread samples in Fast DDS) makes ``publish``
        fail after blocking 100 ms: the message is then offered again (backpressure, counted in
        ``publish_retries``) for up to :data:`PUBLISH_RETRY_TIME` before the error is raised.
        """
        data = bytes(self._ser(msg, robot_msgs.topic_type(topic)))
        pub = self._pubs[topic]
        try:
            pub.publish(data)
        except RuntimeError:
            deadline = time.monotonic() + PUBLISH_RETRY_TIME
            while True:
                self.publish_retries += 1
                time.sleep(0.01)
                try:
                    pub.publish(data)
                    break
                except RuntimeError:
                    if time.monotonic() > deadline:
                        raise
        self.published[topic] += 1

    def diagnose(self, t: float, level: int, message: str, values: dict[str, Any] | None = None) -> None:
        """One /diagnostics status named after this node, stamped ``t`` (sim time, s)."""
        self.send("/diagnostics", msgs.diagnostics(self.T, t, self.NAME, level, message, values))

    def endpoints_matched(self) -> bool:
        for topic, n in self._want_subscribers.items():
            if self._pubs[topic].get_subscription_count() < n:
                return False
        for topic, n in self._want_publishers.items():
            if self._subs[topic].get_publisher_count() < n:
                return False
        return True

    def unmatched(self) -> list[str]:
        """What readiness still waits for (for logs)."""
        out = []
        for topic, n in self._want_subscribers.items():
            got = self._pubs[topic].get_subscription_count()
            if got < n:
                out.append(f"{topic} subscribers {got}/{n}")
        for topic, n in self._want_publishers.items():
            got = self._subs[topic].get_publisher_count()
            if got < n:
                out.append(f"{topic} publishers {got}/{n}")
        return out

    # ---- life cycle hooks
    def sim_time(self) -> float:
        """Latest sim time seen (s) for stamping statuses outside a step; subclasses refine."""
        return 0.0

    def on_ready(self) -> None:
        """Called once when every endpoint is matched."""

    def final_values(self) -> dict[str, Any]:
        """Node-specific figures for the final status."""
        return {}

    def spin_timeout(self) -> float:
        return 0.05

    def poll(self) -> None:
        """Wall-clock duties between events: readiness, 'plant gone', the end."""
        now = time.monotonic()
        if now < self._next_poll:
            return
        self._next_poll = now + POLL_PERIOD
        if self.finishing:
            if not self.done and now > self._recorded_deadline:
                self.log.warning(f"the recorder did not confirm within {RECORDED_TIMEOUT:g} s; leaving")
                self.done = True
            return
        self.on_poll(now)

    def on_poll(self, now: float) -> None:
        if not self.running and self.endpoints_matched():
            if not self.ready:
                self.ready = True
                self.on_ready()
            if now - self._ready_sent >= READY_PERIOD:
                self._ready_sent = now
                self.diagnose(self.sim_time(), 0, "ready", {"node": self.NAME})
        if self._finish_at is None and self.params["use_sim_time"]:  # lock-step: the plant's /clock ends the run
            if self.count_publishers(self.clock_topic) > 0:
                self._plant_seen = True
            elif self._plant_seen:
                self._finish_at = now + DRAIN_TIME
        elif self._finish_at is not None and now >= self._finish_at:
            self.finish("plant finished")

    def finish(self, reason: str, recorded_timeout: float = RECORDED_TIMEOUT) -> None:
        """Publish the final status; end the spin loop once the recorder has everything."""
        if self.finishing:
            return
        self.finishing = True
        self.publish_final(reason)
        if ("recorder", self.get_namespace()) in self.get_node_names_and_namespaces():
            self._recorded_deadline = time.monotonic() + recorded_timeout
            self.subscribe("/diagnostics", self._on_recorded, publishers=0, decode=False)
        else:
            self.done = True

    def interrupt(self, reason: str) -> None:
        """SIGINT/SIGTERM (``reason`` names it) or a failure: stop stepping, publish the final
        status, wait for the recorder as at the end (a shorter while)."""
        self.stop_reason = self.stop_reason or reason
        self.finish(reason, INTERRUPT_RECORDED_TIMEOUT)

    def fail(self, message: str, values: dict[str, Any] | None = None) -> None:
        """A fault that ends this node's run: ERROR status, then :meth:`interrupt`; exit 1."""
        self.log.error(message)
        self.exit_code = 1
        if not self.finishing:
            self.diagnose(self.sim_time(), 2, message, values)
        self.interrupt(f"error: {message}")

    def publish_final(self, reason: str) -> None:
        """The final status (figures and published counts); waits for the DDS acknowledgements."""
        values = {"reason": reason, "publish_retries": self.publish_retries, **self.final_values()}
        counts = dict(self.published)
        counts["/diagnostics"] += 1  # this final status
        values.update({f"published:{k}": v for k, v in counts.items()})
        self.diagnose(self.sim_time(), 0, "final", values)
        self.wait_acked()
        self.log.info(f"{reason}; published {counts}")
        self.log.info(f"final values {json.dumps(values, default=str)}")  # for metrics.json without a recorder

    def _on_recorded(self, raw: bytes) -> None:
        if RECORDED_MESSAGE.encode() not in raw:  # cheap filter before decoding
            return
        for s in self._deser(raw, msgs.TOPICS["/diagnostics"]).status:
            if s.name == "recorder" and s.message == RECORDED_MESSAGE:
                nodes = next((kv.value for kv in s.values if kv.key == "nodes"), "")
                if self.NAME in nodes.split(","):
                    self.done = True

    def wait_acked(self, timeout: float = ACK_TIMEOUT) -> None:
        deadline = time.monotonic() + timeout
        for pub in self._pubs.values():
            left = max(0.0, deadline - time.monotonic())
            pub.wait_for_all_acked(Duration(nanoseconds=int(left * 1e9)))

    def close(self) -> None:
        """Release resources (bag, physics) before the process exits."""


# --------------------------------------------------------------------------- scheduling

SCHED_ENV = "SLIP_UKF_SCHED"  # 'fifo' or 'fifo-low', set by slip-ukf-launch --scheduling realtime
FIFO_PRIORITY = {"fifo": 10, "fifo-low": 5}


def apply_scheduling(policy: str | None) -> str:
    """Scheduling of this process after start-up (imports ran at normal priority); returns it.

    ``fifo`` / ``fifo-low``: every thread (rclpy's and Fast DDS's) SCHED_FIFO at priority 10 / 5
    (needs root or CAP_SYS_NICE; otherwise left as it is): a message wakes its reader at once and
    other load on the machine cannot starve the nodes. The launcher gives the recorder the same
    priority as the loop in lock-step (measured on 2 cores: below the loop it falls thousands of
    messages behind, its full keep-all queues then block the publishers and steps are missed)
    and the lower one in free-run (the loop leaves most of the CPU idle, and the recorder's
    bursts no longer delay a torque: p99 latency 2.7 instead of 5.9 ms). Anything else: unchanged.
    """
    import os

    if policy not in FIFO_PRIORITY:
        return "normal"
    try:
        for tid in os.listdir("/proc/self/task"):
            os.sched_setscheduler(int(tid), os.SCHED_FIFO, os.sched_param(FIFO_PRIORITY[policy]))
    except (OSError, AttributeError):
        return "normal (no permission for SCHED_FIFO)"
    return f"SCHED_FIFO {FIFO_PRIORITY[policy]}"


# --------------------------------------------------------------------------- main


def _params_file_error(args: list[str]) -> str | None:
    """Our one-line message for a ``--params-file`` we cannot read (before rcl parses it and
    logs its own multi-line error); sections of other nodes are left to rcl, which ignores them."""
    ros = args[args.index("--ros-args"):] if "--ros-args" in args else []
    for path in [ros[k + 1] for k, a in enumerate(ros[:-1]) if a == "--params-file"]:
        try:
            cfg.read_param_file(path)
        except ConfigError as err:
            if "unknown section" not in str(err):
                return str(err).splitlines()[0]
    return None


def _init_error(exc: Exception, args: list[str]) -> str:
    """One line for an rcl initialisation failure (bad ``--ros-args``, unreadable params file)."""
    text = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
    return _params_file_error(args) or text.split(", at /")[0]  # rcl appends the C source locations


def run(node_cls: type[SlipNode], args: list[str] | None = None) -> int:
    """init / spin / shutdown of one node; returns the process exit status.

    0 after a completed run or SIGINT/SIGTERM (final status published and recorded, see the
    module notes); 1 after a failure (an exception, a plant blow-up); 2 for a parameter error or
    an unreadable parameter file (one line on stderr, no traceback).
    """
    import traceback

    from rclpy.experimental import EventsExecutor
    from rclpy.signals import SignalHandlerOptions

    argv = sys.argv if args is None else args
    name = node_cls.NAME
    bad_file = _params_file_error(list(argv))
    if bad_file is not None:
        print(f"{name}: error: {bad_file}", file=sys.stderr)
        return 2
    try:
        rclpy.init(args=argv, signal_handler_options=SignalHandlerOptions.NO)
    except Exception as exc:  # noqa: BLE001 - rcl reports argument and params-file errors as RCLError
        print(f"{name}: error: {_init_error(exc, list(argv))}", file=sys.stderr)
        return 2
    stop: list[int] = []

    def on_signal(signum: int, _frame: Any) -> None:
        stop.append(signum)

    previous = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        node = node_cls()
    except (ConfigError, ValueError) as exc:
        print(f"{name}: error: {str(exc).splitlines()[0] if str(exc) else type(exc).__name__}", file=sys.stderr)
        rclpy.try_shutdown()
        for s, h in previous.items():
            signal.signal(s, h)
        return 2
    executor = EventsExecutor()
    executor.add_node(node)
    import os

    sched = apply_scheduling(os.environ.get(SCHED_ENV))
    print(f"{name}: {UP_LINE} (scheduling: {sched})", flush=True)
    handled = 0
    errors = 0
    try:
        while not node.done and rclpy.ok():
            if len(stop) > handled:
                handled = len(stop)
                signame = signal.Signals(stop[-1]).name
                if handled > 1:
                    print(f"{name}: {signame} again, leaving now", flush=True)
                    break
                print(f"{name}: {signame}, shutting down", flush=True)
                node.interrupt(f"interrupted ({signame})")
                continue
            try:
                executor.spin_once(timeout_sec=node.spin_timeout())
                node.poll()
            except Exception as exc:  # noqa: BLE001 - a bug: log it, leave a complete bag, exit 1
                errors += 1
                traceback.print_exc()
                if errors > 1 or node.finishing:
                    node.exit_code = 1
                    break
                node.fail(f"{type(exc).__name__}: {' '.join(str(exc).split())}")
        return node.exit_code
    finally:
        try:
            node.close()
        finally:
            rclpy.try_shutdown()
            node.destroy_node()
            for s, h in previous.items():
                signal.signal(s, h)
