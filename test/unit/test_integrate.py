"""RK4 with zero-order hold (docs/design.md section 3, step 5): the package's linear map of it
against the spec reference's generic RK4 and against the matrix exponential."""
import numpy as np
import pytest
from scipy.linalg import expm

from hfv_control.core.specs import SCHEMA
from hfv_plant.integrate import LinearRK4
from hfv_plant.model import aero_from_params, state_matrices, vehicle_from_params
from spec_reference import rk4


def generic(a, x, w, h, substeps):
    """``substeps`` generic RK4 steps over ``h`` on ``xdot = A x + w``, ``w`` held."""
    return rk4(lambda xx: a @ xx + w, x, h / substeps, substeps)


def plant_a():
    p = SCHEMA.defaults()
    return state_matrices(vehicle_from_params(p), aero_from_params(p), mu=np.radians(2.0))


def exact_step(a, x, w, t):
    """x(t) of xdot = A x + w, w constant: the augmented-matrix exponential."""
    n = a.shape[0]
    m = np.zeros((n + 1, n + 1))
    m[:n, :n] = a
    m[:n, n] = w
    e = expm(m * t)
    return e[:n, :n] @ x + e[:n, n]


@pytest.mark.parametrize("substeps", [1, 2, 5])
def test_linear_rk4_equals_generic_rk4(substeps):
    rng = np.random.default_rng(substeps)
    a = rng.normal(size=(3, 3)) * 5.0
    h = 1e-2
    lin = LinearRK4(a, h, substeps)
    for _ in range(20):
        x = rng.normal(size=3)
        w = rng.normal(size=3)
        want = generic(a, x, w, h, substeps)
        got = lin.step(x, w)
        np.testing.assert_allclose(got, want, rtol=1e-13, atol=1e-14)
    # batched
    xb, wb = rng.normal(size=(7, 3)), rng.normal(size=(7, 3))
    got = lin.step(xb, wb)
    for i in range(7):
        want = generic(a, xb[i], wb[i], h, substeps)
        np.testing.assert_allclose(got[i], want, rtol=1e-13, atol=1e-14)


def test_linear_rk4_on_the_plant_matches_generic():
    a, b = plant_a()
    lin = LinearRK4(a, 1e-3, 2)
    x = np.array([0.01, -0.02, 0.05])
    w = b * 0.003 + np.array([0.05, 0.1, -0.1])
    want = generic(a, x, w, 1e-3, 2)
    np.testing.assert_allclose(lin.step(x, w), want, rtol=1e-14, atol=1e-16)


def test_rk4_one_step_is_fourth_order_taylor():
    """For one step RK4 on a linear system equals the 4th-order Taylor polynomial of expm."""
    a, _ = plant_a()
    h = 1e-3
    m = h * a
    phi = np.eye(3) + m + m @ m / 2 + m @ m @ m / 6 + m @ m @ m @ m / 24
    x = np.array([0.3, -0.1, 0.2])
    np.testing.assert_allclose(LinearRK4(a, h, 1).step(x, np.zeros(3)), phi @ x, rtol=1e-14)
    # and its local error against expm is O(h^5): tiny
    assert np.max(np.abs(phi - expm(m))) < np.max(np.abs(m)) ** 5 / 60


def test_rk4_global_order_four():
    a, b = plant_a()
    x0 = np.array([0.01, 0.0, -0.02])
    w = b * 1e-3 + np.array([0.02, -0.05, 0.01])
    T = 1.0
    exact = exact_step(a, x0, w, T)
    errs = []
    for n in (25, 50, 100):  # h = 0.04, 0.02, 0.01 (stable: limit ~0.12 s)
        got = LinearRK4(a, T, n).step(x0, w)
        errs.append(np.max(np.abs(got - exact)))
    for e_coarse, e_fine in zip(errs, errs[1:]):  # fourth order: 2^4 = 16 per halving of h
        assert 13.0 < e_coarse / e_fine < 19.0, errs
    # with the default 1 ms / 2 substeps (h = 0.5 ms) the relative error over 1 s of the
    # unstable open loop (the state grows ~100x) is at rounding level
    got = LinearRK4(a, T, 2000).step(x0, w)
    assert np.max(np.abs(got - exact)) / np.max(np.abs(exact)) < 1e-11
