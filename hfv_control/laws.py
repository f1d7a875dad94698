"""Controllers and the law combinations (control.md sections 2-5).

A :class:`Controller` is step 2 of the discrete scheme: derivative estimate of
``dhat``, inversion, optional MRAC. A :class:`Law` adds the observer (steps 1
and 3) so the offline loop is ``u_k = law.step(x_k, r)``. The ROS controller
node uses :class:`Controller` alone, fed with the observer node's estimate.

==============  ==============  ========  ========
law             inversion       MRAC      observer
==============  ==============  ========  ========
nominal         cascade         no        no
adaptive        cascade         yes       no
hybrid          cascade         yes       yes
paper_literal   paper_literal   yes       yes
indi            indi            no        no
indi_observer   indi            no        yes
==============  ==============  ========  ========

The two ``indi`` laws (incremental NDI on the q loop, :mod:`.indi`) also need
the measured pitch acceleration: their controller is an
:class:`~hfv_control.indi.IndiController`, built by :func:`make_controller`,
and :meth:`Law.step` takes ``qdot``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Mapping

import numpy as np

from .adaptive import MRAC, PAPER_P, lyapunov_p
from .inversion import Cascade, PaperLiteral
from .observer import SlidingModeObserver


@dataclass(frozen=True)
class LawSpec:
    inversion: str
    adaptive: bool
    observer: bool


LAWS: dict[str, LawSpec] = {
    "nominal": LawSpec("cascade", False, False),
    "adaptive": LawSpec("cascade", True, False),
    "hybrid": LawSpec("cascade", True, True),
    "paper_literal": LawSpec("paper_literal", True, True),
    "indi": LawSpec("indi", False, False),
    "indi_observer": LawSpec("indi", False, True),
}


def period_ns(rate_hz: float) -> int:
    """The control period in whole nanoseconds (time is integer ns everywhere)."""
    return int(round(1e9 / rate_hz))


def reference_from_params(p: Mapping[str, Any]) -> np.ndarray:
    """``r = [alpha_c, q_c, theta_c]`` in rad, rad/s, rad."""
    return np.radians([p["alpha_c_deg"], p["q_c_deg_s"], p["theta_c_deg"]])


class ControllerBase:
    """What step 2 of every law shares (batched over N runs): the law's spec, the period, and
    ``delta``, the filtered backward difference of ``dhat`` (``dhat3_dot``, control.md 5)."""

    #: Only the incremental laws use the measured pitch acceleration.
    needs_qdot = False
    #: The adaptive laws' MRAC (None: no adaptation).
    mrac: MRAC | None = None

    def __init__(self, p: Mapping[str, Any]):
        self.spec = LAWS[p["law"]]
        self.h = period_ns(p["control_rate_hz"]) * 1e-9
        tau = p["cascade.dhat_dot_tau_steps"] * self.h
        self.gain = self.h / (tau + self.h)

    @property
    def uses_observer(self) -> bool:
        return self.spec.observer

    def reset(self, x0: np.ndarray) -> np.ndarray:
        """Zero the dhat filter (and the MRAC's state from ``x0``); returns ``x0`` as (N, 3)."""
        x0 = np.atleast_2d(np.asarray(x0, float))
        self.dhat_prev = np.zeros_like(x0)
        self.delta = np.zeros_like(x0)
        if self.mrac is not None:
            self.mrac.reset(x0)
        return x0

    def dhat_rate(self, dhat: np.ndarray) -> np.ndarray:
        """Advance the filtered ``dhat`` derivative with ``dhat_k``; returns ``delta_k``."""
        self.delta = self.delta + self.gain * ((dhat - self.dhat_prev) / self.h - self.delta)
        self.dhat_prev = dhat
        return self.delta

    def restart_dhat_rate(self, dhat: np.ndarray) -> None:
        """Take ``dhat`` as the current estimate with no derivative (an estimate that appears,
        vanishes or is taken over mid-flight must not kick the command)."""
        self.delta = np.zeros_like(self.delta)
        self.dhat_prev = np.array(dhat, dtype=float)

    def adaptation(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(Theta1, Theta2, xm)``; the neutral values for non-adaptive laws."""
        if self.mrac is None:
            n = self.delta.shape[0]
            return np.zeros((n, 3)), np.ones(n), np.full((n, 3), math.nan)
        return self.mrac.theta1, self.mrac.theta2, self.mrac.xm


class Controller(ControllerBase):
    """Step 2 of the scheme for the (non-incremental) laws; batched over N runs."""

    def __init__(self, p: Mapping[str, Any], a0: np.ndarray, b0: np.ndarray):
        super().__init__(p)
        if self.spec.inversion == "indi":
            raise ValueError(f"law {p['law']!r} is incremental: build it with make_controller()")
        if self.spec.inversion == "cascade":
            self.inversion = Cascade(a0, b0, w_theta=p["cascade.w_theta"], w_q=p["cascade.w_q"])
        else:
            self.inversion = PaperLiteral(a0, b0, k=p["literal.k"])
        self.am = self.inversion.closed_loop_matrix(a0, b0)
        if self.spec.adaptive:
            source = p["adaptive.p_source"]
            if source == "auto":
                source = "paper" if self.spec.inversion == "paper_literal" else "lyapunov"
            if source == "paper":
                pm = PAPER_P
            else:
                pm = lyapunov_p(self.am, p["adaptive.q0"])
            self.mrac = MRAC(a0, b0, self.h, pm, r1=p["adaptive.r1"], r2=p["adaptive.r2"],
                             theta2_bounds=(p["adaptive.theta2_min"], p["adaptive.theta2_max"]),
                             theta1_max=p["adaptive.theta1_max"])
        self.reset(np.zeros(3))

    def step(self, x: np.ndarray, r: np.ndarray, dhat: np.ndarray) -> np.ndarray:
        """``u_k`` from ``x_k``, ``r_k`` and ``dhat_k`` (all (N, 3))."""
        self.dhat_rate(dhat)
        u_ndi = self.inversion.u_ndi(x, r, dhat, self.delta)
        if self.mrac is None:
            return u_ndi
        u = self.mrac.control(x, u_ndi)
        u_ndi_m = self.inversion.u_ndi(self.mrac.xm, r, dhat, self.delta)
        self.mrac.update(x, u_ndi, u_ndi_m, dhat)
        return u


def make_controller(p: Mapping[str, Any], a0: np.ndarray, b0: np.ndarray):
    """The controller of ``p["law"]``: a :class:`Controller`, or for the indi laws an
    :class:`~hfv_control.indi.IndiController` (same ``reset``/``step``/``adaptation``,
    plus the measured ``qdot`` in ``step``; ``needs_qdot`` tells which)."""
    if LAWS[p["law"]].inversion == "indi":
        from .indi import IndiController
        return IndiController(p, a0, b0)
    return Controller(p, a0, b0)


def observer_from_params(p: Mapping[str, Any], a0: np.ndarray, b0: np.ndarray) -> SlidingModeObserver:
    return SlidingModeObserver(a0, b0, period_ns(p["control_rate_hz"]) * 1e-9, phi=p["observer.phi"],
                               eps=p["observer.eps"], form=p["observer.form"],
                               switching=p["observer.switching"])


class Law:
    """A complete law: observer (if any) and controller, with ``reset`` and ``step``.

    The observer integrates its model with the elevator *flown*: the command
    through the plant's actuator limits (:class:`hfv_plant.actuator.ElevatorLimits`,
    the same parameters), so that a saturated elevator is not read as a disturbance.
    """

    def __init__(self, p: Mapping[str, Any], a0: np.ndarray, b0: np.ndarray):
        from hfv_plant.actuator import ElevatorLimits
        self.controller = make_controller(p, a0, b0)
        self.needs_qdot = self.controller.needs_qdot
        self.observer = observer_from_params(p, a0, b0) if self.controller.uses_observer else None
        self.actuator = ElevatorLimits.from_params(p, period_ns(p["control_rate_hz"]))
        self.dhat = np.zeros((1, 3))
        self.u_flown = np.zeros(1)

    def reset(self, x0: np.ndarray) -> None:
        self.controller.reset(x0)
        self.dhat = np.zeros_like(np.atleast_2d(x0), dtype=float)
        self.u_flown = np.zeros(self.dhat.shape[0])
        if self.observer is not None:
            self.observer.reset(x0)

    def step(self, x: np.ndarray, r: np.ndarray, qdot: np.ndarray | None = None,
             u_prev: np.ndarray | None = None) -> np.ndarray:
        """Steps 1-3 of the scheme: returns ``u_k``; ``self.dhat`` holds ``dhat_k``.

        ``qdot`` (N,) is the measured pitch acceleration at ``t_k``, used only by
        the laws whose ``needs_qdot`` is true (see :mod:`.indi` for its timing);
        ``u_prev`` (N,) the elevator flown over the last period if the caller knows
        it (else this law's own record of it, :attr:`u_flown`).
        """
        flown_before = self.u_flown if u_prev is None else u_prev
        if self.observer is not None:
            self.dhat = self.observer.estimate(x)
        if self.needs_qdot:
            u = self.controller.step(x, r, self.dhat, qdot, flown_before)
        else:
            u = self.controller.step(x, r, self.dhat)
        self.u_flown = self.actuator.apply(u, flown_before) if self.actuator.active else u
        if self.observer is not None:
            self.observer.update(x, self.u_flown)
        return u
