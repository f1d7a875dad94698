"""Linear stability margins (hfv_control/sim/analysis.py, hfv-analyze), each number against a second computation."""
import json

import control
import numpy as np
import pytest
from numpy.polynomial import Polynomial
from scipy.optimize import brentq, minimize_scalar

from hfv_control.core.base import LAWS
from hfv_control.sim import analysis
from hfv_control.sim.offline import simulate
from hfv_control.sim.scenarios import run_parameters
from hfv_control.tools import analyze as cli
from hfv_plant.plant import build_plant, period_ns
from spec_reference import rk4

LINEAR_LAWS = [law for law, spec in LAWS.items() if spec.inversion != "paper_literal"]
FROZEN = {"adaptive.r1": [0.0, 0.0, 0.0], "adaptive.r2": 0.0}  # the simulator's MRAC held at Theta1 = 0, Theta2 = 1


def cascade_kx(p, a, b):
    """The cascade law's state gain written out from docs/design.md section 2 (not taken from the code)."""
    wt, wq = p["cascade.w_theta"], p["cascade.w_q"]
    return (np.array([0.0, -(wt + wq), -wq * wt]) - a[1]) / b[1]


def same_roots(a, b, tol):
    """Every root of ``a`` has one of ``b`` within ``tol`` and the counts agree."""
    a, b = np.asarray(a), np.asarray(b)
    assert a.shape == b.shape
    assert max(np.min(np.abs(b - r)) for r in a) < tol and max(np.min(np.abs(a - r)) for r in b) < tol


def boundary_layer(p, run):
    """max |s|/eps of the flight: -ups = phi tanh(s/eps) is dhat (standard form) or dhat + A0 x (paper)."""
    minus_ups = run.dhat + (run.x @ build_plant(p).a0.T if p["observer.form"] == "paper" else 0.0)
    return np.max(np.abs(np.arctanh(minus_ups / np.asarray(p["observer.phi"]))))


def linear_flight(p, domain="discrete"):
    """The linear loop closed by name (no sign convention), flown from the simulator's
    initial state: x0, z0 = x0, filters and the last command at zero."""
    loop = analysis.build_loop(p, domain)
    cl = control.interconnect([loop.plant, loop.controller], inplist=list(analysis.REFERENCE),
                              outlist=list(analysis.MEASURED) + ["u"], dt=loop.plant.dt)
    x0 = np.asarray(p["x0"], float)
    init = dict(zip([f"plant_x_{n}" for n in analysis.MEASURED], x0))
    if LAWS[p["law"]].observer:
        init.update({f"controller_z[{i}]": v for i, v in enumerate(x0)})
    if "controller_qdot_f" in cl.state_labels:  # the indi filter starts at its first sample (indi.py)
        init["controller_qdot_f"] = build_plant(p).a[1] @ x0
    xs0 = np.array([init.get(s, 0.0) for s in cl.state_labels])
    h = period_ns(p["control_rate_hz"]) * 1e-9
    n = int(round(p["duration_s"] / h)) + 1
    r = np.radians([p["alpha_c_deg"], p["q_c_deg_s"], p["theta_c_deg"]])
    y = control.forced_response(cl, T=np.arange(n) * h, U=np.tile(r[:, None], (1, n)), X0=xs0).outputs
    return loop, cl, y[:3].T, y[3]


def delay_margin_by_hand(loop):
    """Second computation of a discrete loop's delay margin, without python-control's margins:
    ``L(e^{jwh}) = C (zI - A)^-1 B + D`` from the loop's matrices with numpy, each gain crossover
    ``|L| = 1`` bracketed on a dense grid up to the Nyquist frequency and refined by brentq,
    then the smallest ``((180 deg + arg L) mod 360 deg) / w`` (what a pure delay must turn)."""
    a, b, c, d = (np.asarray(m) for m in (loop.A, loop.B, loop.C, loop.D))
    eye = np.eye(a.shape[0])

    def ell(w):
        return (c @ np.linalg.solve(np.exp(1j * w * loop.dt) * eye - a, b) + d)[0, 0]

    w = np.geomspace(1e-2, np.pi / loop.dt * (1 - 1e-9), 20001)
    above = np.array([abs(ell(v)) > 1.0 for v in w])
    crossovers = [brentq(lambda v: abs(ell(v)) - 1.0, w[i], w[i + 1], xtol=1e-14, rtol=1e-15)
                  for i in np.flatnonzero(above[:-1] != above[1:])]
    return min(np.remainder(np.angle(ell(wc)) + np.pi, 2 * np.pi) / wc for wc in crossovers)


def periods_of_delay_to_instability(loop):
    """A third computation: the fewest whole periods ``n`` of extra delay at the elevator that
    leave a pole of ``feedback(L z^-n, 1)`` on or outside the unit circle; the delay margin lies
    between ``(n - 1) h`` and ``n h``, since ``z^-n`` on the unit circle is the delay ``n h``."""
    n = 0
    while np.max(np.abs(control.feedback(loop * control.tf([1.0], [1.0] + [0.0] * n, loop.dt), 1).poles())) < 1.0:
        n += 1
    return n


def test_nominal_continuous_margins_by_hand():
    """(a) With the exact model the cascade law is u = kx.x + const: L(s) = -kx (sI - A)^-1 B.
    Crossover by brentq on |L(jw)| = 1, the gain range from Routh-Hurwitz on det(sI - A - k B kx)."""
    p = run_parameters("paper_ideal", law="nominal")
    plant = build_plant(p)
    a, b = plant.a, plant.b
    assert np.array_equal(a, plant.a0) and np.array_equal(b, plant.b0)  # paper_ideal: the model is exact
    kx = cascade_kx(p, a, b)

    def loop(w):
        return -kx @ np.linalg.solve(1j * w * np.eye(3) - a, b)

    w = np.logspace(-2, 4, 20001)
    mag = np.abs([loop(v) for v in w])
    assert np.count_nonzero(np.diff(np.sign(mag - 1.0))) == 1  # one gain crossover
    wc = brentq(lambda v: abs(loop(v)) - 1.0, 1.0, 100.0, xtol=1e-14)
    pm = 180.0 + np.degrees(np.angle(loop(wc)))
    # det(sI - A - k B kx) is affine in k (B kx has rank one): [1, a2, a1, a0](k)
    c0, c1 = np.poly(a), np.poly(a + np.outer(b, kx))
    a2, a1, a0 = (Polynomial([c0[i], c1[i] - c0[i]]) for i in (1, 2, 3))
    routh = (a2, a1, a0, a2 * a1 - a0)
    assert all(q(1.0) > 0 for q in routh)
    roots = sorted(r.real for q in routh for r in q.roots() if abs(r.imag) < 1e-9 and r.real > 0)
    assert roots and max(roots) < 1.0  # nothing above 1: no upper bound
    assert all(q(k) > 0 for q in routh for k in (10.0, 1e3, 1e6))
    low = max(roots)
    # balanced disk margin: alpha = 1/|S - 1/2| = 2 |1 + L| / |1 - L|, minimised over w
    alpha = lambda lw: 2 * abs(1 + loop(10 ** lw)) / abs(1 - loop(10 ** lw))  # noqa: E731
    grid = np.linspace(-2, 4, 6001)
    i = int(np.argmin([alpha(v) for v in grid]))
    disk = minimize_scalar(alpha, bounds=(grid[i - 1], grid[i + 1]), method="bounded", options={"xatol": 1e-10}).fun

    m = analysis.analyze(p, "continuous")
    assert m["gain_margin_low"] == pytest.approx(low, rel=1e-7)
    assert m["gain_margin_high"] is None
    assert m["crossover_rad_s"] == pytest.approx(wc, rel=1e-7)
    assert m["phase_margin_deg"] == pytest.approx(pm, abs=1e-6)
    assert m["delay_margin_s"] == pytest.approx(np.radians(pm) / wc, rel=1e-7)
    assert m["disk_margin"] == pytest.approx(disk, rel=1e-5)
    # the numbers docs/analysis.md derives by hand (closed-loop poles -Y_a, -w_theta, -w_q at k = 1)
    assert (low, wc, pm) == pytest.approx((0.4298, 10.89, 55.88), abs=1e-2)
    same_roots(np.roots(c1), [a[0, 0], -p["cascade.w_theta"], -p["cascade.w_q"]], 1e-9)


def test_nominal_discrete_poles_and_gain_bounds_from_rk4():
    """(b) The sampled loop's poles are eig(Phi + Gamma B kx), Phi and Gamma rebuilt from the
    spec reference's generic RK4 on the basis vectors; the gain bounds are where
    the spectral radius of Phi + k Gamma B kx crosses 1."""
    p = run_parameters("paper_ideal", law="nominal")
    plant = build_plant(p)
    a, b = plant.a, plant.b
    h = period_ns(p["control_rate_hz"]) * 1e-9

    def step(x, w):
        n = p["physics_substeps"]
        return rk4(lambda xx: a @ xx + w, x, h / n, n)

    phi = np.column_stack([step(e, np.zeros(3)) for e in np.eye(3)])
    gam_b = step(np.zeros(3), b)
    kx = cascade_kx(p, a, b)
    loop = analysis.build_loop(p, "discrete").open_loop
    same_roots(control.feedback(loop, 1).poles(), np.linalg.eigvals(phi + np.outer(gam_b, kx)), 1e-12)

    def radius(k):
        return np.max(np.abs(np.linalg.eigvals(phi + k * np.outer(gam_b, kx))))

    m = analysis.analyze(p, "discrete")
    low, high = m["gain_margin_low"], m["gain_margin_high"]
    assert radius(low * (1 - 1e-7)) > 1.0 > radius(low * (1 + 1e-7))
    assert radius(high * (1 - 1e-7)) < 1.0 < radius(high * (1 + 1e-7))
    assert max(radius(k) for k in np.geomspace(low * 1.001, high / 1.001, 50)) < 1.0


@pytest.mark.parametrize("law, sets", [(law, {}) for law in LINEAR_LAWS] + [
    ("hybrid", {"observer.form": "paper"}),
    ("hybrid", {"cascade.dhat_dot_tau_steps": 0.0}),
    ("hybrid", {"control_rate_hz": 500.0, "physics_substeps": 3}),
    ("indi", {"indi.filter_tau_s": 0.01}),
    ("indi_observer", {"indi.filter_tau_s": 0.01, "observer.phi": [1.0, 3.0, 2.5]}),
    # the servo sampled by the map the simulator steps with (no delay here: its chain of poles at
    # z = 0 is defective, their rounding eps^(1/n) above the poles' 1e-6)
    ("hybrid", {"elevator_bandwidth_rad_s": 60.0}),
    ("indi_observer", {"elevator_bandwidth_rad_s": 60.0, "elevator_damping": 0.5}),
    ("indi", {"elevator_bandwidth_rad_s": 60.0, "indi.u_source": "model", "model.actuator": "custom",
              "model.elevator_bandwidth_rad_s": 40.0}),
])
def test_discrete_model_is_the_simulator(law, sets):
    """Every law: the linear discrete loop, flown, is simulate(p) (MRAC frozen by zero adaptation
    gains, small signals so the observer stays deep in its boundary layer), and feedback(L, 1)
    has the poles of that loop closed by name: the sign convention holds."""
    p = run_parameters("paper_ideal", law=law, sets={
        **FROZEN, "duration_s": 3.0, "x0": [1e-4, -2e-4, 5e-5], "theta_c_deg": 0.05, **sets})
    run = simulate(p)
    loop, cl, x, u = linear_flight(p)
    scale = np.max(np.abs(run.x))
    # tanh(s/eps) = (s/eps)(1 - (s/eps)^2/3 + ...): the linearisation's relative error
    tol = 1e-11 + (boundary_layer(p, run) ** 2 if LAWS[law].observer else 0.0)
    assert np.max(np.abs(x - run.x)) < tol * scale
    assert np.max(np.abs(u - run.u)) < tol * np.max(np.abs(run.u))
    same_roots(control.feedback(loop.open_loop, 1).poles(), cl.poles(), 1e-6)
    assert analysis.closed_loop_stable(loop.open_loop)


def test_hybrid_step_response_in_the_boundary_layer():
    """(c) hybrid, paper_ideal as configured (the 3.27 deg step, 20 s): the observer stays in its
    boundary layer (|s| << eps), so with the MRAC frozen the linear model is the simulator to
    rounding; with the MRAC adapting, Theta barely moves and the step response still agrees."""
    p = run_parameters("paper_ideal", law="hybrid")
    run = simulate(p)
    assert boundary_layer(p, run) < 0.01
    step = np.radians(p["theta_c_deg"])
    _, _, x, _ = linear_flight(p)
    assert np.max(np.abs(run.theta2 - 1.0)) < 1e-4 and np.max(np.abs(run.theta1)) < 1e-4
    assert np.max(np.abs(x - run.x)) < 1e-3 * step
    frozen = run_parameters("paper_ideal", law="hybrid", sets=FROZEN)
    _, _, x, _ = linear_flight(frozen)
    assert np.max(np.abs(x - simulate(frozen).x)) < 1e-8 * step


@pytest.mark.parametrize("law, sets, domains, why", [
    ("paper_literal", {}, analysis.DOMAINS, "free integrator"),
    ("hybrid", {"observer.switching": "sign"}, analysis.DOMAINS, "no linearisation"),
    ("indi_observer", {"observer.switching": "sign"}, analysis.DOMAINS, "no linearisation"),
    ("hybrid", {"cascade.dhat_dot_tau_steps": 0.0}, ("continuous",), "improper"),
])
def test_laws_without_margins_give_a_note(law, sets, domains, why):
    """(d) No numbers, every key None, and a note that says why."""
    p = run_parameters("paper_ideal", law=law, sets=sets)
    for domain in domains:
        m = analysis.analyze(p, domain)
        assert set(m) == set(analysis.KEYS) | {"note"} and all(m[k] is None for k in analysis.KEYS)
        assert why in m["note"]


def test_sign_switching_is_irrelevant_without_the_observer():
    p = run_parameters("paper_ideal", law="nominal")
    assert analysis.analyze(run_parameters("paper_ideal", law="nominal", sets={"observer.switching": "sign"}),
                            "discrete") == analysis.analyze(p, "discrete")


def test_frozen_theta_scales_the_loop():
    """Theta2 = 2 doubles L (Theta1 = 0): both gain bounds halve, nothing else changes but the crossover."""
    p = run_parameters("paper_ideal", law="adaptive")
    one = analysis.analyze(p, "discrete")
    two = analysis.analyze(p, "discrete", theta=([0.0, 0.0, 0.0], 2.0))
    assert two["gain_margin_low"] == pytest.approx(one["gain_margin_low"] / 2, rel=1e-7)
    assert two["gain_margin_high"] == pytest.approx(one["gain_margin_high"] / 2, rel=1e-7)
    with pytest.raises(ValueError, match="no adaptation"):
        analysis.analyze(run_parameters("paper_ideal", law="nominal"), "discrete", theta=([0.0] * 3, 1.0))


def test_unstable_closed_loop_gives_a_note():
    """The adaptive law frozen at Theta2 = 0.4 is below the nominal lower gain bound (0.43)."""
    m = analysis.analyze(run_parameters("paper_ideal", law="adaptive"), "continuous", theta=([0.0] * 3, 0.4))
    assert all(m[k] is None for k in analysis.KEYS) and "unstable" in m["note"]


def test_delays_and_servo():
    """A delay of n periods turns the sampled loop by exactly e^{-j w n h}: the crossover stays, the
    delay margin drops by n h; the sensor delay does the same to the nominal law (one loop, all of x
    delayed); the Pade version agrees closely; a very fast servo is the ideal actuator."""
    p = run_parameters("paper_ideal", law="nominal")
    h = period_ns(p["control_rate_hz"]) * 1e-9
    n = 5
    for domain, rel in (("discrete", 1e-7), ("continuous", 1e-4)):
        base = analysis.analyze(p, domain)
        for name in ("elevator_delay_steps", "sensor.delay_steps"):
            late = analysis.analyze({**p, name: n}, domain)
            assert late["crossover_rad_s"] == pytest.approx(base["crossover_rad_s"], rel=rel)
            assert late["delay_margin_s"] == pytest.approx(base["delay_margin_s"] - n * h, rel=rel)
            assert late["phase_margin_deg"] == pytest.approx(
                base["phase_margin_deg"] - np.degrees(base["crossover_rad_s"] * n * h), rel=rel)
        # analysis: a 1e6 rad/s servo lags by about 2 zeta / w = 1.4 us, 1e-3 deg at the 10.9 rad/s crossover
        fast = analysis.analyze({**p, "elevator_bandwidth_rad_s": 1e6, "elevator_damping": 0.7}, domain)
        assert fast["gain_margin_low"] == pytest.approx(base["gain_margin_low"], rel=1e-3)
        assert fast["phase_margin_deg"] == pytest.approx(base["phase_margin_deg"], abs=1e-2)
    # INDI incrementing from its own command has a margin of about one period: two periods of
    # elevator delay destabilise it; from the elevator flown, the same delay costs it 2 ms only
    indi = run_parameters("paper_ideal", law="indi")
    assert "unstable" in analysis.analyze({**indi, "indi.u_source": "command", "elevator_delay_steps": 2},
                                          "discrete")["note"]
    flown = analysis.analyze({**indi, "elevator_delay_steps": 2}, "discrete")
    assert flown["delay_margin_s"] == pytest.approx(analysis.analyze(indi, "discrete")["delay_margin_s"] - 2 * h,
                                                    rel=1e-6)


def test_continuous_controller_is_the_discrete_one_at_low_frequency():
    """The continuous equivalents (Euler observer -> z_dot, filtered difference -> s/(tau s + 1),
    INDI increment / h -> u_dot, from its own command) agree with the discrete controller to
    O(w h) where w h << 1."""
    p = run_parameters("paper_ideal", law="indi_observer", sets={"indi.filter_tau_s": 0.01,
                                                                 "indi.u_source": "command"})
    h = period_ns(p["control_rate_hz"]) * 1e-9
    kc = analysis.build_loop(p, "continuous").controller
    kd = analysis.build_loop(p, "discrete").controller
    for w in (0.3, 3.0):
        c, d = kc(1j * w), kd(np.exp(1j * w * h))
        assert np.max(np.abs(c - d)) < 5 * w * h * np.max(np.abs(d))


def test_cli_json_keys_and_table(tmp_path, capsys):
    """(e) --json gives {law: {domain: {keys}}}; the table carries the same numbers; --plot a PNG."""
    out, png = tmp_path / "m.json", tmp_path / "m.png"
    assert cli.main(["--law", "nominal", "--json", str(out), "--plot", str(png)]) == 0
    data = json.loads(out.read_text())
    assert list(data) == ["nominal"] and list(data["nominal"]) == list(analysis.DOMAINS)
    assert all(list(m) == list(analysis.KEYS) for m in data["nominal"].values())
    assert data["nominal"]["discrete"] == analysis.analyze(run_parameters("paper_ideal", law="nominal"), "discrete")
    assert f"{data['nominal']['continuous']['phase_margin_deg']:.2f}" in capsys.readouterr().out
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert cli.main(["--law", "paper_literal", "--domain", "discrete", "--json", "-"]) == 0
    literal = json.loads(capsys.readouterr().out)["paper_literal"]["discrete"]
    assert literal["note"] and literal["gain_margin_low"] is None


@pytest.mark.parametrize("argv", [
    ["--law", "no_such_law"],
    ["--scenario", "nowhere"],
    ["--set", "cascade.w_q"],
    ["--set", "cascade.w_q=-1"],
    ["--law", "hybrid", "--set", "aero.cz_a=-0.01"],  # Y_a < 0: no Lyapunov P for the MRAC (LawError)
    ["--law", "paper_literal", "--plot", "unused.png"],  # nothing to plot
])
def test_cli_bad_input_exits_2(argv, capsys):
    assert cli.main(argv) == 2
    err = capsys.readouterr().err
    assert err.startswith("hfv-analyze: error:") and err.count("\n") == 1


def test_indi_from_the_flown_elevator_is_the_ndi_when_the_model_is_exact():
    """u = u_f + (nu - qdot)/B0[1] with qdot = A[1] x + B[1] u_f and B = B0 (paper_ideal) is
    u = (nu - A0[1] x)/B0[1]: the cascade NDI, so the margins are the nominal law's, in both
    domains; from its own command the loop crosses over near 1/h instead (about 1 kHz)."""
    nominal = run_parameters("paper_ideal", law="nominal")
    indi = run_parameters("paper_ideal", law="indi")
    for domain in analysis.DOMAINS:
        a, b = analysis.analyze(nominal, domain), analysis.analyze(indi, domain)
        for k in ("gain_margin_low", "phase_margin_deg", "crossover_rad_s", "delay_margin_s"):
            assert b[k] == pytest.approx(a[k], rel=1e-6), (domain, k)
    own = analysis.analyze({**indi, "indi.u_source": "command"}, "discrete")
    assert 900.0 < own["crossover_rad_s"] < 1200.0 and own["delay_margin_s"] < 1.1e-3


def test_adaptation_final_explains_the_realistic_divergence(capsys):
    """Frozen at its start, the hybrid law keeps 22.74 ms of delay margin in paper_realistic. Flown
    as the paper prints it (no hedging, no leakage, the box |Theta1_i| <= 1, Theta2 in [0.5, 2]),
    the servo's lag swings Theta2 and Theta1 and at the Theta its flight ends with the loop is
    unstable, which is why that flight diverges; with the scenario's hedging, leakage and box the
    final loop keeps at least the 15 ms of delay margin issue 22 asks for. In paper_harsh the
    final Theta keeps it stable. Each margin the tool prints is checked against
    :func:`delay_margin_by_hand` and :func:`periods_of_delay_to_instability` of the same loop."""
    def loop_at(scenario, final):
        p = run_parameters(scenario, law="hybrid")
        theta = None
        if final:  # the Theta the scenario's offline flight ends with (hfv-analyze --adaptation final)
            run = simulate(p)
            theta = (run.theta1[-1], float(run.theta2[-1]))
        return analysis.build_loop(p, "discrete", theta=theta).open_loop

    def check(margin, loop):
        # rel 1e-7: python-control finds the crossover on an interpolated response, brentq on the exact one
        assert margin == pytest.approx(delay_margin_by_hand(loop), rel=1e-7)
        n = periods_of_delay_to_instability(loop)
        assert (n - 1) * loop.dt < margin < n * loop.dt

    args = ["--scenario", "paper_realistic", "--law", "hybrid", "--domain", "discrete", "--json", "-"]
    assert cli.main(args) == 0
    start = json.loads(capsys.readouterr().out)["hybrid"]["discrete"]
    check(start["delay_margin_s"], loop_at("paper_realistic", False))
    # the 22.74 ms docs/analysis.md ("Behind a real actuator") and docs/scorecard.md print
    assert start["delay_margin_s"] == pytest.approx(22.74e-3, abs=0.005e-3)
    printed = ["--set", "adaptive.hedging=false", "--set", "adaptive.sigma=0", "--set", "adaptive.theta1_max=1",
               "--set", "adaptive.theta2_min=0.5", "--set", "adaptive.theta2_max=2"]
    assert cli.main(args + ["--adaptation", "final"] + printed) == 0
    final = json.loads(capsys.readouterr().out)["hybrid"]["discrete"]
    assert "unstable" in final["note"]
    assert cli.main(args + ["--adaptation", "final"]) == 0
    final = json.loads(capsys.readouterr().out)["hybrid"]["discrete"]
    assert final["delay_margin_s"] >= 15e-3 and final["projection_box"]["stable"]
    check(final["delay_margin_s"], loop_at("paper_realistic", True))
    assert cli.main(["--scenario", "paper_harsh", "--law", "hybrid", "--domain", "discrete",
                     "--adaptation", "final", "--json", "-"]) == 0
    harsh = json.loads(capsys.readouterr().out)["hybrid"]["discrete"]
    check(harsh["delay_margin_s"], loop_at("paper_harsh", True))


def test_bode_nyquist_figure_reads_in_db_and_degrees_one_colour_a_domain_and_names_markers_off_view():
    """hybrid, paper_ideal, both domains: |L| in dB and the phase in deg against a labelled
    frequency axis (0 dB and -180 + PM at the crossover, as the margins say); each domain in one
    colour over the three panels; the crossover and Nyquist-frequency lines labelled; the Nyquist
    view holds -1 and the markers near it, and names the two -1/k (near -28.9) left out."""
    p = run_parameters("paper_ideal", law="hybrid")
    results = {"hybrid": {d: analysis.analyze(p, d) for d in analysis.DOMAINS}}
    loops = {"hybrid": {d: analysis.build_loop(p, d).open_loop for d in analysis.DOMAINS}}
    mag, ph, nyq = cli.figure(loops, results, "test").axes
    assert mag.get_ylabel() == "|L| (dB)" and ph.get_ylabel() == "phase of L (deg)"
    assert mag.get_xlabel() == ph.get_xlabel() == "frequency (rad/s)" and mag.get_xscale() == "log"
    assert (nyq.get_xlabel(), nyq.get_ylabel()) == ("Re L", "Im L")
    lines = {ax: {ln.get_label(): ln for ln in ax.get_lines()} for ax in (mag, ph, nyq)}
    colours = {d: {lines[ax][d].get_color() for ax in (mag, ph, nyq)} for d in analysis.DOMAINS}
    assert all(len(c) == 1 for c in colours.values()) and colours["continuous"] != colours["discrete"]
    for d, m in results["hybrid"].items():
        wc, style = m["crossover_rad_s"], cli.DOMAIN_STYLE[d]
        w, db = lines[mag][d].get_data()
        _, deg = lines[ph][d].get_data()
        assert abs(np.interp(np.log(wc), np.log(w), db)) < 0.05  # |L| = 1 is 0 dB
        assert np.interp(np.log(wc), np.log(w), deg) == pytest.approx(-180.0 + m["phase_margin_deg"], abs=0.1)
        crossover = [ln for label, ln in lines[mag].items() if label.startswith(f"{d} crossover: {wc:.4g} rad/s")]
        assert len(crossover) == 1 and crossover[0].get_xdata()[0] == wc and crossover[0].get_linestyle() == ":"
        assert f"PM {m['phase_margin_deg']:.1f} deg" in crossover[0].get_label()
        assert crossover[0].get_color() == style["color"]
    wn = np.pi / loops["hybrid"]["discrete"].dt
    nyquist_f = lines[mag][f"Nyquist frequency pi/h, {wn:.4g} rad/s"]
    assert nyquist_f.get_xdata()[0] == wn and nyquist_f.get_linestyle() == "--"
    (x0, x1), (y0, y1) = nyq.get_xlim(), nyq.get_ylim()
    assert x0 < -1.0 < x1 and y0 < 0.0 < y1 and "-1" in lines[nyq]
    shown = [ln for label, ln in lines[nyq].items() if "-1/k" in label]
    high = results["hybrid"]["discrete"]["gain_margin_high"]  # 7.985: docs/analysis.md's table
    assert [ln.get_label() for ln in shown] == [f"discrete: -1/k = {-1 / high:.3g} (k = {high:.4g})"]
    assert f"{high:.4g}" == "7.985"
    assert all(x0 < ln.get_xdata()[0] < x1 for ln in shown)
    note = [t.get_text() for t in nyq.texts if t.get_text().startswith("outside the view:")]
    lows = {d: results["hybrid"][d]["gain_margin_low"] for d in analysis.DOMAINS}
    assert note == ["outside the view: " + "; ".join(f"{d} -1/k = {-1 / k:.3g} (k = {k:.4g})" for d, k in lows.items())]
    assert all(-1 / k < x0 for k in lows.values())
