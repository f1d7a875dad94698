"""Inversion laws (docs/design.md section 2) and the discrete scheme (section 3)."""

import numpy as np
import pytest

from hfv_control.sim.scenarios import run_parameters
from hfv_control.core.inversion import Cascade, PaperLiteral
from hfv_control.core.laws import LAWS, Law
from hfv_control.core.specs import SCHEMA
from hfv_control.sim.offline import simulate
from hfv_plant.plant import build_plant, step_count
from hfv_plant.model import aero_from_params, state_matrices, vehicle_from_params
from spec_reference import cascade_u, literal_u, reference_run


def nominal_model(**over):
    p = dict(SCHEMA.defaults(), **over)
    return state_matrices(vehicle_from_params(p), aero_from_params(p))


# --- paper_literal: the structural property -------------------------------------------

def literal_run(k, scenario="paper_harsh", **sets):
    p = run_parameters(scenario, law="paper_literal", sets=dict({"literal.k": k, "duration_s": 4.0}, **sets))
    return simulate(p)


def max_diff(r1, r2):
    return max(float(np.max(np.abs(getattr(r1, f) - getattr(r2, f)))) for f in ("x", "u", "dhat", "theta2"))


def test_paper_literal_w_theta_has_no_effect():
    base = literal_run([40.0, 0.6, 40.0])
    for w_theta in (0.0, 3.0, 400.0):
        assert max_diff(base, literal_run([40.0, 0.6, w_theta])) <= 1e-15
    # the comparison is sensitive: the gain that B0^+ does see (w_q) changes the run
    assert max_diff(base, literal_run([40.0, 1.2, 40.0])) > 1e-6


def test_paper_literal_w_theta_has_no_effect_even_with_elevator_lift():
    # B0[0] = -Y_de != 0: B0^+ then sees alpha too, but never theta (B0[2] = 0 always)
    sets = {"aero.cz_de": 2e-4}
    base = literal_run([40.0, 0.6, 40.0], **sets)
    assert max_diff(base, literal_run([40.0, 0.6, 2.0], **sets)) <= 1e-15
    assert max_diff(base, literal_run([20.0, 0.6, 40.0], **sets)) > 1e-9


def test_paper_literal_w_alpha_also_has_no_effect_with_default_aero():
    # analysis: with Cz_de = 0, B0 = [0, Mz_de, 0], so B0^+ keeps only the q row of
    # v - A0 x - dhat; alpha_c and w_alpha drop out as well (paper_command's alpha_c is unused)
    base = literal_run([40.0, 0.6, 40.0])
    assert max_diff(base, literal_run([1.0, 0.6, 40.0])) <= 1e-15
    command = literal_run([40.0, 0.6, 40.0], scenario="paper_command")
    assert max_diff(base, command) <= 1e-15


def test_paper_literal_closed_loop_has_a_pole_at_zero():
    a0, b0 = nominal_model()
    for k in ([40.0, 0.6, 40.0], [1.0, 5.0, 9.0]):
        am = PaperLiteral(a0, b0, k=k).closed_loop_matrix(a0, b0)
        eig = np.sort(np.linalg.eigvals(am).real)
        # analysis: theta free integrator (0), alpha mode unchanged (A0[0,0]), q loop at -w_q
        np.testing.assert_allclose(eig, np.sort([a0[0, 0], -k[1], 0.0]), atol=1e-9)


@pytest.mark.parametrize("seed", [0, 1])
def test_paper_literal_matches_eq15_explicitly(seed):
    rng = np.random.default_rng(seed)
    a0 = rng.normal(size=(3, 3))
    b0 = rng.normal(size=3)  # general B0: B0^+ = B0^T / |B0|^2
    k = rng.uniform(0, 50, size=3)
    law = PaperLiteral(a0, b0, k=k)
    x, dhat = rng.normal(size=(8, 3)), rng.normal(size=(8, 3))
    r = rng.normal(size=3)
    got = law.u_ndi(x, r, dhat, np.zeros((8, 3)))
    want = [literal_u(x[i], r, dhat[i], a0, b0, k) for i in range(8)]
    np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-14)


# --- cascade ------------------------------------------------------------------------

@pytest.mark.parametrize("wt,wq", [(2.0, 20.0), (0.5, 7.0), (10.0, 10.0)])
@pytest.mark.parametrize("mu_ide_deg,cm_ad", [(0.0, 0.0), (3.0, -0.3)])
def test_cascade_nominal_poles(wt, wq, mu_ide_deg, cm_ad):
    a0, b0 = nominal_model(**{"vehicle.mu_ide_deg": mu_ide_deg, "aero.cm_ad": cm_ad})
    am = Cascade(a0, b0, w_theta=wt, w_q=wq).closed_loop_matrix(a0, b0)
    eig = np.sort(np.linalg.eigvals(am).real)
    np.testing.assert_allclose(eig, np.sort([a0[0, 0], -wt, -wq]), rtol=1e-7, atol=1e-7)
    if mu_ide_deg == 0.0:
        assert a0[0, 0] == pytest.approx(-6.00, rel=2e-3)  # -Y_a, 5.9987 1/s in docs/design.md section 1.6


def test_cascade_compact_gains_equal_the_explicit_law():
    rng = np.random.default_rng(42)
    for trial in range(5):
        a0 = rng.normal(size=(3, 3)) * 10
        b0 = np.array([rng.normal(), rng.uniform(100, 2000) * rng.choice([-1, 1]), 0.0])
        wt, wq = rng.uniform(0.5, 10), rng.uniform(5, 50)
        law = Cascade(a0, b0, w_theta=wt, w_q=wq)
        n = 16
        x, dhat, delta = rng.normal(size=(n, 3)), rng.normal(size=(n, 3)), rng.normal(size=(n, 3)) * 10
        r = rng.normal(size=3)
        got = law.u_ndi(x, r, dhat, delta)
        want = [cascade_u(x[i], r, dhat[i], delta[i], a0, b0, wt, wq) for i in range(n)]
        np.testing.assert_allclose(got, want, rtol=1e-11, atol=1e-13)
        # per-run commands (N, 3) too
        rb = rng.normal(size=(n, 3))
        got = law.u_ndi(x, rb, dhat, delta)
        want = [cascade_u(x[i], rb[i], dhat[i], delta[i], a0, b0, wt, wq) for i in range(n)]
        np.testing.assert_allclose(got, want, rtol=1e-11, atol=1e-13)


def test_cascade_rejects_zero_pitch_authority():
    a0, b0 = nominal_model()
    with pytest.raises(ValueError):
        Cascade(a0, np.array([0.0, 0.0, 0.0]), w_theta=2, w_q=20)


def test_law_table():
    # the four combinations of docs/design.md (other laws may be added beside them)
    spec_laws = ("nominal", "adaptive", "hybrid", "paper_literal")
    assert {k: (LAWS[k].inversion, LAWS[k].adaptive, LAWS[k].observer) for k in spec_laws} == {
        "nominal": ("cascade", False, False), "adaptive": ("cascade", True, False),
        "hybrid": ("cascade", True, True), "paper_literal": ("paper_literal", True, True)}


# --- the discrete scheme of section 5 against a line-by-line reimplementation --------

SCHEME_CASES = [
    ("paper_harsh", "nominal", {}),
    ("paper_harsh", "adaptive", {}),
    ("paper_harsh", "hybrid", {}),
    ("paper_harsh", "paper_literal", {}),
    ("paper_harsh", "hybrid", {"observer.form": "paper", "seed": 3}),
    ("paper_command", "paper_literal", {"observer.form": "paper", "literal.k": [10.0, 2.0, 1.0]}),
    ("paper_harsh", "hybrid", {"control_rate_hz": 500.0, "physics_substeps": 3, "vehicle.mu_ide_deg": 1.0,
                               "cascade.dhat_dot_tau_steps": 5.0, "cascade.w_theta": 3.0, "adaptive.r2": 5.0,
                               "x0": [0.01, -0.02, 0.03], "observer.phi": [1.0, 3.0, 0.5]}),
    ("paper_ideal", "adaptive", {"adaptive.p_source": "paper", "aero.cz_de": 1e-4, "aero.cm_ad": -0.1}),
    ("paper_harsh", "hybrid", {"iy_ratio": 0.8}),  # the inertia fixed, not drawn
    # behind a real actuator: hedged with the plant's (delay, servo, limits), with leakage
    ("paper_harsh", "hybrid", {"elevator_bandwidth_rad_s": 60.0, "elevator_delay_steps": 5, "elevator_limit_deg": 25.0,
                               "elevator_rate_limit_deg_s": 60.0, "adaptive.sigma": 20.0}),
    ("paper_harsh", "adaptive", {"elevator_bandwidth_rad_s": 60.0, "adaptive.emod": 1.0,
                                 "adaptive.theta1_max": [0.002, 0.001, 0.0005]}),  # the bounds reached
    ("paper_harsh", "hybrid", {"elevator_bandwidth_rad_s": 60.0, "model.actuator": "custom",
                               "model.elevator_bandwidth_rad_s": 40.0, "model.elevator_delay_steps": 2,
                               "adaptive.sigma": 3.0, "adaptive.emod": 0.5}),
    ("paper_harsh", "hybrid", {"elevator_bandwidth_rad_s": 60.0, "adaptive.hedging": False, "duration_s": 0.6}),
    # the servo against its 0.1 deg stop for a third of the flight
    ("paper_harsh", "hybrid", {"elevator_limit_deg": 0.1, "elevator_bandwidth_rad_s": 60.0,
                               "elevator_rate_limit_deg_s": 5.0}),
    # every law behind paper_realistic's servo, transport delay, limits and noisy, late sensors
    *[("paper_realistic", law, {}) for law in LAWS],
    ("paper_realistic", "indi", {"indi.u_source": "model", "indi.filter_tau_s": 0.004}),
    ("paper_realistic", "indi_observer", {"sensor.bias": [1e-3, -2e-4, 5e-4], "model.actuator": "custom",
                                          "model.elevator_bandwidth_rad_s": 40.0, "model.elevator_delay_steps": 3,
                                          "indi.u_source": "model"}),
    # from its own last command INDI has about a period of delay margin (docs/analysis.md): no
    # transport delay here, the sensors noisy and biased but not late
    ("paper_harsh", "indi", {"indi.u_source": "command", "sensor.noise_std": [3.5e-3, 1.15e-3, 3.5e-4],
                             "sensor.qdot_noise_std": 1.63, "sensor.bias": [0.0, 1e-4, -1e-4]}),
]


#: paper_realistic with limits that bite (its 25 deg and 60 deg/s never do), every law: the rate
#: bound, and for the observer's laws, whose commands carry the sensor noise at 200 rad/s, the
#: deflection stop too (law, sets, whether the stop is reached)
LIMITED_CASES = [
    *[(law, {"elevator_limit_deg": 0.1, "elevator_rate_limit_deg_s": 1.0}, False)
      for law in ("nominal", "adaptive", "indi")],
    ("paper_literal", {"elevator_limit_deg": 0.1, "elevator_rate_limit_deg_s": 0.25}, False),
    *[(law, {"elevator_limit_deg": 0.25, "elevator_rate_limit_deg_s": 6.0}, True)
      for law in ("hybrid", "indi_observer")],
]


@pytest.mark.parametrize("scenario,law,sets", SCHEME_CASES)
def test_simulator_follows_section5_scheme(scenario, law, sets):
    """The whole flight against spec_reference.reference_run (the scheme, the laws, the
    actuator and the sensors written a second time from docs/design.md)."""
    follows_the_reference(run_parameters(scenario, law=law, sets=dict({"duration_s": 3.0}, **sets)))


@pytest.mark.parametrize("law,sets,stopped", LIMITED_CASES)
def test_simulator_follows_section5_scheme_in_the_limits(law, sets, stopped):
    """The same with the limits biting, so that the rate clamp and the stop rule are compared and
    not only configured: the rate bound more than 10 times, the deflection stop where stated."""
    p = run_parameters("paper_realistic", law=law, sets=dict({"duration_s": 3.0}, **sets))
    flown = follows_the_reference(p)
    steps = np.abs(np.diff(np.concatenate([[0.0], flown])))
    assert np.sum(np.isclose(steps, np.radians(p["elevator_rate_limit_deg_s"]) * 1e-3, rtol=1e-9)) > 10
    assert (np.sum(np.abs(flown) == np.radians(p["elevator_limit_deg"])) > 10) == stopped


def follows_the_reference(p):
    """Assert ``simulate(p)`` is ``spec_reference.reference_run(p)``; returns the elevator flown."""
    law = p["law"]
    run = simulate(p)
    n = step_count(p)
    assert run.x.shape == (n + 1, 3)
    ref = reference_run(p, n)
    # 1e-9 rad: the two paths differ in the order of their operations only (they agree to 1e-13
    # or better on these cases), which an unstable airframe amplifies over a 3 s flight
    tol = 1e-9
    np.testing.assert_allclose(run.x, ref["x"], rtol=0, atol=tol)
    np.testing.assert_allclose(run.x_meas, ref["x_meas"], rtol=0, atol=tol)
    np.testing.assert_allclose(run.u, ref["u"], rtol=0, atol=tol)
    np.testing.assert_allclose(run.u_applied[:-1], ref["u_applied"], rtol=0, atol=tol)
    np.testing.assert_allclose(run.dhat, ref["dhat"], rtol=0, atol=1e-8)  # dhat = (phi/eps) s: 200 times s
    if LAWS[law].adaptive:
        np.testing.assert_allclose(run.theta2, ref["theta2"], rtol=0, atol=1e-9)
        np.testing.assert_allclose(run.theta1, ref["theta1"], rtol=0, atol=1e-9)
        np.testing.assert_allclose(run.xm, ref["xm"], rtol=0, atol=tol)
    else:
        np.testing.assert_array_equal(run.theta2, 1.0)
        np.testing.assert_array_equal(run.theta1, 0.0)
    # the run moved (the comparison is not between two zero arrays)
    assert np.max(np.abs(run.x[:, 2])) > 1e-3 or law == "paper_literal"
    assert np.max(np.abs(run.u)) > 1e-5
    return ref["u_applied"]


def test_time_axis_and_disturbance_record():
    p = run_parameters("paper_harsh", law="nominal", sets={"duration_s": 1.0})
    run = simulate(p)
    np.testing.assert_allclose(run.t, np.arange(1001) * 1e-3, rtol=0, atol=1e-15)
    ts = run.t
    want = np.c_[0.05 * np.sin(0.1 * ts), 0.1 * np.sin(ts), 0.1 * np.sin(10 * ts)]  # the paper profile, section 1.5
    np.testing.assert_allclose(run.d, want, rtol=1e-12, atol=1e-16)
    # the inertia draw of docs/design.md section 1.4 with paper_harsh's delta_iy = 0.2
    assert run.iy_ratio == pytest.approx(1 + 0.2 * (2 * np.random.default_rng(0).random() - 1), rel=1e-15)


def test_law_reset_restarts_exactly():
    p = run_parameters("paper_harsh", law="hybrid")
    plant = build_plant(p)
    law = Law(p, plant.a0, plant.b0)
    r = np.radians([0.0, 0.0, 3.27])
    xs = np.random.default_rng(0).normal(scale=0.01, size=(50, 1, 3))

    def sweep():
        law.reset(np.zeros((1, 3)))
        return np.array([law.step(x, r)[0] for x in xs])

    first, second = sweep(), sweep()
    np.testing.assert_array_equal(first, second)
    assert np.ptp(first) > 0
