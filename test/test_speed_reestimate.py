"""reestimated.mcap from byte templates (analysis/reestimate.write_estimate_mcap) against the
message-by-message writer it replaced (kept here as the reference): the same file, byte for byte,
and the hand-made /diagnostics CDR against rosbags'."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from conftest import PARAMS

from slip_ukf_ros.analysis import reestimate as re
from slip_ukf_ros.base.config import load_config
from slip_ukf_ros.wire import diagnostic_array_cdr, msgs

E2 = PARAMS / "e2_ode_alpha0001_bezier.yaml"


def reference_write_estimate_mcap(path: Path, run_path: Path, inputs, est, config) -> dict[str, int]:
    """The per-message writer (rosbags dataclasses and serialize_cdr), as it was before."""
    from slip_ukf_ros.bag.mcap_scan import iter_raw
    from slip_ukf_ros.bag.writer import McapFileWriter

    T = msgs.rosbags_resolver()
    twists, twist_covs = re.estimated_twists(re.StepModels(config.shared, inputs.torso), est.x, est.P)
    skip = {"/slip_ukf/odom", "/slip_ukf/joint_states", "/slip_ukf/slip", "/slip_ukf/covariance", "/diagnostics"}
    with McapFileWriter(path) as bag:
        for topic, typename in msgs.TOPICS.items():
            bag.add_topic(topic, typename)
        for topic, t_ns, data in iter_raw(run_path):
            if topic not in skip and topic in msgs.TOPICS:
                bag.write(topic, t_ns, data, trusted=True)
        for k, stamp in enumerate(inputs.stamp_ns.tolist()):
            t = stamp * 1e-9
            x, P = est.x[k], est.P[k]
            odom = msgs.odometry(T, t, x[:3], twists[k], P[:3, :3], twist_covs[k])  # as the estimator node sends it
            bag.write("/slip_ukf/odom", stamp, odom)
            bag.write("/slip_ukf/joint_states", stamp, msgs.joint_state(T, t, msgs.WHEEL_JOINTS, velocity=x[3:5]))
            bag.write("/slip_ukf/slip", stamp, msgs.slip_estimate(T, t, x[5:7], np.diag(P)[5:7]))
            bag.write("/slip_ukf/covariance", stamp, msgs.covariance_array(T, P))
            bag.write(
                "/diagnostics",
                stamp,
                msgs.diagnostics(
                    T, t, "reestimate", 0, "step", {"step": k, "nis": float(est.nis[k]), "repairs": est.repairs}
                ),
            )
        return bag.message_counts()


def test_estimate_file_is_byte_identical_to_reference(tmp_path):
    from slip_ukf_ros.app.sim import main

    run_dir = tmp_path / "run"
    assert main([str(E2), "--set", "duration=3.0", "--out", str(run_dir)]) == 0
    config = load_config(E2, ["duration=3.0"])
    inputs, _ = re.load_inputs(run_dir / "run.mcap")
    est = re.reestimate(inputs, [config], keep_P=True)[0]
    est.nis[4] = np.nan  # a NaN NIS is written as the reference writes it
    ref, new = tmp_path / "ref.mcap", tmp_path / "new.mcap"
    counts_ref = reference_write_estimate_mcap(ref, run_dir / "run.mcap", inputs, est, config)
    counts_new = re.write_estimate_mcap(new, run_dir / "run.mcap", inputs, est, config)
    assert counts_new == counts_ref and counts_new["/slip_ukf/odom"] == 301
    assert new.read_bytes() == ref.read_bytes()


@pytest.mark.parametrize("values", [{}, {"step": 12345, "nis": 2.5e-7, "repairs": 0}, {"ä": "ünïcode", "x": True}])
def test_diagnostic_cdr_equals_rosbags(values):
    T = msgs.rosbags_resolver()
    for level in (0, 2):
        m = msgs.diagnostics(T, 12.345, "node", level, "message", values)
        want = bytes(T.typestore.serialize_cdr(m, "diagnostic_msgs/msg/DiagnosticArray"))
        got = diagnostic_array_cdr(
            msgs.to_ns(12.345),
            "",
            [(level, "node", "message", msgs.HARDWARE_ID, [(k, msgs.value_str(v)) for k, v in values.items()])],
        )
        assert got == want


# --------------------------------------------------------------------------- the compiled series

RTOL = 1e-12  # relative, worst step, as the compiled filters are held to their reference


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    """A real 3 s E2 run (slip-ukf-sim) read back as re-estimation's inputs."""
    from slip_ukf_ros.app.sim import main

    run_dir = tmp_path_factory.mktemp("series") / "run"
    assert main([str(E2), "--set", "duration=3.0", "--out", str(run_dir), "--quiet"]) == 0
    inputs, _ = re.load_inputs(run_dir / "run.mcap")
    return inputs


def _batch(configs, inputs):
    """A fresh batch of ``configs`` as run_batch builds it, and its models."""
    from slip_ukf_ros.compose.factory import make_ukf, random_streams

    models = re.StepModels(configs[0].shared, inputs.torso)
    filters = [make_ukf(c.node("estimator"), models.at(0), random_streams(c.shared["seed"])[1]) for c in configs]
    batch = type(filters[0].batch)(
        models.at(0), filters[0].batch.settings, np.stack([f.x for f in filters]), np.stack([f.P for f in filters])
    )
    Qs, Rs = np.stack([f.batch.Q for f in filters]), np.stack([f.batch.R for f in filters])
    if len(filters) > 1:
        batch.Q, batch.R = Qs, Rs
    return batch, models


def _relative(a: np.ndarray, b: np.ndarray) -> float:
    """Worst step's Frobenius difference over the reference's norm (per step and filter)."""
    axes = tuple(range(2, a.ndim))
    den = np.maximum(np.sqrt((b**2).sum(axis=axes)), 1e-300)
    return float((np.sqrt(((a - b) ** 2).sum(axis=axes)) / den).max())


def _both(configs, inputs):
    fast = re.compiled_series(*_batch(configs, inputs), inputs, float(configs[0].shared["dt"]))
    ref = re.engine_series(*_batch(configs, inputs), inputs, float(configs[0].shared["dt"]), None)
    return fast, ref


@pytest.mark.parametrize("sets", [[], ["estimator.alpha=0.1"], ["estimator.alpha=1.0"], ["estimator.method=ekf"]])
def test_compiled_series_equals_the_engine(recorded, sets):
    configs = [load_config(E2, ["duration=3.0", *sets])]
    fast, ref = _both(configs, recorded)
    assert fast is not None
    for a, b in zip(fast[:2], ref[:2], strict=True):
        assert a.shape == b.shape and _relative(a, b) <= RTOL
    assert np.allclose(fast[2], ref[2], rtol=RTOL, atol=0.0)


@pytest.mark.parametrize("n", [3, 64])
def test_compiled_series_of_a_grid_equals_the_engine(recorded, n):
    """Per-filter Q, R and seeds (a grid), serial kernel and (64 filters) the parallel one."""
    configs = [
        load_config(E2, ["duration=3.0", f"seed={s}", f"estimator.q_diag={[1e-6 * (1 + s)] * 7}"]) for s in range(n)
    ]
    fast, ref = _both(configs, recorded)
    assert fast is not None and fast[0].shape == (recorded.steps, n, 7)
    for a, b in zip(fast[:2], ref[:2], strict=True):
        assert _relative(a, b) <= RTOL
    assert np.allclose(fast[2], ref[2], rtol=RTOL, atol=0.0)


def test_compiled_series_predicts_through_a_gap(recorded):
    """Dropped steps and their torques: several predictions of dt under the torque in force
    before an update (as the engine's sub-steps)."""
    import dataclasses

    keep = np.ones(recorded.steps, dtype=bool)
    keep[[5, 6, 7, 40]] = False
    held = ~np.isin(recorded.torque_ns, recorded.stamp_ns[~keep])
    inputs = dataclasses.replace(
        recorded,
        stamp_ns=recorded.stamp_ns[keep],
        y=recorded.y[keep],
        axle_prev=recorded.axle_prev[keep],
        torso=recorded.torso[keep],
        truth=recorded.truth[keep],
        recorded=None,
        torque_ns=recorded.torque_ns[held],
        torques=recorded.torques[held],
    )
    from slip_ukf_ros.core.series import schedule

    plan = schedule(inputs.stamp_ns, inputs.torque_ns, inputs.torques, 0.01, 0.1)
    assert plan is not None and plan[1].max() == 4  # the gap of 5, 6, 7: four predictions
    configs = [load_config(E2, ["duration=3.0"])]
    fast, ref = _both(configs, inputs)
    assert fast is not None
    for a, b in zip(fast[:2], ref[:2], strict=True):
        assert _relative(a, b) <= RTOL


def test_series_declines_what_it_does_not_cover(recorded):
    """A torque stamped between two steps (the engine splits the interval), a measurement the
    kernel cannot take (NaN: the reference handles it), a varying model: None, the engine runs."""
    import dataclasses

    from slip_ukf_ros.core.series import schedule

    mid = recorded.torque_ns.copy()
    mid[10] += 3_000_000
    assert schedule(recorded.stamp_ns, mid, recorded.torques, 0.01, 0.1) is None
    config = load_config(E2, ["duration=3.0"])
    y = recorded.y.copy()
    y[20, 1] = np.nan
    batch, models = _batch([config], recorded)
    x0 = batch.x.copy()
    assert re.compiled_series(batch, models, dataclasses.replace(recorded, y=y), 0.01) is None
    assert np.array_equal(batch.x, x0)  # unchanged: the engine starts from the same state
    models.varying = True
    assert re.compiled_series(*_batch([config], recorded)[:1], models, recorded, 0.01) is None
