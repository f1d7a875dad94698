"""Controller node: the laws of :mod:`hfv_control.core.laws` on ``hfv/state`` (+ the estimate).

Publishes ``u_k`` on ``hfv/elevator_cmd``, ``Theta1, Theta2, xm`` on ``hfv/adaptation`` and,
latched, the command it tracks on ``hfv/command`` (each time it changes). The command comes
from the parameters ``theta_c_deg`` ... or, once one arrives, from ``hfv/reference`` (until a
command parameter is set again). It never publishes a non-finite command: it holds the last
good one. How inputs are matched to steps is one policy per mode (:class:`LockstepInputs`,
:class:`RealtimeInputs`).
"""
from __future__ import annotations

import math
import time
from typing import Any, Mapping

import numpy as np

from hfv_kernels import finite

from hfv_plant.model import AERO_SPECS, VEHICLE_SPECS, nominal_model
from hfv_plant.plant import period_ns
from hfv_control import topics as T
from hfv_ros import messages as M
from hfv_ros.diagnostics import ERROR
from hfv_ros.params import ParamNode
from hfv_ros.spin import ReadyAnnouncer, ReadyBook, arrival, run_node, warm_in_background
from hfv_ros.timers import wall_timer
from hfv_plant.specs import ACTUATOR_SPECS, LOOP_SPECS, RATE_SPECS

from hfv_control.core.laws import actuator_model, make_controller, reference_from_params
from hfv_control.core.specs import (CONTROLLER_NODE_SPECS, INDI_SPECS, LAW_SPECS, MODEL_SPECS, NODE_PARAMETERS,
                                    REFERENCE_SPECS)

SPECS = (VEHICLE_SPECS + AERO_SPECS + RATE_SPECS + REFERENCE_SPECS + LAW_SPECS + INDI_SPECS + LOOP_SPECS
         + CONTROLLER_NODE_SPECS + ACTUATOR_SPECS + MODEL_SPECS)
QDOT = T.OUTPUTS.index("qdot")
APPLIED = T.OUTPUTS.index("elevator_applied")
CMD_STAMP = T.OUTPUTS.index("elevator_cmd_stamp_s")
COMMAND_PARAMETERS = ("theta_c_deg", "alpha_c_deg", "q_c_deg_s")


def carry_state(new, old) -> None:
    """Keep the filter, increment and adaptation states across a retune of the same law."""
    new.delta, new.dhat_prev = old.delta, old.dhat_prev
    if hasattr(old, "st") and hasattr(new, "st"):  # the incremental (indi) laws: u_prev, filters, started
        new.st = old.st.copy()
    if new.mrac is not None and old.mrac is not None:
        new.mrac.theta1, new.mrac.theta2, new.mrac.xm = old.mrac.theta1, old.mrac.theta2, old.mrac.xm


class LockstepInputs:
    """Lockstep: step k waits for its estimate (if the law uses the observer) and its measured
    outputs (indi laws), matched by stamp; the estimate of one step missing for
    ``estimate_timeout_s`` (wall) makes the law fly on without the observer."""

    def __init__(self, node: "ControllerNode"):
        self.node = node
        self.estimates: dict[int, np.ndarray] = {}
        self.qdots: dict[int, tuple[float, float]] = {}
        self.waiting_since: float | None = None
        self.waiting_for: int | None = None  # the step whose estimate the wait is for

    def restart(self, ns: int) -> None:
        self.estimates = {k: e for k, e in self.estimates.items() if k == ns}
        self.qdots = {k: q for k, q in self.qdots.items() if k == ns}

    def state(self, ns: int) -> None:
        """The state sets nothing more here: steps are taken in order from ``k_ns``."""

    def estimate(self, ns: int, dhat: np.ndarray) -> None:
        node = self.node
        if not node.ctrl.uses_observer:
            return
        if ns < node.k_ns:
            node.diag.count("stale_estimates", f"dropped stale estimate stamped {ns * 1e-9:.6f} s")
            return
        self.estimates[ns] = dhat
        node.pump()

    def measured(self, ns: int, qdot: float, flown: float) -> None:
        if ns >= self.node.k_ns:
            self.qdots[ns] = (qdot, flown)
            self.node.pump()

    def measured_at(self, ns: int) -> tuple[float, float] | None:
        return self.qdots.get(ns)

    def estimate_at(self, ns: int) -> np.ndarray | None:
        return self.estimates.get(ns)

    def discard(self, ns: int) -> None:
        self.estimates.pop(ns, None)
        self.qdots.pop(ns, None)

    def stale_ns(self) -> int:
        return 0

    def reset_wait(self) -> None:
        self.waiting_since = None

    def check_estimate(self) -> None:
        node = self.node
        if node.k_ns in node.states and node.k_ns not in self.estimates:
            now = time.monotonic()
            if self.waiting_since is None or self.waiting_for != node.k_ns:  # a wait for this step
                self.waiting_since, self.waiting_for = now, node.k_ns
            elif now - self.waiting_since > node.p["controller.estimate_timeout_s"]:
                node.fall_back(f"no {T.ESTIMATE.name} stamped {node.k_ns * 1e-9:.6f} s"
                               f" after {now - self.waiting_since:.1f} s")
                self.waiting_since = None
                node.pump()
        else:
            self.waiting_since = None


class RealtimeInputs:
    """Realtime: every state is stepped at once with the latest estimate and outputs; an
    estimate older than ``estimate_stale_steps`` makes the law fly on without the observer."""

    def __init__(self, node: "ControllerNode"):
        self.node = node
        self.latest: tuple[float, float] = (0.0, math.nan)

    def restart(self, ns: int) -> None:
        """Nothing buffered."""

    def state(self, ns: int) -> None:
        self.node.k_ns = ns

    def estimate(self, ns: int, dhat: np.ndarray) -> None:
        """Kept by the node as its latest estimate."""

    def measured(self, ns: int, qdot: float, flown: float) -> None:
        self.latest = (qdot, flown)

    def measured_at(self, ns: int) -> tuple[float, float]:
        return self.latest

    def estimate_at(self, ns: int) -> np.ndarray:
        return self.node.dhat_latest

    def discard(self, ns: int) -> None:
        """Nothing buffered."""

    def stale_ns(self) -> int:
        return self.node.p["controller.estimate_stale_steps"] * self.node.h_ns

    def reset_wait(self) -> None:
        """Staleness is judged by stamps, not by waiting."""

    def check_estimate(self) -> None:
        node = self.node
        if node.estimate_ns >= 0 and node.k_ns - node.estimate_ns > self.stale_ns() > 0:
            node.fall_back(f"the latest estimate is {(node.k_ns - node.estimate_ns) // node.h_ns} steps old")


#: How long the controller waits for an estimate publisher's ready before saying so.
SILENT_WARN_S = 5.0


class ControllerNode(ParamNode):
    """The control laws (NDI, adaptive, hybrid, paper_literal, INDI): publishes u_k on hfv/elevator_cmd."""

    NODE_NAME = "controller"
    SPECS = SPECS
    KNOWN = NODE_PARAMETERS

    def __init__(self, **kwargs):
        super().__init__(self.NODE_NAME, SPECS, **kwargs)
        self.book = ReadyBook(self)  # who announced hfv/ready, reading what
        lockstep = self.p["mode"] == "lockstep"
        self.pub_cmd = M.LoopPublisher(self, T.ELEVATOR_CMD, gate=lockstep, expect=self.book.expected_readers)
        self.pub_adapt = M.LoopPublisher(self, T.ADAPTATION_TOPIC, gate=lockstep, expect=self.book.expected_readers)
        self.pub_command = M.publisher(self, T.COMMAND)
        self.sub_state = M.subscription(self, T.STATE, self.on_state, T.LOOP_SUB, raw=True)
        self.sub_est = M.subscription(self, T.ESTIMATE, self.on_estimate, T.LOOP_SUB, raw=True)
        M.subscription(self, T.REFERENCE, self.on_reference, T.LOOP_SUB)
        # the measured pitch acceleration and the elevator flown, for the incremental laws
        self.sub_out = M.subscription(self, T.OUTPUTS_TOPIC, self.on_outputs, T.LOOP_SUB, raw=True)
        self.inputs = RealtimeInputs(self) if self.p["mode"] == "realtime" else LockstepInputs(self)
        self.fallback = False  # the observer fell silent: flying on without it until it is back
        self.estimate_ns = -1
        wall_timer(self, 0.05, self.check_estimate)
        self.pending = self.ctrl = make_controller(self.p, *nominal_model(self.p))
        self.h_ns = period_ns(self.p["control_rate_hz"])
        self.model = actuator_model(self.p, self.h_ns)  # indi.u_source model: what it assumes is flown
        self.u_model = np.zeros(1)
        self.r = reference_from_params(self.p)
        self.r_published: np.ndarray | None = None
        self.states: dict[int, np.ndarray] = {}
        self.k_ns = 0
        self.start_ns: int | None = None  # the step this node's law was reset at: 0, or where it joined
        #: Joined mid-run, the plant not yet flying our commands: the law restarts at every step
        #: (no adaptation on a loop it does not close; adapting then winds it up and diverges).
        self.awaiting_plant = False
        self.u_good = np.zeros(1)
        self.dhat_latest = np.zeros((1, 3))
        self.zero = np.zeros((1, 3))
        self.msg_command = M.msg_type(T.COMMAND)()
        self.silent_since: float | None = None  # an estimate publisher seen that has not announced ready
        self.told_silent = False
        self.warmed = warm_in_background(self, self.warm)
        self.ready = ReadyAnnouncer(self, self.endpoints_matched, warmed=self.warmed)

    def endpoints_matched(self) -> bool:
        """Ready to fly: the inputs the law needs have publishers, and (a law with the observer)
        every node publishing the estimate has announced ``ready`` itself.

        The plant waits for the controller (``lockstep.wait_for``), not for the observer; so
        the controller's ``ready`` stands for its observer's too. The observer's own endpoints
        having matched is what says it will hear state 0 and command 0: a plant that started
        on the controller's word alone could publish state 0 before its writer had the
        observer's reader, and the observer would join at state 1, a flight that is not the
        offline one."""
        if not (self.sub_state.get_publisher_count() >= 1 and self.pub_cmd.get_subscription_count() >= 1
                and (not self.pending.needs_qdot or self.sub_out.get_publisher_count() >= 1)):
            return False
        if not self.pending.uses_observer:
            return True
        observers = {i.node_name for i in self.get_publishers_info_by_topic(self.sub_est.topic_name)}
        if observers and observers <= self.book.names():
            return True
        silent = sorted(observers - self.book.names())
        if not silent:  # no observer publishes the estimate yet
            return False
        if self.silent_since is None:
            self.silent_since = time.monotonic()
        elif not self.told_silent and time.monotonic() - self.silent_since > SILENT_WARN_S:
            self.told_silent = True
            self.get_logger().warning(
                f"not ready yet: {', '.join(silent)} publish{'es' if len(silent) == 1 else ''}"
                f" {self.sub_est.topic_name}"
                " but never announced hfv/ready (a node standing in for the observer must announce it)")
        return False

    # -- parameters -----------------------------------------------------------------------------
    def check_params(self, p: Mapping[str, Any]) -> None:
        make_controller(p, *nominal_model(p))  # raises LawError/ValueError: the set is refused

    def warm(self) -> None:
        """The compiled kernels from numba's cache (or compiled) now, before ``ready``: one step of
        a throwaway copy of the law."""
        c, z = make_controller(self.p, *nominal_model(self.p)), np.zeros((1, 3))
        c.reset(z)
        if c.needs_qdot:
            c.step(z, self.r, z, np.zeros(1), np.zeros(1))
        else:
            c.step(z, self.r, z)
        c.hedge(np.zeros(1), actuator_model(self.p, self.h_ns).fly(np.zeros(1)))

    def on_params_changed(self, old: Mapping[str, Any], changed: Mapping[str, Any]) -> None:
        self.pending = make_controller(self.p, *nominal_model(self.p))
        self.model = actuator_model(self.p, self.h_ns).takes_over(self.model)
        if any(n in changed for n in COMMAND_PARAMETERS):
            self.r = reference_from_params(self.p)
        if old["law"] != self.p["law"]:
            self.get_logger().warning(
                f"law switched {old['law']} -> {self.p['law']}: adaptive and observer states reset at the next step")
        else:
            self.get_logger().info(f"controller retuned ({', '.join(changed)}): effective from the next step")

    def swap_pending(self, x: np.ndarray) -> None:
        if self.pending is self.ctrl:
            return
        if self.pending.spec == self.ctrl.spec:
            carry_state(self.pending, self.ctrl)
        else:
            self.pending.reset(x)
        self.ctrl = self.pending

    # -- inputs ---------------------------------------------------------------------------------
    def on_reference(self, msg) -> None:
        v = msg.vector
        r = np.array([v.x, v.y, v.z])
        if not finite(r):
            self.diag.count("rejected_references", f"rejected non-finite reference {r.tolist()}")
            return
        self.r = r

    def on_outputs(self, raw: bytes) -> None:
        ns, data = T.decode_joint_state(raw)
        if len(data) != len(T.OUTPUTS) or not all(map(math.isfinite, data)):
            self.diag.count("rejected_outputs", f"rejected outputs {list(data)!r}: need {len(T.OUTPUTS)} finite values")
            return
        cmd_ns = T.seconds_to_ns(data[CMD_STAMP]) if data[CMD_STAMP] >= 0 else -1
        # awaiting_plant is set only with start_ns
        if self.awaiting_plant and self.start_ns is not None and cmd_ns >= 0 and cmd_ns >= self.start_ns:
            self.awaiting_plant = False
            self.get_logger().warning(
                f"the plant flies this controller's commands again (since {data[CMD_STAMP]:.6f} s,"
                f" seen at {ns * 1e-9:.6f} s): the law runs on from here")
        self.inputs.measured(ns, data[QDOT], data[APPLIED])

    def on_state(self, raw: bytes) -> None:
        ns, v = T.decode_vector3_stamped(raw)
        what = arrival(self, ns, self.start_ns is not None, self.warmed, finite=all(map(math.isfinite, v)),
                       afresh="the law starts afresh from this state")  # MRAC's reference model xm = x
        if what == "backlog":
            return
        if what == "start":
            self.start_ns = self.k_ns = ns
            self.awaiting_plant = ns > 0
            if self.estimate_ns > ns:  # from an earlier run: not an estimate of this one
                self.estimate_ns, self.dhat_latest = -1, np.zeros((1, 3))
            self.states.clear()
            self.inputs.restart(ns)
            if self.fallback:
                self.get_logger().info("new run: using the observer again")
            self.fallback = False
        elif ns < self.k_ns:
            self.diag.count("stale_states", f"dropped stale state stamped {ns * 1e-9:.6f} s")
            return
        self.inputs.state(ns)
        self.states[ns] = np.array([v])
        self.pump()

    def on_estimate(self, raw: bytes) -> None:
        ns, v = T.decode_vector3_stamped(raw)
        dhat = np.array([v])
        if not finite(dhat):
            self.diag.count("rejected_estimates", f"rejected non-finite estimate stamped {ns * 1e-9:.6f} s:"
                            " holding the last good one")
            dhat = self.dhat_latest
        self.dhat_latest = dhat
        self.estimate_ns = max(self.estimate_ns, ns)
        if self.fallback and self.ctrl.uses_observer and ns >= self.k_ns - self.inputs.stale_ns():
            self.resume(ns, dhat)
        self.inputs.estimate(ns, dhat)

    # -- the observer falling silent ------------------------------------------------------------
    def fall_back(self, why: str) -> None:
        """Fly on without the observer's estimate (dhat = 0): hybrid becomes adaptive."""
        self.fallback = True
        self.ctrl.restart_dhat_rate(np.zeros_like(self.ctrl.dhat_prev))  # no kick from dhat -> 0
        self.diag.count("observer_lost", f"{why}: falling back to law '{self.p['law']}' without the observer"
                        " (dhat = 0) until it is back", level=ERROR, log_every=1)

    def resume(self, ns: int, dhat: np.ndarray) -> None:
        """The observer is back (restarted, or it was only late): use its estimate again."""
        self.fallback = False
        self.ctrl.restart_dhat_rate(dhat)  # no kick from 0 -> dhat
        self.diag.count("observer_rejoined", f"{T.ESTIMATE.name} is back at {ns * 1e-9:.6f} s:"
                        f" law '{self.p['law']}' uses the observer again", log_every=1)

    def check_estimate(self) -> None:
        if self.fallback or not self.ctrl.uses_observer:
            self.inputs.reset_wait()
            return
        self.inputs.check_estimate()

    # -- stepping -------------------------------------------------------------------------------
    def pump(self) -> None:
        ns = self.k_ns
        x = self.states.get(ns)
        if x is None:
            return
        measured = self.inputs.measured_at(ns) if self.ctrl.needs_qdot else None
        if self.ctrl.needs_qdot and measured is None:
            return
        dhat = self.inputs.estimate_at(ns) if self.ctrl.uses_observer and not self.fallback else self.zero
        if dhat is None:
            return
        self.inputs.discard(ns)
        del self.states[ns]
        self.swap_pending(x)
        self.take_effect(ns)
        if ns == self.start_ns or self.awaiting_plant:
            self.ctrl.reset(x)
            self.u_model = np.zeros(1)
            self.model.reset()
            if ns > 0:  # joining: the estimate is already there, no derivative kick from 0 -> dhat
                self.ctrl.restart_dhat_rate(dhat)
        self.step(ns, x, dhat, measured)
        self.k_ns = ns + self.h_ns

    def step(self, ns: int, x: np.ndarray, dhat: np.ndarray, measured: tuple[float, float] | None) -> None:
        """``u_k``; ``measured`` = (qdot at t_k, the elevator flown before it) for the indi laws."""
        th1, th2, xm = self.ctrl.adaptation()  # Theta_k, xm_k: the values u_k uses
        if finite(x):
            if self.ctrl.needs_qdot:
                assert measured is not None  # on_state steps an indi law only once its qdot is in
                qdot, flown = measured
                source = self.p["indi.u_source"]
                before = (None if source == "command" or (source == "flown" and math.isnan(flown)) else
                          np.array([flown]) if source == "flown" else self.u_model)
                u = self.ctrl.step(x, self.r, dhat, np.array([qdot]), before)
            else:
                u = self.ctrl.step(x, self.r, dhat)
            if finite(u):
                self.u_good = u
                self.u_model = self.model.fly(u)
                self.ctrl.hedge(u, self.u_model)
            else:
                self.diag.count("nonfinite_commands", f"law produced a non-finite command at {ns * 1e-9:.6f} s:"
                                " holding the last good one", level=ERROR)
        else:
            self.diag.count("rejected_states", f"rejected non-finite state {x[0].tolist()} stamped"
                            f" {ns * 1e-9:.6f} s: holding the last good command")
        if self.r_published is None or not np.array_equal(self.r, self.r_published):
            self.r_published = self.r.copy()
            self.pub_command.publish(M.fill_vector3(self.msg_command, ns, self.r))
        self.pub_cmd.send(ns, (float(self.u_good[0]),))
        self.pub_adapt.send(ns, (*th1[0].tolist(), float(th2[0]), *xm[0].tolist()))


def main(args=None) -> int:
    return run_node(ControllerNode, args)
