"""wire/status_rows.py: the per-step /diagnostics statuses filled together from templates, against
cdr_template.diagnostic_array_cdr row by row (which test_speed_reestimate holds to rosbags)."""

from __future__ import annotations

import numpy as np

from slip_ukf_ros.wire import diagnostic_array_cdr, msgs, status_rows


def test_every_row_equals_diagnostic_array_cdr():
    """Steps crossing digit counts, NIS of every repr length (NaN, inf, tiny, huge), empty values,
    stamps past the first second; in any order of the layouts."""
    rng = np.random.default_rng(3)
    K = 1500
    t_ns = np.sort(rng.integers(0, 5_000_000_000_000, K))
    nis = rng.chisquare(5, K) * 10.0 ** rng.integers(-12, 12, K)
    nis[[3, 40, 41]] = np.nan, np.inf, 0.0
    values = {
        "step": [msgs.value_str(k * 7) for k in range(K)],
        "nis": [msgs.value_str(v) for v in nis.tolist()],
        "note": ["" if k % 3 else "é" * (k % 5) for k in range(K)],
    }
    rows = status_rows(t_ns, "reestimate", "step", msgs.HARDWARE_ID, values)
    assert len(rows) == K
    for k in range(K):
        want = diagnostic_array_cdr(
            int(t_ns[k]), "", [(0, "reestimate", "step", msgs.HARDWARE_ID, [(key, values[key][k]) for key in values])]
        )
        assert rows[k] == want, k
