"""Repair of a recording whose writer died (SIGKILL, power loss): ``slip-ukf-analyze --repair``.

A killed recorder leaves a rosbag2 directory without ``metadata.yaml`` and an ``.mcap`` without
its summary and end magic: our readers read it to its last complete record (with a warning), but
rosbags' ``AnyReader`` and the ``mcap`` package's seeking reader cannot open it. The repair
rewrites every complete message (same topics, types, log times and CDR bytes; topics of
:data:`slip_ukf_ros.wire.msgs.TOPICS` with their usual QoS) into a fresh, complete rosbag2 directory
(:class:`~slip_ukf_ros.bag.writer.BagWriter`, zstd chunks) in the place of the old one, which is
kept beside it as ``<bag>.truncated`` (nothing is lost). A bare ``.mcap`` is repaired the same way
into a complete bare ``.mcap`` (the old file kept as ``<file>.truncated``).
"""

from __future__ import annotations

import shutil
import warnings
from pathlib import Path

from slip_ukf_ros.bag import mcap_scan, reader
from slip_ukf_ros.bag.writer import BagWriter, McapFileWriter


def needs_repair(path: str | Path) -> bool:
    """Whether the bag's ``.mcap`` lacks its end (or a rosbag2 directory its metadata.yaml)."""
    p = Path(path)
    if p.is_dir() and not (p / "metadata.yaml").exists():
        return True
    return not reader.is_complete(p)


def _copy(src: Path, writer: BagWriter | McapFileWriter) -> tuple[int, bool]:
    """Every complete message of ``src`` into ``writer`` (open): (messages, src was truncated)."""
    scan = reader.Scan(mcap_scan.mcap_file(src))
    n = 0
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", reader.TruncatedBagWarning)
        for cid, t_ns, data in reader.scan_records(src, scan):
            topic = scan.channels[cid][0]
            if topic not in writer.topics():
                writer.add_topic(topic, scan.typename(cid))
            writer.write(topic, t_ns, bytes(data), trusted=True)
            n += 1
    return n, any(issubclass(w.category, reader.TruncatedBagWarning) for w in caught)


def repair(path: str | Path) -> tuple[Path, int]:
    """Rewrite the bag at ``path`` complete (see the module text); (repaired path, messages).
    :class:`~slip_ukf_ros.bag.reader.BagError` if it is not a bag or has nothing readable."""
    p = Path(path)
    mcap_scan.mcap_file(p)  # a BagError for what is no bag at all
    new = p.with_name(p.name + ".repairing")
    old = p.with_name(p.name + ".truncated")
    if old.exists():
        raise reader.BagError(f"{p}: {old} exists already (an earlier repair?); move it away first")
    if new.exists():
        shutil.rmtree(new) if new.is_dir() else new.unlink()
    writer: BagWriter | McapFileWriter = BagWriter(new) if p.is_dir() else McapFileWriter(new)
    try:
        with writer:
            n, _ = _copy(p, writer)
    except BaseException:
        shutil.rmtree(new, ignore_errors=True) if new.is_dir() else new.unlink(missing_ok=True)
        raise
    p.rename(old)
    new.rename(p)
    return p, n
