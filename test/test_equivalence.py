"""The node suite and the in-process simulator are one experiment, through a slip onset and a clamp.

One short file in the default suite: E2 (ODE plant, seed 11) over 3 s with the right wheel's slip
step (0 → 0.3) moved to 1 s and the plant's ``effort_limit`` lowered to 0.5 N·m, so that the
plant clamps the commanded torque on 9 steps after the onset (measured). ``slip-ukf-launch``
(five real processes over DDS) and ``slip-ukf-sim`` (the fused compiled loop) run it; then:

- the two agree: mean ‖e‖ and slip RMSE within 1e-6 relative, the same steps, no missed step,
  and every step topic within 1e-9 (``slip-ukf-analyze A B --compare``; measured: no difference
  at all, the loops do the same arithmetic);
- re-estimating the launch's bag reproduces the node's recorded estimates to 1e-9 (measured: 0
  in slip, 4e-16 in θ: the recorded yaw is a quaternion's);
- the rule matters: the same file with ``estimator.torque_source: wrench`` (the filter predicts
  with the command, as the simulator used to) parts from it, and ``--compare`` names where: the
  estimate of the step after the first clamp.

``make test-slow`` holds the same on E2 over 100 s with a clamp, E8 (PyBullet, step start, 30 s:
the controller saturates; and with the plant clamping), E9 (creep, 60 s) and the short file through
the NIS gate, the slip bounds, the knee, the oracle and measurement feedback.
"""

from __future__ import annotations

import json
import subprocess

import numpy as np
import pytest
import ros_helpers as rh

from slip_ukf_ros.analysis import compare
from slip_ukf_ros.analysis import reestimate as rees
from slip_ukf_ros.analysis import series as ser
from slip_ukf_ros.wire import APPLIED_TORQUE_TOPIC

REL = 1e-6  # metrics, launch vs sim
STEP_TOL = 1e-9  # every step topic, launch vs sim (the same arithmetic in two processes)
REESTIMATE_TOL = 1e-9  # re-estimation of the launch's bag vs the node's recorded estimate
ONSET = 1.0  # s
SHORT = (
    "duration=3.0",
    "seed=11",
    "plant.effort_limit=0.5",
    "controller.torque_limit=1.0e6",  # the plant clamps
    f"plant.slip_right.times=[0.0,{ONSET},{ONSET},3.0]",
    "plant.slip_right.values=[0.0,0.0,0.3,0.3]",
)


def rel_diff(a: float, b: float) -> float:
    return abs(a - b) / max(abs(a), abs(b), 1e-300)


def assert_one_experiment(launch: dict, sim: dict) -> None:
    """Launch and sim metrics (metrics.json) agree: steps, no missed step, ‖e‖ and slip RMSE."""
    assert launch["steps"] == sim["steps"] and launch["missed_steps"] == 0 and launch["messages_complete"]
    for key in ("mean", "max", "final", "rms"):
        assert rel_diff(launch["tracking_error"][key], sim["tracking_error"][key]) < REL, key
    for side, value in sim["slip_rmse"].items():
        if value is None:
            assert launch["slip_rmse"][side] is None, side
        else:
            assert rel_diff(launch["slip_rmse"][side], value) < REL, side


def reestimation_agreement(out, applied: bool = True) -> dict:
    """What ``slip-ukf-reestimate OUT/bag OUT/params.yaml`` finds against the recorded estimate
    (with the applied torques, or the commands when the run's ``torque_source`` is ``wrench``)."""
    configs, _ = rees.grid_configs(out / "params.yaml", [], [])
    inputs, _ = rees.load_inputs(out / "bag", applied=rees.uses_applied(configs[0]))
    assert inputs.torque_topic == (APPLIED_TORQUE_TOPIC if applied else "/wheel_left/torque")
    est = rees.reestimate(inputs, configs)[0]
    return rees.agreement(est.x, est.P, *inputs.recorded)


def clamped_stamps(out) -> np.ndarray:
    """Stamps (ns) at which the plant integrated another torque than the one commanded."""
    run = ser.read_run(ser.locate(out).bag)
    applied_ns = ser.topic_ns(run, APPLIED_TORQUE_TOPIC)
    applied = np.asarray(run.series[APPLIED_TORQUE_TOPIC]["tau"])
    cmd = [ser.match(applied_ns, ser.topic_ns(run, t)) for t in ("/wheel_left/torque", "/wheel_right/torque")]
    commanded = np.stack(
        [run.series[t]["tau"][i] for t, i in zip(("/wheel_left/torque", "/wheel_right/torque"), cmd, strict=True)],
        axis=1,
    )
    return applied_ns[(commanded != applied).any(axis=1)]


def run_both(params, base, *sets: str) -> dict:
    launch, sim = rh.launch_and_sim(params, base, *sets)
    return {"launch": launch, "sim": sim, "launch_dir": base / "launch", "sim_dir": base / "sim"}


@pytest.fixture(scope="module")
def short(tmp_path_factory) -> dict:
    return run_both(rh.E2, tmp_path_factory.mktemp("equivalence"), *SHORT)


def test_the_run_crosses_an_onset_and_a_clamp(short):
    clamped = clamped_stamps(short["launch_dir"])
    assert len(clamped) >= 1  # measured: 9, the first at 1.93 s
    assert clamped[0] * 1e-9 > ONSET
    plant = short["launch"]["faults"]["plant"]
    assert plant["clamped_torques"] >= len(clamped)
    assert short["sim"]["slip_rmse"]["right_after_onset"] is not None


def test_launch_and_sim_are_one_experiment(short):
    assert_one_experiment(short["launch"], short["sim"])
    result = compare.compare_runs(short["sim_dir"], short["launch_dir"], STEP_TOL)
    assert result.first is None, compare.report(result)
    assert result.same_steps
    steps = {f.topic: f.steps for f in result.fields}
    K = short["sim"]["steps"]
    assert {"/slip_ukf/slip", "/wheel_left/torque", "/wheel_right/torque", "/ground_truth/odom"} <= steps.keys()
    assert steps.pop(APPLIED_TORQUE_TOPIC) == K  # one per step taken: the torque of t_K is never applied
    assert set(steps.values()) == {K + 1}, steps


def test_reestimation_reproduces_the_node(short):
    agree = reestimation_agreement(short["launch_dir"])
    assert agree["steps"] == short["sim"]["steps"] + 1
    assert agree["x"] <= REESTIMATE_TOL and agree["slip"] <= REESTIMATE_TOL, agree


def test_reestimation_of_the_sims_run_reproduces_the_sim(short):
    """run.mcap carries ``/slip_ukf/applied_torque`` too: re-estimating it with the run's parameters
    gives the simulator's estimates (to 1e-9; measured 0 in slip), where the commands would not."""
    configs, _ = rees.grid_configs(short["launch_dir"] / "params.yaml", [], [])
    inputs, _ = rees.load_inputs(short["sim_dir"], applied=rees.uses_applied(configs[0]))
    assert inputs.torque_topic == APPLIED_TORQUE_TOPIC and inputs.steps == short["sim"]["steps"] + 1
    agree = rees.agreement(rees.reestimate(inputs, configs)[0].x, None, *inputs.recorded)
    assert agree["x"] <= REESTIMATE_TOL and agree["slip"] <= REESTIMATE_TOL, agree
    commands = rees.load_inputs(short["sim_dir"], applied=False)[0]
    assert rees.agreement(rees.reestimate(commands, configs)[0].x, None, *inputs.recorded)["slip"] > 1e-6


def test_compare_names_where_the_torque_rule_parts(short, tmp_path, capsys):
    """The simulator with the commands as the filter's torque: ``--compare`` against the launch
    finds the first parting in the estimate one step after the first clamp."""
    from slip_ukf_ros.analysis import analyze
    from slip_ukf_ros.app import sim

    wrench = tmp_path / "wrench"
    assert sim.main([str(rh.E2), "--out", str(wrench), *rh.set_args(*SHORT, "estimator.torque_source=wrench")]) == 0
    cmd = [str(rh.VENV_BIN / "slip-ukf-analyze"), str(wrench), str(short["launch_dir"]), "--compare", "--json"]
    done = subprocess.run(cmd, capture_output=True, text=True, env=rh.ros_env(), timeout=600)
    assert done.returncode == 0, done.stderr
    first = json.loads(done.stdout)["first"]
    first_clamp = int(clamped_stamps(short["launch_dir"])[0])
    assert first is not None
    assert first["first_ns"] == first_clamp + 10_000_000, first  # the estimate of t_{k+1} predicted with τ_k
    assert first["topic"].startswith("/slip_ukf/") and first["first_diff"] > 0
    capsys.readouterr()
    assert analyze.main(cmd[1:-1]) == 0
    text = capsys.readouterr().out
    assert f"first parting: {first['topic']} {first['field']} at t = {first['first_t']:.3f} s" in text


# --------------------------------------------------------------------------- make test-slow

SLOW_CASES = {  # (params, sets, what limits the torque: "plant" clamps it, the "controller" saturates, None)
    # the report's E2 profile over 100 s; the plant's 6 N·m clamps 2 torques at 10.13 s (the
    # controller's limit 1e6: with its default, the plant's effort limit, it would clamp first)
    "E2 100 s, clamped": (rh.E2, ("plant.effort_limit=6.0", "controller.torque_limit=1e6"), "plant"),
    # the file's torque_limit 6 N·m = effort_limit: the controller saturates, the plant never clamps
    "E8 step start, 30 s": (rh.PARAMS / "e8_bullet_low_friction.yaml", ("duration=30",), "controller"),
    "E8 step start, plant clamps": (
        rh.PARAMS / "e8_bullet_low_friction.yaml",
        ("duration=30", "controller.torque_limit=1e6"),
        "plant",
    ),
    "E9 creep, 60 s": (rh.PARAMS / "e9_creep_incline_circle.yaml", (), None),
    # the short file through the other branches of the filter and the controller: the NIS gate
    # (the per-step loop), the slip bounds and the knee; the low-passed oracle, measurement feedback
    "short, NIS gate, bounds, knee": (
        rh.E2,
        (*SHORT, "estimator.nis_gate=0.01", "estimator.slip_bounds=[0.0,0.25]", "controller.compensation_knee=0.2"),
        "plant",
    ),
    "short, oracle, measurement feedback": (
        rh.E2,
        (
            *SHORT,
            "controller.slip_compensation=truth",
            "controller.oracle_filter_tau=0.2",
            "controller.feedback=measurement",
        ),
        "plant",
    ),
    # the filter on the commands: the node reads them from the WrenchStamped, the simulator from the controller
    "short, torque_source wrench": (rh.E2, (*SHORT, "estimator.torque_source=wrench"), "plant"),
}


@pytest.mark.slow
@pytest.mark.parametrize("case", SLOW_CASES)
def test_long_runs_are_one_experiment(case, tmp_path):
    params, sets, limited_by = SLOW_CASES[case]
    both = run_both(params, tmp_path, *sets)
    assert_one_experiment(both["launch"], both["sim"])
    clamped = len(clamped_stamps(both["launch_dir"]))
    if limited_by == "plant":
        assert clamped >= 1
    elif limited_by == "controller":
        assert both["sim"]["saturated_steps"] >= 1 and clamped == 0, (both["sim"]["saturated_steps"], clamped)
    result = compare.compare_runs(both["sim_dir"], both["launch_dir"], STEP_TOL)
    assert result.first is None and result.same_steps, compare.report(result)
    agree = reestimation_agreement(both["launch_dir"], applied="wrench" not in case)
    assert agree["x"] <= REESTIMATE_TOL and agree["slip"] <= REESTIMATE_TOL, agree
