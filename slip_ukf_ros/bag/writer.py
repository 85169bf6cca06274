"""Write MCAP recordings: a rosbag2 directory (:class:`BagWriter`) or one bare file
(:class:`McapFileWriter`), with the same interface and the same on-disk conventions.

Both files have the MCAP header profile ``ros2``, one schema per message type with encoding
``ros2msg`` holding the full message definition (the type and every nested type, as
``typestore.generate_msgdef(..., ros_version=2)`` / ``ros2 bag record`` write it), channels with
message encoding ``cdr`` and the ``offered_qos_profiles`` channel metadata; chunks are zstd
compressed by default. rosbags' ``AnyReader`` and the ``mcap`` reader with
``mcap_ros2.decoder.DecoderFactory`` read both (tested); ``ros2 bag`` should too (no ROS CLI here
to check it).

- :class:`BagWriter` wraps ``rosbags.rosbag2.Writer(path, version=9, storage_plugin=MCAP)``: a real
  rosbag2 directory ``path/`` with ``metadata.yaml`` and ``path/<name>.mcap`` (the launcher's
  ``DIR/bag/``). rosbags writes the index, statistics and metadata.yaml only on close.
- :class:`McapFileWriter` writes one bare, indexed ``.mcap`` file (the simulator's
  ``DIR/run.mcap``) from the ``mcap`` library's records (:mod:`slip_ukf_ros.bag.mcap_fast`: the
  bytes of the library's ``Writer``), because rosbags' writer can only make a directory.
  rosbags' ``AnyReader([Path('run.mcap')])`` opens a bare ``.mcap`` file (its rosbag2 ``Reader``
  dispatches on the ``.mcap`` suffix), so one reader serves both.

``write(topic, t_ns, msg)`` takes a rosbags typestore message (serialised with
``typestore.serialize_cdr``), raw CDR ``bytes``/``memoryview`` (what rclpy ``raw=True``
subscriptions deliver) or an rclpy message (serialised with ``rclpy.serialization``; rclpy is
imported only then). Raw and rclpy-serialised bytes are decoded once as a check and cut at the
message's end (see :meth:`_Base.serialize`). A topic of :data:`slip_ukf_ros.wire.TOPICS` is added
on its first write (``/reference_path`` offered transient local).
"""

from __future__ import annotations

import shutil
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from slip_ukf_ros.bag.mcap_fast import McapStreamWriter
from slip_ukf_ros.bag.reader import BagError, decode_cdr
from slip_ukf_ros.wire import TOPICS, VIEWER_LATCHED, VIEWER_TOPICS, rosbags_resolver

RAW_TYPES = (bytes, bytearray, memoryview)


def qos(depth: int = 10, reliable: bool = True, transient_local: bool = False) -> Any:
    """A rosbags ``Qos`` for ``add_topic(..., qos_profiles=[qos(...)])``."""
    from rosbags.interfaces import (
        Qos,
        QosDurability,
        QosHistory,
        QosLiveliness,
        QosReliability,
        QosTime,
    )

    inf = QosTime(9223372036, 854775807)  # RMW_DURATION_INFINITE since Galactic
    return Qos(
        QosHistory.KEEP_LAST,
        depth,
        QosReliability.RELIABLE if reliable else QosReliability.BEST_EFFORT,
        QosDurability.TRANSIENT_LOCAL if transient_local else QosDurability.VOLATILE,
        inf,
        inf,
        QosLiveliness.AUTOMATIC,
        inf,
        False,
    )


#: QoS offered on the latched topics (a late subscriber of a replay still gets the path)
DEFAULT_QOS: dict[str, Any] = {
    t: lambda: [qos(depth=1, transient_local=True)] for t in ("/reference_path", *VIEWER_LATCHED)
}


def _qos_list(qos_profiles: str | Sequence[Any] | None) -> list[Any]:
    if not qos_profiles:
        return []
    if isinstance(qos_profiles, str):  # rosbag2 metadata.yaml form
        from rosbags.rosbag2.metadata import parse_qos

        return parse_qos(qos_profiles)
    return list(qos_profiles)


#: offered_qos_profiles of the latched topics (``qos(depth=1, transient_local=True)``) as
#: :func:`qos_yaml` dumps it (test/test_writer_qos.py compares): a run.mcap then needs neither
#: ``rosbags.rosbag2`` nor ruamel (~0.08 CPU s of imports)
LATCHED_QOS_YAML = (
    "- avoid_ros_namespace_conventions: false\n  deadline:\n    nsec: 854775807\n    sec: 9223372036\n"
    "  depth: 1\n  durability: transient_local\n  history: keep_last\n  lifespan:\n    nsec: 854775807\n"
    "    sec: 9223372036\n  liveliness: automatic\n  liveliness_lease_duration:\n    nsec: 854775807\n"
    "    sec: 9223372036\n  reliability: reliable"
)
_QOS_TEXT: dict[tuple, str] = {}


def qos_yaml(qos_list: list[Any]) -> str:
    """offered_qos_profiles as rosbags' Writer puts it into the MCAP channel metadata (v9);
    remembered per QoS list, the latched topics' known beforehand."""
    if not qos_list:
        return ""
    if not _QOS_TEXT:
        _QOS_TEXT[(qos(depth=1, transient_local=True),)] = LATCHED_QOS_YAML
    known = _QOS_TEXT.get(tuple(qos_list))
    if known is None:
        known = _QOS_TEXT[tuple(qos_list)] = dump_qos(qos_list)
    return known


def dump_qos(qos_list: list[Any]) -> str:
    """:func:`qos_yaml` by rosbags' ``dump_qos_v9`` and ruamel's safe dumper."""
    from io import StringIO

    from rosbags.rosbag2.metadata import dump_qos_v9
    from ruamel.yaml import YAML

    stream = StringIO()
    yaml = YAML(typ="safe")
    yaml.default_flow_style = False
    yaml.dump(dump_qos_v9(list(qos_list)), stream)
    return stream.getvalue().strip()


def _remove(path: Path) -> None:
    if path.is_dir():
        shutil.rmtree(path)
    elif path.exists():
        path.unlink()


class _Base:
    """Topic table, serialisation and counting shared by both writers."""

    def __init__(self, path: str | Path, overwrite: bool = False):
        self.path = Path(path)
        if self.path.exists():
            if not overwrite:
                raise FileExistsError(f"{self.path} exists already (pass overwrite=True)")
            _remove(self.path)
        self.typestore = rosbags_resolver().typestore
        self._types: dict[str, str] = {}
        self._counts: dict[str, int] = {}
        self._open = False

    # --- subclass hooks
    def _open_storage(self) -> None:
        raise NotImplementedError

    def _add(self, name: str, typename: str, qos_list: list[Any]) -> None:
        raise NotImplementedError

    def _write(self, topic: str, t_ns: int, data: bytes | memoryview) -> None:
        raise NotImplementedError

    def _close_storage(self) -> None:
        raise NotImplementedError

    # --- public interface
    def open(self) -> None:
        if self._open:
            raise RuntimeError(f"{self.path} is already open")
        self._open_storage()
        self._open = True

    def close(self) -> None:
        if self._open:
            self._open = False
            self._close_storage()

    def __enter__(self):
        self.open()
        return self

    def __exit__(self, exc_type, exc, tb) -> bool:
        self.close()  # a partial recording is still worth keeping, even after an error
        return False

    def add_topic(self, name: str, typename: str | None = None, qos_profiles: str | Sequence[Any] = "") -> None:
        """Register ``name`` (type from :data:`TOPICS` when omitted); QoS as a rosbags ``Qos``
        list or the rosbag2 YAML string (default: transient local for /reference_path)."""
        if not self._open:
            raise RuntimeError(f"{self.path} is not open")
        typename = typename or TOPICS.get(name) or VIEWER_TOPICS.get(name)
        if typename is None:
            raise KeyError(f"no type known for topic {name!r}: pass typename")
        if name in self._types:
            if self._types[name] != typename:
                raise ValueError(f"{name} already added as {self._types[name]}, not {typename}")
            return
        qos_list = _qos_list(qos_profiles)
        if not qos_list and name in DEFAULT_QOS:
            qos_list = DEFAULT_QOS[name]()
        self._add(name, typename, qos_list)
        self._types[name] = typename
        self._counts[name] = 0

    def serialize(self, topic: str, msg: Any) -> bytes | memoryview:
        """CDR bytes of ``msg``.

        Raw bytes and rclpy-serialised messages are checked against the topic's type by
        deserialising them (~20 µs) and cut at the message's end: rclpy's ``serialize_message``
        leaves up to 8 trailing padding bytes (JointState with empty arrays) that rosbags'
        strict ``deserialize_cdr`` would reject in any reader of the bag.
        """
        typename = self._types[topic]
        if hasattr(type(msg), "__msgtype__"):  # rosbags typestore dataclass
            if msg.__msgtype__ != typename:
                raise TypeError(f"{topic} is {typename}, got {msg.__msgtype__}")
            return self.typestore.serialize_cdr(msg, typename)
        if not isinstance(msg, RAW_TYPES):  # an rclpy message object
            if (
                hasattr(type(msg), "_TYPE_SUPPORT")
                and f"{type(msg).__module__.split('.')[0]}/msg/{type(msg).__name__}" != typename
            ):
                raise TypeError(f"{topic} is {typename}, got {type(msg).__module__}.{type(msg).__name__}")
            from rclpy.serialization import serialize_message

            msg = serialize_message(msg)
        try:
            _, end = decode_cdr(self.typestore, msg, typename)
        except BagError as err:
            raise TypeError(f"{topic}: bytes are not a valid {typename}: {err}") from err
        return msg if end >= len(msg) - 3 else memoryview(msg)[:end]

    def write(self, topic: str, t_ns: int, msg: Any, trusted: bool = False) -> None:
        """Write one message logged at ``t_ns`` (int nanoseconds).

        ``trusted=True`` writes raw bytes as they are, without the decode check of
        :meth:`serialize`: for bytes that come from a bag this writer (or rosbags) wrote.
        """
        if topic not in self._types:
            self.add_topic(topic)
        data = msg if trusted and isinstance(msg, RAW_TYPES) else self.serialize(topic, msg)
        self._write(topic, int(t_ns), data)
        self._counts[topic] += 1

    def write_many(self, topics: Sequence[str], which: Any, stamps: Any, datas: Sequence[Any]) -> None:
        """Write raw CDR messages in this order, as ``write(topics[which[j]], stamps[j], datas[j],
        trusted=True)`` for each j would (the same file; a writer may do it faster)."""
        for j, t_ns, data in zip(list(which), list(stamps), datas, strict=True):
            self.write(topics[j], t_ns, data, trusted=True)

    def message_counts(self) -> dict[str, int]:
        """{topic: messages written}, topics with no message included."""
        return dict(self._counts)

    def topics(self) -> dict[str, str]:
        return dict(self._types)


class BagWriter(_Base):
    """rosbag2 directory (metadata.yaml + ``<name>.mcap``) written by rosbags' Writer.

    ``compression`` 'zstd' (default) compresses each 1 MiB MCAP chunk (rosbags' storage
    compression: metadata.yaml keeps compression_mode '', as ``ros2 bag`` with MCAP chunk
    compression); '' writes plain chunks (about 11x larger here).
    """

    def __init__(self, path: str | Path, overwrite: bool = False, compression: str = "zstd"):
        super().__init__(path, overwrite)
        if compression not in ("", "zstd"):
            raise ValueError(f"compression must be '' or 'zstd', not {compression!r}")
        self.compression = compression
        self._writer: Any = None
        self._conns: dict[str, Any] = {}

    @property
    def mcap_path(self) -> Path:
        return self.path / f"{self.path.name}.mcap"

    def _open_storage(self) -> None:
        from rosbags.rosbag2 import StoragePlugin, Writer

        self._writer = Writer(self.path, version=9, storage_plugin=StoragePlugin.MCAP)
        if self.compression == "zstd":
            from rosbags.rosbag2 import CompressionFormat, CompressionMode

            self._writer.set_compression(CompressionMode.STORAGE, CompressionFormat.ZSTD)
        self._writer.open()

    def _add(self, name: str, typename: str, qos_list: list[Any]) -> None:
        self._conns[name] = self._writer.add_connection(
            name, typename, typestore=self.typestore, offered_qos_profiles=qos_list
        )

    def _write(self, topic: str, t_ns: int, data: bytes | memoryview) -> None:
        self._writer.write(self._conns[topic], t_ns, data)

    def _close_storage(self) -> None:
        # rosbags' Writer.close() hard-codes ros_distro 'rosbags' into both copies of the
        # metadata (the MCAP 'rosbag2' record and metadata.yaml): say the distro we run on
        storage, fix = self._writer.storage, _distro_fix
        close_storage = storage.close
        storage.close = lambda version, text: close_storage(version, fix(text))
        self._writer.close()
        meta = self.path / "metadata.yaml"
        tmp = meta.with_suffix(".yaml.tmp")
        tmp.write_text(fix(meta.read_text("utf8")), "utf8")
        tmp.replace(meta)


ROS_DISTRO = "jazzy"  #: ``ros_distro`` of the rosbag2 metadata (rosbags would write 'rosbags')


def _distro_fix(metadata_yaml: str) -> str:
    return metadata_yaml.replace("ros_distro: rosbags", f"ros_distro: {ROS_DISTRO}")


class McapFileWriter(_Base):
    """One bare indexed ``.mcap`` file (profile ros2, ros2msg schemas, cdr) via the mcap library.

    ``chunk_size`` bounds what a killed writer loses (the reader recovers every complete chunk);
    ``compression`` is 'zstd' (default: about 11x smaller here, reads as fast), 'lz4' or ''.
    ``fast`` writes the file with :class:`~slip_ukf_ros.bag.mcap_fast.McapStreamWriter` (the same bytes,
    messages ~3x faster; False: the library's ``mcap.writer.Writer``, kept as the reference the tests
    compare with).
    """

    def __init__(
        self,
        path: str | Path,
        overwrite: bool = False,
        chunk_size: int = 512 * 1024,
        compression: str = "zstd",
        fast: bool = True,
    ):
        super().__init__(path, overwrite)
        self.chunk_size = chunk_size
        self.compression = compression
        self.fast = fast
        self._add_message: Any = None
        self._file: Any = None
        self._writer: Any = None
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, int] = {}

    @property
    def fast_path(self) -> bool:
        """Whether the open file's messages go through the byte-level writer (bag/mcap_fast.py),
        not the mcap library's ``add_message`` (``fast=False``, or a library it does not know)."""
        return self._add_message is not None and self._add_message != self._library_add

    @property
    def mcap_path(self) -> Path:
        return self.path

    def _open_storage(self) -> None:
        from mcap.writer import CompressionType, Writer

        from slip_ukf_ros import __version__

        comp = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4, "": CompressionType.NONE}
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._file = self.path.open("xb")
        if self.fast:
            self._writer = McapStreamWriter(self._file, chunk_size=self.chunk_size, compression=self.compression)
        else:
            self._writer = Writer(self._file, chunk_size=self.chunk_size, compression=comp[self.compression])
        self._writer.start(profile="ros2", library=f"slip_ukf_ros-{__version__}")
        self._add_message = self._writer.add_message if self.fast else self._library_add

    def _library_add(self, channel_id: int, log_time: int, data: bytes, publish_time: int, sequence: int) -> None:
        self._writer.add_message(
            channel_id=channel_id, log_time=log_time, data=data, publish_time=publish_time, sequence=sequence
        )

    def _add(self, name: str, typename: str, qos_list: list[Any]) -> None:
        if typename not in self._schemas:
            msgdef, _ = self.typestore.generate_msgdef(typename, ros_version=2)
            self._schemas[typename] = self._writer.register_schema(
                name=typename, encoding="ros2msg", data=msgdef.encode()
            )
        self._channels[name] = self._writer.register_channel(
            topic=name,
            message_encoding="cdr",
            schema_id=self._schemas[typename],
            metadata={"offered_qos_profiles": qos_yaml(qos_list)},
        )

    def _write(self, topic: str, t_ns: int, data: bytes | memoryview) -> None:
        self._add_message(self._channels[topic], t_ns, bytes(data), t_ns, self._counts[topic])

    def write_many(self, topics: Sequence[str], which: Any, stamps: Any, datas: Sequence[Any]) -> None:
        """As :meth:`_Base.write_many`, through :meth:`.McapStreamWriter.add_many` (the same bytes; tested)."""
        if not self.fast:
            super().write_many(topics, which, stamps, datas)
            return
        unique = list(dict.fromkeys(topics))  # a topic named twice: one count, one sequence
        which = np.array([unique.index(t) for t in topics], dtype=np.int64)[np.asarray(which, dtype=np.int64)]
        topics = unique
        for topic in (t for t in topics if t not in self._types):
            self.add_topic(topic)
        seqs = np.empty(len(which), dtype=np.int64)
        for u, topic in enumerate(topics):  # each topic's sequence numbers go on from its count
            mine = which == u
            k = int(mine.sum())
            seqs[mine] = np.arange(self._counts[topic], self._counts[topic] + k)
            self._counts[topic] += k
        cids = np.array([self._channels[t] for t in topics], dtype=np.int64)[which]
        self._writer.add_many(cids, stamps, datas, seqs)

    def _close_storage(self) -> None:
        try:
            self._writer.finish()
        finally:
            self._file.close()
