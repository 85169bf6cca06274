"""The process of one node: scheduling, rclpy init with one-line errors, the spin loop with
SIGINT/SIGTERM as flags, and the guarded teardown (docs/nodes.md "Spinning and the end of a node
process")."""

from __future__ import annotations

import gc
import signal
import sys
from typing import Any, ClassVar, Protocol

import rclpy

from slip_ukf_ros.base import config as cfg
from slip_ukf_ros.base.param_file import ConfigError


class RunnableNode(Protocol):
    """What :func:`run` needs of a node: ``nodes/common.py``'s ``SlipNode`` (an rclpy ``Node``) is the
    one implementation. ``done`` ends the spin loop; ``finishing`` is set once the final status is
    on its way; ``exit_code`` is the process's exit status."""

    NAME: ClassVar[str]
    done: bool
    finishing: bool
    exit_code: int

    def spin_timeout(self) -> float: ...  # s (wall) for the next ``spin_once``

    def poll(self) -> None: ...

    def interrupt(self, reason: str) -> None: ...

    def fail(self, message: str, values: dict[str, Any] | None = None) -> None: ...

    def close(self) -> None: ...

    def destroy_node(self) -> None: ...


UP_LINE = "up: waiting for peers"  # printed once a node spins (tests and the launcher wait for it)
TEARDOWN_LINE = "teardown"  # printed when the spin loop has ended (the launcher looks for what follows)
TEARDOWN_GUARD = 20.0  # s (wall) for close / shutdown / destroy before the stacks are dumped and the process exits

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


# --------------------------------------------------------------------------- the heap


def settle_heap() -> None:
    """Collect once, then freeze every surviving object (modules, compiled kernels, the node's
    tables) into the collector's permanent generation, so that a full collection during the run
    walks only what the run allocated. Called before the spin loop and again when the node is
    ready (docs/performance.md §6: unfrozen, the gen-2 collections of a free-run took 95-180 ms
    in the estimator and controller and 29 ms in the trajectory, each a burst of deadline misses)."""
    gc.collect()
    gc.freeze()


# --------------------------------------------------------------------------- main


def _params_file_error(args: list[str]) -> str | None:
    """Our one-line message for a ``--params-file`` we cannot read (before rcl parses it and
    logs its own multi-line error); sections of other nodes are left to rcl, which ignores them."""
    ros = args[args.index("--ros-args") :] if "--ros-args" in args else []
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


def run(node_cls: type[RunnableNode], args: list[str] | None = None) -> int:
    """init / spin / shutdown of one node; returns the process exit status.

    0 after a completed run or SIGINT/SIGTERM (final status published and recorded, see the
    module notes); 1 after a failure (an exception, a plant blow-up); 2 for a parameter error or
    an unreadable parameter file (one line on stderr, no traceback).
    """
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
    import faulthandler

    faulthandler.register(signal.SIGUSR1, all_threads=True)  # `kill -USR1 PID`: every thread's stack into the log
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
    settle_heap()
    print(f"{name}: {UP_LINE} (scheduling: {sched})", flush=True)
    code = 1
    try:
        code = _spin(node, executor, stop)
    finally:
        _teardown(node, previous)
    return code


def _spin(node: RunnableNode, executor: Any, stop: list[int]) -> int:
    """The event loop until the node is done; SIGINT/SIGTERM (``stop``) end it as the module notes
    say; an exception in a callback is logged, then the node fails (exit 1)."""
    import traceback

    name = node.NAME
    handled = 0
    errors = 0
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


def _teardown(node: RunnableNode, previous: dict[int, Any]) -> None:
    """Close the node's resources, shut rclpy down and destroy the node (its endpoints leave the
    graph), under a guard that stays armed through the interpreter's finalisation (rclpy's and
    Fast DDS's objects): past :data:`TEARDOWN_GUARD` s (wall) every thread's stack goes into the
    log and the process exits with status 1 (the launcher names it in ``teardown_killed``)."""
    import faulthandler

    print(f"{node.NAME}: {TEARDOWN_LINE}", flush=True)
    faulthandler.dump_traceback_later(TEARDOWN_GUARD, exit=True)
    try:
        node.close()
    finally:
        rclpy.try_shutdown()
        node.destroy_node()
        for s, h in previous.items():
            signal.signal(s, h)
