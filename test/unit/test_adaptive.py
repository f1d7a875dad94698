"""MRAC (docs/design.md section 2.3): sign of the adaptation, Lyapunov P, projection.

Matched case (derivation used below). With the default aerodynamics (Y_de = 0,
Mz_ad = 0) an inertia change only scales row 1 of A and B by kk = Iy0/Iy, so
``A = A0 + B0 (kk - 1) A0[1] / b1`` and ``B = kk B0`` (b1 = B0[1]). With
``u = Theta2 u_ndi + Theta1 x`` and the reference model
``xm_dot = A0 xm + B0 u_ndi(xm)``, ``u_ndi(x) = kx x + kr r``, the error
``e1 = xm - x`` obeys

    e1_dot = Am e1 - kk B0 (dTheta2 u_ndi + dTheta1 x),
    Theta2* = 1/kk,  Theta1* = -(kk - 1) A0[1] / (kk b1),  dTheta = Theta - Theta*.

So ``V = e1^T P e1 + kk (dTheta1 R1^-1 dTheta1^T + dTheta2^2 / R2)`` has
``V_dot = -q0 |e1|^2`` exactly when ``Theta1_dot = + sigma x^T R1`` and
``Theta2_dot = + R2 sigma u_ndi`` with ``sigma = B0^T P e1``.
"""
import functools

import numpy as np
import pytest

from hfv_control.core.adaptive import MRAC, PAPER_P, LawError, lyapunov_p
from hfv_control.sim.scenarios import run_parameters
from hfv_control.core.inversion import Cascade, PaperLiteral
from hfv_control.core.laws import Controller
from hfv_control.core.specs import SCHEMA
from hfv_plant.integrate import LinearRK4
from hfv_plant.model import Plant, aero_from_params, vehicle_from_params
from spec_reference import lyapunov_kron, spec_derivatives

# the defaults of docs/design.md section 2.3 (adaptive.q0, adaptive.r1, adaptive.r2) at 1 kHz
H = 1e-3
Q0 = 10.0
R1 = np.array([0.5, 0.5, 0.5])
R2 = 20.0


def matched_plant(iy_ratio=1.2):
    p = SCHEMA.defaults()
    v = vehicle_from_params(p)
    return Plant.build(v, aero_from_params(p), iy=iy_ratio * v.iy0, delta_mu=0.0)


def cascade_am(plant, wt=2.0, wq=20.0):
    law = Cascade(plant.a0, plant.b0, w_theta=wt, w_q=wq)
    return law, law.closed_loop_matrix(plant.a0, plant.b0)


@functools.lru_cache(maxsize=None)
def fly_matched(sign, seconds=10.0, iy_ratio=1.2):
    """The section-5 loop with the MRAC of the core, adaptation gains times ``sign``."""
    plant = matched_plant(iy_ratio)
    a0, b0 = plant.a0, plant.b0
    assert b0[0] == 0.0 and plant.a[0, 0] == a0[0, 0]  # the matched structure
    law, am = cascade_am(plant)
    p = lyapunov_p(am, Q0)
    mrac = MRAC(a0, b0, H, p, r1=sign * R1, r2=sign * R2)
    rk = LinearRK4(plant.a, H, 2)
    kk = 1.0 / iy_ratio
    th2_star = 1.0 / kk
    th1_star = -(kk - 1.0) / (kk * b0[1]) * a0[1]
    r = np.radians([0.0, 0.0, 3.27])
    zero = np.zeros((1, 3))
    x = np.zeros((1, 3))
    mrac.reset(x)
    v_full, v_err, e2 = [], [], []
    for k in range(int(round(seconds / H)) + 1):
        e1 = (mrac.xm - x)[0]
        dt1 = mrac.theta1[0] - th1_star
        dt2 = mrac.theta2[0] - th2_star
        ve = float(e1 @ p @ e1)
        v_err.append(ve)
        v_full.append(ve + kk * (dt1 @ (dt1 / R1) + dt2 ** 2 / R2))
        e2.append(e1 @ e1)
        u_ndi = law.u_ndi(x, r, zero, zero)
        u = mrac.control(x, u_ndi)
        mrac.update(x, u_ndi, law.u_ndi(mrac.xm, r, zero, zero), zero)
        x = rk.step(x, u[:, None] * plant.b)
    return np.array(v_full), np.array(v_err), np.array(e2), mrac


def test_matched_case_lyapunov_function_decreases():
    v, ve, e2, mrac = fly_matched(+1)
    # V(0) = kk (Theta1* R1^-1 Theta1*^T + (1 - Theta2*)^2 / R2) = 2.6e-3; it falls by the integral
    # of q0 |e1|^2 (3.1e-5 in this flight, checked below)
    assert v[-1] < v[0] - 2e-5
    # non-increasing up to the O(h) mismatch of the Euler reference model (1e-5 of V)
    assert np.max(np.diff(v)) < 1e-7
    # V_dot = -q0 |e1|^2: the decrease equals the integral, to discretisation error
    assert v[-1] - v[0] == pytest.approx(-Q0 * H * np.sum(e2[:-1]), rel=0.25)
    # the tracking error stays tiny (Lyapunov bounds e1^T P e1 by V(0) = 2.6e-3; the flight keeps
    # it two orders below) and decays once the step is flown (Am's slowest pole, -2 1/s, over 8 s)
    assert np.max(ve) < 2e-5
    assert ve[-1] < 1e-3 * np.max(ve)
    # Theta moved towards the ideal gains (Theta2* = 1.2)
    assert 1.0 < mrac.theta2[0] < 1.2


def test_flipped_adaptation_sign_makes_the_error_grow():
    # docs/design.md section 2.3: with the opposite sign the flight departs
    v_ok, ve_ok, _, _ = fly_matched(+1)
    v, ve, _, mrac = fly_matched(-1)
    assert v[-1] > 10 * v[0]                        # V grows instead of decaying
    assert np.max(ve) > 1000 * np.max(ve_ok)       # e1^T P e1 three orders larger
    assert ve[-1] > 0.5 * np.max(ve)               # and does not come back
    assert mrac.theta2[0] == 0.5                   # driven into the projection bound
    assert np.all(np.diff(v[::500]) > 0)           # monotone growth (sampled every 0.5 s)


def test_lyapunov_p_solves_the_equation_and_is_positive_definite():
    plant = matched_plant(1.0)
    for wt, wq in ((2.0, 20.0), (1.0, 5.0), (8.0, 30.0)):
        _, am = cascade_am(plant, wt, wq)
        p = lyapunov_p(am, Q0)
        np.testing.assert_allclose(am.T @ p + p @ am, -Q0 * np.eye(3), atol=1e-9 * Q0)
        np.testing.assert_allclose(p, p.T, atol=0)
        assert np.min(np.linalg.eigvalsh(p)) > 0
        np.testing.assert_allclose(p, lyapunov_kron(am, Q0), rtol=1e-9, atol=1e-12)


def test_lyapunov_p_refuses_a_non_hurwitz_loop():
    plant = matched_plant(1.0)
    am = PaperLiteral(plant.a0, plant.b0, k=[40.0, 0.6, 40.0]).closed_loop_matrix(plant.a0, plant.b0)
    with pytest.raises(LawError, match="Hurwitz"):
        lyapunov_p(am, Q0)


def test_paper_p_violates_condition_32():
    plant = matched_plant(1.0)
    _, am = cascade_am(plant)
    np.testing.assert_array_equal(PAPER_P, np.diag([15.0, 2.0, 0.0]))
    eig = np.linalg.eigvalsh(PAPER_P @ am + am.T @ PAPER_P)
    # analysis: with B0 = [0, b1, 0] the cascade replaces A0's q row by its own, so
    # Am = [[-Y_a, 1, 0], [0, -(wt + wq), -wq wt], [0, 1, 0]] and, with P = diag(15, 2, 0),
    # P Am + Am^T P = [[-30 Y_a, 15, 0], [15, -4 (wt + wq), -2 wq wt], [0, -2 wq wt, 0]];
    # Y_a by eq. 5 (spec_reference), wt, wq = 2, 20 (cascade_am's)
    y_a, wt, wq = spec_derivatives(SCHEMA.defaults())["y_a"], 2.0, 20.0
    by_hand = np.array([[-30.0 * y_a, 15.0, 0.0], [15.0, -4.0 * (wt + wq), -2.0 * wq * wt], [0.0, -2.0 * wq * wt, 0.0]])
    np.testing.assert_allclose(eig, np.linalg.eigvalsh(by_hand), rtol=1e-12, atol=1e-10)
    assert eig.max() == pytest.approx(47.6, abs=0.05)  # the +47.6 of docs/design.md section 2.3
    assert np.sum(eig > 0) == 1


def test_controller_picks_p_for_the_active_law():
    plant = matched_plant(1.0)
    p = run_parameters("paper_ideal", law="adaptive", sets={"cascade.w_theta": 3.0, "adaptive.q0": 4.0})
    ctl = Controller(p, plant.a0, plant.b0)
    _, am = cascade_am(plant, 3.0, 20.0)
    np.testing.assert_allclose(ctl.mrac.p, lyapunov_kron(am, 4.0), rtol=1e-9, atol=1e-12)
    ctl = Controller(run_parameters("paper_ideal", law="hybrid", sets={"adaptive.p_source": "paper"}),
                     plant.a0, plant.b0)
    np.testing.assert_array_equal(ctl.mrac.p, PAPER_P)
    ctl = Controller(run_parameters("paper_ideal", law="paper_literal"), plant.a0, plant.b0)
    np.testing.assert_array_equal(ctl.mrac.p, PAPER_P)  # auto: no Lyapunov P exists there
    with pytest.raises(LawError):
        Controller(run_parameters("paper_ideal", law="paper_literal", sets={"adaptive.p_source": "lyapunov"}),
                   plant.a0, plant.b0)
    assert Controller(run_parameters("paper_ideal", law="nominal"), plant.a0, plant.b0).mrac is None


def test_projection_clamps_theta():
    plant = matched_plant(1.0)
    mrac = MRAC(plant.a0, plant.b0, H, np.eye(3), r1=[1e6, 1e6, 1e6], r2=1e6, theta2_bounds=(0.5, 2.0),
                theta1_max=1.0)
    x = np.array([[0.1, -0.2, 0.3]])
    mrac.reset(np.zeros((1, 3)))
    mrac.xm = np.array([[0.0, 1.0, 0.0]])  # sigma = b1 * 1.2 > 0
    mrac.update(x, np.array([1.0]), np.array([0.0]), np.zeros((1, 3)))
    np.testing.assert_array_equal(mrac.theta1, [[1.0, -1.0, 1.0]])
    assert mrac.theta2[0] == 2.0
    mrac.xm = np.array([[0.0, -10.0, 0.0]])
    mrac.update(x, np.array([1.0]), np.array([0.0]), np.zeros((1, 3)))
    np.testing.assert_array_equal(mrac.theta1, [[-1.0, 1.0, -1.0]])
    assert mrac.theta2[0] == 0.5
