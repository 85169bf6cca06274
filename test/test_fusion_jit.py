"""The fusion UKF's compiled kernels (core/jit/fusion.py) against its numpy reference (core/fusion.py).

One fused closed-loop run on the ODE plant (gyro and lateral accelerometer, wheel speeds and a 5 Hz
localization pose 0.15 s late, so every pose rewinds the filter and replays the steps after its
stamp), with slip onsets on both wheels and a 1 m jump of the localization that the NIS gate
rejects, run twice: once on the kernels, once on the reference. The estimates, covariances and
every update's NIS agree to a tolerance (the kernels sum in another order: never bit-equality),
the same updates are gated, and each run went the path it claims (the kernels' calls and the
reference's are counted).
"""

from __future__ import annotations

import numpy as np
import pytest
from fusion_synth import Synth
from test_fusion import SLIPS, _ode_run

from slip_ukf_ros.core import fusion as fusion_module
from slip_ukf_ros.core.jit import HAVE_NUMBA
from slip_ukf_ros.core.readings import SensorReading

#: imu0 measures vyaw and ay (the gyro and the lateral accelerometer: rows 5 and 9)
GYRO_ACCEL = [False] * 11 + [True, False, True, False]
pytestmark = pytest.mark.skipif(not HAVE_NUMBA, reason="numba not installed")


def _jumping_synth() -> Synth:
    """Gyro + map pose synthesised from the plant's truth, the pose 1 m off from 9 s to 10 s."""
    synth = Synth(
        np.random.default_rng(4), imu=True, loc=True, gyro_bias0=0.002, wheel_std=np.sqrt(1e-5), accel_std=0.02
    )
    inner = synth._loc

    def jumping(sample, t_ns):
        r = inner(sample, t_ns)
        if 9.0 <= sample.t < 10.0:
            r = SensorReading(
                r.kind, r.stamp_ns, r.arrival_ns, r.frame_id, r.values + np.array([1.0, 0.0, 0.0]), r.covariance
            )
        return r

    synth._loc = jumping
    return synth


def _run(monkeypatch, compiled: bool, seconds: float):
    """The fused run on the kernels or the reference, with the calls of each path counted."""
    from slip_ukf_ros.core.jit import fusion as kernels

    calls = {"kernel": 0, "numpy": 0}

    def counted(fn, key):
        def wrapper(*args, **kwargs):
            calls[key] += 1
            return fn(*args, **kwargs)

        return wrapper

    monkeypatch.setattr(kernels, "update", counted(kernels.update, "kernel"))
    monkeypatch.setattr(kernels, "predict", counted(kernels.predict, "kernel"))
    monkeypatch.setattr(fusion_module, "measure", counted(fusion_module.measure, "numpy"))
    monkeypatch.setattr(
        fusion_module.FusionUKF, "predict_numpy", counted(fusion_module.FusionUKF.predict_numpy, "numpy")
    )
    monkeypatch.setenv("SLIP_UKF_JIT", "1" if compiled else "0")
    log, step, _f = _ode_run(_jumping_synth(), SLIPS, imu=True, pose=True, seconds=seconds, imu_config=GYRO_ACCEL)
    monkeypatch.undo()
    return log, step, calls


def _parts(step) -> list[tuple[int, tuple[int, ...], float, bool]]:
    return [(s.stamp_ns, rows, float(nis[0]), bool(g[0])) for s in step.steps for rows, nis, g in s.parts]


@pytest.mark.parametrize("seconds", [pytest.param(20.0, marks=pytest.mark.slow), 10.5])
def test_compiled_fusion_equals_the_numpy_reference(monkeypatch, seconds) -> None:
    """Slip onsets at 5 s and 8 s, the gated jump from 9 s, late poses throughout: kernels = reference."""
    ref_log, ref_step, ref_calls = _run(monkeypatch, False, seconds)
    jit_log, jit_step, jit_calls = _run(monkeypatch, True, seconds)
    assert ref_calls["kernel"] == 0 and ref_calls["numpy"] > 1000, ref_calls
    assert jit_calls["numpy"] == 0 and jit_calls["kernel"] > 1000, jit_calls
    assert jit_step.engine.count["rewinds"] > 50 and jit_step.engine.count == ref_step.engine.count
    # the slips moved, and the jump's poses were gated, on both paths alike
    assert ref_log.x_hat[-1, 6] > 0.2 and ref_log.x_hat[-1, 5] > 0.05, ref_log.x_hat[-1, 5:7]
    ref, got = _parts(ref_step), _parts(jit_step)
    assert [p[:2] + p[3:] for p in got] == [p[:2] + p[3:] for p in ref]
    assert sum(1 for p in ref if p[1] == (6, 7, 8) and p[3]) >= 4
    assert sum(1 for p in ref if p[1] == (5, 9)) > 900  # the gyro with the lateral accelerometer (row 9)
    # α = 0.001 (E2's) amplifies rounding (W₀ ≈ −10⁶): measured over 20 s, NIS 3e-6 relative, the
    # states 4e-8 (wheel speeds, rad/s) and 5e-9 (slips), variances 1.3e-7 relative
    nis_ref, nis_jit = np.array([p[2] for p in ref]), np.array([p[2] for p in got])
    np.testing.assert_allclose(nis_jit, nis_ref, rtol=1e-4, atol=1e-9, equal_nan=True)
    np.testing.assert_allclose(jit_log.x_hat, ref_log.x_hat, rtol=0, atol=1e-6)
    # covariances relative to their scale √(P_ii P_jj) (a small cross term rounds alike in absolute terms)
    sd = np.sqrt(np.einsum("kii->ki", ref_log.P))
    scale = sd[:, :, None] * sd[:, None, :]
    assert np.all(np.abs(jit_log.P - ref_log.P) <= 1e-5 * scale + 1e-15), np.max(np.abs(jit_log.P - ref_log.P) / scale)
    full_ref = np.array([s.x[0] for s in ref_step.steps])  # every state: the gyro bias, the map offset too
    np.testing.assert_allclose(np.array([s.x[0] for s in jit_step.steps]), full_ref, rtol=0, atol=1e-6)
