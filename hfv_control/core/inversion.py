"""Baseline dynamic inversions (docs/design.md section 2) and the cascade's pitch-acceleration
command, which INDI shares.

Each is affine in ``(x, r, dhat, delta)``, so each is stored as four
gain vectors: ``u_ndi = kx.x + kr.r + kd.dhat + kdelta.delta``. They work on
batches: ``x``, ``dhat``, ``delta`` of shape (N, 3), ``r`` of shape (3,) or
(N, 3), result (N,). ``r = [alpha_c, q_c, theta_c]``; commands are piecewise
constant (``r_dot = 0``). ``delta`` is the filtered derivative of ``dhat``.
"""
from __future__ import annotations

import numpy as np

from hfv_kernels import K, rows
from hfv_control.core.adaptive import LawError


class AffineInversion:
    """``u_ndi = x.kx + r.kr + dhat.kd + delta.kdelta``."""

    name = "affine"

    def __init__(self, kx, kr, kd, kdelta):
        self.kx, self.kr, self.kd, self.kdelta = (np.asarray(k, float) for k in (kx, kr, kd, kdelta))
        #: the four gain vectors as the kernels take them: kx, kr, kd, kdelta one after another
        #: (hfv_kernels.step.G_*)
        self.k = np.concatenate([self.kx, self.kr, self.kd, self.kdelta])

    def u_ndi(self, x, r, dhat, delta):
        f = lambda a: np.ascontiguousarray(a, dtype=float)  # noqa: E731
        x = np.atleast_2d(f(x))
        out = np.empty(x.shape[0])
        K.affine_batch(self.k, x, rows(r, x.shape), rows(dhat, x.shape), rows(delta, x.shape), out)
        return out

    def closed_loop_matrix(self, a0: np.ndarray, b0: np.ndarray) -> np.ndarray:
        """Nominal closed loop ``Am = A0 + B0 kx`` (no disturbance, dhat = 0)."""
        return a0 + np.outer(b0, self.kx)


class PitchAccelerationCommand(AffineInversion):
    """The cascade's outer theta loop and pitch-acceleration command ``nu`` (docs/design.md
    section 2.1), which the cascade inverts through the nominal q row and INDI increments
    towards (:mod:`hfv_control.core.indi`)::

        q_cmd    = -w_theta (theta - theta_c) - dhat3
        qdot_cmd = -w_theta (q + dhat3) - dhat3_dot
        nu       = qdot_cmd - w_q (q - q_cmd)

    as an affine map of ``(x, r, dhat, delta)``: ``nu = -(w_theta + w_q) q - w_q w_theta
    (theta - theta_c) - (w_theta + w_q) dhat3 - dhat3_dot``.
    """

    name = "pitch_acceleration_command"

    def __init__(self, *, w_theta: float, w_q: float):
        wt, wq = w_theta, w_q
        super().__init__(kx=np.array([0.0, -(wt + wq), -wq * wt]),
                         kr=np.array([0.0, 0.0, wq * wt]),
                         kd=np.array([0.0, 0.0, -(wt + wq)]),
                         kdelta=np.array([0.0, 0.0, -1.0]))
        self.w_theta, self.w_q = wt, wq


class Cascade(AffineInversion):
    """Two-time-scale NDI in theta mode (the default law): the :class:`PitchAccelerationCommand`
    ``nu`` through the q row of the nominal model, ``u = (nu - A0[1] x - dhat2) / B0[1]``."""

    name = "cascade"

    def __init__(self, a0: np.ndarray, b0: np.ndarray, *, w_theta: float, w_q: float):
        if b0[1] == 0.0:
            raise LawError("cascade NDI needs B0[1] != 0: the nominal model has no elevator pitch authority"
                           " (aero.cm_de, or a vehicle whose dynamic pressure rounds it to 0)")
        nu = PitchAccelerationCommand(w_theta=w_theta, w_q=w_q)
        b1 = b0[1]
        super().__init__(kx=(nu.kx - a0[1]) / b1, kr=nu.kr / b1, kd=(nu.kd - np.array([0.0, 1.0, 0.0])) / b1,
                         kdelta=nu.kdelta / b1)
        self.w_theta, self.w_q = w_theta, w_q


class PaperLiteral(AffineInversion):
    """Eq. 15 as printed: ``u = B0^+ (v - A0 x - dhat)``, ``v = -K (x - xc)``.

    With one elevator ``B0^+`` projects on B0's direction, so ``K[2]``
    (w_theta) has no effect and theta is a free integrator of q.
    """

    name = "paper_literal"

    def __init__(self, a0: np.ndarray, b0: np.ndarray, *, k):
        bp = np.linalg.pinv(np.asarray(b0, float)[:, None])[0]
        k = np.asarray(k, float)
        super().__init__(kx=-(np.diag(k) + a0).T @ bp, kr=k * bp, kd=-bp, kdelta=np.zeros(3))
