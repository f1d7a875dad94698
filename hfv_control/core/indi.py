"""Incremental NDI on the pitch-rate loop (laws ``indi`` and ``indi_observer``).

The outer theta loop and the pitch-acceleration command are those of the
cascade law (:class:`~hfv_control.core.inversion.PitchAccelerationCommand`,
docs/design.md section 2; gains ``cascade.w_theta``, ``cascade.w_q``)::

    q_cmd    = -w_theta (theta - theta_c) - dhat3
    qdot_cmd = -w_theta (q + dhat3) - dhat3_dot
    nu       = qdot_cmd - w_q (q - q_cmd)

but the inner loop inverts *increments* around the measured state instead of
the nominal model (Smeur et al. 2016; Paparazzi ``stabilization_indi``)::

    u_k = u_f,k + (nu_k - qdot_f,k) / B0[1]

``qdot_f`` and ``u_f`` are the measured pitch acceleration and the previous
command through the *same* first-order filter (time constant
``indi.filter_tau_s``; 0 = no filter, then ``u_f,k = u_{k-1}`` and
``qdot_f,k = qdot_meas,k``), so the pair stays synchronised::

    a = h / (tau + h)
    qdot_f,k = qdot_f,k-1 + a (qdot_meas,k - qdot_f,k-1)
    u_f,k    = u_f,k-1    + a (u_{k-1}     - u_f,k-1)

Because ``qdot_meas`` already contains ``A x``, the true ``B u`` and the pitch
disturbance ``d2``, the law needs neither ``A0[1]`` nor ``dhat2``; with
``B = rho B0`` the increment converges geometrically (factor ``1 - rho`` per
step) to the exact inversion ``u = (nu - A[1] x - d2) / B[1]`` of the *true*
plant, so the closed loop does not depend on the inertia. What it cannot see
is ``d3``, which enters ``theta_dot = q + d3`` directly: ``indi_observer`` adds
the sliding-mode observer's ``dhat3`` (and its filtered derivative) to the
outer loop, exactly as the cascade law does; ``dhat1``/``dhat2`` are unused.

Timing (what is causal). At step k the controller knows ``x_k`` and the
derivative a rate sensor measures at ``t_k`` *before* ``u_k`` is applied::

    qdot_meas,k = A[1] x_k + B[1] u_{k-1} + d2_{k-1}

the plant's true ``qdot`` with the input and the disturbance held over the last
period (``u_{-1} = 0``, ``d_{-1} = 0``). That is what the plant node publishes
on ``hfv/outputs`` with ``x_k`` (``hfv_plant.model.outputs(x_k, u_{k-1},
d_{k-1})[4]``), and what the compiled offline loop computes
(``hfv_kernels.step.qdot``). Using ``u_k`` or ``d_k`` there
would be an algebraic loop (``u_k`` is being computed) or knowledge of the
future. ``u_{k-1}`` in the increment is the elevator the plant *flew* over the
last period when the caller passes it (``u_prev``: after the actuator's
deflection and rate limits, ``hfv/outputs``' ``elevator_applied``; offline the
same :class:`hfv_plant.actuator.Actuator`), otherwise the controller's own
previous command. With the applied value a saturated elevator does not wind
the increment up: the command stays one increment from what is flown.

On the first step the filter states start at the first samples
(``qdot_f,0 = qdot_meas,0``, ``u_f,0 = u_{-1} = 0``), as if the vehicle had been
held at ``x_0`` with ``u = 0`` before ``t_0``.

Everything is batched over N runs: ``x`` (N, 3), ``qdot`` (N,).
"""
from __future__ import annotations

from typing import Any, Mapping

import numpy as np

from hfv_control.core.inversion import Cascade, PitchAccelerationCommand
from hfv_kernels import K, rows
from hfv_control.core.adaptive import LawError
from hfv_control.core.base import ControllerBase


class IndiController(ControllerBase):
    """Step 2 of the scheme for the indi laws; the interface of
    :class:`hfv_control.core.laws.Controller` plus the measured pitch acceleration::

        ctrl = IndiController(p, a0, b0)       # or laws.make_controller(p, a0, b0)
        ctrl.reset(x0)
        u_k = ctrl.step(x_k, r, dhat_k, qdot_meas_k)

    ``dhat_k`` is the observer's estimate (zeros for ``indi``); only its third
    component is used. See the module docstring for the timing of ``qdot``.
    """

    needs_qdot = True

    def __init__(self, p: Mapping[str, Any], a0: np.ndarray, b0: np.ndarray):
        super().__init__(p)
        if self.spec.inversion != "indi":
            raise ValueError(f"law {p['law']!r} is not an indi law")
        if b0[1] == 0.0:
            raise LawError("INDI needs B0[1] != 0: the nominal model has no elevator pitch authority"
                           " (aero.cm_de, or a vehicle whose dynamic pressure rounds it to 0)")
        tau_f = p["indi.filter_tau_s"]
        self.filter_tau = tau_f
        self.filter_gain = self.h / (tau_f + self.h)
        self.b0q = float(b0[1])
        self.command = PitchAccelerationCommand(w_theta=p["cascade.w_theta"], w_q=p["cascade.w_q"])
        # The nominal closed loop INDI reproduces exactly (inner loop ideal): the cascade's.
        self.am = Cascade(a0, b0, w_theta=p["cascade.w_theta"], w_q=p["cascade.w_q"]).closed_loop_matrix(a0, b0)
        self.reset(np.zeros(3))

    def reset(self, x0: np.ndarray) -> np.ndarray:
        x0 = super().reset(x0)
        #: per run: u_prev, u_f, qdot_f, started, nu (hfv_kernels.step.I_*)
        self.st = np.zeros((x0.shape[0], K.I_SIZE))
        return x0

    # the state's columns by name (the node carries them across a retune)
    u_prev = property(lambda self: self.st[:, K.I_UPREV].copy(),
                      lambda self, v: self.st.__setitem__((slice(None), K.I_UPREV), v))
    u_f = property(lambda self: self.st[:, K.I_UF].copy(),
                   lambda self, v: self.st.__setitem__((slice(None), K.I_UF), v))
    qdot_f = property(lambda self: self.st[:, K.I_QF].copy(),
                      lambda self, v: self.st.__setitem__((slice(None), K.I_QF), v))
    nu = property(lambda self: self.st[:, K.I_NU].copy())

    def step(self, x: np.ndarray, r: np.ndarray, dhat: np.ndarray, qdot: np.ndarray | None = None,
             u_prev: np.ndarray | None = None) -> np.ndarray:
        """``u_k`` from ``x_k``, ``r_k``, ``dhat_k`` (N, 3), ``qdot_meas,k`` (N,) and, if known,
        the elevator ``u_prev`` (N,) flown over the last period (else the last command)."""
        if qdot is None:
            raise ValueError("the indi laws need the measured pitch acceleration qdot")
        shape = self.delta.shape
        f = lambda a: rows(a, shape)  # noqa: E731
        n = shape[0]
        qdot = np.ascontiguousarray(qdot, dtype=float).reshape(-1)
        known = u_prev is not None
        u_prev = np.ascontiguousarray(u_prev, dtype=float).reshape(-1) if known else np.zeros(n)
        self.dhat_rate(dhat)
        u = np.empty(n)
        K.indi_step_batch(self.command.k, self.filter_gain, self.b0q, self.st, f(x), f(r), f(dhat), self.delta,
                          qdot, u_prev, known, u)
        return u
