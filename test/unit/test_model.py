"""Plant model against docs/design.md section 1 (numbers and formulas)."""
import dataclasses
import math

import numpy as np
import pytest

from hfv_control.sim.scenarios import run_parameters
from hfv_control.core.specs import SCHEMA
from hfv_plant.plant import BatchPlant, build_plant
from hfv_plant.model import (Plant, aero_from_params, derivatives, inertia_draw, outputs, state_matrices,
                             vehicle_from_params)
from spec_reference import spec_ab, spec_cd, spec_derivatives

DEFAULTS = SCHEMA.defaults()


def model(p=DEFAULTS):
    return vehicle_from_params(p), aero_from_params(p)


def test_defaults_are_table2_and_the_winged_cone_set():
    p = DEFAULTS
    table2 = {"vehicle.mass_kg": 9295.44, "vehicle.iy0_kg_m2": 75673.8, "vehicle.wing_area_m2": 28.87,
              "vehicle.span_m": 9.144, "vehicle.rho_kg_m3": 1.22, "vehicle.speed_m_s": 5104.41,
              "vehicle.gravity_m_s2": 9.806, "vehicle.thrust_p0": 15.1, "vehicle.alpha0_deg": 3.25,
              "vehicle.mu_ide_deg": 0.0, "vehicle.l_xs_m": 0.0}
    for name, value in table2.items():
        assert p[name] == pytest.approx(value, rel=1e-12), name
    # per-degree coefficients times 57.3 are the per-radian values of the docs/design.md table
    assert p["aero.cz_a"] * 57.3 == pytest.approx(0.6203, rel=1e-9)
    assert p["aero.cz_de"] == 0.0
    assert p["aero.cm_a"] * 57.3 == pytest.approx(0.003446, rel=1e-9)
    assert p["aero.cm_de"] * 57.3 == pytest.approx(0.0292, rel=1e-9)
    assert p["aero.cm_ad"] == 0.0
    assert p["aero.cm_q"] == pytest.approx(-0.11685, rel=1e-12)


def test_default_derivatives_match_control_md():
    # the nominal column of docs/design.md section 1.6 (and difference 1 of section 5)
    d = derivatives(*model())
    assert d.y_a == pytest.approx(6.00, rel=2e-3)
    assert d.y_de == 0.0
    assert d.mz_a == pytest.approx(191.1, rel=2e-3)
    assert d.mz_de == pytest.approx(1619.0, rel=2e-3)
    assert d.mz_ad == 0.0
    assert d.mz_q == pytest.approx(-11.60, rel=2e-3)
    assert d.mz_a > 0.0  # statically unstable


def test_derivatives_follow_eqs_5_to_10_for_other_parameters():
    p = dict(DEFAULTS)
    p.update({"vehicle.mass_kg": 12000.0, "vehicle.rho_kg_m3": 0.02, "vehicle.speed_m_s": 3000.0,
              "vehicle.alpha0_deg": 5.0, "vehicle.thrust_p0": 2000.0, "aero.cz_de": 2e-4,
              "aero.cm_ad": -0.07, "aero.cm_a": -3e-5})
    for iy in (None, 90000.0):
        got = dataclasses.asdict(derivatives(*model(p), iy=iy))
        want = spec_derivatives(p, iy)
        for k in want:
            assert got[k] == pytest.approx(want[k], rel=1e-12, abs=1e-300), k
    # inertia only scales the moment derivatives, by Iy0 / Iy
    d0, d1 = derivatives(*model(p)), derivatives(*model(p), iy=2 * p["vehicle.iy0_kg_m2"])
    assert d1.mz_a == pytest.approx(d0.mz_a / 2) and d1.mz_q == pytest.approx(d0.mz_q / 2)
    assert d1.y_a == d0.y_a


def test_open_loop_eigenvalues():
    a, b = state_matrices(*model())
    eig = np.sort(np.linalg.eigvals(a).real)
    np.testing.assert_allclose(eig, [-22.91, 0.0, 5.30], atol=0.01)  # docs/design.md section 1.6
    # second computation: theta is a pure integrator of q, the (alpha, q) block has
    # s^2 + (Y_a - Mz_q) s - (Y_a Mz_q + Mz_a) with the spec's rounded numbers
    ya, mza, mzq = 6.00, 191.1, -11.60
    roots = np.sort(np.roots([1.0, ya - mzq, -(ya * mzq + mza)]))
    np.testing.assert_allclose(eig[[0, 2]], roots, rtol=3e-3)


@pytest.mark.parametrize("mu_deg,iy_ratio", [(0.0, 1.0), (2.0, 1.0), (-4.0, 1.2), (30.0, 0.85)])
def test_state_matrices_structure_with_gs_terms(mu_deg, iy_ratio):
    p = dict(DEFAULTS)
    p.update({"aero.cz_de": 3e-4, "aero.cm_ad": -0.2})  # make every term of A, B nonzero
    v, ae = model(p)
    iy = iy_ratio * p["vehicle.iy0_kg_m2"]
    mu = math.radians(mu_deg)
    a, b = state_matrices(v, ae, mu=mu, iy=iy)
    a_ref, b_ref = spec_ab(p, mu, iy)
    np.testing.assert_allclose(a, a_ref, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(b, b_ref, rtol=1e-12, atol=1e-15)
    gs = 9.806 / 5104.41 * math.sin(mu)  # (g / V) sin(mu), g and V of Table 2 (docs/design.md 1.3)
    assert a[0, 2] == pytest.approx(-gs, rel=1e-12, abs=1e-18)
    np.testing.assert_array_equal(a[2], [0.0, 1.0, 0.0])
    assert a[0, 1] == 1.0 and b[2] == 0.0
    if mu_deg != 0.0:
        assert a[1, 2] != 0.0  # -Mz_ad gs


def test_state_matrices_default_mu_is_mu_ide():
    p = dict(DEFAULTS, **{"vehicle.mu_ide_deg": 1.5})
    v, ae = model(p)
    a, _ = state_matrices(v, ae)
    a_ref, _ = spec_ab(p, math.radians(1.5))
    np.testing.assert_allclose(a, a_ref, rtol=1e-12, atol=1e-18)


def test_plant_build_truth_and_nominal():
    p = run_parameters("paper_harsh", sets={"seed": 7, "delta_mu_deg": -3.0})
    plant = build_plant(p)
    r = np.random.default_rng(7).random()
    iy = p["vehicle.iy0_kg_m2"] * (1 + 0.2 * (2 * r - 1))
    assert plant.iy == pytest.approx(iy, rel=1e-15)
    assert plant.iy_ratio == pytest.approx(iy / p["vehicle.iy0_kg_m2"], rel=1e-15)
    a, b = spec_ab(p, math.radians(-3.0), iy)
    a0, b0 = spec_ab(p, 0.0)
    np.testing.assert_allclose(plant.a, a, rtol=1e-12, atol=1e-18)
    np.testing.assert_allclose(plant.b, b, rtol=1e-12)
    np.testing.assert_allclose(plant.a0, a0, rtol=1e-12, atol=1e-18)
    np.testing.assert_allclose(plant.b0, b0, rtol=1e-12)
    assert plant.mu_true == pytest.approx(math.radians(-3.0))


def test_outputs_are_c_x_plus_d_u_and_the_derived_ones():
    p = dict(DEFAULTS, **{"aero.cz_de": 3e-4, "aero.cm_ad": -0.2, "vehicle.l_xs_m": 4.0})
    v, ae = model(p)
    a, b = state_matrices(v, ae, mu=math.radians(2.0), iy=1.1 * v.iy0)
    c, dd = spec_cd(a, b)

    rng = np.random.default_rng(1)
    x = rng.normal(scale=0.05, size=(6, 3))
    u = rng.normal(scale=0.01, size=6)
    d = rng.normal(scale=0.1, size=(6, 3))
    y = outputs(x, u, d, a, b, v)
    assert y.shape == (6, 7)
    for i in range(6):
        xdot = a @ x[i] + b * u[i] + d[i]
        y5 = c @ x[i] + dd * u[i] + np.array([d[i, 0], 0, 0, 0, d[i, 1]])
        np.testing.assert_allclose(y[i, :5], y5, rtol=1e-12, atol=1e-15)
        assert y[i, 0] == pytest.approx(xdot[0]) and y[i, 4] == pytest.approx(xdot[1])
        assert y[i, 5] == pytest.approx(x[i, 2] - x[i, 0], abs=1e-15)  # mu = theta - alpha
        # Nys of docs/design.md section 1.3: V and g of Table 2, l_xs = 4 m as set above
        nys = 5104.41 / 9.806 * (x[i, 1] - xdot[0]) + 4.0 / 9.806 * xdot[1]
        assert y[i, 6] == pytest.approx(nys, rel=1e-12)
    # a single sample works too
    np.testing.assert_allclose(outputs(x[0], u[0], d[0], a, b, v), y[0])


def test_inertia_draw_formula_and_bounds():
    iy0, diy = 75673.8, 0.2  # Iy0 of Table 2, paper_harsh's delta_iy
    ratios = []
    for seed in range(2000):
        r = np.random.default_rng(seed).random()
        iy = inertia_draw(iy0, diy, seed)
        assert iy == pytest.approx(iy0 * (1 + diy * (2 * r - 1)), rel=1e-15)
        ratios.append(iy / iy0)
    ratios = np.array(ratios)
    assert ratios.min() >= 1 - diy and ratios.max() <= 1 + diy
    # the draw covers the whole interval: 2000 uniform draws miss the last 1 % of an end with
    # probability 0.99^2000 = 2e-9; their mean is within 0.01 of 1: 3.9 standard errors
    # (0.4 / sqrt(12) / sqrt(2000) = 2.6e-3)
    assert ratios.min() < 1 - 0.98 * diy and ratios.max() > 1 + 0.98 * diy
    assert abs(ratios.mean() - 1.0) < 0.01
    assert inertia_draw(iy0, diy, 5) == inertia_draw(iy0, diy, 5)  # deterministic
    for seed in (0, 1, 123456789):
        assert inertia_draw(iy0, 0.0, seed) == iy0


def test_a_batch_shares_the_nominal_model_only_between_equal_airframes():
    """BatchPlant computes A0, B0 once for runs of one airframe, and per run otherwise."""
    p = run_parameters("paper_harsh")
    other = SCHEMA.resolve({"aero.cm_a": 2.0 * p["aero.cm_a"]}, base=p)
    batch = BatchPlant([p, SCHEMA.resolve({"seed": 3}, base=p), other])
    first, same, diff = batch.plants
    assert same.a0 is first.a0 and same.b0 is first.b0
    for pl, q in ((same, SCHEMA.resolve({"seed": 3}, base=p)), (diff, other)):  # as a plant built alone
        alone = build_plant(q)
        for name in ("a", "b", "a0", "b0"):
            np.testing.assert_array_equal(getattr(pl, name), getattr(alone, name))
    assert not np.array_equal(diff.a0, first.a0)


def test_plant_dataclass_iy_ratio():
    v, ae = model()
    pl = Plant.build(v, ae, iy=1.2 * v.iy0, delta_mu=0.0)
    assert pl.iy_ratio == pytest.approx(1.2)
    np.testing.assert_array_equal(pl.a[0], pl.a0[0])   # alpha row has no inertia
    np.testing.assert_allclose(pl.a[1], pl.a0[1] / 1.2, rtol=1e-14)
    np.testing.assert_allclose(pl.b, pl.b0 / 1.2, rtol=1e-14)
