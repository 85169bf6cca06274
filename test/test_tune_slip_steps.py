"""The tuner on a run with slip steps and R 100× too small (slow: the tuner on 100 s runs).

E2 as the report runs it (ODE, slip steps of 0.2 and 0.3, Q = R = 1e-5·I, the plant's noise
1e-5), its filter's R set 100× too small (1e-7) and Q as shipped: tuned together by the command
as the README prints it (no ``--max-passes``), Q and R come out with every R row within 1.5× of the
plant's noise (measured 0.98–1.02×) and the held-out ANIS inside its 95 % band (4.923 in
[4.887, 5.114]). At 20 passes the search is not settled (held-out ANIS 4.74, out), so it goes on
(analysis/tune.Budget) and converges at 31. R alone with this Q gives 0.57× (the pose's Q of
1e-5 absorbs it: docs/tuning.md). And the run the slip steps really fool: the known-noise file
with Q = 1e-9·I, whose slips cannot follow a step (R alone: θ 362×, ω_R 4450× too large); Q and R
together, the default command: every row within 3 % (measured 0.97–1.02×), held-out ANIS 5.02 in
its band, 34 passes.
The default suite's representative is test_tune.py's known-noise case (R alone, slip steps at 10
and 20 s, R within 1.5×, held-out ANIS in band).
"""

from __future__ import annotations

import numpy as np
import pytest
from test_tune import E2, KNOWN, KNOWN_VARIANCES, sim, tune

pytestmark = pytest.mark.slow

PLANT_NOISE = 1e-5  # E2's measurement_noise_std squared, every channel


def test_e2_r_100x_too_small_q_and_r_tuned_together(tmp_path):
    run = sim(E2, tmp_path / "run")
    m = tune(run, E2, tmp_path / "tune", "--set", "estimator.r_diag=[1e-7,1e-7,1e-7,1e-7,1e-7]")
    np.testing.assert_allclose(m["start"]["estimator.r_diag"], [1e-7] * 5)
    ratio = np.array(m["tuned"]["estimator.r_diag"]) / PLANT_NOISE
    assert np.all((ratio > 1 / 1.5) & (ratio < 1.5)), ratio
    assert m["anis_in_band"]["after"]["held_out"], (m["anis"], m["anis_band"])
    assert not m["anis_in_band"]["before"]["held_out"]
    assert m["search"]["passes"] > 20 and not m["search"]["stop"].startswith("cap"), m["search"]  # measured: 31


def test_slips_that_cannot_follow_the_steps_q_and_r_tuned_together(tmp_path):
    run = sim(KNOWN, tmp_path / "run")
    m = tune(run, KNOWN, tmp_path / "tune", "--set", "estimator.q_diag=[1e-9,1e-9,1e-9,1e-9,1e-9,1e-9,1e-9]")
    ratio = np.array(m["tuned"]["estimator.r_diag"]) / KNOWN_VARIANCES
    assert np.all((ratio > 1 / 1.5) & (ratio < 1.5)), ratio
    assert m["anis_in_band"]["after"]["held_out"], (m["anis"], m["anis_band"])
