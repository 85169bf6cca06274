"""CDR bytes of one ``/diagnostics`` status per step, many steps at once (re-estimation's NIS).

A DiagnosticArray with one status whose key/value strings change from step to step has a fixed
layout for every step whose value strings have the same lengths: such steps are filled together
from one template row with numpy (the stamp, then each value's bytes at its offset), one group
per combination of lengths (a few dozen for 10k steps). The bytes are those of
:func:`~slip_ukf_ros.wire.cdr_template.diagnostic_array_cdr` (which writes each group's first row,
the template; test/test_status_rows.py compares every row), so of rosbags' ``serialize_cdr``.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from slip_ukf_ros.wire.cdr_template import diagnostic_array_cdr


def status_rows(
    t_ns: np.ndarray, name: str, message: str, hardware_id: str, values: dict[str, Sequence[str]]
) -> list[bytes]:
    """CDR of ``diagnostic_array_cdr(t_ns[k], '', [(0, name, message, hardware_id, [(key,
    values[key][k]) …])])`` for every step k (stamps in ns, ≥ 0)."""
    keys = list(values)
    t_ns = np.asarray(t_ns, dtype=np.int64)
    n = len(t_ns)
    enc = [[s.encode() for s in values[key]] for key in keys]
    lengths = np.array([[len(b) for b in column] for column in enc], dtype=np.int64).reshape(len(keys), n).T
    layouts, group = np.unique(lengths, axis=0, return_inverse=True)
    group = group.reshape(-1)
    stamp = np.empty((n, 2), dtype="<u4")
    stamp[:, 0], stamp[:, 1] = (t_ns // 1_000_000_000).astype("<u4"), (t_ns % 1_000_000_000).astype("<u4")
    rows: list[bytes] = [b""] * n
    for g in range(len(layouts)):
        (idx,) = np.nonzero(group == g)
        k0 = int(idx[0])
        pairs = [(key, enc[j][k0]) for j, key in enumerate(keys)]
        offsets: list[int] = []  # where each value's text sits in the row
        first = diagnostic_array_cdr(
            int(t_ns[k0]), "", [(0, name, message, hardware_id, [(k, v.decode()) for k, v in pairs])], offsets
        )
        table = np.tile(np.frombuffer(first, dtype=np.uint8), (len(idx), 1))
        table[:, 4:12] = stamp[idx].view(np.uint8)
        for j, off in enumerate(offsets):
            width = int(layouts[g, j])
            column = enc[j]
            table[:, off : off + width] = np.frombuffer(
                b"".join([column[k] for k in idx.tolist()]), dtype=np.uint8
            ).reshape(len(idx), width)
        flat, w = table.tobytes(), len(first)
        for i, k in enumerate(idx.tolist()):
            rows[k] = flat[i * w : (i + 1) * w]
    return rows
