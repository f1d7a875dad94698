"""Controller node: the laws of hfv_control.laws on ``hfv/state`` (+ ``hfv/disturbance_estimate``).

Publishes ``u_k`` on ``hfv/elevator_cmd`` and ``Theta1, Theta2, xm`` on
``hfv/adaptation``. The command comes from the parameters ``theta_c_deg`` ...
or, once one arrives, from ``hfv/reference`` (until a command parameter is set
again). It never publishes a non-finite command: it holds the last good one.
"""
from __future__ import annotations

from typing import Any, Mapping

import numpy as np
from geometry_msgs.msg import Vector3Stamped
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, MultiArrayDimension

from hfv_plant.model import AERO_SPECS, VEHICLE_SPECS

from .laws import Controller, period_ns, reference_from_params
from .observer_node import RATE_SPECS, nominal_model
from .parameters import LAW_SPECS, REFERENCE_SPECS
from .ros_support import (NODE_SPECS, QOS_LOOP, QOS_LOOP_OUT, TOPIC_ADAPTATION, TOPIC_ELEVATOR, TOPIC_ESTIMATE,
                          TOPIC_REFERENCE, TOPIC_STATE, ParamNode, ReadyAnnouncer, finite, parse_vector3_stamped,
                          run_node, set_stamp)

SPECS = VEHICLE_SPECS + AERO_SPECS + RATE_SPECS + REFERENCE_SPECS + LAW_SPECS + NODE_SPECS
ADAPTATION_LABEL = "t,theta1_alpha,theta1_q,theta1_theta,theta2,xm_alpha,xm_q,xm_theta"


def carry_state(new: Controller, old: Controller) -> None:
    """Keep the filter and adaptation states across a retune of the same law."""
    new.delta, new.dhat_prev = old.delta, old.dhat_prev
    if new.mrac is not None and old.mrac is not None:
        new.mrac.theta1, new.mrac.theta2, new.mrac.xm = old.mrac.theta1, old.mrac.theta2, old.mrac.xm


class ControllerNode(ParamNode):
    """Nominal / adaptive / hybrid / paper_literal NDI: publishes u_k on hfv/elevator_cmd."""

    def __init__(self, **kwargs):
        super().__init__("controller", SPECS, **kwargs)
        self.pub_cmd = self.create_publisher(JointState, TOPIC_ELEVATOR, QOS_LOOP_OUT)
        self.pub_adapt = self.create_publisher(Float64MultiArray, TOPIC_ADAPTATION, QOS_LOOP_OUT)
        # raw: see ros_support.parse_vector3_stamped
        self.sub_state = self.create_subscription(Vector3Stamped, TOPIC_STATE, self.on_state, QOS_LOOP, raw=True)
        self.sub_est = self.create_subscription(Vector3Stamped, TOPIC_ESTIMATE, self.on_estimate, QOS_LOOP, raw=True)
        self.create_subscription(Vector3Stamped, TOPIC_REFERENCE, self.on_reference, QOS_LOOP)
        self.ctrl = self.pending
        self.h_ns = period_ns(self.p["control_rate_hz"])
        self.r = reference_from_params(self.p)
        self.states: dict[int, np.ndarray] = {}
        self.estimates: dict[int, np.ndarray] = {}
        self.k_ns = 0
        self.u_good = np.zeros(1)
        self.dhat_latest = np.zeros((1, 3))
        self.zero = np.zeros((1, 3))
        self.msg_cmd = JointState(name=["elevator"], position=[0.0])
        self.msg_adapt = Float64MultiArray()
        self.msg_adapt.layout.dim = [MultiArrayDimension(label=ADAPTATION_LABEL, size=8, stride=8)]
        self.ready = ReadyAnnouncer(self, self.endpoints_matched)

    def endpoints_matched(self) -> bool:
        return (self.sub_state.get_publisher_count() >= 1 and self.pub_cmd.get_subscription_count() >= 1
                and (not self.pending.uses_observer or self.sub_est.get_publisher_count() >= 1))

    # -- parameters -----------------------------------------------------------
    def check_params(self, p: Mapping[str, Any]) -> None:
        a0, b0 = nominal_model(p)
        self.pending = Controller(p, a0, b0)  # raises LawError/ValueError: the set is rejected

    def on_params_changed(self, old: Mapping[str, Any], changed: Mapping[str, Any]) -> None:
        if any(n in changed for n in ("theta_c_deg", "alpha_c_deg", "q_c_deg_s")):
            self.r = reference_from_params(self.p)
        if old["law"] != self.p["law"]:
            self.get_logger().warning(
                f"law switched {old['law']} -> {self.p['law']}: adaptive and observer states reset at the next step")
        else:
            self.get_logger().info(f"controller retuned ({', '.join(changed)}): effective from the next step")

    def _swap_pending(self, x: np.ndarray) -> None:
        if self.pending is self.ctrl:
            return
        if self.pending.spec == self.ctrl.spec:
            carry_state(self.pending, self.ctrl)
        else:
            self.pending.reset(x)
        self.ctrl = self.pending
        self.h_ns = period_ns(self.p["control_rate_hz"])

    # -- inputs ---------------------------------------------------------------
    def on_reference(self, msg: Vector3Stamped) -> None:
        v = msg.vector
        r = np.array([v.x, v.y, v.z])
        if not np.all(np.isfinite(r)):
            self.diag.count("rejected_references", f"rejected non-finite reference {r.tolist()}")
            return
        self.r = r

    def on_state(self, raw: bytes) -> None:
        ns, v = parse_vector3_stamped(raw)
        if ns == 0:
            self.k_ns = 0
            self.states.clear()
            self.estimates = {k: e for k, e in self.estimates.items() if k == 0}
        elif ns < self.k_ns:
            self.diag.count("stale_states", f"dropped stale state stamped {ns * 1e-9:.6f} s")
            return
        if self.p["mode"] == "realtime":
            self.k_ns = ns
        self.states[ns] = np.array([v])
        self.pump()

    def on_estimate(self, raw: bytes) -> None:
        ns, v = parse_vector3_stamped(raw)
        dhat = np.array([v])
        if not finite(v):
            self.diag.count("rejected_estimates", f"rejected non-finite estimate stamped {ns * 1e-9:.6f} s:"
                            " holding the last good one")
            dhat = self.dhat_latest
        self.dhat_latest = dhat
        if self.p["mode"] == "realtime":
            return
        if ns < self.k_ns:
            self.diag.count("stale_estimates", f"dropped stale estimate stamped {ns * 1e-9:.6f} s")
            return
        self.estimates[ns] = dhat
        self.pump()

    # -- stepping -------------------------------------------------------------
    def pump(self) -> None:
        ns = self.k_ns
        x = self.states.get(ns)
        if x is None:
            return
        if self.ctrl.uses_observer:
            if self.p["mode"] == "realtime":
                dhat = self.dhat_latest
            elif ns in self.estimates:
                dhat = self.estimates.pop(ns)
            else:
                return
        else:
            self.estimates.pop(ns, None)
            dhat = self.zero
        del self.states[ns]
        if ns == 0:
            self._swap_pending(x)
            self.ctrl.reset(x)
        else:
            self._swap_pending(x)
        self.step(ns, x, dhat)
        self.k_ns = ns + self.h_ns

    def step(self, ns: int, x: np.ndarray, dhat: np.ndarray) -> None:
        th1, th2, xm = self.ctrl.adaptation()  # Theta_k, xm_k: the values u_k uses
        if finite(x[0]):
            u = self.ctrl.step(x, self.r, dhat)
            if finite(u):
                self.u_good = u
            else:
                self.diag.count("nonfinite_commands", f"law produced a non-finite command at {ns * 1e-9:.6f} s:"
                                " holding the last good one", level=2)
        else:
            self.diag.count("rejected_states", f"rejected non-finite state {x[0].tolist()} stamped"
                            f" {ns * 1e-9:.6f} s: holding the last good command")
        m = self.msg_cmd
        set_stamp(m.header.stamp, ns)
        m.position[0] = float(self.u_good[0])
        self.pub_cmd.publish(m)
        self.msg_adapt.data = [ns * 1e-9, *th1[0].tolist(), float(th2[0]), *xm[0].tolist()]
        self.pub_adapt.publish(self.msg_adapt)


def main(args=None) -> int:
    return run_node(ControllerNode, args)
