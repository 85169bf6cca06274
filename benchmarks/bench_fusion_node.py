"""The fused estimator node on S2: p99 latency from a message's arrival to
its slip estimate, and the node's CPU as a % of one core.

The estimator node runs alone with the README's S2 arguments (``imu0: base_imu``, ``pose0:
amcl_pose`` in ``map``, torques from the joint_states efforts). A feeder in this process
publishes, at their wall-clock times, the messages of an in-process E9 S2 run
(``params/e9_creep_incline_circle_s2.yaml``, the PyBullet creep plant): ``joint_states`` at 100 Hz
(measured wheel speeds, the applied torques as efforts, 3 ms after the step as a TIAGo's),
``base_imu`` at 200 Hz and ``amcl_pose`` at 5 Hz, 0.15 s after its stamp, each stamped on the
wall clock. Two best-effort readers per output stand in for the controller and a recorder (a reliable reader
in this busy process held the node's keep-all writers back).

- latency: the estimator's own trace (``SLIP_UKF_TRACE_DIR``, nodes/trace.py: CLOCK_MONOTONIC
  at the handler's entry and at each publish): for each input message, from its arrival to the
  first ``/slip_ukf/slip`` published after it whose stamp is at or past the message's (a late
  ``amcl_pose`` is in the next estimate, by rewinding);
- CPU: the node's utime + stime (``/proc/PID/stat``) over the feeding, divided by its wall time,
  and per message taken; on a loaded machine the node may get less than it needs and fall
  behind, so ``cpu_percent_at_the_stream_rate`` (CPU per message × the stream's 305 messages/s)
  is what it would take to keep up.

Targets: p99 ≤ 2 ms and ≤ 15 % of one core. Not a test: the figures depend on the
machine and its load (printed with the load average).

    python benchmarks/bench_fusion_node.py [--duration 20] [--keep DIR]
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import yaml

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "test"))
import ros_helpers  # noqa: E402 - the README's S2 arguments, shared with the test

ROOT = Path(__file__).resolve().parents[1]
S2 = ROOT / "params" / "e9_creep_incline_circle_s2.yaml"
S2_ARGS = ros_helpers.S2_ESTIMATOR_ARGS
OUTPUTS = (
    "/slip_ukf/odom",
    "/slip_ukf/joint_states",
    "/slip_ukf/slip",
    "/slip_ukf/covariance",
    "/slip_ukf/nis",
    "/slip_ukf/step_status",
)
INPUTS = ("/joint_states", "/base_imu", "/amcl_pose")
JS_OFFSET_NS = 3_000_000
READY_LINE = "endpoints matched: ready"


def messages(duration: float) -> tuple[list[tuple[int, int, str, bytes]], dict]:
    """``(arrival_ns, stamp_ns, topic, cdr)`` of an in-process E9 S2 run, by arrival, and its config."""
    from slip_ukf_ros.app.sim import run_experiment
    from slip_ukf_ros.base.config import load_config
    from slip_ukf_ros.wire import msgs, robot_msgs

    config = load_config(S2, [f"duration={duration}"])
    log, _ = run_experiment(config)
    T = msgs.rosbags_resolver()
    store = T.typestore
    out = []
    for reading in log.readings or []:
        if reading.kind in ("imu", "loc_pose"):
            topic = "/base_imu" if reading.kind == "imu" else "/amcl_pose"
            msg = robot_msgs.reading_message(T, reading)
            out.append(
                (
                    reading.arrival_ns,
                    reading.stamp_ns,
                    topic,
                    bytes(store.serialize_cdr(msg, robot_msgs.topic_type(topic))),
                )
            )
    for k, t in enumerate(log.t[:-1]):
        stamp = int(round(t * 1e9)) + JS_OFFSET_NS
        msg = msgs.joint_state(
            T,
            msgs.Nanoseconds(stamp),
            msgs.WHEEL_JOINTS,
            position=(0.0, 0.0),
            velocity=log.measurement[k, 3:5],
            effort=log.applied[k],
        )
        out.append((stamp, stamp, "/joint_states", bytes(store.serialize_cdr(msg, "sensor_msgs/msg/JointState"))))
    out.sort(key=lambda m: (m[0], m[1]))
    return out, config.to_param_file()


def restamp(raw: bytes, stamp_ns: int) -> bytes:
    """The CDR message with its header stamp (the first field after the 4-byte encapsulation) set."""
    import struct

    fmt = "<iI" if raw[1] == 1 else ">iI"
    return raw[:4] + struct.pack(fmt, stamp_ns // 1_000_000_000, stamp_ns % 1_000_000_000) + raw[12:]


def cpu_s(pid: int) -> float:
    """utime + stime of a process, s."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def latencies(trace: list, sent_stamps: set[int]) -> np.ndarray:
    """ms from each input message's arrival to the first slip estimate published after it whose
    stamp is at or past the message's (see the module docstring)."""
    rx = [(t, s) for t, k, topic, s in trace if k == "rx" and topic in INPUTS and s in sent_stamps]
    tx = [(t, s) for t, k, topic, s in trace if k == "tx" and topic == "/slip_ukf/slip"]
    tx_t = np.array([t for t, _ in tx])
    tx_s = np.array([s for _, s in tx])
    # the newest estimate stamp published up to each publication: a later one at or past the stamp
    best = np.maximum.accumulate(tx_s) if len(tx_s) else tx_s
    out = []
    for t, s in rx:
        i = np.searchsorted(tx_t, t)
        j = i + np.searchsorted(best[i:], s) if i < len(best) else len(best)
        if j < len(tx_t):
            out.append((tx_t[j] - t) / 1e6)
    return np.array(out)


def run(duration: float, folder: Path) -> dict:
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy

    from slip_ukf_ros.app import domains
    from slip_ukf_ros.app.processes import FASTDDS_PROFILE
    from slip_ukf_ros.nodes.messaging import STEP_QOS, qos_for
    from slip_ukf_ros.wire import msgs, robot_msgs

    stream, doc = messages(duration)
    doc["/**"]["ros__parameters"]["use_sim_time"] = False
    for section in doc.values():  # an empty list has no ROS type
        for key in [k for k, v in section["ros__parameters"].items() if isinstance(v, list) and not v]:
            del section["ros__parameters"][key]
    params = folder / "s2.yaml"
    params.write_text(yaml.safe_dump(doc))
    domain, lock = domains.acquire()
    profile = folder / "fastdds.xml"
    profile.write_text(FASTDDS_PROFILE)
    env = dict(
        os.environ,
        ROS_DOMAIN_ID=str(domain),
        ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
        SLIP_UKF_TRACE_DIR=str(folder),
        FASTRTPS_DEFAULT_PROFILES_FILE=str(profile),
        FASTDDS_DEFAULT_PROFILES_FILE=str(profile),
        PYTHONUNBUFFERED="1",
    )
    log = folder / "estimator.log"
    proc = subprocess.Popen(
        [sys.executable, "-m", "slip_ukf_ros.nodes.estimator", "--ros-args", "--params-file", str(params), *S2_ARGS],
        env=env,
        stdout=log.open("w"),
        stderr=subprocess.STDOUT,
        cwd=ROOT,
    )
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=domain)
    node = rclpy.create_node("feeder", context=ctx)
    executor = SingleThreadedExecutor(context=ctx)
    executor.add_node(node)
    types = msgs.rclpy_resolver()
    pubs = {t: node.create_publisher(types(robot_msgs.topic_type(t)), t, STEP_QOS) for t in INPUTS}
    # readiness wants a controller and a recorder on the outputs: best-effort stand-ins, so that this
    # busy process never holds the node's reliable writers back
    lossy = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10, reliability=ReliabilityPolicy.BEST_EFFORT)
    subs = [
        node.create_subscription(
            types(robot_msgs.topic_type(t)),
            t,
            lambda _r: None,
            lossy if t != msgs.RUN_CONTROL else qos_for(t),
            raw=True,
        )
        for t in (*OUTPUTS, msgs.RUN_CONTROL)
        for _ in range(2)
    ]
    try:
        while READY_LINE not in log.read_text():  # its endpoints matched: it takes messages from now on
            executor.spin_once(timeout_sec=0.05)
            if proc.poll() is not None:
                raise RuntimeError(log.read_text())
        wall0, stamp0 = time.monotonic(), time.time_ns()
        cpu0 = cpu_s(proc.pid)
        sent_stamps = set()
        for arrival, stamp, topic, raw in stream:
            due = wall0 + arrival * 1e-9
            while (now := time.monotonic()) < due:
                executor.spin_once(timeout_sec=min(0.002, due - now))
            pubs[topic].publish(restamp(raw, stamp0 + stamp))
            sent_stamps.add(stamp0 + stamp)
        wall = time.monotonic() - wall0
        cpu = cpu_s(proc.pid) - cpu0
        end = time.monotonic() + 2.0
        while time.monotonic() < end:
            executor.spin_once(timeout_sec=0.05)
        proc.send_signal(signal.SIGINT)
        proc.wait(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
        del subs
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown(context=ctx)
        lock.close()
    trace = json.loads((folder / "estimator.json").read_text())
    lat = latencies(trace, sent_stamps)
    counts = {t: sum(1 for _, _, topic, _ in stream if topic == t) for t in INPUTS}
    final = [line for line in log.read_text().splitlines() if "final values" in line]
    values = json.loads(final[-1].split("final values ", 1)[1]) if final else {}
    taken = {
        k: values.get(k)
        for k in ("joint_states_received", "imu0_received", "pose0_received", "steps", "merged_late", "replayed")
    }
    taken_n = sum(int(taken[k] or 0) for k in ("joint_states_received", "imu0_received", "pose0_received"))
    cpu_us = 1e6 * cpu / max(taken_n, 1)
    return {
        "duration_s": duration,
        "messages": counts,
        "estimator": taken,
        "cpu_us_per_message": cpu_us,
        "cpu_percent_at_the_stream_rate": cpu_us * len(stream) / duration / 1e4,
        "latency_ms_median": float(np.median(lat)),
        "latency_ms_p99": float(np.percentile(lat, 99)),
        "latency_ms_max": float(lat.max()),
        "latencies": int(lat.size),
        "cpu_percent_of_one_core": 100 * cpu / wall,
        "load_average_1min": os.getloadavg()[0],
        "targets": {"p99_ms": 2.0, "cpu_percent": 15.0},
    }


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=20.0, help="s of E9 S2 fed in real time")
    ap.add_argument("--keep", type=Path, default=None, help="keep the trace and logs here")
    a = ap.parse_args()
    if a.keep:
        a.keep.mkdir(parents=True, exist_ok=True)
        result = run(a.duration, a.keep)
    else:
        with tempfile.TemporaryDirectory() as tmp:
            result = run(a.duration, Path(tmp))
    print(json.dumps(result, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
