"""The estimator node's fused inputs (``estimator.odom0``, ``imu0``, ``pose0``; core/fusion_inputs.py).

:func:`attach` is the estimator node's one hook: without declared inputs it returns None and the
node is today's 7-state estimator. With them:

- the filter is the fusion UKF (:func:`new_filter`, called by the node's ``new_filter``), the
  node runs asynchronously (every message a filter step at its own stamp; ``/odom``, today's
  pose topic, is not fused: declare a ``pose0`` for a pose), and the engine keeps at least
  :data:`MIN_HISTORY_S` of history so that a message older than the newest step (a late
  ``amcl_pose``, an IMU sample overtaken by ``joint_states``) rewinds and replays the filter;
- each declared topic is subscribed reliable, keep-all (as ``joint_states``: a keep-last reader
  that falls behind drops what it has not taken; a best-effort reader lost 3 of 4 IMU messages
  under load); a driver that publishes best-effort (many IMU drivers) needs the
  parameter ``qos_overrides./base_imu.subscription.reliability: best_effort`` (rclpy's QoS
  overrides, declared for these subscriptions); its messages become measurements
  (:func:`~slip_ukf_ros.core.fusion_inputs.to_measurement`: the components declared, the
  message's covariance or the override, the documented floor for an all-zero one, the input's
  NIS gate);
- messages are stepped in stamp order across topics (nodes/estimator_order.py): a message older
  than the newest step is in the estimate by rewinding (``merged_late``), every other message
  gets its own estimate;
- ``slip_ukf/stall`` (diagnostic_msgs/DiagnosticArray, on every change) says which wheel is stalled
  and whether the base is immobilized (core/fusion_outputs.py); the 1 Hz diagnostics carry those
  flags, the slip combinations the inputs observe and each input's counts.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.qos_overriding_options import QoSOverridingOptions

from slip_ukf_ros.compose.factory import make_ukf
from slip_ukf_ros.compose.fusion_sim import make_fusion_step
from slip_ukf_ros.core.engine import Measurement, Step
from slip_ukf_ros.core.fusion_inputs import InputSpec, inputs_from_config, to_measurement
from slip_ukf_ros.core.fusion_loop import FusionView
from slip_ukf_ros.core.fusion_outputs import ImmobilizationDetector, SlipObservability
from slip_ukf_ros.core.model import RobotParams
from slip_ukf_ros.nodes.estimator_order import StampOrder
from slip_ukf_ros.wire import msgs, robot_msgs

MIN_HISTORY_S = 1.0
STALL_TOPIC = "/slip_ukf/stall"
_DIAG = "diagnostic_msgs/msg/DiagnosticArray"
_KIND = {"odom0": "encoder_odom", "imu0": "imu", "pose0": "loc_pose"}
_TYPE = {
    "odom0": "nav_msgs/msg/Odometry",
    "imu0": "sensor_msgs/msg/Imu",
    "pose0": "geometry_msgs/msg/PoseWithCovarianceStamped",
}
INPUT_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_ALL,
    depth=1000,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
)


def new_filter(config: Any, section: dict[str, Any], params: RobotParams, rng: np.random.Generator) -> Any:
    """The node's filter: today's (:func:`~slip_ukf_ros.compose.factory.make_ukf`) without declared inputs,
    else the fusion UKF, its seven states started as the 7-state filter's (the same stream)."""
    ukf = make_ukf(section, params, rng)
    inputs = inputs_from_config(section)
    if not inputs:
        return ukf
    x0 = ukf.x
    return make_fusion_step(config, params, np.asarray(x0, dtype=float), inputs).filter


class FusedInputs:
    """The declared inputs of one estimator node (see the module docstring)."""

    def __init__(self, node: Any, inputs: list[InputSpec]) -> None:
        self.node, self.inputs = node, inputs
        node.paired = False
        engine = node.engine
        if engine.history_ns < MIN_HISTORY_S * 1e9:
            engine.history_ns = int(MIN_HISTORY_S * 1e9)
            engine.reset(node.ukf.batch)
        for spec in inputs:
            self._subscribe(spec)
        section = node.section
        self.stall = ImmobilizationDetector(section["stall_slip"], section["stall_window"])
        P0 = np.diag(section["p0_diag"])[5:7, 5:7]
        self.observability = SlipObservability(P0, np.diag(section["q_diag"])[5:7, 5:7])
        pub = node.create_publisher(node._rclpy_types(_DIAG), msgs.relative(STALL_TOPIC), 10)
        node._pubs[STALL_TOPIC] = pub
        node.published.setdefault(STALL_TOPIC, 0)
        self._flags: dict[str, bool] | None = None
        self.order = StampOrder(node)

    def _subscribe(self, spec: InputSpec) -> None:
        node = self.node
        deser = node._decoder(node.T.typestore, _TYPE[spec.name])
        node.T.typestore.get_msgdef(_TYPE[spec.name])

        def handler(raw: bytes) -> None:
            if not node.finishing:
                self.on_message(spec, deser(raw))

        topic = spec.topic if spec.topic.startswith("/") else "/" + spec.topic
        if node.trace is not None:  # SLIP_UKF_TRACE_DIR (nodes/trace.py): arrivals on the node's clock
            handler = node.trace.wrap(topic, handler)
        node.create_subscription(
            node._rclpy_types(_TYPE[spec.name]),
            msgs.relative(topic),
            handler,
            INPUT_QOS,
            raw=True,
            qos_overriding_options=QoSOverridingOptions.with_default_policies(),
        )

    def on_message(self, spec: InputSpec, msg: Any) -> None:
        """One message of a declared input: a measurement at its stamp, then the engine's queue."""
        node = self.node
        node.resolve_source()
        node.running = True
        node.last_rx = time.monotonic()  # sensor_timeout: any input counts (a late pose's stamp does not)
        reading = robot_msgs.reading_from_message(_KIND[spec.name], msg)
        m = to_measurement(spec, reading, node.ukf.params)
        if m is None:
            node.count["rejected_nonfinite"] += 1
            return
        if np.isfinite(spec.rejection_threshold):
            m = Measurement(m.stamp_ns, m.rows, m.values, None, m.cov, spec.rejection_threshold**2)
        node.engine.add(m)
        if spec.name != "pose0":
            node.rx_stamp = max(m.stamp_ns, node.rx_stamp)
        self.order.queued(spec.name, m.stamp_ns)

    def on_step(self, result: Step) -> None:
        """After each published step: the stall flags (``slip_ukf/stall`` when they change) and the
        predictions the slips' no-information covariance grows by."""
        node = self.node
        self.observability.advance(result.predictions)
        flags = self.stall.update(result.params, result.stamp_ns, result.x[0, :7])
        if flags != self._flags:
            self._flags = flags
            level = 1 if flags["base"] or flags["left"] or flags["right"] else 0
            text = "immobilized" if flags["base"] else ("wheel stalled" if level else "moving")
            values = {
                "left_stalled": int(flags["left"]),
                "right_stalled": int(flags["right"]),
                "immobilized": int(flags["base"]),
                "i_L": float(result.x[0, 5]),
                "i_R": float(result.x[0, 6]),
            }
            node.send(STALL_TOPIC, node.wire.diagnostics(result.stamp_ns * 1e-9, node.NAME, level, text, values))

    def figures(self) -> dict[str, Any]:
        """For the 1 Hz diagnostics: observed slip combinations, variance ratios, stall flags, counts."""
        P = self.node.ukf.batch.P[0, 5:7, 5:7]
        ratios = self.observability.ratios(P)
        out: dict[str, Any] = {"slip_observed": ", ".join(self.observability.observed(P)) or "none"}
        out.update({f"slip_variance_ratio[{k}]": v for k, v in ratios.items()})
        flags = self.stall.flags
        out.update(
            {
                "left_stalled": int(flags["left"]),
                "right_stalled": int(flags["right"]),
                "immobilized": int(flags["base"]),
                "immobilized_events": self.stall.raised,
            }
        )
        for spec in self.inputs:
            out.update({f"{spec.name}_{k}": v for k, v in spec.counts.items()})
        out.update(self.order.figures())
        return out


def is_fused(filt: Any) -> bool:
    """The node's filter is the fusion UKF (inputs are declared)."""
    return isinstance(filt, FusionView)


def attach(node: Any) -> FusedInputs | None:
    """The node's fused inputs (None: none declared, today's estimator)."""
    inputs = inputs_from_config(node.section)
    if not inputs:
        return None
    if not isinstance(node.ukf, FusionView):
        raise ValueError("estimator: fused inputs declared but the filter is not the fusion UKF")
    fused = FusedInputs(node, inputs)
    publish_step, summary = node.publish_step, node.summary

    def publish_step_and_stall(result: Step, tic: float, repairs: int) -> None:
        publish_step(result, tic, repairs)
        fused.on_step(result)

    def summary_with_fusion() -> tuple[int, str, dict[str, Any]]:
        level, text, values = summary()
        return level, text, {**values, **fused.figures()}

    add_async, poll, spin_timeout, check_sensors = node.add_async, node.poll, node.spin_timeout, node.check_sensors

    def add_async_in_order(stamp: int, part: str, value: Any, process: bool = True, counted: bool = False) -> None:
        add_async(stamp, part, value, process=False, counted=counted)  # queued: StampOrder steps it
        if value is not None:
            fused.order.queued("joint_states" if part == "omega" else part, stamp)

    def poll_in_order() -> None:
        fused.order.poll()
        poll()

    final_values = node.final_values
    node.final_values = lambda: {**final_values(), **fused.figures()}
    node.publish_step, node.summary = publish_step_and_stall, summary_with_fusion  # the node's hooks
    node.add_async, node.poll = add_async_in_order, poll_in_order
    node.check_sensors = lambda: check_sensors() if node.silent or fused.order.silent() else None
    node.spin_timeout = lambda: fused.order.spin_timeout(spin_timeout())
    return fused
