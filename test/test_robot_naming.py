"""ROS 2 naming: relative topics, parameters keyed on the node's kind, frames.

Real ``estimator`` processes over real DDS, fed by test peers (test/faults_peer.py's
:class:`Peer` with a namespace prefix); their estimates are compared with the core filter run in
the test on the same input (:class:`test_faults_estimator.Replica`), so "no message crosses"
means each robot's estimate is exactly that of its own input.
"""

from __future__ import annotations

import math
import subprocess
import sys
import time

import faults_peer as fp
import numpy as np
import pytest
import ros_helpers as rh
import yaml
from faults_peer import Peer, start_node, stop_node
from test_faults_estimator import DT, Replica, t_ns

from slip_ukf_ros.base.config import load_config
from slip_ukf_ros.nodes.messaging import qos_for
from slip_ukf_ros.wire import msgs

IN = ("/odom", "/joint_states", "/clock", *msgs.TORQUE_TOPICS)
OUT = rh.ESTIMATOR_OUTPUTS


class NsPeer(Peer):
    """A peer whose topics are those of :data:`msgs.TOPICS` under namespace ``ns`` (keys unchanged)."""

    def __init__(self, domain: int, ns: str):
        self.ns = ns
        super().__init__(domain, name=f"peer{ns.replace('/', '_')}")

    def publisher(self, topic: str, copies: int = 1) -> None:
        typ = self._types(msgs.TOPICS[topic])
        for _ in range(copies):
            self.pubs[topic].append(self.node.create_publisher(typ, self.ns + topic, qos_for(topic)))

    def subscriber(self, topic: str, copies: int = 1) -> None:
        typename, store = msgs.TOPICS[topic], self.T.typestore

        def on_raw(raw: bytes) -> None:
            self.got[topic].append(store.deserialize_cdr(raw, typename))

        for k in range(copies):
            self.subs[topic].append(
                self.node.create_subscription(
                    self._types(typename),
                    self.ns + topic,
                    on_raw if k == 0 else (lambda _r: None),
                    qos_for(topic),
                    raw=True,
                )
            )


def _robot(peer: NsPeer, k: int, offset: float, rng: np.random.Generator) -> np.ndarray:
    """(x, y, θ, ω_L, ω_R) of robot ``offset`` at step k: straight at 0.2 m/s, a little noise."""
    s = 0.2 * k * DT
    y = np.array(
        [
            1.0 + offset + s * math.cos(math.pi / 4),
            1.0 + s * math.sin(math.pi / 4),
            math.pi / 4,
            0.2 / 0.0985,
            0.2 / 0.0985,
        ]
    )
    return y + 1e-3 * rng.standard_normal(5)


def _estimate(peer: NsPeer, k: int) -> np.ndarray:
    stamp = t_ns(k)
    peer.wait(
        lambda: (
            stamp in peer.stamps("/slip_ukf/slip")
            and stamp in peer.stamps("/slip_ukf/odom")
            and stamp in peer.stamps("/slip_ukf/joint_states")
        ),
        10,
        f"{peer.ns} estimate {k}",
    )
    pose = msgs.odometry_to_arrays(peer.got["/slip_ukf/odom"][peer.stamps("/slip_ukf/odom").index(stamp)])[1]
    om = msgs.wheel_arrays(
        peer.got["/slip_ukf/joint_states"][peer.stamps("/slip_ukf/joint_states").index(stamp)], "velocity"
    )
    sl = msgs.wheel_arrays(peer.got["/slip_ukf/slip"][peer.stamps("/slip_ukf/slip").index(stamp)], "position")
    return np.concatenate([pose, om, sl])


def test_two_robots_in_namespaces_no_message_crosses(tmp_path) -> None:
    domain = fp.domain(0)
    peers = {ns: NsPeer(domain, ns) for ns in ("/r1", "/r2")}
    root = Peer(domain, name="root_listener")  # nothing may appear in the root namespace
    for topic in OUT[:3]:
        root.subscriber(topic)
    procs = {}
    try:
        for ns, peer in peers.items():
            for topic in IN:
                peer.publisher(topic)
            for topic in OUT:
                peer.subscriber(topic, copies=1 if topic == "/slip_ukf/covariance" else 2)
            log = tmp_path / f"estimator{ns.replace('/', '_')}.log"
            procs[ns] = (start_node("estimator", domain, log, "-r", f"__ns:={ns}"), log)
        for ns, peer in peers.items():
            peer.wait(lambda p=peer: p.matched(list(IN), list(OUT[:3])), rh.HANG_GUARD, f"{ns} endpoints")
            peer.wait_ready("estimator")
            # exactly one estimator answers in each namespace: its readiness, nobody else's
            assert {n for m in peer.got[msgs.RUN_CONTROL] for n in msgs.diagnostics_to_dict(m)} == {"estimator"}
        replicas = {ns: Replica() for ns in peers}
        rng = np.random.default_rng(11)
        for k in range(12):
            for j, (ns, peer) in enumerate(peers.items()):
                y = _robot(peer, k, offset=3.0 * j, rng=rng)
                T = peer.T
                peer.send("/odom", msgs.odometry(T, k * DT, y[:3], (0.0, 0.0)))
                peer.send("/joint_states", msgs.measured_joint_states(T, k * DT, y[3:5]))
                peer.send("/clock", msgs.clock(T, k * DT))
                x = _estimate(peer, k)
                np.testing.assert_allclose(x, replicas[ns].step(y), rtol=0, atol=1e-9)
                left, right = msgs.wheel_torques(T, k * DT, np.zeros(2))
                peer.send(msgs.TORQUE_TOPICS[0], left)
                peer.send(msgs.TORQUE_TOPICS[1], right)
        for ns, peer in peers.items():
            assert peer.stamps("/slip_ukf/slip") == [t_ns(k) for k in range(12)], ns
        root.spin(0.2)
        assert all(not root.got[t] for t in OUT[:3])
    finally:
        for proc, log in procs.values():
            assert stop_node(proc, log) == 0
        for p in (*peers.values(), root):
            p.close()


def _param_services(peer: Peer, node: str, names: list[str]):
    from rcl_interfaces.srv import DescribeParameters, GetParameters

    out = []
    for srv, suffix, req in (
        (GetParameters, "get_parameters", GetParameters.Request(names=names)),
        (DescribeParameters, "describe_parameters", DescribeParameters.Request(names=names)),
    ):
        client = peer.node.create_client(srv, f"/{node}/{suffix}")
        peer.wait(lambda c=client: c.service_is_ready(), rh.HANG_GUARD, f"{suffix} service")
        future = client.call_async(req)
        peer.wait(future.done, rh.HANG_GUARD, f"{suffix} answer")
        out.append(future.result())
    return out


def test_renamed_estimator_reads_its_section_and_answers_parameter_services(tmp_path) -> None:
    params = tmp_path / "robot.yaml"
    params.write_text(
        "/**:\n  ros__parameters: {seed: 4, base_frame_id: base_footprint}\n"
        "slip_estimator:\n  ros__parameters: {alpha: 0.5, history_length: 0.25}\n"
    )
    domain = fp.domain(0)
    peer = Peer(domain, name="param_client")
    log = tmp_path / "estimator.log"
    proc = start_node("estimator", domain, log, "-r", "__node:=slip_estimator", params=params)
    try:
        got, described = _param_services(
            peer, "slip_estimator", ["alpha", "history_length", "seed", "base_frame_id", "use_sim_time"]
        )
        values = [
            v.double_value
            if v.type == 3
            else v.integer_value
            if v.type == 2
            else v.string_value
            if v.type == 4
            else v.bool_value
            for v in got.values
        ]
        assert values == [0.5, 0.25, 4, "base_footprint", False]
        d = {p.name: p for p in described.descriptors}
        assert "sigma-point spread" in d["alpha"].description and d["alpha"].read_only
        assert d["alpha"].floating_point_range[0].to_value == 1.0
        assert "rewinding" in d["history_length"].description
    finally:
        assert stop_node(proc, log) == 0
        peer.close()


def test_unknown_parameter_exits_2_naming_it(tmp_path) -> None:
    cmd = [
        sys.executable,
        "-m",
        "slip_ukf_ros.nodes.estimator",
        "--ros-args",
        "-r",
        "__node:=slip_estimator",
        "--params-file",
        str(rh.E2),
        "-p",
        "histroy_length:=1.0",
    ]
    out = subprocess.run(cmd, env=rh.ros_env(), capture_output=True, text=True, timeout=rh.HANG_GUARD, cwd=rh.ROOT)
    assert out.returncode == 2, out.stderr
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in out.stderr
    assert "'slip_estimator.histroy_length'" in lines[0] and "history_length" in lines[0]


def test_parameter_file_sections_under_namespaces_and_wildcards_work_in_the_sim(tmp_path) -> None:
    """What rcl matches for a node (``/NS/NAME``, ``/**/NAME``, ``/NS/**``) the sim reads too."""
    params = tmp_path / "ns.yaml"
    params.write_text(
        "/r1/**:\n  ros__parameters: {seed: 9}\n"
        "/**/estimator:\n  ros__parameters: {alpha: 0.25}\n"
        "/r1/controller:\n  ros__parameters: {k1: 2.0}\n"
    )
    config = load_config(params)
    assert config.shared["seed"] == 9 and config.node("estimator")["alpha"] == 0.25
    assert config.node("controller")["k1"] == 2.0 and config.node("estimator")["seed"] == 9
    assert config.shared["use_sim_time"] is False  # ROS's default; slip-ukf-launch sets it true


def test_launch_refuses_the_tiago_interface_before_anything_runs(tmp_path) -> None:
    out = rh.run_command(
        [
            str(rh.VENV_BIN / "slip-ukf-launch"),
            str(rh.E2),
            "--set",
            "plant.interface=tiago",
            "--out",
            str(tmp_path / "run"),
        ],
        rh.ros_env(),
        timeout=rh.HANG_GUARD,
    )
    assert out.returncode == 2 and "Traceback" not in out.stderr
    assert len(out.stderr.strip().splitlines()) == 1 and "plant.interface" in out.stderr and "suite" in out.stderr
    assert not (tmp_path / "run").exists()


@pytest.mark.slow
def test_two_whole_suites_in_namespaces_run_as_if_alone(tmp_path) -> None:
    """Plant, estimator, controller, trajectory and recorder twice, in /r1 and /r2 of one graph
    (seeds 1 and 2, lock-step): each bag holds one message per step on every step topic and its
    estimate equals ``slip-ukf-sim``'s of its own seed (1e-6 of the series' scale, as for one
    suite in test_nodes.py); a message of the other robot in a loop would break both."""
    from slip_ukf_ros.app.launch import write_param_file
    from slip_ukf_ros.app.sim import run_experiment
    from slip_ukf_ros.bag.reader import read_series

    domain = fp.domain(0)
    procs, runs = [], {}
    try:
        for ns, seed in (("/r1", 1), ("/r2", 2)):
            # step_timeout: ten processes on a loaded machine must not miss a step (lock-step stays exact)
            config = load_config(rh.E2, ["duration=2.0", f"seed={seed}", "plant.step_timeout=60.0"])
            config.nodes["recorder"]["out"] = str(tmp_path / ns[1:] / "bag")
            (tmp_path / ns[1:]).mkdir()
            params = write_param_file(config, tmp_path / ns[1:] / "params.yaml")
            doc = yaml.safe_load(params.read_text())  # a section NAME is rcl's /NAME: /**/NAME in any namespace
            params.write_text(yaml.safe_dump({k if k == "/**" else f"/**/{k}": v for k, v in doc.items()}))
            runs[ns] = config
            for name in ("recorder", "estimator", "controller", "trajectory", "plant"):
                log = tmp_path / ns[1:] / f"{name}.log"
                procs.append((start_node(name, domain, log, "-r", f"__ns:={ns}", params=params), log))
        deadline = time.monotonic() + rh.HANG_GUARD  # a hang guard: the runs end by themselves
        while any(p.poll() is None for p, _ in procs) and time.monotonic() < deadline:
            time.sleep(0.2)
        for proc, log in procs:
            assert proc.poll() == 0, log.read_text()[-3000:]
    finally:
        for proc, log in procs:
            if proc.poll() is None:
                stop_node(proc, log)
    steps = 200
    for ns, config in runs.items():
        series = read_series(tmp_path / ns[1:] / "bag")
        for topic in ("/odom", "/joint_states", "/slip_ukf/slip", "/wheel_left/torque", "/reference", "/clock"):
            assert series.counts[topic] == steps + 1, (ns, topic, series.counts[topic])
        log, _ = run_experiment(config)
        ours = series["/slip_ukf/slip"]["i"]
        scale = float(np.abs(log.x_hat[:, 5:7]).max())
        np.testing.assert_allclose(ours, log.x_hat[:, 5:7], rtol=0, atol=1e-6 * scale, err_msg=ns)
    assert not np.allclose(
        read_series(tmp_path / "r1" / "bag")["/odom"]["pose"], read_series(tmp_path / "r2" / "bag")["/odom"]["pose"]
    )  # two robots, two noises
