"""bag/writer.py's offered_qos_profiles text known beforehand equals rosbags' + ruamel's dump."""

from __future__ import annotations

from slip_ukf_ros.bag import writer


def test_latched_qos_text_is_rosbags_dump():
    latched = [writer.qos(depth=1, transient_local=True)]
    assert writer.LATCHED_QOS_YAML == writer.dump_qos(latched)
    assert writer.qos_yaml(latched) == writer.LATCHED_QOS_YAML
    other = [writer.qos(depth=5, reliable=False)]
    assert writer.qos_yaml(other) == writer.dump_qos(other) != writer.LATCHED_QOS_YAML
    assert writer.qos_yaml([]) == ""
