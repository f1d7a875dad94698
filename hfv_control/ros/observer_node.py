"""Observer node: the sliding-mode disturbance observer on ``hfv/state`` and ``hfv/elevator_cmd``.

Per step k (docs/design.md section 3): estimate from ``x_k`` (publish ``dhat_k``), then integrate ``z``
with the elevator flown over the period. How inputs are taken is one policy per mode:
:class:`LockstepSteps` matches them by stamp (a state k+1 that arrives before command k
waits in a buffer), :class:`RealtimeSteps` steps on each new state with the plant's report of
the elevator flown for it (waiting for that report, at most until a later state or report).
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
from hfv_ros.params import ParamNode
from hfv_ros.spin import ReadyAnnouncer, ReadyBook, arrival, run_node, warm_in_background
from hfv_ros.timers import wall_timer
from hfv_plant.specs import ACTUATOR_SPECS, LOOP_SPECS, RATE_SPECS

from hfv_control.core.laws import actuator_model, observer_from_params
from hfv_control.core.specs import MODEL_SPECS, NODE_PARAMETERS, OBSERVER_SPECS

SPECS = VEHICLE_SPECS + AERO_SPECS + RATE_SPECS + OBSERVER_SPECS + LOOP_SPECS + ACTUATOR_SPECS + MODEL_SPECS
APPLIED = T.OUTPUTS.index("elevator_applied")


class LockstepSteps:
    """Lockstep: state k, then command k, strictly in step order, matched by stamp."""

    def __init__(self, node: "ObserverNode"):
        self.node = node
        self.states: dict[int, np.ndarray] = {}
        self.cmds: dict[int, float] = {}
        self.awaiting_command = False

    def restart(self, ns: int) -> None:
        self.states.clear()
        self.cmds = {k: u for k, u in self.cmds.items() if k == ns}
        self.awaiting_command = False

    def state(self, ns: int, x: np.ndarray) -> None:
        node = self.node
        if ns < node.k_ns or (ns == node.k_ns and self.awaiting_command):
            node.diag.count("stale_states", f"dropped stale or duplicated state stamped {ns * 1e-9:.6f} s")
            return
        self.states[ns] = x
        self.pump()

    def command(self, ns: int, u: float) -> None:
        node = self.node
        if ns < node.k_ns:
            node.diag.count("stale_commands", f"dropped stale command stamped {ns * 1e-9:.6f} s")
            return
        self.cmds[ns] = u
        self.pump()

    def outputs(self, ns: int, flown: float | None) -> None:
        """Lockstep models the elevator from the commands, as offline does (hfv_control.core.laws.Law)."""

    def pump(self) -> None:
        node = self.node
        while True:
            ns = node.k_ns
            if not self.awaiting_command:
                x = self.states.pop(ns, None)
                if x is None:
                    return
                if ns != node.start_ns:
                    node.swap_pending()
                    node.take_effect(ns)
                node.estimate(ns, x)
                self.awaiting_command = True
            else:
                if ns not in self.cmds:
                    return
                node.obs.update(node.x_cur, node.fly(self.cmds.pop(ns)))
                node.k_ns = ns + node.h_ns
                self.awaiting_command = False


class RealtimeSteps:
    """Realtime: on each state, integrate z with the elevator flown over the last period, then
    estimate. Flown: the plant's report on hfv/outputs stamped with that state when the law
    assumes the plant's actuator (``model.actuator: plant``), else the command the node had when
    the state came, through the actuator model (which runs on every step's command either way,
    so that it is current when a report is missing).

    The plant sends a step's outputs just before its state, but they are two topics, and a loaded
    machine delivers them in either order. So once this plant's reports have been seen (since
    the start or the join), a state whose report has not come yet waits for it: until the report
    (then the step is taken with it), a malformed one, or a later state or report (then the step
    is taken with the model, counted as ``modelled_elevator``); a state whose report cannot come
    any more (a later one is there) does not wait, nor does any once ``model.actuator`` is no longer
    the plant's. The estimate of a waiting state goes out when it is taken: at most a period late
    while the plant flies; if nothing more comes (the plant stopped, its last report lost), after
    :data:`WAIT_LIMIT_S` of wall time, with the model (:meth:`expire`, on a wall timer). Taking the
    step with the model at once was wrong whenever the plant did not fly the command (a rejected
    command held, a late one). A state stamped at or before the last one taken or waiting is
    dropped (``stale_states``)."""

    #: How far ahead of the last state taken a report is kept, in steps (the outputs may run ahead).
    AHEAD_STEPS = 64
    #: The longest a state waits for its report in wall time, in seconds (and at least two
    #: periods): a hundred periods at 1 kHz, when a flying plant would have sent a later state.
    WAIT_LIMIT_S = 0.1

    def __init__(self, node: "ObserverNode"):
        self.node = node
        #: stamp of the outputs -> the elevator flown before it (None: the report was unusable)
        self.reports: dict[int, float | None] = {}
        #: a state whose report has not come: (stamp, state, the latest command when it came)
        self.waiting: tuple[int, np.ndarray, float] | None = None
        self.waiting_since = 0.0  # time.monotonic() when it began to wait
        self.last_ns: int | None = None  # the stamp of the last state taken
        self.reported = False  # this plant's reports seen since the (re)start

    @property
    def reporting(self) -> bool:
        """The law assumes the plant's actuator: the plant's reports are the elevator flown."""
        return self.node.p["model.actuator"] == "plant"

    def restart(self, ns: int) -> None:
        """A new run (``ns`` 0) or a join at ``ns``: the reports of this state and the next ones
        (outputs come just before their state, and may run ahead) are kept, and say this plant
        reports; anything else is another run's."""
        top = ns + self.AHEAD_STEPS * self.node.h_ns
        self.reports = {k: v for k, v in self.reports.items() if ns <= k <= top}
        self.reported = bool(self.reports)
        self.waiting = self.last_ns = None

    def state(self, ns: int, x: np.ndarray) -> None:
        node = self.node
        if not finite(x):
            node.diag.count("rejected_states", f"rejected non-finite state stamped {ns * 1e-9:.6f} s")
            return
        newest = self.waiting[0] if self.waiting is not None else self.last_ns
        if newest is not None and ns <= newest:
            node.diag.count("stale_states", f"dropped stale or duplicated state stamped {ns * 1e-9:.6f} s")
            return
        if self.waiting is not None:  # its report did not come before this state
            self.step(*self.waiting)
        if (ns != node.start_ns and self.reported and self.reporting and ns not in self.reports
                and not any(k > ns for k in self.reports)):  # later ones there: its own is lost (in-order topics)
            self.waiting, self.waiting_since = (ns, x, node.u_latest), time.monotonic()
            return
        self.step(ns, x, node.u_latest)

    def expire(self, now: float) -> None:
        """Take a state that has waited too long (``now``: ``time.monotonic()``) with the model; any
        waiting state once the plant's reports are no longer the elevator flown."""
        if self.waiting is None:
            return
        limit = max(self.WAIT_LIMIT_S, 2e-9 * self.node.h_ns)
        if not self.reporting or now - self.waiting_since >= limit:
            self.step(*self.waiting)

    def step(self, ns: int, x: np.ndarray, u_cmd: float) -> None:
        node = self.node
        self.waiting = None
        self.last_ns = ns
        if ns != node.start_ns:
            node.swap_pending()
            node.take_effect(ns)
            report = self.reports.pop(ns, None) if self.reporting else None
            flown = node.fly(u_cmd)
            if report is not None:
                node.u_flown = flown = np.array([report])
            elif self.reported and self.reporting:
                node.diag.count("modelled_elevator", f"no usable hfv/outputs for the state stamped {ns * 1e-9:.6f} s"
                                " in time: its elevator modelled from the command", log_every=1000)
            node.obs.update(node.x_cur, flown)
        for old in [k for k in self.reports if k <= ns]:
            del self.reports[old]
        node.estimate(ns, x)

    def command(self, ns: int, u: float) -> None:
        """The latest command is kept by the node (for the model when no report comes)."""

    def outputs(self, ns: int, flown: float | None) -> None:
        """The plant's report stamped ``ns`` (``flown`` None: it came malformed). Kept from just
        after the last state taken to :data:`AHEAD_STEPS` beyond it; any report stamped 0 too
        (a new run's first)."""
        if not self.reporting:
            return
        last = self.last_ns
        if ns != 0 and last is not None and not last < ns <= last + self.AHEAD_STEPS * self.node.h_ns:
            return
        self.reports[ns] = flown
        self.reported = True
        if last is None:  # before the first state: the newest are the ones a join will need
            while len(self.reports) > self.AHEAD_STEPS:
                del self.reports[min(self.reports)]
        if self.waiting is not None and self.waiting[0] <= ns:
            self.step(*self.waiting)


class ObserverNode(ParamNode):
    """Sliding-mode disturbance observer: publishes dhat_k on hfv/disturbance_estimate."""

    NODE_NAME = "observer"
    SPECS = SPECS
    KNOWN = NODE_PARAMETERS

    def __init__(self, **kwargs):
        super().__init__(self.NODE_NAME, SPECS, **kwargs)
        self.book = ReadyBook(self)
        self.pub = M.LoopPublisher(self, T.ESTIMATE, gate=self.p["mode"] == "lockstep",
                                   expect=self.book.expected_readers)
        self.sub_state = M.subscription(self, T.STATE, self.on_state, T.LOOP_SUB, raw=True)
        self.sub_cmd = M.subscription(self, T.ELEVATOR_CMD, self.on_command, T.LOOP_SUB, raw=True)
        self.sub_out = M.subscription(self, T.OUTPUTS_TOPIC, self.on_outputs, T.LOOP_SUB, raw=True)
        self.steps = RealtimeSteps(self) if self.p["mode"] == "realtime" else LockstepSteps(self)
        if isinstance(self.steps, RealtimeSteps):  # a report lost at the end of a flight: a bounded wait
            steps = self.steps  # the node's for good (mode is read-only)
            self.wait_timer = wall_timer(self, RealtimeSteps.WAIT_LIMIT_S / 2, lambda: steps.expire(time.monotonic()))
        #: The elevator flown, as the law's actuator model says for the commands (as offline,
        #: hfv_control.core.laws.Law); None = not known yet (joined mid-flight).
        self.u_flown: np.ndarray | None = np.zeros(1)
        self.pending = self.obs = self.build(self.p)
        self.h_ns = period_ns(self.p["control_rate_hz"])
        self.k_ns = 0
        self.start_ns: int | None = None  # the step the observer was reset at: 0, or where it joined
        self.x_cur = np.zeros((1, 3))
        self.dhat = np.zeros((1, 3))
        self.u_latest = 0.0
        self.warmed = warmed = warm_in_background(self, self.warm)
        self.ready = ReadyAnnouncer(self, lambda: self.sub_state.get_publisher_count() >= 1
                                    and self.sub_cmd.get_publisher_count() >= 1
                                    and self.pub.get_subscription_count() >= 1, warmed=warmed)

    def build(self, p: Mapping[str, Any]):
        """The observer of ``p``; the law's actuator model too, keeping the running one's delay line
        and servo state when its shape allows (a retune must not restart the model from rest)."""
        self.actuator = actuator_model(p, period_ns(p["control_rate_hz"])).takes_over(getattr(self, "actuator", None))
        return observer_from_params(p, *nominal_model(p))

    def check_params(self, p: Mapping[str, Any]) -> None:
        observer_from_params(p, *nominal_model(p))  # raises on bad gains: the set is refused

    def warm(self) -> None:
        """The compiled kernels from numba's cache (or compiled) now, before ``ready``."""
        obs, z = observer_from_params(self.p, *nominal_model(self.p)), np.zeros((1, 3))  # not the node's own
        obs.reset(z)
        obs.estimate(z)
        obs.update(z, actuator_model(self.p, self.h_ns).fly(np.zeros(1)))

    def on_params_changed(self, old: Mapping[str, Any], changed: Mapping[str, Any]) -> None:
        self.pending = self.build(self.p)
        self.get_logger().info(f"observer retuned ({', '.join(changed)}): effective from the next step")
        if "model.actuator" in changed and isinstance(self.steps, RealtimeSteps):
            self.steps.expire(time.monotonic())  # off the plant's actuator: a waiting state goes now

    def swap_pending(self) -> None:
        """A retune takes over the running observer's state at the next step."""
        if self.pending is not self.obs:
            self.pending.z, self.pending.ups = self.obs.z, self.obs.ups
            self.obs = self.pending

    # -- inputs ------------------------------------------------------------------------------
    def on_state(self, raw: bytes) -> None:
        ns, v = T.decode_vector3_stamped(raw)
        x = np.array([v])
        what = arrival(self, ns, self.start_ns is not None, self.warmed, finite=finite(x),
                       afresh="the observer starts afresh from this state")
        if what == "backlog":
            return
        if what == "start":
            self.swap_pending()
            self.obs.reset(x)
            self.x_cur = x
            self.start_ns = self.k_ns = ns
            self.u_flown = np.zeros(1) if ns == 0 else None
            self.actuator.reset()
            self.steps.restart(ns)
        self.steps.state(ns, x)

    def on_command(self, raw: bytes) -> None:
        ns, position = T.decode_joint_state(raw)
        u = position[0] if len(position) == 1 else math.nan
        if not (math.isfinite(u) and abs(u) <= T.ABSURD_ELEVATOR_RAD):  # as the plant, which holds the last good one
            self.diag.count("rejected_commands", f"rejected elevator command {list(position)!r}"
                            f" stamped {ns * 1e-9:.6f} s (need one finite value within"
                            f" +-{T.ABSURD_ELEVATOR_RAD:g} rad): using the last good one")
            u = self.u_latest
        self.u_latest = u
        self.steps.command(ns, u)

    def on_outputs(self, raw: bytes) -> None:
        ns, data = T.decode_joint_state(raw)
        if len(data) != len(T.OUTPUTS) or not all(map(math.isfinite, data)):
            self.diag.count("rejected_outputs", f"rejected outputs {list(data)!r}: need {len(T.OUTPUTS)} finite"
                            " values; modelling the elevator from the commands")
            self.steps.outputs(ns, None)
            return
        self.steps.outputs(ns, data[APPLIED])

    # -- the observer ----------------------------------------------------------------------
    def fly(self, u: float) -> np.ndarray:
        """The elevator flown for command ``u``, as the law's model of the actuator says (one step
        of it; joined mid-flight, the model starts at rest at the first command)."""
        if self.u_flown is None:
            self.actuator.reset(at=u)
        self.u_flown = self.actuator.fly(np.array([u]))
        return self.u_flown

    def estimate(self, ns: int, x: np.ndarray) -> None:
        """``dhat_k`` from ``x_k``, published (a non-finite state keeps the last estimate)."""
        if finite(x):
            self.x_cur = x
            self.dhat = self.obs.estimate(x)
        else:
            self.diag.count("rejected_states", f"rejected non-finite state stamped {ns * 1e-9:.6f} s:"
                            " holding the last good estimate")
        self.pub.send(ns, self.dhat[0].tolist())


def main(args=None) -> int:
    return run_node(ObserverNode, args)
