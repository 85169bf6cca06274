"""slip_ukf_ros.wire is the one API for messages and their bytes; bag/mcap_fast uses mcap's public API only.

Outside wire/ (the package, the tests, the benchmarks), names come from ``slip_ukf_ros.wire``
itself (``from slip_ukf_ros.wire import TOPICS, msgs``), never from a module behind it
(``slip_ukf_ros.wire.step_cdr``), and no private name of it is imported or reached through a
namespace (``msgs._value_str``). Every public name of the modules behind it is exported. The
checker is shown failing on each kind of breach.
"""

from __future__ import annotations

import ast
import importlib
import io
from pathlib import Path

import numpy as np
import pytest

from slip_ukf_ros import wire

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "slip_ukf_ros"
WIRE = "slip_ukf_ros.wire"
WIRE_MODULES = ("topics", "builders", "readers", "msgs", "robot_msgs", "cdr_template", "status_rows", "step_cdr")


def breaches(source: str, exported: set[str]) -> list[str]:
    """What ``source`` (a module outside wire/) does against the wire API: an import of a module
    behind ``slip_ukf_ros.wire``, a name it does not export, or a private name through a namespace."""
    tree = ast.parse(source)
    found, namespaces = [], set()
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            if node.module.startswith(WIRE + "."):
                found.append(f"line {node.lineno}: from {node.module} import ...: import from {WIRE}")
            elif node.module == WIRE:
                for alias in node.names:
                    if alias.name not in exported:
                        found.append(f"line {node.lineno}: {alias.name} is not in {WIRE}.__all__")
                    elif alias.name in ("msgs", "robot_msgs"):
                        namespaces.add(alias.asname or alias.name)
            elif node.module == "slip_ukf_ros":
                namespaces.update(a.asname or a.name for a in node.names if a.name == "wire")
        elif isinstance(node, ast.Import):
            for alias in node.names:
                if alias.name.startswith(WIRE + "."):
                    found.append(f"line {node.lineno}: import {alias.name}: import from {WIRE}")
    for node in ast.walk(tree):
        if (
            isinstance(node, ast.Attribute)
            and isinstance(node.value, ast.Name)
            and node.value.id in namespaces
            and node.attr.startswith("_")
            and not node.attr.startswith("__")
        ):
            found.append(f"line {node.lineno}: {node.value.id}.{node.attr} is private")
    return found


def _sources() -> list[Path]:
    files = [*PACKAGE.rglob("*.py"), *(ROOT / "test").rglob("*.py"), *(ROOT / "benchmarks").rglob("*.py")]
    return sorted(p for p in files if (PACKAGE / "wire") not in p.parents)


def test_every_module_outside_wire_uses_the_public_wire_api():
    exported = set(wire.__all__)
    found = [f"{p.relative_to(ROOT)} {b}" for p in _sources() for b in breaches(p.read_text("utf8"), exported)]
    assert not found, "\n".join(found)


def test_the_checker_fails_on_each_breach():
    exported = set(wire.__all__)
    bad = (
        "from slip_ukf_ros.wire.step_cdr import cdr_end\n"
        "import slip_ukf_ros.wire.cdr_template\n"
        "from slip_ukf_ros.wire import _PAD\n"
        "from slip_ukf_ros.wire import msgs\n"
        "msgs._value_str(1)\n"
        "from slip_ukf_ros import wire as w\n"
        "w._anything\n"
    )
    found = breaches(bad, exported)
    assert len(found) == 5, found
    assert sorted(f.split(":")[0] for f in found) == ["line 1", "line 2", "line 3", "line 5", "line 7"]
    assert not breaches("from slip_ukf_ros.wire import TOPICS, msgs\nmsgs.value_str(1)\n", exported)


def test_wire_exports_every_public_name_of_its_modules():
    exported = set(wire.__all__)
    assert len(exported) == len(wire.__all__), "a name listed twice"
    missing = []
    for name in WIRE_MODULES:
        module = importlib.import_module(f"{WIRE}.{name}")
        tree = ast.parse(Path(module.__file__).read_text("utf8"))
        for node in tree.body:
            names = (
                [node.name]
                if isinstance(node, (ast.FunctionDef, ast.ClassDef))
                else [
                    t.id for t in getattr(node, "targets", [getattr(node, "target", None)]) if isinstance(t, ast.Name)
                ]
            )
            missing += [f"{name}.{n}" for n in names if not n.startswith("_") and n not in exported]
            for n in names:
                if n in exported and not n.startswith("_"):
                    assert getattr(wire, n) is getattr(module, n), f"wire.{n} is not {name}.{n}"
    assert not missing, missing
    assert set(wire.msgs.__all__) <= exported


def test_value_str_and_cov6():
    """The formerly private helpers, as the builders use them."""
    assert [wire.value_str(v) for v in ("a", True, np.bool_(False), 3, np.int64(4), 0.1)] == [
        "a",
        "true",
        "false",
        "3",
        "4",
        "0.1",
    ]
    cov = np.array(wire.cov6([[1.0, 2.0], [3.0, 4.0]], wire.TWIST_COV_INDEX)).reshape(6, 6)
    assert (cov[0, 0], cov[0, 5], cov[5, 0], cov[5, 5]) == (1.0, 2.0, 3.0, 4.0)
    assert [cov[k, k] for k in (1, 2, 3, 4)] == [wire.UNOBSERVED_VARIANCE] * 4
    assert wire.cov6(None, wire.POSE_COV_INDEX) == [0.0] * 36
    assert wire.stamp_parts(wire.Nanoseconds(3_000_000_007)) == (3, 7) == wire.stamp_parts(3.000000007)


def test_mcap_fast_uses_only_the_public_api_of_mcap():
    """No private attribute of another object, no private name imported from mcap, no getattr of one."""
    path = PACKAGE / "bag" / "mcap_fast.py"
    tree = ast.parse(path.read_text("utf8"))
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.module and node.module.split(".")[0] == "mcap":
            found += [f"{node.module}.{a.name}" for a in node.names if a.name.startswith("_")]
            found += [node.module] if any(part.startswith("_") for part in node.module.split(".")) else []
        elif (
            isinstance(node, ast.Attribute)
            and node.attr.startswith("_")
            and not node.attr.startswith("__")
            and not (isinstance(node.value, ast.Name) and node.value.id == "self")
        ):
            found.append(f"line {node.lineno}: .{node.attr}")
        elif isinstance(node, ast.Call) and isinstance(node.func, ast.Name) and node.func.id == "getattr":
            found.append(f"line {node.lineno}: getattr")
    assert not found, found


@pytest.mark.parametrize("compression", ["zstd", "lz4", ""])
def test_mcap_stream_writer_is_the_library_writers_file(compression):
    """A few channels and messages over several small chunks: the bytes of ``mcap.writer.Writer``
    with the same calls (every compression), read back by the mcap library's indexed reader."""
    pytest.importorskip("lz4") if compression == "lz4" else None
    from mcap.reader import make_reader
    from mcap.writer import CompressionType, Writer

    from slip_ukf_ros.bag.mcap_fast import McapStreamWriter

    rng = np.random.default_rng(1)
    messages = [
        (int(c), int(t), rng.bytes(int(n)), k)
        for k, (c, t, n) in enumerate(
            zip(rng.integers(1, 4, 300), np.sort(rng.integers(0, 10**9, 300)), rng.integers(1, 90, 300), strict=True)
        )
    ]
    files = []
    for ours in (False, True):
        out = io.BytesIO()
        w = (
            McapStreamWriter(out, chunk_size=2000, compression=compression)
            if ours
            else Writer(
                out,
                chunk_size=2000,
                compression={"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4, "": CompressionType.NONE}[
                    compression
                ],
            )
        )
        w.start(profile="ros2", library="test")
        sid = w.register_schema(name="s", encoding="ros2msg", data=b"float64 x")
        for topic in ("/a", "/b", "/c"):
            w.register_channel(topic=topic, message_encoding="cdr", schema_id=sid, metadata={"k": topic})
        for c, t, data, k in messages[:100]:
            w.add_message(channel_id=c, log_time=t, data=data, publish_time=t, sequence=k)
        if ours:
            rest = messages[100:]
            w.add_many([m[0] for m in rest], [m[1] for m in rest], [m[2] for m in rest], [m[3] for m in rest])
        else:
            for c, t, data, k in messages[100:]:
                w.add_message(channel_id=c, log_time=t, data=data, publish_time=t, sequence=k)
        w.finish()
        files.append(out.getvalue())
    assert files[0] == files[1]
    reader = make_reader(io.BytesIO(files[1]))
    assert reader.get_summary().statistics.chunk_count > 5
    back = [(ch.id, m.log_time, m.data, m.sequence) for _, ch, m in reader.iter_messages(log_time_order=False)]
    assert back == messages


def test_mcap_stream_writer_names_a_bad_compression():
    from slip_ukf_ros.bag.mcap_fast import McapStreamWriter

    with pytest.raises(ValueError, match="compression must be one of 'zstd', 'lz4', '', not 'gzip'"):
        McapStreamWriter(io.BytesIO(), compression="gzip")


@pytest.mark.parametrize("names", [["a"], ["abcd"], ["abcde", "f"], ["wheel_left_joint", "wheel_right_joint"]])
def test_the_recorders_track_reads_joint_states_at_any_alignment(names):
    """bag/track.py reads JointStates with wire.CdrReader: an empty position sequence has no element
    alignment, so joint names of any length give the velocities (and stamps) rosbags reads."""
    from slip_ukf_ros.bag.track import joint_state_arrays

    T = wire.rosbags_resolver()
    velocity = [0.5 + k for k in range(len(names))]
    for position in ([], [0.25] * len(names)):
        raw = bytes(
            T.typestore.serialize_cdr(
                wire.joint_state(T, wire.Nanoseconds(7_000_000_011), names, position, velocity),
                "sensor_msgs/msg/JointState",
            )
        )
        assert joint_state_arrays(raw) == (7_000_000_011, tuple(position), tuple(velocity))
