"""Helpers for the tests that start real ROS 2 processes (test_nodes.py, test_colcon.py).

- every process gets ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` and a ``ROS_DOMAIN_ID`` of its
  own from the allocator ``slip-ukf-launch`` uses (:mod:`slip_ukf_ros.app.domains`: the pool
  ``SLIP_UKF_DOMAIN_RANGE``, lock files in ``/tmp/slip_ukf_ros_domains/``, never the user's own
  ``ROS_DOMAIN_ID``), so parallel test runs and launches never see each other;
- :func:`colcon_install` builds the package once per test run into a temporary workspace.
"""

from __future__ import annotations

import contextlib
import fcntl
import json
import os
import pty
import shutil
import signal
import struct
import subprocess
import sys
import termios
import threading
import time
from pathlib import Path
from typing import IO

import pytest

from slip_ukf_ros.app import domains
from slip_ukf_ros.nodes.common import START_LINE
from slip_ukf_ros.wire import RUN_CONTROL

ROOT = Path(__file__).resolve().parents[1]
PARAMS = ROOT / "params"
E2 = PARAMS / "e2_ode_alpha0001_bezier.yaml"
VENV_BIN = Path(sys.executable).parent
NODES = ("plant", "estimator", "controller", "trajectory", "recorder")
#: the README's S2 estimator command: gyro yaw rate from base_imu, x, y, yaw from amcl_pose (robot_localization order)
IMU0 = "[" + ",".join(["false"] * 11 + ["true"] + ["false"] * 3) + "]"
POSE0 = "[true,true,false,false,false,true," + ",".join(["false"] * 9) + "]"
S2_ESTIMATOR_ARGS = (
    "-p",
    "estimator:imu0:=base_imu",
    "-p",
    f"estimator:imu0_config:={IMU0}",
    "-p",
    "estimator:pose0:=amcl_pose",
    "-p",
    f"estimator:pose0_config:={POSE0}",
    "-p",
    "estimator:pose0_rejection_threshold:=5.0",
    "-p",
    "estimator:torque_source:=joint_states",
    "-p",
    "estimator:sensor_timeout:=0.2",
)
#: what the estimator node publishes (a peer that feeds it by hand subscribes to all of them)
ESTIMATOR_OUTPUTS = (
    "/slip_ukf/odom",
    "/slip_ukf/joint_states",
    "/slip_ukf/slip",
    "/slip_ukf/covariance",
    "/diagnostics",
    RUN_CONTROL,
    "/slip_ukf/step_status",
    "/slip_ukf/nis",
)
SOURCES = ("setup.py", "setup.cfg", "package.xml", "LICENSE", "resource", "slip_ukf_ros", "params", "urdf", "launch")
#: --set overrides of every launch a test starts, so that no wall timeout of a node fires because the
#: machine was busy: the lock-step plant counts a step as missed when its torques take longer than
#: ``step_timeout`` (2 s by default: 10 minutes here), and the estimator makes step k a prediction
#: when y_k is not there ``measurement_timeout`` after /clock t_k (10 ms by default: 10 s here, the
#: most it takes; a run without lost measurements then never predicts only, and reproduces the
#: in-process run and re-estimation exactly). Fault runs that drop measurements set it back.
NO_ACCIDENTAL_TIMEOUTS = ("plant.step_timeout=600", "estimator.measurement_timeout=10")

#: run length of a launch that a test stops itself (a signal, a killed node) once it reached some
#: sim time: long enough that the run cannot end first however slowly the test process gets to
#: watch it (on a loaded machine the lock-step nodes, under SCHED_FIFO, can run far ahead of it)
UNTIL_STOPPED = "duration=600"


#: s a test waits for something that must happen (a node up, a message, an exit) before it calls
#: it a hang: generous, so that it never fires because the machine is loaded (measured here: a
#: node's start-up alone took > 120 s at load average 25 with two CPU hogs)
HANG_GUARD = 600.0

#: simulated seconds of the E2 run that the suite's shared node-suite run (conftest.py's
#: ``e2_suite_run``) lasts: test_nodes, test_viewer and test_analysis read the same bag
E2_SUITE_DURATION = 5.0


def set_args(*sets: str) -> list[str]:
    """``["--set", s1, "--set", s2, ...]`` for a command line."""
    return [a for s in sets for a in ("--set", s)]


_held: list[IO[str]] = []


def domain_id() -> int:
    """A free ROS_DOMAIN_ID of the shared pool, locked until the test ends (:func:`release_domains`)."""
    domain, fh = domains.acquire()
    _held.append(fh)
    return domain


def release_domains() -> None:
    """Give back every domain id this process holds (called after each test by conftest.py)."""
    while _held:
        _held.pop().close()


def ros_env(domain: int | None = None, **extra: str) -> dict[str, str]:
    env = dict(os.environ)
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    env["ROS_DOMAIN_ID"] = str(domain_id() if domain is None else domain)
    env["PYTHONUNBUFFERED"] = "1"
    env["PATH"] = f"{VENV_BIN}{os.pathsep}{env.get('PATH', '')}"
    env.update(extra)
    return env


def launcher_env(base: dict[str, str] | None = None) -> dict[str, str]:
    """``base`` (default :func:`ros_env`) without ROS_DOMAIN_ID: the launcher takes a free id of the
    pool itself (an explicit one costs it a second of looking for other nodes on that domain)."""
    env = dict(ros_env() if base is None else base)
    env.pop("ROS_DOMAIN_ID", None)
    return env


def run_command(args: list[str], env: dict[str, str], timeout: float = 600.0) -> subprocess.CompletedProcess:
    return subprocess.run(args, env=env, capture_output=True, text=True, timeout=timeout, cwd=ROOT)


def launch(params: Path, out: Path, *sets: str, timeout: float = 600.0, env: dict[str, str] | None = None):
    """``slip-ukf-launch params --set ... --out out`` in a fresh domain (with
    :data:`NO_ACCIDENTAL_TIMEOUTS` first); the CompletedProcess."""
    cmd = [str(VENV_BIN / "slip-ukf-launch"), str(params), "--out", str(out), *set_args(*NO_ACCIDENTAL_TIMEOUTS, *sets)]
    return run_command(cmd, env or launcher_env(), timeout)


def sim(params: Path, out: Path, *sets: str, timeout: float = 600.0, env: dict[str, str] | None = None):
    """``slip-ukf-sim params --set ... --out out``; the CompletedProcess."""
    cmd = [str(VENV_BIN / "slip-ukf-sim"), str(params), "--out", str(out), *set_args(*sets)]
    return run_command(cmd, env or ros_env(), timeout)


def logs(out: Path) -> str:
    """The tails of a launch's node logs (for a failure message)."""
    paths = sorted((out / "logs").glob("*.log"))
    return "\n".join(f"--- {p.name}\n{p.read_text(errors='replace')[-2000:]}" for p in paths)


def launch_and_sim(params: Path, base: Path, *sets: str) -> tuple[dict, dict]:
    """The same file and overrides through the node suite (``base/launch``) and in-process
    (``base/sim``): both metrics.json documents (launch, sim)."""
    run = launch(params, base / "launch", *sets)
    assert run.returncode == 0, f"{run.stdout}\n{run.stderr}\n{logs(base / 'launch')}"
    ref = sim(params, base / "sim", *sets)
    assert ref.returncode == 0, ref.stderr
    return (
        json.loads((base / "launch" / "metrics.json").read_text()),
        json.loads((base / "sim" / "metrics.json").read_text()),
    )


def assert_suite_reproduces_sim(got: dict, ref: dict, rel: float = 1e-6) -> None:
    """The node suite's metrics equal the in-process run's to ``rel`` (what the robot did and what
    the filter read; the in-process run feeds its estimator what /odom carries)."""
    assert got["missed_steps"] == 0 and got["messages_complete"]
    assert got["steps"] == ref["steps"]
    assert got["tracking_error"]["mean"] == pytest.approx(ref["tracking_error"]["mean"], rel=rel)
    for side in ("left", "right"):
        for key in ("slip_estimate_mean", "true_slip_mean"):
            assert got[key][side] == pytest.approx(ref[key][side], rel=rel, abs=1e-9), (key, side)


def run_on_pty(
    args: list[str], cwd: Path, env: dict[str, str] | None = None, timeout: float = 600.0
) -> tuple[int, str, str]:
    """Run ``args`` with its stderr a 120-column pseudo-terminal (stdout a pipe): (exit status,
    stdout, what the command wrote to its terminal). ``env`` defaults to :func:`ros_env`."""
    master, slave = pty.openpty()
    fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", 24, 120, 0, 0))
    proc = subprocess.Popen(
        args, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=slave, env=env or ros_env(), cwd=cwd
    )
    os.close(slave)
    chunks: list[bytes] = []

    def drain() -> None:
        while True:
            try:
                data = os.read(master, 4096)
            except OSError:  # EIO: the terminal's last writer closed it
                return
            if not data:
                return
            chunks.append(data)

    reader = threading.Thread(target=drain, daemon=True)
    reader.start()
    try:
        out, _ = proc.communicate(timeout=timeout)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        reader.join(30)
        os.close(master)
    return proc.returncode, out.decode(), b"".join(chunks).decode(errors="replace")


def e2_sim_and_launch(base: Path, duration: float = E2_SUITE_DURATION) -> dict:
    """The E2 file shortened to ``duration``, once in-process (``slip-ukf-sim``, stderr a pipe,
    ``base/sim``) and once through the node suite (``slip-ukf-launch``, stderr a terminal,
    ``base/launch``): both metrics.json documents ("sim", "launch"), the two directories ("sim_dir",
    "dir"), the launcher's stdout and terminal ("stdout", "terminal"), the sim's stderr."""
    sim_out, launch_out = base / "sim", base / "launch"
    ref = sim(E2, sim_out, f"duration={duration}")
    assert ref.returncode == 0, ref.stderr
    cmd = [
        str(VENV_BIN / "slip-ukf-launch"),
        str(E2),
        "--out",
        str(launch_out),
        *set_args(*NO_ACCIDENTAL_TIMEOUTS, f"duration={duration}"),
    ]
    rc, stdout, terminal = run_on_pty(cmd, base, launcher_env())
    assert rc == 0, f"{stdout}\n{terminal}\n{logs(launch_out)}"
    return {
        "sim": json.loads((sim_out / "metrics.json").read_text()),
        "launch": json.loads((launch_out / "metrics.json").read_text()),
        "sim_dir": sim_out,
        "dir": launch_out,
        "stdout": stdout,
        "terminal": terminal,
        "sim_stderr": ref.stderr,
    }


def start_launch(params: Path, out: Path, *sets: str, env: dict[str, str] | None = None) -> subprocess.Popen:
    """``slip-ukf-launch`` in the background (with :data:`NO_ACCIDENTAL_TIMEOUTS` first), its pipes
    captured; ``env`` (default :func:`ros_env`) gives it its ROS_DOMAIN_ID."""
    cmd = [str(VENV_BIN / "slip-ukf-launch"), str(params), "--out", str(out), *set_args(*NO_ACCIDENTAL_TIMEOUTS, *sets)]
    return subprocess.Popen(cmd, env=env or ros_env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def node_pids(name: str, marker: str) -> list[int]:
    """Process ids of the node ``name`` (``python -m slip_ukf_ros.nodes.NAME``) whose command line
    holds ``marker`` (a run's output path)."""
    pids = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            with contextlib.suppress(OSError):
                cmd = [c.decode(errors="replace") for c in (entry / "cmdline").read_bytes().split(b"\0")]
                if f"slip_ukf_ros.nodes.{name}" in cmd and any(marker in c for c in cmd):
                    pids.append(int(entry.name))
    return pids


def kill_node_mid_run(proc: subprocess.Popen, out: Path, name: str, domain: int, sim_time: float) -> tuple[str, str]:
    """SIGKILL the node ``name`` of the launch ``proc`` (output ``out``, on ``domain``) once its run
    has published /clock ≥ ``sim_time`` (counted in steps, however long that took); then wait for
    the launcher: its (stdout, stderr). The launcher is killed if the test fails on the way."""
    import faults_peer as fp  # it imports this module

    try:
        assert wait_for_text(out / "logs" / "plant.log", START_LINE, 600, proc), "the run did not start"
        fp.wait_for_sim_time(domain, sim_time, proc)
        pids = node_pids(name, str(out))
        assert len(pids) == 1, pids
        os.kill(pids[0], signal.SIGKILL)
        return proc.communicate(timeout=600)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()


def wait_for_text(path: Path, text: str, timeout: float, proc: subprocess.Popen | None = None) -> bool:
    """Wait until ``text`` appears in the file ``path`` (False on timeout or if ``proc`` ended)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if path.exists() and text in path.read_text(errors="replace"):
            return True
        if proc is not None and proc.poll() is not None:
            return path.exists() and text in path.read_text(errors="replace")
        time.sleep(0.05)
    return False


def stop(proc: subprocess.Popen, timeout: float = HANG_GUARD) -> int:
    """SIGINT, then SIGKILL after ``timeout`` (a hang guard, not a bound: a node may drain for
    several seconds, longer on a loaded machine); the exit status."""
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
    try:
        return proc.wait(timeout=timeout)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()
        raise


_colcon: dict[str, Path] = {}


def colcon_install(base: Path) -> Path:
    """Build the package with colcon once per test run (sources copied to ``base/ws/src``);
    returns the install prefix of the package (``.../install/slip_ukf_ros``)."""
    if "prefix" in _colcon:
        return _colcon["prefix"]
    ws = base / "ws"
    src = ws / "src" / "slip_ukf_ros"
    src.mkdir(parents=True)
    for name in SOURCES:
        path = ROOT / name
        if path.is_dir():
            shutil.copytree(path, src / name, ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
        else:
            shutil.copy2(path, src / name)
    env = ros_env()
    result = subprocess.run(
        [str(VENV_BIN / "colcon"), "build", "--build-base", str(ws / "build"), "--install-base", str(ws / "install")],
        cwd=ws,
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
    )
    if result.returncode != 0:
        log = f"{result.stdout[-3000:]}\n{result.stderr[-3000:]}"
        raise RuntimeError(f"colcon build failed ({result.returncode}):\n{log}")
    _colcon["prefix"] = ws / "install" / "slip_ukf_ros"
    return _colcon["prefix"]


def installed_env(prefix: Path, domain: int | None = None) -> dict[str, str]:
    """What sourcing ``install/setup.sh`` gives the package: ament index, Python path."""
    site = next((prefix / "lib").glob("python3*/site-packages"))
    env = ros_env(domain)
    env["AMENT_PREFIX_PATH"] = str(prefix)
    env["PYTHONPATH"] = os.pathsep.join(p for p in (str(site), env.get("PYTHONPATH", "")) if p)
    return env


def ros2_run_path(package: str, executable: str, env: dict[str, str]) -> Path:
    """Resolve an executable as ``ros2 run`` does: ament index prefix + lib/<package>/<name>."""
    code = f"from ament_index_python.packages import get_package_prefix; print(get_package_prefix({package!r}))"
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True)
    return Path(out.stdout.strip()) / "lib" / package / executable


# ---- the TIAGo-shaped rig (test_robot_tiago, test_sensors_tiago, test_fusion_nodes)
#: what a TIAGo's estimator, controller and trajectory take: the estimator and the trajectory read
#: the base's odometry topic
TIAGO_REMAP = ("-r", "odom:=mobile_base_controller/odom")


def tiago_param_file(
    path: Path, sets: tuple[str, ...], plant: dict | None = None, estimator: dict | None = None
) -> tuple[Path, object]:
    """E2 with ``sets`` as a TIAGo-shaped run's parameter file at ``path``: ``plant.interface:
    tiago`` (its drivers' topics, stamps and wall clock), ``use_sim_time`` false, the estimator's
    torques from the efforts; ``plant``, ``estimator``: further parameters. Returns (path, config)."""
    import yaml

    from slip_ukf_ros.base.config import load_config

    config = load_config(E2, list(sets))
    doc = config.to_param_file()
    doc["/**"]["ros__parameters"]["use_sim_time"] = False
    doc["plant"]["ros__parameters"].update(interface="tiago", **(plant or {}))
    doc["estimator"]["ros__parameters"].update(torque_source="joint_states", history_length=0.05, **(estimator or {}))
    for section in doc.values():
        for key in [k for k, v in section["ros__parameters"].items() if isinstance(v, list) and not v]:
            del section["ros__parameters"][key]
    path.write_text(yaml.safe_dump(doc))
    return path, config


def _estimator_done(peer, sent: int | None) -> int | None:
    """The ``steps`` of the estimator's latest 1 Hz summary once it says the run's measurements
    are stepped, else None: with ``sent`` (the fused estimator), it took that many messages and
    none is queued (``*_received``, ``queued``) or ten summaries in a row (ten seconds of its own
    running) said the same; without, two summaries in a row counted the same steps."""
    summaries = [s["values"] for s in peer.statuses("estimator") if "steps" in s["values"]]  # running or predicting
    if len(summaries) < 2:
        return None
    last = summaries[-1]
    if sent is None:
        return int(last["steps"]) if last["steps"] == summaries[-2]["steps"] else None
    received = [sum(int(v) for k, v in s.items() if k.endswith("_received")) for s in summaries if "queued" in s]
    if received and received[-1] >= sent and int(last.get("queued", 1)) == 0:
        return int(last["steps"])
    return int(last["steps"]) if len(received) >= 10 and len(set(received[-10:])) == 1 else None


def run_tiago_rig(
    tmp_path: Path,
    params: Path,
    listen: tuple[str, ...],
    estimator_args: tuple[str, ...] = (),
    drain: tuple[str, ...] = (),
    trajectory_args: tuple[str, ...] = TIAGO_REMAP,
):
    """Estimator, controller, trajectory and a TIAGo-shaped plant as the README's robot recipe
    starts them (real processes over DDS, SIGINT at the end as on a robot); a test peer takes
    ``listen`` (two subscriptions each: readiness counts a recorder too). The peer keeps each
    message's bytes and decodes them after the run (a Python callback that decodes falls behind a
    200 Hz IMU, and a keep-all reader that falls behind slows its writers), except the status
    topics, decoded as they come. ``trajectory_args``: the trajectory's remapping (it answers each
    stamp of the topic it takes as ``odom``; the controller pairs that reference with the estimate of
    the same stamp). Before the estimator is stopped, it has stepped the run's
    measurements (:func:`_estimator_done`; ``drain``: the plant topics whose messages the fused
    estimator must have taken) and the peer has taken each of its steps' outputs. Returns the
    peer (``got``: decoded messages per topic) and the final values of the plant and the estimator."""
    import faults_peer as fp

    from slip_ukf_ros.nodes.messaging import STEP_QOS, qos_for
    from slip_ukf_ros.wire import msgs as m
    from slip_ukf_ros.wire import robot_msgs

    peer = fp.Peer(fp.domain(0), name="listener")
    store = peer.T.typestore
    raw: dict[str, list[bytes]] = {t: [] for t in listen}
    for topic in dict.fromkeys((*listen, "/diagnostics", m.RUN_CONTROL)):
        typename = robot_msgs.topic_type(topic)
        live = topic in ("/diagnostics", m.RUN_CONTROL)

        def keep(data: bytes, t: str = topic, name: str = typename, now: bool = live) -> None:
            peer.got[t].append(store.deserialize_cdr(data, name)) if now else raw[t].append(data)

        qos = qos_for(topic) if topic in m.TOPICS else STEP_QOS
        for k in range(2):
            cb = keep if k == 0 else (lambda _r: None)
            peer.subs[topic].append(peer.node.create_subscription(peer._types(typename), topic, cb, qos, raw=True))
    procs = {}
    try:
        for name, args in (
            ("estimator", (*TIAGO_REMAP, *estimator_args)),
            ("controller", ()),
            ("trajectory", trajectory_args),
            ("plant", ()),
        ):
            log = tmp_path / f"{name}.log"
            procs[name] = (fp.start_node(name, peer.domain, log, *args, params=params), log)
        plant = procs["plant"][0]
        peer.wait(lambda: plant.poll() is not None, HANG_GUARD, "the plant's end")
        assert plant.returncode == 0, procs["plant"][1].read_text()
        final = peer.statuses("plant", "final")[-1]["values"]
        sent = sum(int(final[f"published:{t}"]) for t in drain) if drain else None
        steps: list[int] = []
        peer.wait(
            lambda: steps.append(_estimator_done(peer, sent) or 0) or steps[-1] > 0,
            HANG_GUARD,
            "the estimator's last step",
        )
        outputs = [t for t in ("/slip_ukf/slip", "/slip_ukf/step_status") if t in raw]
        # a reader drops what it has not taken when its writer leaves: take every step first
        peer.wait(lambda: all(len(raw[t]) >= steps[-1] for t in outputs), HANG_GUARD, "the estimator's outputs")
        for name in ("estimator", "controller", "trajectory"):
            proc, log = procs.pop(name)
            proc.send_signal(signal.SIGINT)
            peer.wait(lambda p=proc: p.poll() is not None, HANG_GUARD, f"{name} to exit")
            assert proc.returncode == 0 and "Traceback" not in log.read_text(), log.read_text()
    finally:
        for proc, log in procs.values():
            if proc.poll() is None:
                fp.stop_node(proc, log)
        peer.close()
    for topic, items in raw.items():
        typename = robot_msgs.topic_type(topic)
        peer.got[topic].extend(store.deserialize_cdr(data, typename) for data in items)
    finals = {name: peer.statuses(name, "final")[-1]["values"] for name in ("plant", "estimator")}
    return peer, finals
