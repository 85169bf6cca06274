"""``slip-ukf-launch``: the ROS 2 node suite as separate processes, recorded to ``DIR/bag/``.

Validates the parameter file first (exit 2 on a mistake), writes the effective parameters to
``DIR/params.yaml`` and starts recorder, estimator, controller, trajectory and plant (last), each
as ``python -m slip_ukf_ros.nodes.NAME --ros-args --params-file DIR/params.yaml`` with its output
in ``DIR/logs/NAME.log``. Unless set already, ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` and a
free ``ROS_DOMAIN_ID`` of the shared pool (:mod:`slip_ukf_ros.app.domains`: ``SLIP_UKF_DOMAIN_RANGE``,
default 1–101, held with a lock file in ``/tmp/slip_ukf_ros_domains/``) are set.
The plant starts stepping once every node reported its endpoints matched. At the end
``DIR/metrics.json`` is computed from the bag with the same scoring as ``slip-ukf-sim``.
Ctrl-C / SIGTERM stop the children (SIGINT, then SIGTERM, then SIGKILL) with the bag closed; a
node that dies stops the run with a non-zero exit naming it. Either way every node that could
publishes its final status first and the recorder confirms it, so the bag holds every message
published until then, and ``DIR/metrics.json`` is written with ``status`` ``interrupted`` or
``failed`` and the published-vs-recorded counts. The output directory is checked before anything
starts: writable (a file is written and removed) and with room for the bag (about
:data:`BAG_BYTES_PER_STEP` per step, see :func:`check_room`); ``--out`` never reuses a non-empty
directory unless ``--overwrite`` is given. ``--scheduling realtime`` (default)
runs the nodes under SCHED_FIFO where permitted (measured on 2 cores: lock-step 1.2-1.5x faster,
free-run p99 latency 2.9 instead of 7.6 ms, and other load on the machine cannot starve the run);
a Fast DDS profile (heartbeats every 50 ms) makes the final acknowledgements quick.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import signal
import sys
import time
from pathlib import Path
from typing import IO, Any

import yaml

from slip_ukf_ros.app import domains, processes
from slip_ukf_ros.app.launch_metrics import (
    fill_published,
    metrics_from_bag,
    partial_metrics,
)
from slip_ukf_ros.app.processes import (
    Child,
    describe_exit,
    log_error_line,
    node_environment,
)
from slip_ukf_ros.base import cli, progress
from slip_ukf_ros.base.cli import UserError, prepare_out_dir, run_cli
from slip_ukf_ros.base.config import Config, load_config

NODE_ORDER = ("recorder", "estimator", "controller", "trajectory", "plant")  # plant last
DOMAIN_LOCK_DIR = domains.LOCK_DIR
# s per escalation step (SIGINT → SIGTERM → SIGKILL); > the recorder's 8 s drain, with margin for a loaded machine
STOP_GRACE = 15.0
FOLLOW_TIMEOUT = 90.0  # s for the others to leave after the plant finished: > their RECORDED_TIMEOUT + ACK_TIMEOUT
EARLY_EXIT_GRACE = 3.0  # s a node may exit 0 before the plant does
EXIT_FAILED = 1
PROGRESS_FORMAT = "{l_bar}{bar}| {n:.1f}/{total:.1f} s simulated [{elapsed}<{remaining}]"
LOG_TAIL = 15  # lines of a failed node's log shown on stderr
EXIT_INTERRUPTED = 130
BAG_BYTES_PER_STEP = 1500  # measured: E2 (ODE) bag 1.02 MB for 1001 steps; PyBullet adds the torso joint
ROOM_MARGIN = 1.5  # free space asked for: margin x estimated bag + logs
ROOM_BASE = 16 * 2**20  # bytes: logs, params, metrics, filesystem slack


class RunFailedError(Exception):
    """The run stopped abnormally (a node died, nothing matched in time); ``node`` names it."""

    def __init__(self, message: str, node: str | None = None):
        super().__init__(message)
        self.node = node


# --------------------------------------------------------------------------- run directory


def check_room(out: Path, steps: int) -> int:
    """Raise UserError unless ``out`` has room for the bag of ``steps`` steps; the bytes needed."""
    need = int(ROOM_BASE + ROOM_MARGIN * BAG_BYTES_PER_STEP * (steps + 1))
    try:
        free = shutil.disk_usage(out).free
    except OSError as exc:
        raise UserError(f"--out {out}: cannot query free space ({exc.strerror or exc})") from None
    if free < need:
        raise UserError(
            f"--out {out}: not enough free space: {free / 2**20:.1f} MiB free, the run needs about "
            f"{need / 2**20:.1f} MiB ({steps} steps)"
        )
    return need


def write_param_file(config: Config, path: Path) -> Path:
    """The effective parameters as a ROS 2 parameter file (empty lists left out: rcl cannot type them)."""
    data = config.to_param_file()
    data["/**"]["ros__parameters"]["use_sim_time"] = True  # the suite runs on the plant's /clock
    for section in data.values():
        params = section["ros__parameters"]
        for key in [k for k, v in params.items() if isinstance(v, list) and not v]:
            del params[key]
    path.write_text(yaml.safe_dump(data, sort_keys=False, default_flow_style=None))
    return path


# --------------------------------------------------------------------------- the children


def stop_children(children: list[Child], grace: float = STOP_GRACE) -> None:
    """SIGINT → SIGTERM → SIGKILL; the recorder last, so it records what the others sent."""
    processes.stop_children(children, grace)


class Suite:
    """Starts the nodes, watches them, stops them."""

    def __init__(
        self,
        out: Path,
        params: Path,
        env: dict[str, str],
        ready_timeout: float,
        timeout: float | None,
        scheduling: str = "realtime",
        freerun: bool = False,
    ):
        self.out, self.params, self.env = out, params, env
        self.scheduling, self.freerun = scheduling, freerun
        self.ready_timeout, self.timeout = ready_timeout, timeout
        self.children: list[Child] = []
        self.teardown_killed: list[str] = []  # nodes killed after their final report (kill_hung_after_final)
        self.interrupted: int | None = None
        self.started_at: float | None = None
        self.progress: Any = None  # a progress bar of simulated seconds (slip_ukf_ros.base.progress)

    def start(self) -> None:
        from slip_ukf_ros.nodes.runner import SCHED_ENV

        logs = self.out / "logs"
        logs.mkdir(exist_ok=True)
        for name in NODE_ORDER:
            cmd = [sys.executable, "-m", f"slip_ukf_ros.nodes.{name}", "--ros-args", "--params-file", str(self.params)]
            env = dict(self.env)
            if self.scheduling == "realtime":
                env[SCHED_ENV] = "fifo-low" if name == "recorder" and self.freerun else "fifo"
            self.children.append(Child(name, cmd, env, logs / f"{name}.log"))

    def child(self, name: str) -> Child:
        return next(c for c in self.children if c.name == name)

    def watch(self) -> None:
        """Return when the run completed; raise RunFailedError / set ``interrupted`` otherwise."""
        from slip_ukf_ros.nodes.common import START_LINE

        t0 = time.monotonic()
        plant = self.child("plant")
        plant_done_at: float | None = None
        while True:
            if self.interrupted is not None:
                return
            now = time.monotonic()
            if self.progress is not None and not self.progress.disable:
                self.progress.update(max(0.0, recorded_sim_time(self.child("recorder").log_path) - self.progress.n))
            if self.started_at is None and START_LINE in plant.log_text():
                self.started_at = now
            rc = plant.returncode
            if rc is not None:
                if rc != 0 and not self.timed_out_in_teardown(plant):
                    raise self.died(plant, rc)
                plant_done_at = plant_done_at or now
            for c in self.children:
                if c is plant:
                    continue
                rc = c.returncode
                if rc is None:
                    continue
                if rc != 0 and not self.timed_out_in_teardown(c):
                    raise self.died(c, rc)
                if plant_done_at is None and now - c.exited_at > EARLY_EXIT_GRACE:
                    raise RunFailedError(f"node '{c.name}' left before the run ended; see {c.log_path}", c.name)
            if plant_done_at is not None:
                if all(c.returncode is not None for c in self.children):
                    return
                if now - plant_done_at > FOLLOW_TIMEOUT:
                    self.kill_hung_after_final()
                    late = [c.name for c in self.children if c.returncode is None]
                    if late:
                        raise RunFailedError(f"node(s) {', '.join(late)} did not stop after the plant finished")
                    return
            if self.started_at is None and now - t0 > self.ready_timeout:
                waiting = [ln for ln in plant.log_text().splitlines() if "waiting for" in ln]
                why = waiting[-1].split("waiting for:", 1)[-1].strip() if waiting else "the plant never reported"
                raise RunFailedError(f"the nodes did not match within {self.ready_timeout:g} s (waiting for: {why})")
            if self.timeout is not None and now - t0 > self.timeout:
                raise RunFailedError(f"run exceeded --timeout {self.timeout:g} s")
            time.sleep(0.05)

    @staticmethod
    def died(c: Child, rc: int) -> RunFailedError:
        why = log_error_line(c.log_text()) if rc > 0 else None
        detail = f": {why}" if why else ""
        return RunFailedError(f"node '{c.name}' died ({describe_exit(rc)}){detail}; see {c.log_path}", c.name)

    def timed_out_in_teardown(self, c: Child) -> bool:
        """A node that exited 1 from its own teardown guard (nodes/common.py ``_teardown``: its
        loop had ended, the final status was out; its log holds every thread's stack): named in
        ``teardown_killed`` and on stderr; the run's data are complete."""
        from slip_ukf_ros.nodes.runner import TEARDOWN_LINE

        if c.name in self.teardown_killed:
            return True
        text = c.log_text()
        marker = f"{c.name}: {TEARDOWN_LINE}"
        if c.returncode != 1 or marker not in text:
            return False
        before, after = text.split(marker, 1)
        if "; published {" not in before or "Timeout (" not in after:  # no final report, or no guard
            return False
        self.teardown_killed.append(c.name)
        print(
            f"slip-ukf-launch: warning: node '{c.name}' did not finish its teardown; it left by its "
            f"guard (stacks in {c.log_path})",
            file=sys.stderr,
            flush=True,
        )
        return True

    def kill_hung_after_final(self) -> None:
        """A node that logged its final report ("plant finished; published ...": its messages are
        out and counted) but did not exit within FOLLOW_TIMEOUT hangs in its teardown (seen about
        once in 25 launches on a loaded machine, in rclpy's shutdown): kill it, name it in
        ``teardown_killed`` and on stderr; the run's data are complete. A node without its final
        report is still a failure."""
        for c in self.children:
            if c.returncode is None and "plant finished; published" in c.log_text():
                c.signal(signal.SIGKILL)
                c.proc.wait()
                self.teardown_killed.append(c.name)
                print(
                    f"slip-ukf-launch: warning: node '{c.name}' hung after its final report; killed (see {c.log_path})",
                    file=sys.stderr,
                    flush=True,
                )

    def stop(self) -> None:
        stop_children(self.children)
        for c in self.children:
            c.close()


def recorded_sim_time(log_path: Path) -> float:
    """Simulated seconds recorded so far: the recorder's last progress line (0 before it)."""
    from slip_ukf_ros.nodes.recorder import PROGRESS_PREFIX

    try:
        with open(log_path, "rb") as fh:
            fh.seek(max(0, fh.seek(0, os.SEEK_END) - 512))
            tail = fh.read().decode(errors="replace")
    except OSError:
        return 0.0
    found = [ln for ln in tail.splitlines() if ln.startswith(PROGRESS_PREFIX) and ln.endswith(" s")]
    return float(found[-1][len(PROGRESS_PREFIX) : -2]) if found else 0.0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="slip-ukf-launch", description=__doc__.splitlines()[0])
    cli.add_params_args(parser)
    cli.add_out_args(
        parser, "output directory (bag/, logs/, params.yaml, metrics.json)", "allow reusing an existing run directory"
    )
    parser.add_argument(
        "--ready-timeout",
        type=float,
        default=60.0,
        metavar="S",
        help="wall seconds for every node to match before the first step (default 60)",
    )
    parser.add_argument("--timeout", type=float, default=None, metavar="S", help="stop the run after S wall seconds")
    parser.add_argument(
        "--scheduling",
        choices=("realtime", "normal"),
        default="realtime",
        help="realtime (default): every node under SCHED_FIFO when permitted (root or CAP_SYS_NICE), "
        "else normal; normal: leave the scheduler alone",
    )
    return cli.add_tail_args(parser)


def main(argv: list[str] | None = None) -> int:
    return run_cli(build_parser(), _main, argv)


def claim_domain() -> tuple[int | None, list[IO[str]]]:
    """This run's ROS_DOMAIN_ID and its locks (:func:`slip_ukf_ros.app.domains.for_run`); (None, [])
    after printing one line when the domain is taken (exit 1); UserError for a bad value (exit 2)."""
    env = dict(os.environ)
    env.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    try:
        return domains.for_run(env)
    except domains.DomainBusyError as exc:
        print(f"slip-ukf-launch: error: {exc}", file=sys.stderr)
        return None, []
    except domains.DomainError as exc:
        raise UserError(str(exc)) from None


def shared_topics(metrics: dict[str, Any]) -> list[str]:
    """Topics with more messages recorded than this run published: another run on the domain."""
    messages = metrics.get("messages") or {}
    return [
        f"{t} ({m['recorded']} recorded, {m['published']} published)"
        for t, m in messages.items()
        if m.get("published") is not None and m["recorded"] > m["published"]
    ]


def _main(args: argparse.Namespace) -> int:
    config = load_config(args.params, args.set)
    if config.node("plant")["interface"] != "suite":
        raise UserError(
            f"plant.interface: {config.node('plant')['interface']!r} is a robot's topics, for nodes started by hand "
            "(README 'On your robot'); slip-ukf-launch runs the suite: allowed plant.interface: suite"
        )
    domain, locks = claim_domain()
    if domain is None:
        return EXIT_FAILED
    try:
        return _run(args, config, domain)
    finally:
        for fh in locks:
            fh.close()


def _run(args: argparse.Namespace, config: Config, domain: int) -> int:
    out = prepare_out_dir(args.out, args.overwrite).absolute()
    for stale in ("bag", "logs"):
        if (out / stale).exists():
            shutil.rmtree(out / stale)
    for stale in ("metrics.json", "params.yaml", "fastdds.xml"):
        (out / stale).unlink(missing_ok=True)
    from slip_ukf_ros.compose.factory import step_count

    check_room(out, step_count(config))
    config.nodes["recorder"]["out"] = str(out / "bag")
    params = write_param_file(config, out / "params.yaml")
    env, lock = node_environment(fastdds_profile=out / "fastdds.xml", domain=domain)
    freerun = config.node("plant")["clock_mode"] == "freerun"
    suite = Suite(out, params, env, args.ready_timeout, args.timeout, args.scheduling, freerun)

    def on_signal(signum: int, _frame: Any) -> None:
        suite.interrupted = signum

    previous = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    failure: str | None = None
    tic = time.perf_counter()
    try:
        print(f"slip-ukf-launch: ROS_DOMAIN_ID={env['ROS_DOMAIN_ID']}, logs in {out / 'logs'}", flush=True)
        suite.start()
        try:
            with progress.bar(
                config.shared["duration"], "slip-ukf-launch", unit="s", quiet=args.quiet, bar_format=PROGRESS_FORMAT
            ) as bar:
                suite.progress = bar
                suite.watch()
        except RunFailedError as exc:
            failure = str(exc)
            print(f"slip-ukf-launch: error: {failure}; stopping the run", file=sys.stderr, flush=True)
            if exc.node is not None:
                tail = suite.child(exc.node).log_text().splitlines()[-LOG_TAIL:]
                print("\n".join(f"  {exc.node}| {line}" for line in tail), file=sys.stderr, flush=True)
    finally:
        suite.stop()
        for s, h in previous.items():
            signal.signal(s, h)
        if lock is not None:
            lock.close()
    wall = time.perf_counter() - tic
    if suite.interrupted is not None or failure is not None:
        return _finish_partial(out, config, suite.interrupted, failure, wall)
    return _finish_completed(out, config, domain, suite.teardown_killed, wall)


def _finish_partial(out: Path, config: Config, interrupted: int | None, failure: str | None, wall: float) -> int:
    """metrics.json and the exit status of an interrupted or failed run."""
    bag = out / "bag"
    status = "interrupted" if interrupted is not None else "failed"
    why = signal.Signals(interrupted).name if interrupted is not None else failure
    metrics = partial_metrics(bag, config, status, why)
    fill_published(metrics, out / "logs")
    metrics.setdefault("timing", {})["launch_wall_s"] = wall
    (out / "metrics.json").write_text(json.dumps(metrics, indent=2) + "\n")
    counts = (
        "every published message recorded"
        if metrics.get("messages_complete")
        else ("bag counts differ from published counts (a node died without its final status)")
    )
    if interrupted is not None:
        print(f"slip-ukf-launch: interrupted ({why}); bag in {bag}: {counts}", file=sys.stderr)
        return EXIT_INTERRUPTED
    print(f"slip-ukf-launch: run failed; partial bag in {bag}: {counts}", file=sys.stderr)
    return EXIT_FAILED


def _finish_completed(out: Path, config: Config, domain: int, teardown_killed: list[str], wall: float) -> int:
    """metrics.json, the summary line and the exit status of a run that completed."""
    bag = out / "bag"
    metrics = metrics_from_bag(bag, config)
    metrics["status"] = "completed"
    metrics["teardown_killed"] = teardown_killed
    metrics["timing"]["launch_wall_s"] = wall
    shared = shared_topics(metrics)
    if shared:
        metrics["status"], metrics["reason"] = "failed", f"ROS_DOMAIN_ID={domain} shared with another run"
    (out / "metrics.json").write_text(json.dumps(metrics, indent=2) + "\n")
    if shared:
        print(
            f"slip-ukf-launch: error: ROS_DOMAIN_ID={domain} was shared with another run: {', '.join(shared[:3])}; "
            f"the bag in {bag} mixes both",
            file=sys.stderr,
        )
        return EXIT_FAILED
    te, sr = metrics["tracking_error"], metrics["slip_rmse"]
    rt = metrics["timing"]["round_trip_ms"]
    print(
        f"steps {metrics['steps']}  missed {metrics['missed_steps']}  |e| mean {te['mean']:.4f} max {te['max']:.4f} "
        f"final {te['final']:.4f}  slip RMSE L {_fmt(sr['left'])} R {_fmt(sr['right'])}  "
        f"RTF {_fmt(metrics['timing']['real_time_factor'], 1)}  round trip median {_fmt(rt['median'], 2)} ms "
        f"p99 {_fmt(rt['p99'], 2)} ms  -> {out}"
    )
    if not metrics["messages_complete"]:
        lost = {t: m for t, m in metrics["messages"].items() if m["published"] != m["recorded"]}
        print(f"slip-ukf-launch: warning: bag counts differ from published counts: {lost}", file=sys.stderr)
    return 0


def _fmt(x: float | None, digits: int = 4) -> str:
    return "n/a" if x is None else f"{x:.{digits}f}"


if __name__ == "__main__":
    sys.exit(main())
