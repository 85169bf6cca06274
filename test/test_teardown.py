"""A node leaves even when the recorder never confirms its messages (the teardown hang, issue 16).

One real ``trajectory`` process and a peer in the test process that is *named* ``recorder`` (so
the node waits for its ``recorded`` status after the final one) but never confirms anything. On
SIGINT the node publishes its final status on the run control topic, waits its documented
:data:`~slip_ukf_ros.nodes.common.INTERRUPT_RECORDED_TIMEOUT`, says so, tears down under its
guard and exits 0. The 120 s wait is a hang guard, not a bound.
"""

from __future__ import annotations

import signal

import faults_peer as fp
import ros_helpers as rh
from faults_peer import Peer, start_node

from slip_ukf_ros import msgs
from slip_ukf_ros.nodes.common import INTERRUPT_RECORDED_TIMEOUT, TEARDOWN_LINE, UP_LINE


def test_node_leaves_when_the_recorder_never_confirms(tmp_path) -> None:
    domain = fp.domain()
    peer = Peer(domain, name="recorder")  # the node looks for a recorder by name
    peer.subscriber(msgs.RUN_CONTROL, copies=2)
    log = tmp_path / "trajectory.log"
    proc = start_node("trajectory", domain, log)
    try:
        assert rh.wait_for_text(log, UP_LINE, 120, proc), log.read_text()
        peer.wait(lambda: peer.matched([], [msgs.RUN_CONTROL]), 120, "the node's run control publisher")
        proc.send_signal(signal.SIGINT)
        peer.wait(lambda: bool(peer.statuses("trajectory", "final")), 120, "the final status")
        rc = proc.wait(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
        peer.close()
    text = log.read_text()
    assert rc == 0, text
    final = peer.statuses("trajectory", "final")[-1]["values"]
    assert final["reason"] == "interrupted (SIGINT)"
    assert f"did not confirm within {INTERRUPT_RECORDED_TIMEOUT:g} s" in text, text
    assert f"trajectory: {TEARDOWN_LINE}" in text and "Timeout (" not in text, text
