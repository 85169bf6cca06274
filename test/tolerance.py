"""How the tests compare numbers that came along two different code paths.

Bit-equality is asserted only where the same code ran on the same bytes. Two independent decoders of
one recording (rosbags vs the ``mcap`` reader, the column scan vs record-by-record deserialisation),
or two numeric paths (numpy vs libm, SIMD vs scalar loops), are compared with :data:`DECODER_ULPS`
units in the last place, relative: a decoded double is a byte copy, and the only arithmetic on the
way (θ from the quaternion, :func:`slip_ukf_ros.wire.msgs.yaw_of`) is one expression whose libm/SIMD
variants differ by at most 1 ulp (numpy's AVX-512 ``arctan2`` vs ``math.atan2``); 4 ulp leaves room
for one such step on either side and is still 10⁵ times below any physical effect in these runs.
"""

from __future__ import annotations

import numpy as np

EPS = float(np.finfo(np.float64).eps)
DECODER_ULPS = 4


def assert_same_decoded(actual, desired, err_msg: str = "", ulps: int = DECODER_ULPS) -> None:
    """``actual`` equals ``desired`` to ``ulps`` ulp (relative), NaN where NaN; integers exactly."""
    a, d = np.asarray(actual), np.asarray(desired)
    assert a.shape == d.shape, f"{err_msg}: shapes {a.shape} and {d.shape}"
    if a.dtype.kind in "fc" or d.dtype.kind in "fc":
        np.testing.assert_allclose(a, d, rtol=ulps * EPS, atol=0, equal_nan=True, err_msg=err_msg)
    else:
        np.testing.assert_array_equal(a, d, err_msg=err_msg)
