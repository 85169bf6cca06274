"""The compiled UKF and EKF (core/jit/filters.py) held to the numpy reference (``compiled=False``).

Both paths compute the same mathematics with different orders of floating-point operations, so
they are compared with a relative tolerance, never for bit equality: worst over every step of
``‖x_jit − x_ref‖ / ‖x_ref‖`` and the same for P (Frobenius norms). At α = 0.001 the compiled
filter is held to FilterPy in test_ukf.py (which runs the compiled path: it is the default).
"""

from __future__ import annotations

import os
import subprocess
import sys

import numpy as np
import pytest
from conftest import PARAMS

from slip_ukf_ros.base.config import load_config
from slip_ukf_ros.compose.factory import robot_params
from slip_ukf_ros.core import jit
from slip_ukf_ros.core.ekf import BatchedSlipEKF, SlipEKF
from slip_ukf_ros.core.kalman import UKFSettings
from slip_ukf_ros.core.model import model_force
from slip_ukf_ros.core.ukf import BatchedSlipUKF, SlipUKF

pytestmark = pytest.mark.skipif(not jit.HAVE_NUMBA, reason="numba not installed")


@pytest.fixture(scope="module")
def e2():
    """30 s of E2 closed-loop data: (log, params, estimator section)."""
    from slip_ukf_ros.app.sim import run_experiment

    config = load_config(PARAMS / "e2_ode_alpha0001_bezier.yaml", ["duration=30.0"])
    log, _ = run_experiment(config)
    return log, robot_params(config.shared), config.node("estimator")


def _settings(est: dict, alpha: float, **kw) -> UKFSettings:
    return UKFSettings(alpha, est["beta"], est["kappa"], Q=np.diag(est["q_diag"]), R=np.diag(est["r_diag"]), **kw)


def _worst(cls, e2, settings, steps=None) -> tuple[float, float]:
    """Worst relative deviation (x, P) of the compiled filter from the reference over the data."""
    log, params, est = e2
    x0, P0 = np.asarray(est["x0"]), np.diag(est["p0_diag"])
    ref, fast = cls(params, settings, x0, P0), cls(params, settings, x0, P0)
    ref.batch.compiled = False
    assert fast.batch.compiled
    tau = model_force(params, log.axle)
    worst = np.zeros(2)
    for k in range(steps or len(log.t)):
        for f in (ref, fast):
            if k:
                f.predict(tau[k - 1], 0.01)
            f.update(log.measurement[k])
        worst = np.maximum(
            worst,
            [
                np.linalg.norm(fast.x - ref.x) / np.linalg.norm(ref.x),
                np.linalg.norm(fast.P - ref.P) / np.linalg.norm(ref.P),
            ],
        )
    assert fast.repairs == ref.repairs == 0
    return float(worst[0]), float(worst[1])


def test_compiled_ukf_matches_reference_at_alpha_1(e2):
    """With and without the slip bounds (which act on x and P, core/constraints.py)."""
    for bounds in (None, (0.0, 0.95)):
        wx, wP = _worst(SlipUKF, e2, _settings(e2[2], 1.0, slip_bounds=bounds))
        print(f"alpha 1, bounds {bounds}: x {wx:.3g} P {wP:.3g}")  # measured 7.9e-14 / 2.4e-13, 3.1e-15 / 2.1e-13
        assert wx < 1e-12 and wP < 1e-12, (bounds, wx, wP)


def test_compiled_ukf_matches_reference_at_alpha_01(e2):
    """α = 0.1, slip bounds off: x within 1e-12. P: the 1e-12 target is the rounding floor of the problem here
    (Wc0 ≈ −96 cancels in P̄, the update cancels P̄ − KPxzᵀ): over the whole 100 s E2 run FilterPy
    against FilterPy with numpy's Cholesky differs by 9.2e-13, the numpy reference against
    FilterPy by 1.24e-12, and compiled against reference by 1.09e-12 (compensated sums in the
    kernel do not lower it: the reference's own rounding dominates). So P is held to 1e-12 or
    to 2× FilterPy's own spread on the same data, whichever is larger (measured on these 30 s:
    8.3e-13)."""
    from test_ukf import _run_against_filterpy

    log, params, est = e2
    wx, wP = _worst(SlipUKF, e2, _settings(est, 0.1, slip_bounds=None))
    config = load_config(PARAMS / "e2_ode_alpha0001_bezier.yaml", ["duration=30.0"])
    *_, spread_x, spread_P = _run_against_filterpy(config, log, 0.1, sqrt_method=lambda A: np.linalg.cholesky(A).T)
    print(f"alpha 0.1: x {wx:.3g} P {wP:.3g}; FilterPy's own spread x {spread_x:.3g} P {spread_P:.3g}")
    assert wx < 1e-12, wx
    assert wP < max(1e-12, 2 * spread_P), (wP, spread_P)
    # With the bounds [0, 0.95]: the truncation (core/constraints.py) rescales P's slip rows at each
    # bound hit of the first seconds, while ‖P‖ falls from 0.3 to 1e-3 as the slips are learnt, so
    # the relative P deviation of the two paths grows with it (measured x 5.3e-14, P 4.7e-12 on
    # these 30 s; the single-step kernels agree to 1e-12 at random states, test_slip_bounds.py).
    wx, wP = _worst(SlipUKF, e2, _settings(est, 0.1))
    print(f"alpha 0.1, bounds: x {wx:.3g} P {wP:.3g}")
    assert wx < 1e-12 and wP < 1e-11, (wx, wP)


@pytest.mark.parametrize("alpha", [1.0, 0.001])
def test_compiled_ekf_matches_reference(e2, alpha):
    wx, wP = _worst(SlipEKF, e2, _settings(e2[2], alpha))
    assert wx < 1e-12 and wP < 1e-12, (wx, wP)


@pytest.mark.parametrize("cls", [BatchedSlipUKF, BatchedSlipEKF])
def test_parallel_batch_matches_reference_batch(e2, cls):
    """N = 80 filters (the prange kernels), different x0, P0, per-filter Q and R stacks (as
    re-estimation grids set them) and slip bounds clipping."""
    from slip_ukf_ros.core.jit import filters

    log, params, est = e2
    n = 80
    assert n >= filters.PARALLEL_FROM
    rng = np.random.default_rng(3)
    x0 = np.asarray(est["x0"]) + 0.05 * rng.standard_normal((n, 7))
    P0 = np.stack([np.eye(7) * s for s in np.linspace(0.1, 3.0, n)])
    settings = _settings(est, 0.5, slip_bounds=(0.0, 0.3))
    ref, fast = cls(params, settings, x0, P0), cls(params, settings, x0, P0)
    ref.compiled = False
    scale = np.geomspace(0.1, 10.0, n)[:, None, None]
    for f in (ref, fast):
        f.Q, f.R = settings.Q * scale, settings.R * scale[::-1]
    tau = model_force(params, log.axle)
    for k in range(300):
        for f in (ref, fast):
            if k:
                f.predict(tau[k - 1], 0.01)
            nis = f.update(np.broadcast_to(log.measurement[k], (n, 5)))
        np.testing.assert_allclose(nis, ref.nis, rtol=1e-9)
    np.testing.assert_allclose(fast.x, ref.x, rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(fast.P, ref.P, rtol=1e-9, atol=1e-15 * np.abs(ref.P).max())
    for name in ("S", "K", "innovation", "nis_raw"):
        np.testing.assert_allclose(getattr(fast, name), getattr(ref, name), rtol=1e-9, atol=1e-12)
    assert fast.x[:, 5:7].max() <= 0.3 and type(fast.x) is np.ndarray and fast.x.shape == (n, 7)


def test_mask_and_gate_use_the_reference_update(e2):
    """Calls the kernel does not cover (mask, NIS gate on) run the numpy update itself: from the
    same state, the same numbers bit for bit (one code path), gate decisions included."""
    log, params, est = e2
    for settings, mask in (
        (_settings(est, 1.0), np.array([True, False])),
        (_settings(est, 1.0, nis_gate=3.0, nis_gate_max_rejects=2), None),
    ):
        x0 = np.tile(np.asarray(est["x0"]), (2, 1))
        P0 = np.stack([np.diag(est["p0_diag"])] * 2)
        ref, fast = BatchedSlipUKF(params, settings, x0, P0), BatchedSlipUKF(params, settings, x0, P0)
        ref.compiled = False
        gated = 0
        for k in range(60):
            if k:
                ref.predict(model_force(params, log.axle[k - 1]), 0.01)
            for name in ("x", "P", "gate_rejects", "gate_open", "gate_openings"):
                setattr(fast, name, getattr(ref, name).copy())
            y = np.tile(log.measurement[k] + (0.2 if k % 7 == 0 else 0.0), (2, 1))
            for f in (ref, fast):
                f.update(y, mask)
            gated += int(ref.gated.sum())
            for name in ("x", "P", "nis", "nis_raw", "gated", "gate_openings"):
                np.testing.assert_array_equal(getattr(fast, name), getattr(ref, name))
        assert gated > 0 or mask is not None


def test_repair_falls_back_to_the_reference_and_is_counted(e2):
    _, params, est = e2
    f = SlipUKF(params, _settings(est, 0.1), np.zeros(7), np.eye(7))
    f.batch.P[0] = -np.eye(7)  # not positive definite: the kernel declines, numpy repairs
    f.predict(np.zeros(2), 0.01)
    assert f.repairs == 1 and np.all(np.linalg.eigvalsh(f.P) > 0)


def test_environment_switch_runs_the_reference(monkeypatch, e2):
    _, params, est = e2
    monkeypatch.setenv(jit.ENV, "0")
    assert not jit.enabled() and not SlipUKF(params, _settings(est, 1.0), np.zeros(7), np.eye(7)).batch.compiled
    monkeypatch.setenv(jit.ENV, "1")
    assert jit.enabled() and SlipEKF(params, _settings(est, 1.0), np.zeros(7), np.eye(7)).batch.compiled


def test_cache_dir_is_chosen_where_writable(monkeypatch, tmp_path):
    """NUMBA_CACHE_DIR when writable, else the XDG cache, else temp; None when nothing is."""
    bad = "/proc/slip_ukf_no_such_dir"  # cannot be created, even by root
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path / "numba"))
    assert jit.choose_cache_dir() == tmp_path / "numba"
    monkeypatch.setenv("NUMBA_CACHE_DIR", bad)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert jit.choose_cache_dir() == tmp_path / "xdg" / "slip_ukf_ros" / "numba"
    monkeypatch.setenv("XDG_CACHE_HOME", bad)
    monkeypatch.setenv("TMPDIR", str(tmp_path / "tmp"))
    (tmp_path / "tmp").mkdir()
    import tempfile

    monkeypatch.setattr(tempfile, "tempdir", None)
    monkeypatch.setenv("HOME", bad)
    assert jit.choose_cache_dir().parent == tmp_path / "tmp"
    monkeypatch.setattr(jit, "is_writable", lambda path: False)
    assert jit.choose_cache_dir() is None


@pytest.mark.slow
def test_nothing_writable_still_runs(tmp_path):
    """A read-only install with no writable home or cache (NUMBA_CACHE_DIR, HOME, XDG unusable):
    the kernels cache in the system temp directory and run (the case where even that is not
    writable, no cache at all, is test_cache_dir_is_chosen_where_writable's last line)."""
    bad = "/proc/slip_ukf_no_such_dir"
    env = {**os.environ, "NUMBA_CACHE_DIR": bad, "XDG_CACHE_HOME": bad, "HOME": bad, "TMPDIR": bad, "SLIP_UKF_JIT": "1"}
    code = (
        "import numpy as np\n"
        "from slip_ukf_ros.core import jit\n"
        "from slip_ukf_ros.core.ukf import SlipUKF, UKFSettings\n"
        "from slip_ukf_ros.core.model import RobotParams\n"
        "f = SlipUKF(RobotParams(0.1, 0.4, 30.0, 1.5), UKFSettings(), np.zeros(7), np.eye(7))\n"
        "f.predict(np.ones(2), 0.01); f.update(np.zeros(5))\n"
        "import tempfile\n"
        "print(jit.CACHE_DIR.parent == __import__('pathlib').Path(tempfile.gettempdir()), jit.CACHE,"
        " f.batch.compiled, np.isfinite(f.x).all())\n"
    )
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.split() == ["True", "True", "True", "True"]


@pytest.mark.parametrize("cls", [SlipUKF, SlipEKF])
def test_fused_step_equals_predict_then_update(e2, cls, monkeypatch):
    """predict() is deferred and runs fused with the next update() (one compiled call); reading
    the state in between runs the predict kernel alone. Both orders compute the same arithmetic in
    two compiled functions (no fastmath: LLVM does not reassociate), so they are held to 1e-14
    relative (measured: 0). The fused path never calls the predict alone; states handed out
    before a step are not changed by it (new arrays each step)."""
    log, params, est = e2
    x0, P0 = np.asarray(est["x0"]), np.diag(est["p0_diag"])
    fused, split = cls(params, _settings(est, 0.5), x0, P0), cls(params, _settings(est, 0.5), x0, P0)
    flushes = []
    original = type(fused.batch)._flush
    monkeypatch.setattr(type(fused.batch), "_flush", lambda self: (flushes.append(self), original(self))[1])
    tau = model_force(params, log.axle)
    kept = []
    for k in range(300):
        for f in (fused, split):
            if k:
                f.predict(tau[k - 1], 0.01)
            if f is split and k:
                split.batch.x  # noqa: B018 - runs the deferred predict alone
            f.update(log.measurement[k])
        kept.append((fused.batch.x, fused.x.copy()))
        np.testing.assert_allclose(fused.x, split.x, rtol=1e-14, atol=0)
        np.testing.assert_allclose(fused.P, split.P, rtol=1e-14, atol=1e-300)
    assert [f for f in flushes if f is fused.batch] == []
    assert sum(f is split.batch for f in flushes) == 299
    assert all(np.array_equal(a[0], b) for a, b in kept)
