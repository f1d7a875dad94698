"""Sliding-mode disturbance observer (docs/design.md section 2.4) on a constant disturbance.

Set-up: truth plant = nominal model (A = A0, B = B0) plus a constant d, kept
near trim by the nominal cascade law as a regulator (r = 0, dhat not fed back),
h = 1 ms, RK4 with 2 substeps. Analysis for the standard form:
``s_dot = d + ups``, so with phi_i > |d_i| the boundary layer is reached and
``dhat = -ups -> d`` with time constant eps/phi = 5 ms; the discrete scheme
leaves a bias of about (h/2) (A0 xdot)_i (~1e-3 on q here, decaying with xdot).
With phi_i < |d_i| ``tanh`` saturates: dhat_i sticks at phi_i and s_i ramps at
d_i - phi_i.
"""
import numpy as np
import pytest

from hfv_control.core.inversion import Cascade
from hfv_control.core.observer import SlidingModeObserver
from hfv_control.core.specs import SCHEMA
from hfv_plant.integrate import LinearRK4
from hfv_plant.model import aero_from_params, state_matrices, vehicle_from_params

H = 1e-3
D = np.array([0.01, 0.05, -0.02])


def nominal():
    p = SCHEMA.defaults()
    return state_matrices(vehicle_from_params(p), aero_from_params(p))


def run_observer(form, phi, seconds, eps=0.01, switching="tanh", d=D):
    a0, b0 = nominal()
    reg = Cascade(a0, b0, w_theta=2.0, w_q=20.0)
    rk = LinearRK4(a0, H, 2)
    obs = SlidingModeObserver(a0, b0, H, phi=phi, eps=eps, form=form, switching=switching)
    x = np.zeros((1, 3))
    obs.reset(x)
    zero = np.zeros((1, 3))
    dh, ss, xs = [], [], []
    for _ in range(int(round(seconds / H)) + 1):
        dhat = obs.estimate(x)
        u = reg.u_ndi(x, np.zeros(3), zero, zero)
        dh.append(dhat[0].copy())
        ss.append((x - obs.z)[0].copy())
        xs.append(x[0].copy())
        obs.update(x, u)
        x = rk.step(x, u[:, None] * b0 + d)
    return np.array(dh), np.array(ss), np.array(xs)


def test_standard_form_converges_to_constant_disturbance():
    dh, s, x = run_observer("standard", (2.0, 2.0, 2.0), 1.0)
    err = np.abs(dh - D)
    k01 = 100  # t = 0.1 s
    # after 20 time constants eps/phi what is left is the discrete bias (h/2) (A0 xdot)_i of the
    # module docstring: at most 1.7e-5 on alpha and theta, 6.1e-4 on q (3 % of d_q) in this flight
    assert np.all(err[k01:, [0, 2]] < 1e-4)
    assert np.all(err[k01:, 1] < 1.5e-3)
    assert np.all(err[-1] < 2e-4)                   # shrinks with xdot as the plant comes to rest
    # the sliding variable sits in the boundary layer at tanh(s/eps) = d/phi
    np.testing.assert_allclose(s[-1], 0.01 * np.arctanh(D / 2.0), rtol=0.05)
    assert np.max(np.abs(x)) < 0.05  # the regulator kept the plant near trim (3 deg: the small-angle model)


def test_standard_form_with_other_phi_and_eps():
    # halving eps / doubling phi does not change the limit, only the time constant: the same
    # discrete bias as above
    dh, _, _ = run_observer("standard", (4.0, 4.0, 4.0), 0.3, eps=0.005)
    assert np.all(np.abs(dh[100:] - D) < 1.5e-3)


def test_paper_form_converges_too():
    dh, s, x = run_observer("paper", (2.0, 2.0, 2.0), 3.0)
    a0, _ = nominal()
    # requirement of the paper form: phi > |A0 x + d| all along
    assert np.max(np.abs(x @ a0.T + D)) < 2.0
    err = np.abs(dh - D)
    # the paper form estimates A0 x + d through the same boundary layer: once the regulator has
    # brought x to rest (its poles -2, -6, -20 1/s: e^-6 after 3 s) only the discrete bias is left
    assert np.all(err[-500:] < 3e-4)                # last 0.5 s
    assert err[-1, 1] < 0.2 * err[200, 1]           # still converging after the transient


@pytest.mark.parametrize("form", ["standard", "paper"])
def test_phi_below_disturbance_fails_on_that_channel(form):
    phi = (2.0, 0.03, 2.0)  # phi_q = 0.03 < |d_q| = 0.05
    dh, s, _ = run_observer(form, phi, 1.0)
    err = np.abs(dh - D)
    assert err[-1, 1] > 0.015                       # never reaches d_q: stuck 0.02 short, at phi_q
    assert abs(dh[-1, 1]) <= 0.03 + 1e-12 or form == "paper"
    assert abs(s[-1, 1]) > 2.0 * 0.01               # s_q left the boundary layer (|s| ~ eps = 0.01) ...
    assert abs(s[-1, 1]) > abs(s[500, 1])           # ... and keeps growing
    if form == "standard":
        # s_q ramps at about d_q - phi_q = 0.02 per second
        rate = (s[-1, 1] - s[500, 1]) / 0.5
        assert rate == pytest.approx(0.02, rel=0.1)
        # the other channels are unaffected: the discrete bias of the first test
        assert np.all(err[-1, [0, 2]] < 1e-4)


def test_sign_switching_takes_only_plus_minus_phi():
    phi = np.array([2.0, 1.5, 0.5])
    dh, _, _ = run_observer("standard", phi, 0.2, switching="sign")
    mag = np.abs(dh[1:])
    assert np.all(np.isclose(mag, phi) | (mag == 0.0))
    # it chatters: the sign flips often, yet the mean is the disturbance
    flips = np.sum(np.diff(np.sign(dh[1:, 1])) != 0)
    assert flips > 50  # a quarter of the 200 steps at least
    # the mean of the +-phi_q switching that holds s_q at 0 is d_q (the equivalent control), to
    # about one step's share of the 100 averaged: phi_q / 100 = 0.015
    assert np.mean(dh[100:, 1]) == pytest.approx(D[1], abs=0.02)


def test_observer_argument_checks():
    a0, b0 = nominal()
    with pytest.raises(ValueError):
        SlidingModeObserver(a0, b0, H, phi=(2, 2, 2), eps=0.0)
    with pytest.raises(ValueError):
        SlidingModeObserver(a0, b0, H, phi=(2, 2, 2), eps=0.01, form="literal")
    with pytest.raises(ValueError):
        SlidingModeObserver(a0, b0, H, phi=(2, 2, 2), eps=0.01, switching="sat")
