"""run.mcap from byte templates (bag/runlog.py, wire/cdr_template.py) against the reference writer.

The fast writer must produce the reference writer's file byte for byte (same bytes, same
chunks, same index): both are deterministic functions of the run log, so any difference is a
serialisation bug. The log of a real short E2 run is used, with the slip mask and NaNs varied
to reach every template shape (all four /ground_truth/slip name lists).
"""

from __future__ import annotations

import numpy as np
import pytest

from slip_ukf_ros.bag.runlog import ExtraMessage, write_run_mcap, write_run_mcap_reference
from slip_ukf_ros.base.config import load_config
from slip_ukf_ros.compose.factory import robot_params
from slip_ukf_ros.wire import Template, cdr_layout, msgs

E2 = "e2_ode_alpha0001_bezier.yaml"


@pytest.fixture(scope="module")
def run(params_dir):
    from slip_ukf_ros.app.sim import run_experiment

    config = load_config(params_dir / E2, ["duration=3.0"])
    log, _ = run_experiment(config)
    return log, config, robot_params(config.shared)


def test_fast_writer_is_byte_identical_to_reference(run, tmp_path):
    log, config, params = run
    ref, new = tmp_path / "ref.mcap", tmp_path / "new.mcap"
    counts_ref = write_run_mcap_reference(log, ref, config, params)
    counts_new = write_run_mcap(log, new, config, params)
    assert counts_new == counts_ref
    assert counts_new["/clock"] == len(log.t) and counts_new["/diagnostics"] == 4
    assert new.read_bytes() == ref.read_bytes()


def test_every_mask_pattern_and_nan_byte_identical(run, tmp_path):
    log, config, params = run
    rng = np.random.default_rng(7)
    log.slip_valid = rng.random(log.slip_valid.shape) < 0.6
    assert len({tuple(r) for r in log.slip_valid.tolist()}) == 4
    log.x_hat = log.x_hat.copy()
    log.x_hat[5, 5] = np.nan  # a diverged estimate is recorded as it is
    log.axle = log.axle.copy()
    log.axle[7, 1] = -0.0
    ref, new = tmp_path / "ref.mcap", tmp_path / "new.mcap"
    write_run_mcap_reference(log, ref, config, params)
    write_run_mcap(log, new, config, params)
    assert new.read_bytes() == ref.read_bytes()


def test_extra_messages_are_appended_in_time_order(run, tmp_path):
    """Pre-serialised messages of another topic go into the file at their stamp; an
    independent reader (mcap + mcap_ros2's decoder) reads them back with the run's topics."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    log, config, params = run
    T = msgs.rosbags_resolver()
    stamps = [msgs.to_ns(log.t[0]), msgs.to_ns(log.t[150]) + 1, msgs.to_ns(log.t[-1]) + 10]
    extra = [
        ExtraMessage(
            "/extra_text",
            "std_msgs/msg/String",
            s,
            bytes(T.typestore.serialize_cdr(T("std_msgs/msg/String")(data=f"m{j}"), "std_msgs/msg/String")),
        )
        for j, s in reversed(list(enumerate(stamps)))
    ]
    path = tmp_path / "run.mcap"
    counts = write_run_mcap(log, path, config, params, extra=extra)
    assert counts["/extra_text"] == 3
    seen, last_log_time = [], -1
    with path.open("rb") as f:
        for _, channel, message, decoded in make_reader(f, decoder_factories=[DecoderFactory()]).iter_decoded_messages(
            log_time_order=False
        ):
            assert message.log_time >= last_log_time or channel.topic == "/reference_path"
            last_log_time = max(last_log_time, message.log_time)
            if channel.topic == "/extra_text":
                seen.append((message.log_time, decoded.data))
    assert seen == [(s, f"m{j}") for j, s in enumerate(stamps)]


def test_layout_matches_serialisation():
    """Offsets of a JointState with strings and sequences, checked against rosbags' bytes."""
    T = msgs.rosbags_resolver()
    m = msgs.joint_state(T, 1.5, ["a", "bcdef", "g"], position=[1.0, 2.0, 3.0], effort=[4.0, 5.0, 6.0])
    slots = cdr_layout(T.typestore, "sensor_msgs/msg/JointState", m)
    data = bytes(T.typestore.serialize_cdr(m, "sensor_msgs/msg/JointState"))
    pos, eff = slots["position"], slots["effort"]
    assert np.frombuffer(data, "<f8", 3, pos.offset).tolist() == [1.0, 2.0, 3.0]
    assert np.frombuffer(data, "<f8", 3, eff.offset).tolist() == [4.0, 5.0, 6.0]
    assert "velocity" not in slots  # empty sequence: no slot
    tpl = Template(T.typestore, "sensor_msgs/msg/JointState", m, 2)
    tpl.fill("position", [[7.0, 8.0, 9.0], [1.0, 2.0, 3.0]])
    tpl.fill_stamp("header.stamp", [3_000_000_001, 1_500_000_000])
    tpl.check(T.typestore, 1, m)
    back = T.typestore.deserialize_cdr(tpl.row(0), "sensor_msgs/msg/JointState")
    assert back.position.tolist() == [7.0, 8.0, 9.0] and (back.header.stamp.sec, back.header.stamp.nanosec) == (3, 1)
    with pytest.raises(AssertionError):
        tpl.check(T.typestore, 0, m)


@pytest.mark.parametrize("compression", ["zstd", ""])
def test_fast_add_message_is_byte_identical_to_the_mcap_library(run, tmp_path, compression):
    """McapFileWriter's fast message path against the mcap library's own add_message: the same
    messages (a run's, all topics) with small chunks (many chunk boundaries) give the same file."""
    from slip_ukf_ros.bag.mcap_scan import iter_raw
    from slip_ukf_ros.bag.writer import McapFileWriter

    log, config, params = run
    src = tmp_path / "src.mcap"
    write_run_mcap(log, src, config, params)
    messages = list(iter_raw(src))
    files = []
    for fast in (False, True):
        path = tmp_path / f"fast{fast}.mcap"
        with McapFileWriter(path, chunk_size=4096, compression=compression, fast=fast) as bag:
            assert bag.fast_path == fast
            for topic, typename in msgs.TOPICS.items():
                bag.add_topic(topic, typename)
            for topic, t_ns, data in messages:
                bag.write(topic, t_ns, data, trusted=True)
        files.append(path.read_bytes())
    assert len(messages) > 3000 and files[0] == files[1]


@pytest.mark.parametrize("compression", ["zstd", ""])
@pytest.mark.parametrize("chunk_size", [700, 4096, 512 * 1024])
def test_write_many_is_byte_identical_to_the_mcap_library(run, tmp_path, compression, chunk_size):
    """McapFileWriter.write_many (mcap_fast.McapStreamWriter.add_many) against the library's add_message one
    message at a time: a run's messages in three calls (the split falls inside chunks, sequence
    numbers go on), chunks smaller than one message (700 B: a chunk per message), many and few
    chunk boundaries; the same file. raw_in_file_order (through the index) gives iter_raw's
    messages in iter_raw's order."""
    from slip_ukf_ros.bag.mcap_scan import iter_raw, raw_in_file_order
    from slip_ukf_ros.bag.writer import McapFileWriter

    log, config, params = run
    src = tmp_path / "src.mcap"
    write_run_mcap(log, src, config, params)
    messages = [(t, s, bytes(d)) for t, s, d in iter_raw(src)]
    topics, which, stamps, datas = raw_in_file_order(src, lambda t: True)
    assert [(topics[w], s, bytes(d)) for w, s, d in zip(which, stamps, datas, strict=True)] == messages
    files = []
    for fast in (False, True):
        path = tmp_path / f"many{fast}.mcap"
        with McapFileWriter(path, chunk_size=chunk_size, compression=compression, fast=fast) as bag:
            for topic in [*msgs.TOPICS, *topics]:  # viewer topics too, in one order for both
                bag.add_topic(topic)
            if fast:
                cuts = [0, 1, len(datas) // 3, len(datas)]
                for a, b in zip(cuts[:-1], cuts[1:], strict=True):
                    bag.write_many(topics, which[a:b], stamps[a:b], datas[a:b])
            else:
                for topic, t_ns, data in messages:
                    bag.write(topic, t_ns, data, trusted=True)  # the library's add_message (fast=False)
            counts = bag.message_counts()
        files.append((path.read_bytes(), counts))
    assert len(messages) > 3000 and files[0] == files[1]
