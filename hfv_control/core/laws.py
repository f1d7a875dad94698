"""Controllers and the law combinations (docs/design.md sections 2-3).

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
:class:`~hfv_control.core.indi.IndiController`, built by :func:`make_controller`,
and :meth:`Law.step` takes ``qdot``.
"""
from __future__ import annotations

import warnings
from typing import Any, Mapping

import numpy as np

from hfv_plant.actuator import Actuator
from hfv_plant.plant import period_ns
from hfv_control.core.adaptive import MRAC, PAPER_P, lyapunov_p
from hfv_control.core.base import LAWS, ControllerBase, reference_from_params  # noqa: F401 (part of this module's API)
from hfv_control.core.indi import IndiController
from hfv_control.core.inversion import AffineInversion, Cascade, PaperLiteral
from hfv_control.core.observer import SlidingModeObserver
from hfv_control.core.projection import BoxCheck, FrozenLoop, ProjectionWarning, check_box


class Controller(ControllerBase):
    """Step 2 of the scheme for the (non-incremental) laws; batched over N runs."""

    def __init__(self, p: Mapping[str, Any], a0: np.ndarray, b0: np.ndarray):
        super().__init__(p)
        if self.spec.inversion == "indi":
            raise ValueError(f"law {p['law']!r} is incremental: build it with make_controller()")
        self.inversion: AffineInversion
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
            # an ideal model flies every command as it is: nothing to hedge
            hedging = p["adaptive.hedging"] and actuator_model(p, period_ns(p["control_rate_hz"])).active
            self.mrac = MRAC(a0, b0, self.h, pm, r1=p["adaptive.r1"], r2=p["adaptive.r2"],
                             theta2_bounds=(p["adaptive.theta2_min"], p["adaptive.theta2_max"]),
                             theta1_max=p["adaptive.theta1_max"], sigma=p["adaptive.sigma"],
                             emod=p["adaptive.emod"], hedging=hedging)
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
    :class:`~hfv_control.core.indi.IndiController` (same ``reset``/``step``/``adaptation``,
    plus the measured ``qdot`` in ``step``; ``needs_qdot`` tells which)."""
    if LAWS[p["law"]].inversion == "indi":
        return IndiController(p, a0, b0)
    return Controller(p, a0, b0)


def frozen_loop(p: Mapping[str, Any], a0: np.ndarray, b0: np.ndarray, controller: Controller) -> FrozenLoop:
    """The discrete loop of the adaptive ``controller`` with its gains frozen, the scenario's
    actuator, sensor delays and rate, on the law's model of the airframe (:mod:`hfv_control.core.projection`)."""
    h_ns = period_ns(p["control_rate_hz"])
    observer = observer_from_params(p, a0, b0).cfg if controller.uses_observer else None
    return FrozenLoop(p, a0, b0, controller.inversion.k, controller.gain, observer, Actuator.from_params(p, h_ns),
                      actuator_model(p, h_ns))


def box_check(p: Mapping[str, Any], a0: np.ndarray, b0: np.ndarray, controller: Controller) -> BoxCheck:
    """:func:`frozen_loop` at every corner of the adaptive ``controller``'s projection box."""
    if controller.mrac is None:
        raise ValueError(f"law {p['law']!r} does not adapt: it has no projection box")
    return check_box(frozen_loop(p, a0, b0, controller), controller.mrac.theta1_max, controller.mrac.theta2_bounds)


def box_warning(p: Mapping[str, Any], box: BoxCheck) -> str:
    """One line: which corner of ``p``'s projection box is not frozen-stable."""
    return (f"law {p['law']}: the projection box (adaptive.theta1_max, adaptive.theta2_min/max) is not"
            f" frozen-stable with this actuator at {p['control_rate_hz']:g} Hz: at the corner {box.describe()};"
            " the adaptation may drive the loop unstable before it reaches the bound")


def actuator_model(p: Mapping[str, Any], h_ns: int) -> Actuator:
    """The actuator the laws assume (``model.actuator``): the plant's, a custom one, or none."""
    kind = p["model.actuator"]
    if kind == "none":
        return Actuator(0.0, 0.0, h=h_ns * 1e-9)
    return Actuator.from_params(p, h_ns, prefix="model." if kind == "custom" else "")


#: indi.u_source as the kernels take it (hfv_kernels.step.FLOWN, MODEL, COMMAND).
U_SOURCES = ("flown", "model", "command")


def observer_from_params(p: Mapping[str, Any], a0: np.ndarray, b0: np.ndarray) -> SlidingModeObserver:
    return SlidingModeObserver(a0, b0, period_ns(p["control_rate_hz"]) * 1e-9, phi=p["observer.phi"],
                               eps=p["observer.eps"], form=p["observer.form"],
                               switching=p["observer.switching"])


class Law:
    """A complete law: observer (if any) and controller, with ``reset`` and ``step``.

    The observer integrates its model with the elevator the law assumes is flown: its
    commands through :func:`actuator_model` (by default the plant's actuator, the same
    parameters), so that a saturated elevator is not read as a disturbance; the adaptive laws
    hedge their reference model with the same elevator.

    An adaptive law checks its projection box when it is built (:attr:`box`, a
    :class:`~hfv_control.core.projection.BoxCheck`: the whole loop's parameters are needed, the
    observer's and the sensors' too) and warns (:class:`ProjectionWarning`) when the loop frozen
    at one of its corners is unstable: it still flies, since the paper's law with the default
    box (|Theta1_i| <= 1) has such corners even behind an ideal actuator.
    """

    #: the projection box's corners, frozen (None: a law that does not adapt)
    box: BoxCheck | None = None

    def __init__(self, p: Mapping[str, Any], a0: np.ndarray, b0: np.ndarray):
        self.controller = make_controller(p, a0, b0)
        if self.controller.mrac is not None:
            self.box = box_check(p, a0, b0, self.controller)
            if not self.box.stable:
                warnings.warn(ProjectionWarning(box_warning(p, self.box)), stacklevel=2)
        self.needs_qdot = self.controller.needs_qdot
        self.u_source = p["indi.u_source"]
        self.observer = observer_from_params(p, a0, b0) if self.controller.uses_observer else None
        self.actuator = actuator_model(p, period_ns(p["control_rate_hz"]))
        self.dhat = np.zeros((1, 3))
        self.u_model = np.zeros(1)

    def reset(self, x0: np.ndarray) -> None:
        self.controller.reset(x0)
        self.dhat = np.zeros_like(np.atleast_2d(x0), dtype=float)
        self.u_model = np.zeros(self.dhat.shape[0])
        self.actuator.reset(self.dhat.shape[0])
        if self.observer is not None:
            self.observer.reset(x0)

    def step(self, x: np.ndarray, r: np.ndarray, qdot: np.ndarray | None = None,
             u_prev: np.ndarray | None = None) -> np.ndarray:
        """Steps 1-3 of the scheme: returns ``u_k``; ``self.dhat`` holds ``dhat_k``.

        ``qdot`` (N,) is the measured pitch acceleration at ``t_k``, used only by the laws whose
        ``needs_qdot`` is true (see :mod:`.indi` for its timing); ``u_prev`` (N,) the elevator the
        plant flew over the last period (what INDI increments from with ``indi.u_source: flown``).
        """
        if self.observer is not None:
            self.dhat = self.observer.estimate(x)
        if self.needs_qdot:
            before = {"flown": u_prev, "model": self.u_model, "command": None}[self.u_source]
            u = self.controller.step(x, r, self.dhat, qdot, before)
        else:
            u = self.controller.step(x, r, self.dhat)
        self.u_model = self.actuator.fly(u)
        self.controller.hedge(u, self.u_model)
        if self.observer is not None:
            self.observer.update(x, self.u_model)
        return u
