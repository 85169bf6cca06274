"""A node leaves even when the recorder never confirms its messages (the teardown hang, docs/nodes.md).

One real ``trajectory`` process and a peer in the test process that is *named* ``recorder`` (so
the node waits for its ``recorded`` status after the final one) but never confirms anything. On
SIGINT the node publishes its final status on the run control topic, waits its documented
:data:`~slip_ukf_ros.nodes.common.INTERRUPT_RECORDED_TIMEOUT`, says so, tears down under its
guard and exits 0. The waits are hang guards (rh.HANG_GUARD), not bounds.
"""

from __future__ import annotations

import signal
import time

import faults_peer as fp
import ros_helpers as rh
from faults_peer import Peer, start_node

from slip_ukf_ros.nodes.common import INTERRUPT_RECORDED_TIMEOUT
from slip_ukf_ros.nodes.runner import TEARDOWN_LINE, UP_LINE
from slip_ukf_ros.wire import msgs


def _sigint_run(tmp_path, attempt: int) -> tuple[int, str, list]:
    """One node, SIGINT once its run control publisher is matched; (exit status, log, finals)."""
    domain = fp.domain()
    peer = Peer(domain, name="recorder")  # the node looks for a recorder by name
    peer.subscriber(msgs.RUN_CONTROL, copies=2)
    log = tmp_path / f"trajectory_{attempt}.log"
    proc = start_node("trajectory", domain, log)
    try:
        assert rh.wait_for_text(log, UP_LINE, rh.HANG_GUARD, proc), log.read_text()
        peer.wait(lambda: peer.matched([], [msgs.RUN_CONTROL]), rh.HANG_GUARD, "the node's run control publisher")
        proc.send_signal(signal.SIGINT)
        deadline = time.monotonic() + rh.HANG_GUARD  # a hang guard, not a bound
        while proc.poll() is None and time.monotonic() < deadline:
            peer.spin(0.05)  # take the final status while the node is there (a reader drops it after)
        return proc.wait(timeout=1), log.read_text(), peer.statuses("trajectory", "final")
    finally:
        if proc.poll() is None:
            proc.kill()
        peer.close()


def test_node_leaves_when_the_recorder_never_confirms(tmp_path) -> None:
    """The node must know the recorder when it finishes: its graph learns of it by DDS discovery,
    which under load can lag the peer's view of the node (then the node rightly leaves at once,
    without a recorder to wait for, seen once in three loaded passes). Such an attempt does not
    test the case and is repeated (at most 5 times; the assertions hold for the one that does)."""
    for attempt in range(5):
        rc, text, finals = _sigint_run(tmp_path, attempt)
        if f"did not confirm within {INTERRUPT_RECORDED_TIMEOUT:g} s" in text:
            break
        assert rc == 0 and "recorder" not in text, text  # it left at once: no recorder in its graph yet
    assert rc == 0, text
    assert finals and finals[-1]["values"]["reason"] == "interrupted (SIGINT)", text
    assert f"did not confirm within {INTERRUPT_RECORDED_TIMEOUT:g} s" in text, text
    assert f"trajectory: {TEARDOWN_LINE}" in text and "Timeout (" not in text, text
