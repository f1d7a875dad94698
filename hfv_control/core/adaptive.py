"""MRAC laws for the inertia uncertainty (docs/design.md section 3).

``u = Theta2 u_ndi + Theta1 x``; reference model
``xm_dot = A0 xm + B0 (u_ndi(xm) - (u - u_model)) + dhat``, hedged (pseudo-control hedging)
by what the law's actuator model says was not flown of ``u`` (``u_model``; no hedge when
hedging is off or the model is ideal); with ``e1 = xm - x`` and ``sigma = B0^T P e1``:
``Theta1_dot = sigma x^T R1 - l1 Theta1``, ``Theta2_dot = R2 sigma u_ndi - l2 (Theta2 - 1)``
with the leakage ``l = sigma_mod + emod |sigma| R`` (sigma- and e-modification; 0 in the
paper's law). The sign is + for ``e1 = xm - x``. Projection clamps Theta2 to
[theta2_min, theta2_max] and each |Theta1_i| to theta1_max[i].
"""
from __future__ import annotations

import numpy as np

from hfv_kernels import K, rows

PAPER_P = np.diag([15.0, 2.0, 0.0])


class LawError(ValueError):
    """A law that cannot be built with the given gains."""


def lyapunov_p(am: np.ndarray, q0: float) -> np.ndarray:
    """``P`` solving ``Am^T P + P Am = -q0 I``; ``Am`` must be Hurwitz."""
    eig = np.linalg.eigvals(am)
    if np.max(eig.real) >= -1e-6:  # (a pole at 0 to rounding makes P arbitrary)
        raise LawError(
            "the nominal closed loop is not Hurwitz (eigenvalues "
            + ", ".join(f"{e.real:.3g}" for e in eig)
            + "): no Lyapunov P exists; choose adaptive.p_source=paper")
    from scipy.linalg import solve_continuous_lyapunov  # here: scipy costs 0.4 s, and the plant's
    # executables import the laws' module for the parameter names only
    p = solve_continuous_lyapunov(am.T, -q0 * np.eye(am.shape[0]))
    return 0.5 * (p + p.T)


class MRAC:
    """Adaptive gains and reference model, batched over runs.

    ``theta1_max``: the bound of each |Theta1_i| (a number bounds all three); ``sigma``: the
    sigma-modification rate (1/s); ``emod``: the e-modification gain; ``hedging``: whether
    :meth:`hedge` hedges the reference model (the caller passes False for an ideal actuator
    model, where there is nothing to hedge)."""

    def __init__(self, a0: np.ndarray, b0: np.ndarray, h: float, p: np.ndarray, *,
                 r1, r2: float, theta2_bounds=(0.5, 2.0), theta1_max=1.0, sigma: float = 0.0,
                 emod: float = 0.0, hedging: bool = False):
        self.a0_t = np.array(a0).T
        self.b0 = np.array(b0)
        self.h = h
        self.p = np.array(p)
        self.pb = self.p @ self.b0  # sigma = B0^T P e1 = e1 . (P B0) for symmetric P
        self.r1 = np.asarray(r1, float)
        self.r2 = float(r2)
        self.theta2_bounds = theta2_bounds
        self.theta1_max = np.broadcast_to(np.asarray(theta1_max, float), (3,)).copy()
        self.sigma, self.emod, self.hedging = float(sigma), float(emod), bool(hedging)
        self.cfg = np.concatenate([self.a0_t.ravel(), self.b0, self.pb, self.r1,
                                   [self.r2, theta2_bounds[0], theta2_bounds[1]], self.theta1_max,
                                   [h, self.sigma, self.emod, 1.0 if self.hedging else 0.0]]).astype(float)
        self.reset(np.zeros(3))

    def reset(self, x0: np.ndarray) -> None:
        """``xm_0 = x_0``, ``Theta1 = 0``, ``Theta2 = 1``."""
        self.xm = np.array(np.atleast_2d(x0), dtype=float)
        n = self.xm.shape[0]
        self.theta1 = np.zeros((n, 3))
        self.theta2 = np.ones(n)

    def control(self, x: np.ndarray, u_ndi: np.ndarray) -> np.ndarray:
        out = np.empty(self.theta2.shape[0])
        K.mrac_control_batch(self.theta1, self.theta2, np.ascontiguousarray(x, dtype=float),
                             np.ascontiguousarray(u_ndi, dtype=float).reshape(-1), out)
        return out

    def update(self, x: np.ndarray, u_ndi: np.ndarray, u_ndi_m: np.ndarray, dhat: np.ndarray) -> None:
        """Euler step of Theta (then projection) and of the reference model (in place)."""
        f = lambda a: np.ascontiguousarray(a, dtype=float)  # noqa: E731
        self.theta1, self.theta2, self.xm = f(self.theta1).copy(), f(self.theta2).copy(), f(self.xm).copy()
        K.mrac_update_batch(self.cfg, self.theta1, self.theta2, self.xm, f(x), f(u_ndi).reshape(-1),
                            f(u_ndi_m).reshape(-1), rows(dhat, self.xm.shape))

    def hedge(self, u: np.ndarray, u_model: np.ndarray) -> None:
        """After :meth:`update`: hedge the reference model's step by ``u - u_model`` (N,), the
        command and what the law's actuator model flies for it (in place; nothing without hedging)."""
        if not self.hedging:
            return
        f = lambda a: np.ascontiguousarray(a, dtype=float).reshape(-1)  # noqa: E731
        K.mrac_hedge_batch(self.cfg, self.xm, f(u), f(u_model))
