"""A stand-in for the rest of the node suite, for the fault tests (test_faults_*.py).

:class:`Peer` is one rclpy node in the test process (its own context and domain) that publishes
and subscribes any topic of :data:`slip_ukf_ros.wire.msgs.TOPICS` the way the nodes do (CDR bytes of
the rosbags-built messages, reliable keep-all), so a test can feed one real node process exactly
the input it wants (NaN, stale stamps, gaps, torques out of range) and read what it publishes.
:func:`start_node` starts a node process (``python -m slip_ukf_ros.nodes.NAME``) in that domain.
"""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import time
from collections import defaultdict
from collections.abc import Callable
from pathlib import Path
from typing import Any

import rclpy
import ros_helpers as rh
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy

from slip_ukf_ros.nodes.common import START_LINE
from slip_ukf_ros.nodes.messaging import STEP_QOS, qos_for
from slip_ukf_ros.nodes.runner import UP_LINE
from slip_ukf_ros.wire import msgs

#: a reader that keeps only the newest message (reliable: it matches the suite's writers)
NEWEST_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1, reliability=ReliabilityPolicy.RELIABLE)
#: ... the newest 1000: a reader that falls behind loses the oldest, and never holds a writer up
RECENT_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000, reliability=ReliabilityPolicy.RELIABLE)
_DOMAIN: list[int] = []
_LOCKS: list[object] = []


def domain(slot: int = 0) -> int:
    """The ROS_DOMAIN_ID of this test (the same for every process of the test, held with
    ros_helpers' lock, which conftest.py gives back after each test); ``slot`` > 0 for a second
    set of processes running at the same time."""
    if any(lock not in rh._held for lock in _LOCKS):  # the previous test's: released
        _DOMAIN.clear()
        _LOCKS.clear()
    while len(_DOMAIN) <= slot:
        _DOMAIN.append(rh.domain_id())
        _LOCKS.append(rh._held[-1])
    return _DOMAIN[slot]


def env(slot: int = 0) -> dict[str, str]:
    """The nodes' environment: the shared domain and the launcher's Fast DDS profile (heartbeats
    every 50 ms, so a node's final acknowledgement wait at SIGINT takes milliseconds, not 3 s)."""
    import tempfile

    from slip_ukf_ros.app.processes import FASTDDS_PROFILE

    profile = Path(tempfile.gettempdir()) / f"slip_ukf_ros_faults_fastdds_{os.getpid()}.xml"
    if not profile.exists():
        profile.write_text(FASTDDS_PROFILE)
    return rh.ros_env(
        domain(slot), FASTRTPS_DEFAULT_PROFILES_FILE=str(profile), FASTDDS_DEFAULT_PROFILES_FILE=str(profile)
    )


def launch(params: Path, out: Path, *sets: str, timeout: float = 600.0):
    """``slip-ukf-launch`` with the nodes' environment; the launcher picks the domain itself."""
    return rh.launch(params, out, *sets, timeout=timeout, env=rh.launcher_env(env()))


def sim(params: Path, out: Path, *sets: str, timeout: float = 600.0):
    cmd = [str(rh.VENV_BIN / "slip-ukf-sim"), str(params), "--out", str(out)]
    for s in sets:
        cmd += ["--set", s]
    return rh.run_command(cmd, env(), timeout)


class Peer:
    def __init__(self, domain: int, name: str = "faults_peer"):
        self.domain = domain
        self.ctx = rclpy.Context()
        rclpy.init(context=self.ctx, domain_id=domain)
        self.node = rclpy.create_node(name, context=self.ctx)
        self.executor = SingleThreadedExecutor(context=self.ctx)
        self.executor.add_node(self.node)
        self.T = msgs.rosbags_resolver()
        self._types = msgs.rclpy_resolver()
        self.pubs: dict[str, list[Any]] = defaultdict(list)
        self.subs: dict[str, list[Any]] = defaultdict(list)
        self.got: dict[str, list[Any]] = defaultdict(list)  # topic → decoded messages, in arrival order
        self.watched: list[tuple[subprocess.Popen, Path]] = []  # node processes whose exit ends a wait

    # ---- endpoints
    def publisher(self, topic: str, copies: int = 1) -> None:
        for _ in range(copies):
            self.pubs[topic].append(self.node.create_publisher(self._types(msgs.TOPICS[topic]), topic, qos_for(topic)))

    def subscriber(self, topic: str, copies: int = 1, qos: Any = None) -> None:
        """``qos``: the reader's own (default: the suite's, keep-all)."""
        typename = msgs.TOPICS[topic]
        store = self.T.typestore

        def on_raw(raw: bytes) -> None:
            self.got[topic].append(store.deserialize_cdr(raw, typename))

        for k in range(copies):
            cb = on_raw if k == 0 else (lambda _raw: None)
            default = STEP_QOS if topic != "/reference_path" else qos_for(topic)
            self.subs[topic].append(
                self.node.create_subscription(self._types(typename), topic, cb, qos or default, raw=True)
            )

    def send(self, topic: str, msg: Any, copy: int = 0) -> None:
        self.pubs[topic][copy].publish(bytes(self.T.typestore.serialize_cdr(msg, msgs.TOPICS[topic])))

    # ---- waiting
    def spin(self, seconds: float) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.executor.spin_once(timeout_sec=min(0.01, max(0.0, end - time.monotonic())))

    def watch(self, proc: subprocess.Popen, log: Path) -> None:
        """Every later :meth:`wait` fails at once, with the node's log, if ``proc`` has exited (a
        node that failed publishes nothing more: waiting for it would last the whole guard)."""
        self.watched.append((proc, log))

    def wait(self, predicate: Callable[[], bool], timeout: float = rh.HANG_GUARD, what: str = "") -> None:
        """Spin until ``predicate()``; fails when a watched node exits first, or past ``timeout``
        (a hang guard only)."""
        end = time.monotonic() + timeout
        while not predicate():
            for proc, log in self.watched:
                if proc.poll() is not None:
                    self.spin(0.1)  # what the node sent before it left
                    if predicate():
                        return
                    tail = "\n".join(log.read_text(errors="replace").splitlines()[-40:])
                    raise AssertionError(
                        f"waiting for {what or predicate}: the node exited with status "
                        f"{proc.returncode}; the end of {log.name}:\n{tail}"
                    )
            if time.monotonic() > end:
                raise AssertionError(f"timed out waiting for {what or predicate}")
            self.executor.spin_once(timeout_sec=0.01)

    def matched(self, pub_topics: list[str], sub_topics: list[str]) -> bool:
        return all(p.get_subscription_count() > 0 for t in pub_topics for p in self.pubs[t]) and all(
            s.get_publisher_count() > 0 for t in sub_topics for s in self.subs[t]
        )

    def wait_ready(self, name: str, timeout: float = rh.HANG_GUARD) -> None:
        """Until node ``name`` reports ``ready`` (its endpoints matched, from its side too)."""
        self.wait(lambda: bool(self.statuses(name, "ready")), timeout, f"{name} ready")

    def stamps(self, topic: str) -> list[int]:
        return [msgs.stamp_to_ns(m.header.stamp) for m in self.got[topic]]

    def statuses(self, name: str, message: str | None = None) -> list[dict[str, Any]]:
        """Every status of node ``name`` (named ``slip_ukf/NAME`` on /diagnostics, ``NAME`` on the
        run control and step status topics; dicts of msgs.diagnostics_to_dict), each topic in
        arrival order."""
        out = []
        for m in [m for topic in msgs.STATUS_TOPICS for m in self.got[topic]]:
            d = msgs.diagnostics_to_dict(m)
            s = d.get(name, d.get(f"slip_ukf/{name}"))
            if s is not None and (message is None or s["message"] == message):
                out.append(s)
        return out

    def close(self) -> None:
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.ctx)


def start_node(name: str, domain: int, log: Path, *ros_args: str, params: Path = rh.E2) -> subprocess.Popen:
    """``python -m slip_ukf_ros.nodes.NAME --ros-args --params-file params ros_args...``; waits for UP_LINE."""
    cmd = [sys.executable, "-m", f"slip_ukf_ros.nodes.{name}", "--ros-args", "--params-file", str(params), *ros_args]
    slot = _DOMAIN.index(domain) if domain in _DOMAIN else 0
    proc = subprocess.Popen(
        cmd,
        env=env(slot) if domain in _DOMAIN else rh.ros_env(domain),
        stdout=log.open("w"),
        stderr=subprocess.STDOUT,
        cwd=rh.ROOT,
    )
    if not rh.wait_for_text(log, UP_LINE, rh.HANG_GUARD, proc):
        proc.kill()
        raise AssertionError(f"{name} did not come up:\n{log.read_text()}")
    return proc


def stop_node(proc: subprocess.Popen, log: Path) -> int:
    rc = rh.stop(proc)
    assert "Traceback" not in log.read_text(), log.read_text()
    return rc


def wait_for_sim_time(
    domain: int, seconds: float, proc: subprocess.Popen | None = None, timeout: float = 600.0
) -> None:
    """Until the run on ``domain`` has published ``/clock`` ≥ ``seconds`` (a subscriber of its own,
    closed again at once): how far a run got, counted in its steps, not in wall time. ``timeout``
    is a hang guard only; the wait ends early (and fails) if ``proc`` exits first."""
    target = msgs.to_ns(seconds)
    peer = Peer(domain, "progress_probe")
    try:
        peer.subscriber("/clock")

        def reached() -> bool:
            if proc is not None and proc.poll() is not None:
                raise AssertionError(f"the run ended (exit {proc.returncode}) before t = {seconds} s")
            got = peer.got["/clock"]
            return bool(got) and msgs.stamp_to_ns(got[-1].clock) >= target

        peer.wait(reached, timeout, f"/clock at {seconds} s")
    finally:
        peer.close()


#: ``estimator_stall_run`` modes: the launch's --set values and the stall, in sim seconds. Lock-step:
#: steps missed after 0.05 s (wall), so the plant still moves on while the estimator is stopped:
#: 0.6 s of sim time is about the 3 s (wall) stall the issue probed, > estimate_timeout 0.2: the
#: watchdog fires. Free-run: wall-clock paced, 3 s of sim time ≈ 3 s of wall time, > 0.5 s.
STALL_MODES = {
    "lockstep": (("plant.step_timeout=0.05", "controller.estimate_timeout=0.2"), 0.6),
    "freerun": (("plant.clock_mode=freerun", "controller.estimate_timeout=0.5"), 3.0),
}
STALL_AT_S = 2.0  # sim time reached before the stop (two clean 1 Hz summaries before it)


def _controller_ok_after(peer: Peer, t_s: float) -> bool:
    """Whether two 1 Hz summaries of the controller stamped after ``t_s`` (s) both said OK."""
    levels = [
        msgs.stamp_to_ns(m.header.stamp) * 1e-9
        for m in peer.got["/diagnostics"]
        if (s := msgs.diagnostics_to_dict(m).get("slip_ukf/controller")) is not None
        and "period_s" in s["values"]
        and s["level"] == 0
    ]
    return sum(t > t_s for t in levels) >= 2


#: lock-step: plant steps the controller is stopped for, once it answers again after the stall
HELD_STEPS = 4


def _plant_missed(out: Path) -> int:
    """Steps the run's plant held its last pair on so far (its log's ``(N missed)``)."""
    return max(map(int, re.findall(r"\((\d+) missed\)", (out / "logs" / "plant.log").read_text())), default=0)


def _hold_controller(
    probe: Peer, out: Path, clock: Callable[[], float], clock_at: Callable[[float], Callable[[], bool]]
) -> tuple[float, float]:
    """Lock-step: stop the controller (SIGSTOP) until the plant held its last pair on
    :data:`HELD_STEPS` more steps (``plant.step_timeout``; its log counts them), then continue
    it. The controller, continued, answers those steps' estimates late (a few steps of sim time,
    far inside ``estimate_timeout``: no watchdog): the bag's commands of those stamps are not what
    the plant integrated, whatever the load. (The estimator's stall alone leaves no such command:
    its stamps get none, or the watchdog's zeros, and the plant's hold is what the commands' own
    fallback, the newest pair before, says.) The /clock (s) seen at the stop and at the continue."""
    (pid,) = rh.node_pids("controller", str(out))
    os.kill(pid, signal.SIGSTOP)
    t0, held = clock(), _plant_missed(out)
    try:
        probe.wait(lambda: _plant_missed(out) >= held + HELD_STEPS, what=f"{HELD_STEPS} steps held")
        t1 = clock()
    finally:
        os.kill(pid, signal.SIGCONT)
    probe.wait(clock_at(t1 + 0.5), what=f"/clock at {t1 + 0.5} s")  # the late answers are in the bag
    return t0, t1


def estimator_stall_run(out: Path, mode: str) -> dict[str, Any]:
    """One ``slip-ukf-launch`` E2 run (real processes over DDS) whose estimator is stopped with
    SIGSTOP once the run's /clock reached :data:`STALL_AT_S`, continued once the clock moved on by
    the mode's stall (:data:`STALL_MODES`), and stopped with SIGINT once the controller's log said
    'estimates back' and two of its summaries after that said OK. Every wait is on the run's own
    /clock or its logs, none is a bound on the wall clock (600 s hang guards). Shared by
    test_applied_torque and test_diagnostics (conftest.py's ``freerun_stall``). The dict: ``out``,
    ``mode``, ``sets``, ``metrics`` (metrics.json), ``run`` (the bag's series), ``t_stop`` and
    ``t_cont`` (the /clock, s, when the estimator was stopped and continued), ``back`` (the sim
    time of the controller's 'estimates back', s), ``held`` (lock-step: the /clock at the stop and
    the continue of the controller, s, :func:`_hold_controller`; free-run: None)."""
    from slip_ukf_ros.analysis import series as ser

    sets, stall_s = STALL_MODES[mode]
    cmd = [
        str(rh.VENV_BIN / "slip-ukf-launch"),
        str(rh.E2),
        "--out",
        str(out),
        *rh.set_args(*rh.NO_ACCIDENTAL_TIMEOUTS, *sets, rh.UNTIL_STOPPED),
    ]
    if mode == "lockstep":
        # a lock-step suite at SCHED_FIFO keeps both cores busy, and this process's probe (normal
        # scheduling) was starved: its reliable /clock reader stopped draining until the plant's
        # publish failed. The stall's behaviour does not depend on the class.
        cmd += ["--scheduling", "normal"]
    proc = subprocess.Popen(cmd, env=env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    probe = None
    try:
        assert rh.wait_for_text(out / "logs" / "plant.log", START_LINE, rh.HANG_GUARD, proc), "the run did not start"
        probe = Peer(domain(), "stall_probe")  # after the start: the launcher looks for foreign nodes first
        # the newest /clock only: a keep-all reader of this process, starved on a loaded machine,
        # fell 16 s of /clock behind, and the 3 s stall became 21.8 s (the estimator then started
        # a new filter after its gap, which no bag shows)
        probe.subscriber("/clock", qos=NEWEST_QOS)
        probe.subscriber("/diagnostics", qos=RECENT_QOS)  # (keep-all: the plant failed to publish once it was full)

        def clock() -> float:
            got = probe.got["/clock"]
            return msgs.stamp_to_ns(got[-1].clock) * 1e-9 if got else -1.0

        def clock_at(seconds: float) -> Callable[[], bool]:
            def reached() -> bool:
                assert proc.poll() is None, f"the run ended (exit {proc.returncode}) before t = {seconds} s"
                return clock() >= seconds

            return reached

        probe.wait(clock_at(STALL_AT_S), what=f"/clock at {STALL_AT_S} s")
        t_stop = clock()
        (pid,) = rh.node_pids("estimator", str(out))
        os.kill(pid, signal.SIGSTOP)
        try:
            probe.wait(clock_at(t_stop + stall_s), what=f"/clock at {t_stop + stall_s} s")
            t_cont = clock()
        finally:
            os.kill(pid, signal.SIGCONT)
        ctl_log = out / "logs" / "controller.log"
        assert rh.wait_for_text(ctl_log, "estimates back", rh.HANG_GUARD, proc), "no estimate back"
        back = float(re.findall(r"estimates back at t = ([0-9.]+) s", ctl_log.read_text())[0])
        probe.wait(lambda: clock_at(back)() and _controller_ok_after(probe, back), what="the controller OK again")
        held = _hold_controller(probe, out, clock, clock_at) if mode == "lockstep" else None
        proc.send_signal(signal.SIGINT)
        probe.close()
        probe = None
        stdout, stderr = proc.communicate(timeout=rh.HANG_GUARD)
    finally:
        if probe is not None:
            probe.close()
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 130, (stdout, stderr)  # stopped by SIGINT, the bag complete
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["messages_complete"], metrics["messages"]
    return {
        "out": out,
        "mode": mode,
        "sets": sets,
        "metrics": metrics,
        "run": ser.read_run(out / "bag"),
        "t_stop": t_stop,
        "t_cont": t_cont,
        "back": back,
        "held": held,
    }
