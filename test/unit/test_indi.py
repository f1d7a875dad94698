"""Incremental NDI laws ``indi`` and ``indi_observer`` (hfv_control/core/indi.py)."""
import numpy as np
import pytest

from hfv_control.tools import sim as cli
from hfv_control.sim.scenarios import run_parameters
from hfv_control.core.indi import IndiController
from hfv_control.core.laws import LAWS, Controller, Law, make_controller, reference_from_params
from hfv_control.core.specs import SCHEMA
from hfv_control.sim.offline import simulate, simulate_batch
from hfv_plant.plant import BatchPlant, period_ns
from hfv_plant.model import outputs
from hfv_plant.schema import ParameterError
from spec_reference import ReferenceIndi, dhat_derivative, spec_ab

HARSH_TS_S, HARSH_ESS, HARSH_OV_PCT = 3.0, 1.5e-3, 3.0  # docs/design.md section 4


def ratio_run(base, ratio):
    """Parameters whose inertia draw gives exactly Iy/Iy0 = ratio (a seed with the right sign of 2r - 1)."""
    if ratio == 1.0:
        return SCHEMA.resolve({"seed": 0, "delta_iy": 0.0}, base=base)
    for seed in range(100):
        x = 2.0 * np.random.default_rng(seed).random() - 1.0
        if abs(x) > 0.3 and np.sign(x) == np.sign(ratio - 1.0):
            return SCHEMA.resolve({"seed": seed, "delta_iy": abs(ratio - 1.0) / abs(x)}, base=base)
    raise AssertionError("no seed found")


def theta_metrics(ps):
    b = simulate_batch(ps, record="theta")
    return b, [b.theta_metrics(i) for i in range(len(ps))]


def test_laws_registered():
    assert LAWS["indi"].inversion == "indi" and not LAWS["indi"].observer and not LAWS["indi"].adaptive
    assert LAWS["indi_observer"].inversion == "indi" and LAWS["indi_observer"].observer
    assert "indi" in SCHEMA["law"].choices and "indi_observer" in SCHEMA["law"].choices
    assert SCHEMA["indi.filter_tau_s"].default == 0.0
    with pytest.raises(ParameterError):
        run_parameters("paper_ideal", law="indi", sets={"indi.filter_tau_s": -1.0})


def test_make_controller_and_controller_guard():
    p = run_parameters("paper_ideal", law="indi")
    plant = BatchPlant([p])
    ctrl = make_controller(p, plant.a0, plant.b0)
    assert isinstance(ctrl, IndiController) and ctrl.needs_qdot and not ctrl.uses_observer
    assert not make_controller(run_parameters("paper_ideal", law="hybrid"), plant.a0, plant.b0).needs_qdot
    with pytest.raises(ValueError, match="make_controller"):
        Controller(p, plant.a0, plant.b0)
    law = Law(p, plant.a0, plant.b0)
    law.reset(np.zeros((1, 3)))
    with pytest.raises(ValueError, match="qdot"):
        law.step(np.zeros((1, 3)), reference_from_params(p))


@pytest.mark.parametrize("tau", [0.0, 0.004])
@pytest.mark.parametrize("known", [False, True])
def test_the_increment_follows_the_spec_reference(tau, known):
    """u_k = u_f + (nu - qdot_f)/B0[1] against spec_reference.ReferenceIndi, a second computation
    from docs/design.md (nu line by line from section 2.1; the filter, its start at the first
    samples and u_{k-1} from section 2.5) on B0 of eqs. 5-10 (spec_ab): two runs of random states,
    estimates, measured qdot and (``known``) elevators flown, without and with the filter. The
    same nu and commands to rounding (1e-12 relative)."""
    p = run_parameters("paper_harsh", law="indi_observer", sets={"indi.filter_tau_s": tau})
    plant = BatchPlant([p])
    r = reference_from_params(p)
    c = IndiController(p, plant.a0, plant.b0)
    c.reset(np.zeros((2, 3)))
    h = period_ns(p["control_rate_hz"]) * 1e-9
    _, b0 = spec_ab(p, np.radians(p["vehicle.mu_ide_deg"]))
    refs = [ReferenceIndi(p, b0, h) for _ in range(2)]
    tau_d = p["cascade.dhat_dot_tau_steps"] * h
    delta, dprev = np.zeros((2, 3)), np.zeros((2, 3))
    rng = np.random.default_rng(11)
    for k in range(60):
        x, dhat = rng.normal(scale=0.01, size=(2, 3)), rng.normal(scale=0.1, size=(2, 3))
        qdot, u_prev = rng.normal(size=2), rng.normal(scale=1e-3, size=2)
        u = c.step(x, r, dhat, qdot, u_prev if known else None)
        delta = dhat_derivative(delta, dhat, dprev, h, tau_d)
        dprev = dhat
        for i, ref in enumerate(refs):
            want = ref.step(x[i], r, dhat[i], delta[i], qdot[i], u_prev[i] if known else None)
            assert c.nu[i] == pytest.approx(ref.nu, rel=1e-12, abs=1e-15), (k, i)
            assert u[i] == pytest.approx(want, rel=1e-12, abs=1e-18), (k, i)


def test_offline_qdot_is_the_causal_measurement():
    """The qdot the offline flight feeds the law at step k is outputs(x_k, u_{k-1}, d_{k-1})[qdot]
    and its previous input the elevator flown, u_{k-1} (0 before t_0): a controller stepped by hand
    with exactly those gives the offline commands, bit for bit."""
    p = run_parameters("paper_harsh", law="indi", sets={"duration_s": 0.05, "seed": 3,
                                                        "disturbance.phase_rad": [0.5, 1.0, 1.5]})
    run = simulate(p)
    plant = BatchPlant([p]).plants[0]
    u_held = np.concatenate([[0.0], run.u[:-1]])
    d_held = np.vstack([np.zeros(3), run.d[:-1]])
    qdot = outputs(run.x, u_held, d_held, plant.a, plant.b, plant.vehicle)[:, 4]
    c = IndiController(p, plant.a0, plant.b0)
    c.reset(run.x[:1])
    r = reference_from_params(p)
    u = [c.step(run.x[k:k + 1], r, np.zeros((1, 3)), qdot[k:k + 1], u_held[k:k + 1])[0] for k in range(len(run.t))]
    np.testing.assert_array_equal(u, run.u)


@pytest.mark.parametrize("law", ["indi", "indi_observer"])
def test_ideal_settling_independent_of_inertia(law):
    """Ideal model, Iy/Iy0 = 0.8, 1.0, 1.2: theta ts within 5 % of each other (and tighter than nominal's)."""
    base = run_parameters("paper_ideal", law=law, sets={"duration_s": 6.0})
    ps = [ratio_run(base, q) for q in (0.8, 1.0, 1.2)]
    b, ms = theta_metrics(ps)
    np.testing.assert_allclose(b.iy_ratio, [0.8, 1.0, 1.2], rtol=0, atol=1e-12)
    ts = np.array([m.ts_s for m in ms])
    assert all(m.settled for m in ms)
    # docs/design.md section 2.5: 2.010 / 2.011 / 2.011 s; the nominal closed loop's 2 % time is
    # 2.0087 s (test_scenarios.cascade_ts) and it does not overshoot
    assert ts.max() <= 1.05 * ts.min(), ts
    assert ts.max() <= 2.1 and max(m.ov_pct for m in ms) <= 0.5
    nb = run_parameters("paper_ideal", law="nominal", sets={"duration_s": 6.0})
    _, nm = theta_metrics([ratio_run(nb, q) for q in (0.8, 1.0, 1.2)])
    nts = np.array([m.ts_s for m in nm])
    assert ts.max() - ts.min() < nts.max() - nts.min()


def test_pitch_disturbance_rejected():
    """d = [0, 0.1 sin t, 0] only (inertia and mu errors of paper_harsh kept): theta ess <= 1.5e-3 rad."""
    base = run_parameters("paper_harsh", law="indi", sets={
        "duration_s": 10.0, "disturbance.profile": "custom", "disturbance.amplitude": [0.0, 0.1, 0.0],
        "disturbance.frequency_rad_s": [0.0, 1.0, 0.0]})
    ps = [SCHEMA.resolve({"seed": s}, base=base) for s in range(6)]
    _, ms = theta_metrics(ps)
    assert all(m.settled for m in ms)
    assert max(m.ess for m in ms) <= HARSH_ESS  # docs/design.md section 2.5: 2.2e-6 rad at seed 0


def test_indi_observer_meets_harsh_margins_and_plain_indi_cannot_see_d3():
    seeds = range(10)
    res = {}
    for law in ("indi_observer", "indi"):
        base = run_parameters("paper_harsh", law=law)
        res[law] = theta_metrics([SCHEMA.resolve({"seed": s}, base=base) for s in seeds])[1]
    for m in res["indi_observer"]:
        assert m.settled and m.ts_s <= HARSH_TS_S and m.ess <= HARSH_ESS and m.ov_pct <= HARSH_OV_PCT, m
    # d3 enters theta_dot directly: the inner-loop INDI alone leaves a theta error the observer removes
    # (docs/design.md section 2.5, seed 0: 1.06e-2 against 6.3e-4 rad)
    assert min(m.ess for m in res["indi"]) > 5 * max(m.ess for m in res["indi_observer"])


def test_hfv_sim_runs_indi(capsys):
    assert cli.main(["--law", "indi_observer", "--duration", "3", "--json", "-"]) == 0
    out = capsys.readouterr().out
    assert '"law": "indi_observer"' in out
