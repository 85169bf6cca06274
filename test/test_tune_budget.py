"""The tuner's stopping rule (analysis/tune.Budget) on its own and in the search (no run needed).

Up to the soft cap (20 passes) the search runs as before; there it stops if the result is settled
(the last two passes gained < ½ nat per tuned variance and the held-out ANIS is in the central half
of its band), else it goes on to the hard cap (``--max-passes``, 60). The rule on real runs (E2
with R 100× too small: not settled at 20, converged at 31, every R row within 2 %) is
test_tune_slip_steps.py's.
"""

from __future__ import annotations

import numpy as np

from slip_ukf_ros.analysis import tune as tu

D = 12  # q_diag and r_diag tuned together


class Good:
    """A held-out check that answers ``value`` and counts its calls."""

    def __init__(self, value: bool) -> None:
        self.value, self.calls = value, 0

    def __call__(self, _theta: np.ndarray) -> bool:
        self.calls += 1
        return self.value


def flat_trace(n: int, gain: float) -> list[float]:
    """``n`` passes, the last two gaining ``gain`` nats together."""
    return [0.0] * (n - 2) + [gain / 2, gain]


def test_before_the_soft_cap_the_held_out_part_is_not_looked_at() -> None:
    good = Good(True)
    budget = tu.Budget(20, 60, good)
    assert budget.left(np.zeros(D), flat_trace(10, 0.0)) == 10 and good.calls == 0


def test_a_settled_result_stops_at_the_soft_cap() -> None:
    good = Good(True)
    budget = tu.Budget(20, 60, good)
    assert budget.left(np.zeros(D), flat_trace(20, 0.5 * D - 0.1)) <= 0
    assert good.calls == 1 and budget.stop.startswith("settled")


def test_out_of_band_or_still_climbing_goes_on_to_the_hard_cap() -> None:
    out_of_band = Good(False)
    assert tu.Budget(20, 60, out_of_band).left(np.zeros(D), flat_trace(20, 0.0)) == 40
    climbing = Good(True)
    assert tu.Budget(20, 60, climbing).left(np.zeros(D), flat_trace(20, 0.5 * D + 1.0)) == 40
    assert climbing.calls == 0  # the likelihood still moves: no need to look at the held-out part
    capped = tu.Budget(20, 60, out_of_band)
    assert capped.left(np.zeros(D), flat_trace(60, 0.0)) == 0 and capped.stop == "cap (60 passes)"


def test_without_a_check_or_below_the_soft_cap_the_cap_is_the_smaller() -> None:
    assert tu.Budget(20, 60).left(np.zeros(D), flat_trace(20, 0.0)) == 0
    assert tu.Budget(20, 8, Good(False)).left(np.zeros(D), flat_trace(8, 0.0)) == 0


def climbing_objective(theta: np.ndarray) -> np.ndarray:
    """A likelihood that keeps rising towards the upper log10 bound (it never converges early)."""
    return 100.0 * np.sum(np.atleast_2d(theta), axis=1)


def flat_objective(theta: np.ndarray) -> np.ndarray:
    """A likelihood that no candidate improves (the search finds no step, nothing moves)."""
    return np.zeros(len(np.atleast_2d(theta)))


def test_the_search_follows_its_budget() -> None:
    layout = tu.Layout(("estimator.r_diag",))
    start = np.full(5, -10.0)
    # nothing moves: settled at the soft cap if the held-out part is in its band, else on to the hard cap
    settled = tu.search(flat_objective, start, layout, budget=tu.Budget(5, 12, Good(True)))
    assert settled.passes == 5 and settled.stop.startswith("settled"), settled.stop
    capped = tu.search(flat_objective, start, layout, budget=tu.Budget(5, 12, Good(False)))
    assert capped.passes == 12 and capped.stop == "cap (12 passes)", capped.stop
    # still climbing by far more than ½ nat per variance: never settled, whatever the held-out part says
    climbing = tu.search(climbing_objective, start, layout, budget=tu.Budget(5, 9, Good(True)))
    assert climbing.passes == 9 and climbing.stop == "cap (9 passes)", climbing.stop
    # no budget: max_passes is the cap, as before the rule
    plain = tu.search(climbing_objective, start, layout, max_passes=7)
    assert plain.passes == 7 and plain.stop == "cap (7 passes)", plain.stop


def test_settled_means_the_centre_of_the_band() -> None:
    band = [4.887, 5.114]  # E2's held-out band (2 100 steps of five rows)
    assert tu.settled_anis(5.0, band) and tu.settled_anis(4.95, band)
    assert not tu.settled_anis(4.893, band)  # inside the band, at its edge: the search goes on
    assert not tu.settled_anis(5.2, band) and not tu.settled_anis(None, band)
