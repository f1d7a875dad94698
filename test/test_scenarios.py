"""Scenario tests with the margins of docs/design.md section 4 (20 s runs at 1 kHz)."""
import functools
import math

import numpy as np
import pytest
from scipy.optimize import brentq

from hfv_control.sim.scenarios import run_parameters
from hfv_control.sim.offline import simulate
from hfv_plant.plant import build_plant

CASCADE_LAWS = ("nominal", "adaptive", "hybrid")


@functools.lru_cache(maxsize=None)
def _run(scenario, law, seed):
    return simulate(run_parameters(scenario, law=law, sets={"seed": seed}))


@functools.lru_cache(maxsize=None)
def _scored(scenario, law, seed):
    return _run(scenario, law, seed).score()


def run(scenario, law, seed=0):
    """Each (scenario, law, seed) is simulated once per session (cache keyed on all three)."""
    return _run(scenario, law, seed)


def scored(scenario, law, seed=0):
    return _scored(scenario, law, seed)


def theta(scenario, law, seed=0):
    return scored(scenario, law, seed)["channels"]["theta"]


def cascade_step_response(t, wt=2.0, wq=20.0):
    """theta/theta_c of the nominal closed loop wq wt / ((s + wt)(s + wq))."""
    return 1.0 - (wq * np.exp(-wt * t) - wt * np.exp(-wq * t)) / (wq - wt)


def cascade_ts(wt=2.0, wq=20.0, band=0.02):
    return brentq(lambda s: 1.0 - cascade_step_response(s, wt, wq) - band, 0.01, 100.0)


@pytest.mark.parametrize("law", CASCADE_LAWS)
def test_ideal_margins(law):
    m = theta("paper_ideal", law)
    assert m["settled"] is True
    # analysis: wq wt / ((s + wt)(s + wq)) settles in 2.0087 s without overshoot (cascade_ts below)
    assert m["ts_s"] <= 2.1
    assert m["ov_pct"] <= 0.5
    assert m["step"] == pytest.approx(math.radians(3.27))
    # study: all three settle in 2.01 s; analysis: the 2 % time of wq wt/((s+wt)(s+wq)) is 2.0087 s
    assert m["ts_s"] == pytest.approx(cascade_ts(), abs=5e-3)
    s = scored("paper_ideal", law)["summary"]
    assert s["channels"] == ["theta"] and s["all_settled"] is True and s["ts_max_s"] == m["ts_s"]


@pytest.mark.parametrize("law", CASCADE_LAWS)
def test_ideal_theta_follows_the_nominal_closed_loop(law):
    r = run("paper_ideal", law)
    want = r.r[2] * cascade_step_response(r.t)
    # the 1 kHz loop against its continuous closed form: about a period's lag, h times the closed
    # form's steepest slope (1.55 of the step per second, at t = ln(wq/wt)/(wq - wt)) = 1.55e-3
    assert np.max(np.abs(r.x[:, 2] - want)) < 2e-3 * r.r[2]
    assert r.iy_ratio == 1.0
    np.testing.assert_array_equal(r.d, 0.0)


def test_ideal_adaptation_stays_idle():
    # no uncertainty: xm and x agree to discretisation, Theta barely moves.
    # Row k of the time series holds xm_k, the reference-model state u_k used.
    r = run("paper_ideal", "adaptive")
    assert np.max(np.abs(r.theta2 - 1.0)) < 1e-3
    assert np.max(np.abs(r.theta1)) < 1e-3
    peak = np.max(np.abs(r.x), axis=0)
    aligned = np.max(np.abs(r.xm - r.x), axis=0)
    assert np.all(aligned < 2e-3 * peak)  # Euler reference model vs RK4 plant: O(h)
    # one step out of alignment is a much larger difference on q: the rows are aligned
    assert np.max(np.abs(r.xm[:-1] - r.x[1:]), axis=0)[1] > 10 * aligned[1]


def test_harsh_hybrid_margins():
    # the specification of the harsh case, docs/design.md section 4
    m = theta("paper_harsh", "hybrid")
    assert m["settled"] is True
    assert m["ts_s"] <= 3.0
    assert m["ess"] <= 1.5e-3
    assert m["ov_pct"] <= 3.0


def test_harsh_hybrid_beats_nominal_steady_state():
    # docs/design.md section 4: 5.58e-4 against 1.28e-2 rad (the paper's Table 3: 20 times smaller at least)
    assert theta("paper_harsh", "hybrid")["ess"] < 0.2 * theta("paper_harsh", "nominal")["ess"]


def test_harsh_nominal_is_not_settled_as_in_the_study():
    m = theta("paper_harsh", "nominal")
    assert m["settled"] is False and m["ts_s"] is None
    # docs/design.md section 4, seed 0: 1.28e-2 rad and 22.8 % (22.6 % over seeds 0-9)
    assert 0.5 * 1.3e-2 < m["ess"] < 2 * 1.3e-2
    assert 15.0 < m["ov_pct"] < 30.0
    s = scored("paper_harsh", "nominal")["summary"]
    assert s["all_settled"] is False and s["ts_max_s"] is None and s["ts_min_s"] is None


@pytest.mark.parametrize("scenario", ["paper_ideal", "paper_harsh"])
def test_paper_literal_does_not_settle(scenario):
    m = theta(scenario, "paper_literal")
    assert m["settled"] is False and m["ts_s"] is None
    # theta is nowhere near the command at the end: docs/design.md section 2.2, theta stays within
    # 0.020 rad of zero (ess 5.71e-2, the step)
    assert m["ess"] > 0.5 * m["step"]
    s = scored(scenario, "paper_literal")["summary"]
    assert s["all_settled"] is False and s["ts_max_s"] is None


def test_paper_command_scores_theta_and_reports_alpha():
    # the cascade law uses theta_c only, so the paper's alpha_c = 4 deg changes nothing in
    # the flight; it only adds a step to the alpha channel, which is reported, not scored
    cmd = run("paper_command", "hybrid")
    harsh = run("paper_harsh", "hybrid")
    np.testing.assert_array_equal(cmd.x, harsh.x)
    sc = cmd.score()
    assert sc["summary"]["channels"] == ["theta"]
    assert sc["channels"]["theta"] == scored("paper_harsh", "hybrid")["channels"]["theta"]
    alpha = sc["channels"]["alpha"]
    assert alpha["step"] == pytest.approx(math.radians(4.0))
    assert alpha["settled"] is False
    # not an equilibrium: at alpha = alpha_c, q = theta = 0 the model's alpha_dot (A0 row 0,
    # docs/design.md section 1.3, mu = 0) is -Y_a alpha_c, Y_a by eq. 5 from Table 2 and Cz_a;
    # docs/design.md section 4 prints -0.42 rad/s
    p = cmd.params
    qbar_s = 0.5 * p["vehicle.rho_kg_m3"] * p["vehicle.speed_m_s"] ** 2 * p["vehicle.wing_area_m2"]
    y_a = (p["vehicle.thrust_p0"] * math.cos(math.radians(p["vehicle.alpha0_deg"])) / 57.3
           + 57.3 * p["aero.cz_a"] * qbar_s) / (p["vehicle.mass_kg"] * p["vehicle.speed_m_s"])
    alphadot = build_plant(p).a0[0] @ np.radians([4.0, 0.0, 0.0])
    assert alphadot == pytest.approx(-y_a * math.radians(4.0), rel=1e-12)
    assert alphadot == pytest.approx(-0.42, abs=0.005)


def test_the_seed_changes_the_inertia_draw():
    a, b = run("paper_harsh", "nominal"), run("paper_harsh", "nominal", seed=1)
    rs = [np.random.default_rng(s).random() for s in (0, 1)]
    # the inertia draw of docs/design.md section 1.4, paper_harsh's delta_iy = 0.2
    assert a.iy_ratio == pytest.approx(1 + 0.2 * (2 * rs[0] - 1))
    assert b.iy_ratio == pytest.approx(1 + 0.2 * (2 * rs[1] - 1))
    assert np.max(np.abs(a.x - b.x)) > 1e-6


@pytest.mark.soak
def test_study_table_ten_seeds():
    """docs/design.md section 4 study table, mean of seeds 0..9 (slow: make soak)."""
    def mean(law, key):
        return float(np.mean([theta("paper_harsh", law, s)[key] for s in range(10)]))

    for law, ess, ov in (("nominal", 1.3e-2, 22.6), ("adaptive", 1.1e-2, 21.2)):
        assert all(theta("paper_harsh", law, s)["settled"] is False for s in range(10))
        assert mean(law, "ess") == pytest.approx(ess, rel=0.05)
        assert mean(law, "ov_pct") == pytest.approx(ov, rel=0.05)
    for s in range(10):
        m = theta("paper_harsh", "hybrid", s)
        assert m["settled"] and m["ts_s"] <= 3.0 and m["ess"] <= 1.5e-3 and m["ov_pct"] <= 3.0
        assert theta("paper_harsh", "paper_literal", s)["settled"] is False
