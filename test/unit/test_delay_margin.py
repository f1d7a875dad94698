"""The linear delay margins (hfv-analyze, discrete) against the nonlinear simulation: the
smallest elevator_delay_steps at which a paper_ideal flight stops settling, by vectorised
bisection (hfv_control.sim.delay), is the predicted margin within 10 %."""
import math

import pytest

from hfv_plant.plant import period_ns
from hfv_control.sim import analysis
from hfv_control.sim.delay import first_unsettling_delay, settles
from hfv_control.sim.scenarios import run_parameters


# the margins and periods in the comments: docs/analysis.md's table of the delay margin flown
@pytest.mark.parametrize("law, sets", [
    ("nominal", {}),                              # 89.0 ms predicted, 88 periods found
    ("hybrid", {}),                               # 6.83 ms, 7 periods: the observer's fast loop
    ("indi", {"indi.u_source": "command"}),       # 0.98 ms, 1 period: increments from its own command
    ("indi", {}),                                 # u_source flown: algebraically the NDI when B = B0
    ("indi_observer", {}),                        # 89.5 ms, 89 periods
])
def test_bisection_finds_the_predicted_delay_margin(law, sets):
    p = run_parameters("paper_ideal", law=law, sets=sets)
    h = period_ns(p["control_rate_hz"]) * 1e-9
    predicted = analysis.analyze(p, "discrete")["delay_margin_s"]
    n = first_unsettling_delay(p, n_max=400)
    assert n is not None
    assert abs(n * h - predicted) <= 0.1 * predicted, (n, predicted)
    # the integer below settles, the one found does not (the bisection's invariant, flown again)
    assert list(settles(p, [n - 1, n])) == [True, False]


def test_adaptation_shrinks_the_delay_margin():
    """Frozen at Theta = (0, 1) the adaptive law is the nominal one (89.0 ms), but while it adapts
    the delay makes Theta2 drift: the flight stops settling at 18 periods, settles again at 20, 21
    and 23, and never after 24 (docs/analysis.md)."""
    p = run_parameters("paper_ideal", law="adaptive")
    predicted = analysis.analyze(p, "discrete")["delay_margin_s"]
    assert predicted == pytest.approx(analysis.analyze(run_parameters("paper_ideal", law="nominal"),
                                                       "discrete")["delay_margin_s"], rel=1e-9)
    n = first_unsettling_delay(p, n_max=400)
    assert n == 18 and n * 1e-3 < 0.25 * predicted  # 18 ms against 89 ms
    assert list(settles(p, range(17, 26))) == [True, False, False, True, True, False, True, False, False]


def test_bisection_edges():
    p = run_parameters("paper_ideal", law="nominal")
    assert first_unsettling_delay(p, n_max=50) is None  # still settles at 50 periods
    with pytest.raises(ValueError, match="does not settle even at the scenario's delay"):
        first_unsettling_delay({**p, "elevator_delay_steps": 120}, n_max=200)
    assert math.isfinite(analysis.analyze(p, "discrete")["delay_margin_s"])
