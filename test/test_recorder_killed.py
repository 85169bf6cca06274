"""A recorder killed with SIGKILL mid-run. The launcher stops the run naming it; our
readers read the bag to its last complete chunk; ``slip-ukf-analyze --repair`` rewrites it complete
so that rosbags' AnyReader and the ``mcap`` reader open it and read every message that was on disk
before the kill; metrics.json has the published counts from the nodes' own final reports.

Slow (``make test-slow``): with their recorder gone the nodes wait for its confirmation of their
final statuses until their own timeout (measured 6.6 min for the module on a loaded 2-core machine).
"""

from __future__ import annotations

import json
import warnings

import faults_peer as fp
import pytest
import ros_helpers as rh

from slip_ukf_ros.bag import reader as rd
from slip_ukf_ros.wire import msgs

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def killed_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("killed") / "run"
    domain = fp.domain()
    proc = rh.start_launch(rh.E2, out, rh.UNTIL_STOPPED, env=fp.env())
    stdout, stderr = rh.kill_node_mid_run(proc, out, "recorder", domain, 5.0)  # 500 steps: several MCAP chunks
    bag = out / "bag"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", rd.TruncatedBagWarning)
        before = rd.read_series(bag)  # what was on disk: read by our reader, before the repair
    return {"out": out, "bag": bag, "rc": proc.returncode, "stderr": stderr, "before": before}


def test_the_run_stops_naming_the_recorder_and_counts_come_from_the_nodes(killed_run):
    assert killed_run["rc"] == 1, killed_run["stderr"]
    assert "node 'recorder' died (killed by SIGKILL)" in killed_run["stderr"]
    m = json.loads((killed_run["out"] / "metrics.json").read_text())
    assert m["status"] == "failed" and m["published_source"].startswith("node logs")
    assert m["faults_source"].startswith("node logs for controller, estimator, plant, trajectory")
    assert m["faults"]["plant"]["missed_steps"] is not None and m["faults"]["estimator"]["resets"] is not None
    published = {t: v["published"] for t, v in m["messages"].items()}
    for topic in ("/clock", "/odom", "/slip_ukf/slip", *msgs.TORQUE_TOPICS):
        assert published[topic] >= 500, (topic, published[topic])  # the nodes went on after the kill
        assert m["messages"][topic]["recorded"] <= published[topic]


def test_repair_makes_the_bag_readable_by_anyreader_and_mcap(killed_run):
    from mcap.reader import make_reader
    from rosbags.highlevel import AnyReader

    bag, before = killed_run["bag"], killed_run["before"]
    assert before.truncated and before.counts["/clock"] > 0
    assert not (bag / "metadata.yaml").exists()
    r = rh.run_command(
        [str(rh.VENV_BIN / "slip-ukf-analyze"), str(killed_run["out"]), "--repair", "--json"], rh.ros_env(), timeout=600
    )
    assert r.returncode == 0, r.stderr
    assert "repaired" in r.stderr and "Traceback" not in r.stderr
    assert (bag.parent / "bag.truncated").is_dir()  # the original is kept
    counts: dict[str, int] = {}
    with AnyReader([bag]) as reader:
        for conn, _t, _raw in reader.messages():
            counts[conn.topic] = counts.get(conn.topic, 0) + 1
    assert counts == {t: n for t, n in before.counts.items() if n}  # every message on disk before the kill
    with next(bag.glob("*.mcap")).open("rb") as fh:
        mreader = make_reader(fh)
        assert mreader.get_summary() is not None
        n = sum(1 for _ in mreader.iter_messages(topics=["/clock"]))
    assert n == before.counts["/clock"]
    again = rh.run_command([str(rh.VENV_BIN / "slip-ukf-analyze"), str(bag), "--repair"], rh.ros_env(), timeout=600)
    assert again.returncode == 0 and "nothing to repair" in again.stderr
