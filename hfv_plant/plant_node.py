"""Plant node: owns simulation time and integrates the truth model.

Lockstep: publish ``x_k`` (stamped ``t_k``), wait for ``u_k`` and ``d_k`` with that stamp,
integrate to ``t_{k+1}``, repeat. Realtime: step on absolute deadlines of the monotonic clock
(:class:`hfv_ros.pacing.Pacer`, a thread of its own) with the latest inputs held, and
measure the loop (tick lateness, input latency, late inputs, the achieved rate): a flight that
misses ``realtime.*``'s thresholds ends ``realtime_missed``, not ``completed``. How inputs are
taken is one policy object per mode (:class:`LockstepInputs`, :class:`RealtimeInputs`); the
stepping itself is the same.

One flight per graph, one law per flight: before its first step, and while it flies, the plant
checks that no other plant publishes its state topic (the same namespace on the same domain
would answer each other's steps) and that each loop topic has one publishing node (a second
controller left running would fly a mix of two laws), and refuses or stops with a message
naming the nodes. A flight whose theta leaves the command by more than
``hfv_plant.metrics.DIVERGED_RAD`` has departed: the plant ends it there, ``diverged``.
"""
from __future__ import annotations

import json
import threading
import time
import traceback
from array import array
from typing import Any, Mapping

import numpy as np

from hfv_kernels import finite
from rclpy.duration import Duration
from rclpy.task import Future
from std_msgs.msg import String
from geometry_msgs.msg import Vector3Stamped

from hfv_plant import metrics
from hfv_plant.actuator import Actuator
from hfv_plant.model import AERO_SPECS, VEHICLE_SPECS, outputs
from hfv_plant.plant import PlantStepper, build_plant, period_ns, step_count
from hfv_plant import topics as T
from hfv_ros import messages as M
from hfv_ros.diagnostics import ERROR, OK, WARN
from hfv_ros.environment import domain_id
from hfv_ros.pacing import Pacer, percentiles_us
from hfv_ros.params import ParamNode
from hfv_ros.spin import ReadyBook, ready_message, run_node, warm_in_background
from hfv_ros.timers import wall_timer
from hfv_plant.sensors import SENSOR_SPECS, Sensors
from hfv_plant.specs import ACTUATOR_SPECS, LOOP_SPECS, PLANT_NODE_SPECS, RUN_SPECS, UNCERTAINTY_SPECS

SPECS = (VEHICLE_SPECS + AERO_SPECS + UNCERTAINTY_SPECS + RUN_SPECS + LOOP_SPECS + ACTUATOR_SPECS + SENSOR_SPECS
         + PLANT_NODE_SPECS)
#: Realtime health on /diagnostics: an achieved rate below this share of the target, or late
#: inputs in more than this share of a diagnostics period's steps, is an ERROR (a shortfall
#: against the flight's own thresholds, realtime.*, is a WARN).
RATE_ERROR_SHARE = 0.9
LATE_ERROR_SHARE = 0.1
#: The loop topics the plant checks and how many nodes must publish each: one (the controller's,
#: the injector's), at most one (the estimate: a law without the observer flies without one).
ONE_PUBLISHER = ((T.ELEVATOR_CMD, 1), (T.DISTURBANCE, 1), (T.ESTIMATE, 0))
#: Realtime: how many of the last states' send times are kept, to time the inputs answering them.
SENT_RING = 4096
#: How long a plant that refused to fly (a clash) stays in the graph, so that the other
#: plant surely sees it and stops too.
CONFLICT_LINGER_S = 3.0
#: How long a clash other than a second plant is watched before it is acted on, for discovery to
#: show its cause (a second flight's plant after its injector).
CLASH_SETTLE_S = 0.5
INPUTS = (T.ELEVATOR_CMD.name, T.DISTURBANCE.name)


def _short(topic: str) -> str:
    return topic.replace("hfv/", "")


class _HeldInputs:
    """What both input policies share: the inputs held at their last value (``held``)."""

    plant: PlantNode
    held: set[str]

    def rejoined(self, topic: str) -> None:
        if topic in self.held:
            self.held.discard(topic)
            self.plant.diag.count("rejoined_" + _short(topic), f"{topic} is published again at step"
                                  f" {self.plant.k}: no longer held", log_every=1)


class LockstepInputs(_HeldInputs):
    """Lockstep: inputs are buffered by stamp; step k is taken once ``u_k`` and ``d_k`` are in.

    An input stamped before the current step is stale and dropped. One later than
    ``step_timeout_s`` (wall) ends the flight or, with ``lockstep.on_timeout: hold``, is held
    until its publisher is back.
    """

    def __init__(self, plant: "PlantNode"):
        self.plant = plant
        self.cmd: dict[int, tuple[float, int]] = {}
        self.dist: dict[int, np.ndarray] = {}
        self.held: set[str] = set()
        self.ever_held: set[str] = set()  # its late inputs may come after the plant went on

    def accept(self, topic: str, ns: int) -> bool:
        """An input for the current step or a later one. One for a step already taken, or a second
        one for a step, on a topic never held, has a second publisher behind it (in lockstep every
        publisher answers every state): the flight ends, a conflict naming them."""
        now_ns = self.plant.k * self.plant.h_ns
        again = ns in (self.cmd if topic == T.ELEVATOR_CMD.name else self.dist)
        if ns < now_ns or again:
            if topic not in self.ever_held:
                twins = self.plant.second_publisher(topic)
                if twins is not None:
                    self.plant.halt_for_conflict(twins)
                    return False
            self.plant.diag.count("stale_" + _short(topic), f"dropped {'stale' if not again else 'repeated'} {topic}"
                                  f" stamped {ns * 1e-9:.6f} s (now at {now_ns * 1e-9:.6f} s)")
            return False
        return True

    def command(self, ns: int, value: float, src: int) -> None:
        self.cmd[ns] = (value, src)
        self.plant.advance()

    def disturbance(self, ns: int, d: np.ndarray) -> None:
        self.dist[ns] = d
        self.plant.advance()

    def take(self) -> tuple[tuple[float, int], np.ndarray] | None:
        """The inputs of the current step, or None while one is missing."""
        pl = self.plant
        ns = pl.k * pl.h_ns
        if T.ELEVATOR_CMD.name in self.held:
            self.cmd.setdefault(ns, (float(pl.u_last[0]), pl.u_src_ns))
        if T.DISTURBANCE.name in self.held:
            self.dist.setdefault(ns, pl.d_last)
        if ns not in self.cmd or ns not in self.dist:
            return None
        return self.cmd.pop(ns), self.dist.pop(ns)

    def watchdog(self) -> None:
        pl = self.plant
        late = time.monotonic() - pl.progress_wall
        if late < pl.p["step_timeout_s"]:
            return
        ns = pl.k * pl.h_ns
        missing = [t for t, buf in ((T.ELEVATOR_CMD.name, self.cmd), (T.DISTURBANCE.name, self.dist))
                   if ns not in buf]
        msg = f"lockstep timeout: no {' or '.join(missing)} stamped {ns * 1e-9:.6f} s after {late:.1f} s"
        pl.diag.count("timeouts", msg, level=ERROR)
        if pl.p["lockstep.on_timeout"] == "hold":
            self.held.update(missing)
            self.ever_held.update(missing)
            pl.get_logger().warning(f"holding the last {' and '.join(missing)} until it is published again")
            pl.advance()
        else:
            pl.finish("timeout", msg)

    def level(self) -> tuple[int, str]:
        return OK, ""

    def report(self) -> dict:
        return {}


class RealtimeInputs(_HeldInputs):
    """Realtime: the newest input wins however late it is, and is held until the next one.

    Only an input older than the last accepted on its topic is dropped. A step flown with an
    input older than the state it answers (a command or disturbance stamped before ``t_k`` for
    the step from ``t_k``) is *late*, counted per topic and per step; an input silent for
    ``step_timeout_s`` (wall) is reported as held, and its return too. Each input's latency is
    its arrival less the wall time its state was published.
    """

    def __init__(self, plant: "PlantNode"):
        self.plant = plant
        self.latest: dict[str, int] = {}
        self.heard = {t: time.monotonic() for t in INPUTS}
        self.late = {t: 0 for t in INPUTS}  # steps flown with this input late
        self.late_steps = 0  # steps flown with any input late
        self.steps = 0  # steps flown (a departing one too: it counts among the late ones if its input was)
        self.first_late: list[int] = []  # the first few of them (where in the flight lateness starts)
        self.latency_ns = {t: array("q") for t in INPUTS}  # each input's, from its state's sending
        self.held: set[str] = set()
        self._window = (0, 0, 0, time.monotonic())  # steps, late steps, ticks, wall at the last look
        self.last: tuple[int, str] = (OK, "")

    def accept(self, topic: str, ns: int) -> bool:
        if ns < self.latest.get(topic, -1):
            self.plant.diag.count("stale_" + _short(topic), f"dropped out-of-order {topic} stamped {ns * 1e-9:.6f} s")
            return False
        now = time.monotonic_ns()
        first = ns > self.latest.get(topic, -1)
        self.latest[topic] = ns
        self.heard[topic] = now * 1e-9
        k = ns // self.plant.h_ns
        slot = k % SENT_RING
        if first and self.plant.sent_k[slot] == k:
            self.latency_ns[topic].append(now - int(self.plant.sent_ns[slot]))
        return True

    def command(self, ns: int, value: float, src: int) -> None:
        self.plant.u_last, self.plant.u_src_ns = np.array([value]), src

    def disturbance(self, ns: int, d: np.ndarray) -> None:
        self.plant.d_last, self.plant.d_src_ns = d, ns

    def step(self, k: int) -> None:
        """The step from ``t_k`` is about to be flown with the inputs held: count the late ones."""
        pl = self.plant
        now_ns = k * pl.h_ns
        late = False
        for topic, src in ((T.ELEVATOR_CMD.name, pl.u_src_ns), (T.DISTURBANCE.name, pl.d_src_ns)):
            if src < now_ns:
                self.late[topic] += 1
                late = True
        self.steps += 1
        self.late_steps += late
        if late and len(self.first_late) < 5:
            self.first_late.append(k)

    def watchdog(self) -> None:
        pl = self.plant
        now = time.monotonic()
        for topic in INPUTS:
            silent = now - self.heard[topic]
            if topic in self.held or silent < pl.p["step_timeout_s"]:
                continue
            self.held.add(topic)
            pl.diag.count("silent_" + _short(topic), f"no {topic} for {silent:.1f} s (step {pl.k}): holding the"
                          " last one until it is published again", level=ERROR, log_every=1)

    def level(self) -> tuple[int, str]:
        """Over the last diagnostics period: WARN for an achieved rate or a share of late steps
        short of the flight's thresholds (realtime.*); ERROR past :data:`LATE_ERROR_SHARE` /
        :data:`RATE_ERROR_SHARE`."""
        pl = self.plant
        pacer = pl.pacer
        steps0, late0, ticks0, wall0 = self._window
        now = time.monotonic()
        ticks = pacer.ticks if pacer is not None else 0
        steps = pl.k - steps0
        if now - wall0 <= 0 or steps <= 0:  # no step since the last look (not started, or over)
            return self.last
        late = self.late_steps - late0
        self._window = (pl.k, self.late_steps, ticks, now)
        target = pl.target_rate_hz()
        rate = (ticks - ticks0) / (now - wall0)
        share = late / steps
        level = OK
        if rate < pl.p["realtime.min_rate_pct"] / 100.0 * target or share > pl.p["realtime.max_late_pct"] / 100.0:
            level = WARN
        if rate < RATE_ERROR_SHARE * target or share > LATE_ERROR_SHARE:
            level = ERROR
        self.last = (level, "" if level == OK else f"realtime: {rate:.0f} Hz of {target:.0f} Hz over the last"
                     f" period" + (f"; {late} of {steps} steps flown with a late input" if late else ""))
        return self.last

    def report(self) -> dict:
        """The flight's realtime figures and whether they meet its thresholds (``met``, and
        what ``missed`` them)."""
        pl, pacer = self.plant, self.plant.pacer
        p = pl.p
        steps = max(self.steps, 1)
        rate = pacer.achieved_rate_hz() if pacer is not None else None
        lateness = pacer.lateness_us() if pacer is not None else percentiles_us(np.empty(0))
        target = pl.target_rate_hz()
        late_pct = 100.0 * self.late_steps / steps
        missed = []
        if rate is None or rate < p["realtime.min_rate_pct"] / 100.0 * target:
            missed.append(f"achieved {rate or 0:.1f} Hz, below {p['realtime.min_rate_pct']:g} % of {target:g} Hz")
        if late_pct > p["realtime.max_late_pct"]:
            missed.append(f"{self.late_steps} of {steps} steps ({late_pct:.2f} %) flown with a late input, more than"
                          f" {p['realtime.max_late_pct']:g} %")
        if lateness["max"] is not None and lateness["max"] > 1e3 * p["realtime.max_overrun_ms"]:
            missed.append(f"a tick {lateness['max'] * 1e-3:.2f} ms late, more than {p['realtime.max_overrun_ms']:g} ms")
        return {"realtime": {
            "control_rate_hz": 1e9 / pl.h_ns, "speed": p["realtime.speed"], "target_rate_hz": target,
            "achieved_rate_hz": rate, "tick_lateness_us": lateness, "overruns": pacer.overruns if pacer else 0,
            "late_steps": self.late_steps, "late_steps_pct": late_pct,
            "late_inputs": {_short(t): n for t, n in self.late.items()},
            # copies: the executor's thread appends to them as inputs come, and this may run in the loop's
            "input_latency_us": {_short(t): percentiles_us(np.frombuffer(v[:], dtype=np.int64))
                                 for t, v in self.latency_ns.items()},
            "first_late_steps": list(self.first_late),
            "scheduling": pacer.scheduling if pacer else "",
            "thresholds": {"min_rate_pct": p["realtime.min_rate_pct"], "max_late_pct": p["realtime.max_late_pct"],
                           "max_overrun_ms": p["realtime.max_overrun_ms"]},
            "met": not missed, "missed": missed}}


class PlantNode(ParamNode):
    """The truth plant: publishes /clock, state and outputs; integrates commanded elevator + disturbance."""

    NODE_NAME = "plant"
    SPECS = SPECS
    # set by start(), for each flight (rebuild() looks for theta: none before the first)
    theta: np.ndarray
    u_last: np.ndarray
    u_src_ns: int
    d_last: np.ndarray
    d_src_ns: int

    def __init__(self, **kwargs):
        super().__init__(self.NODE_NAME, SPECS, **kwargs)
        self.book = ReadyBook(self)  # who announced hfv/ready, reading what
        self.clash_since: float | None = None  # a clash seen since (settled_clash)
        self.clash_named: str | None = None
        self.halted = False  # a conflict seen: no step more (halt_for_conflict)

        def expect(topic: str) -> set[str]:  # the plant's flight waited for those it heard
            return self.book.readers_among(topic, self.p["lockstep.wait_for"])
        self.pub_state = M.LoopPublisher(self, T.STATE, expect=expect)
        #: the truth, published while the sensors are not ideal (else hfv/state is the truth)
        self.pub_true = M.LoopPublisher(self, T.STATE_TRUE, expect=expect)
        self.pub_out = M.LoopPublisher(self, T.OUTPUTS_TOPIC, expect=expect)
        self.pub_ready = M.publisher(self, T.READY)
        self.pub_clock = (M.publisher(self, T.CLOCK)
                          if self.p["publish_clock"] else None)
        self.pub_done = M.publisher(self, T.DONE)
        self.sensors = Sensors(self.p)
        self.sub_cmd = M.subscription(self, T.ELEVATOR_CMD, self.on_command, T.LOOP_SUB, raw=True)
        self.sub_dist = M.subscription(self, T.DISTURBANCE, self.on_disturbance, T.LOOP_SUB, raw=True)
        M.subscription(self, T.COMMAND, self.on_tracked_command, T.LATCHED_SUB)
        self.finished = Future()
        self.exit_code = 0
        self.running = False
        self.reference: np.ndarray | None = None  # the command the controller tracks (hfv/command)
        self._msg_clock = M.msg_type(T.CLOCK)()
        #: the stepping and the inputs: the realtime loop steps in a thread of its own
        self.lock = threading.RLock()
        self.pacer: Pacer | None = None
        self.k = 0
        self.rebuild()
        #: when the last SENT_RING states went out (monotonic ns), by step modulo the ring
        self.sent_k, self.sent_ns = np.full(SENT_RING, -1, dtype=np.int64), np.zeros(SENT_RING, dtype=np.int64)
        self.inputs = RealtimeInputs(self) if self.p["mode"] == "realtime" else LockstepInputs(self)
        self.diag.level_of = self.inputs.level
        self.start_timer = wall_timer(self, 0.02, self.maybe_start)
        self.watchdog = wall_timer(self, min(0.25, self.p["step_timeout_s"] / 4), self.check)
        self.pace_timer = None
        self.warmed = warm_in_background(self, self.warm)

    def warm(self) -> None:
        """Take the compiled kernels from numba's cache (or compile them) before the first step,
        not at it (a cold cache would outlast step_timeout_s)."""
        z = np.zeros((1, 3))
        self.stepper.step(z, np.zeros(1), z)
        outputs(z, np.zeros(1), z, self.model.a, self.model.b, self.model.vehicle)
        Actuator.from_params(self.p, self.h_ns).fly(np.zeros(1))
        Sensors(dict(self.p, **{"sensor.qdot_noise_std": 1.0})).measure(0, z, 0.0)
        metrics.channel_metrics(np.zeros(2), np.zeros(2), 0.0)

    # -- model -------------------------------------------------------------------------------
    def rebuild(self) -> None:
        p = self.p
        self.model = build_plant(p)
        self.stepper = PlantStepper(self.model, p)
        self.h_ns = period_ns(p["control_rate_hz"])
        self.n_steps = step_count(p)
        self.actuator = Actuator.from_params(p, self.h_ns).takes_over(getattr(self, "actuator", None))
        sensors = Sensors(p)
        if getattr(self, "sensors", None) is not None and sensors.state.shape == self.sensors.state.shape:
            sensors.state = self.sensors.state  # new noise or bias from the next step, the history kept
        self.sensors = sensors
        if getattr(self, "theta", None) is not None and len(self.theta) != self.n_steps + 1:  # duration_s retuned
            theta = np.full(self.n_steps + 1, np.nan)
            keep = min(len(theta), len(self.theta))
            theta[:keep] = self.theta[:keep]
            self.theta = theta
        self.dirty = False

    def check_params(self, p: Mapping[str, Any]) -> None:
        PlantStepper(build_plant(p), p)  # raises on parameters that give no usable model: refused

    def on_params_changed(self, old: Mapping[str, Any], changed: Mapping[str, Any]) -> None:
        self.dirty = True
        self.get_logger().info(f"parameters changed ({', '.join(changed)}): effective from the next step")

    # -- start -------------------------------------------------------------------------------
    def on_tracked_command(self, msg: Vector3Stamped) -> None:
        v = msg.vector
        self.reference = np.array([v.x, v.y, v.z])

    def endpoints_matched(self) -> bool:
        """The inputs have publishers, and every node answering the states (publishing the
        command, the disturbance or the estimate: each reads ``hfv/state``) has its state
        reader in this node's graph. The state's writer holds its first message until it has
        matched every reader the graph knows (:class:`~hfv_ros.messages.LoopPublisher`),
        so with both, state 0 reaches each of them: a node's own ``ready`` says only that its
        reader has matched our writer, not that our side knows its reader yet."""
        if not (self.pub_state.get_subscription_count() >= 2 and self.sub_cmd.get_publisher_count() >= 1
                and self.sub_dist.get_publisher_count() >= 1):
            return False
        readers = {i.node_name for i in self.get_subscriptions_info_by_topic(self.pub_state.topic_name)}
        answering = {i.node_name for t in (T.ELEVATOR_CMD, T.DISTURBANCE, T.ESTIMATE)
                     for i in self.get_publishers_info_by_topic(t.name)}
        return answering <= readers

    def clash(self) -> str | None:
        """Another plant in this graph, or a loop topic published by more than one node (a
        leftover controller would fly a mix of two laws): the message saying so, or None."""
        topics = [self.pub_state.topic_name] + ([self.pub_clock.topic_name] if self.pub_clock is not None else [])
        for topic in topics:
            others = self.count_publishers(topic) - 1
            if others > 0:
                fix = ("set publish_clock:=false on all plants but one" if topic == T.CLOCK.name else
                       "give each flight its own ROS_DOMAIN_ID, or a namespace (--ros-args -r __ns:=/veh2)")
                return (f"another plant publishes {topic} on ROS domain {domain_id()}: two flights in one graph"
                        f" would answer each other's steps; {fix}")
        for topic, _ in ONE_PUBLISHER:
            nodes = self.publishing_nodes(topic)
            if len(nodes) > 1:
                return (f"{len(nodes)} nodes publish {self.resolve_topic_name(topic.name)}: {', '.join(nodes)};"
                        f" a flight takes each input from one node: stop the others, or give them their own namespace"
                        f" or ROS_DOMAIN_ID")
        return None

    def settled_clash(self) -> str | None:
        """:meth:`clash` once it has held for :data:`CLASH_SETTLE_S` (at once for another
        plant): discovery names a second flight's nodes one by one, and its plant may show
        after its disturbance injector; the refusal then names the cause, not a symptom."""
        clash = self.clash()
        now = time.monotonic()
        if clash is None:
            self.clash_since = None
            return None
        if self.clash_since is None:
            self.clash_since = now
        if clash.startswith("another plant") or now - self.clash_since >= CLASH_SETTLE_S:
            self.clash_named = clash
            return clash
        return None

    def publishers_of(self, name: str) -> list[str]:
        """The fully qualified node names of ``name``'s publishers, one per endpoint, leaving out
        those whose node discovery has not named yet (rmw says ``_NODE_NAME_UNKNOWN_`` for a
        moment: the check runs again in a quarter of a second)."""
        infos = self.get_publishers_info_by_topic(self.resolve_topic_name(name))
        return sorted(i.node_namespace.rstrip("/") + "/" + i.node_name for i in infos
                      if not i.node_name.startswith("_NODE_NAME_UNKNOWN"))

    def publishing_nodes(self, topic) -> list[str]:
        """The nodes publishing ``topic`` (a node that was killed and started again counts once:
        DDS keeps a dead node's endpoints until its lease ends)."""
        return sorted(set(self.publishers_of(topic.name)))

    def second_publisher(self, topic: str) -> str | None:
        """Said when an input came twice for one step: the message naming the topic's publishers
        when there is more than one (same-named twins included), else None (nothing to name)."""
        names = self.publishers_of(topic)
        if len(names) < 2:
            return None
        return (f"{len(names)} publishers answer the steps on {self.resolve_topic_name(topic)} ({', '.join(names)}):"
                f" a flight takes each input from one node: stop the others, or give them their own namespace or"
                f" ROS_DOMAIN_ID")

    def target_rate_hz(self) -> float:
        """The steps a wall second a realtime flight should take: the rate times ``realtime.speed``."""
        return 1e9 / self.h_ns * self.p["realtime.speed"]

    def maybe_start(self) -> None:
        if self.running or not self.p["autostart"] or self.finished.done():
            return
        if self.settled_clash() is not None:  # refuse now: the other plant may leave before we are ready
            self.start()
            return
        waiting = [n for n in self.p["lockstep.wait_for"] if n not in self.book.heard]
        if waiting or not self.warmed.is_set() or not self.endpoints_matched():
            return
        self.start()

    def start(self) -> None:
        """Reset to ``x_0`` and publish step 0 (unless another plant is in the graph)."""
        self.start_timer.cancel()
        if self.dirty:
            self.rebuild()
        self.take_effect(0)
        self.k = 0
        self.x = np.array([self.p["x0"]], dtype=float)
        self.theta = np.full(self.n_steps + 1, np.nan)  # the truth's theta, for the end-of-flight line
        self.sent_k[:] = -1
        self.pacer = None
        self.u_last = np.zeros(1)
        self.u_applied = np.zeros(1)
        self.u_src_ns = -1  # stamp of the command held in u_last (-1: none received yet)
        self.d_src_ns = -1  # ... and of the disturbance in d_last
        self.u_applied_src_ns = -1  # ... and of the one integrated over the last period
        self.d_last = np.zeros((1, 3))
        self.actuator.reset()
        self.sensors = Sensors(self.p)
        self.saturated = 0
        self.inputs = RealtimeInputs(self) if self.p["mode"] == "realtime" else LockstepInputs(self)
        self.diag.level_of = self.inputs.level
        self.running = True
        clash = self.clash()
        if clash is not None:
            self.finish("conflict", self.clash_named or clash)
            return
        self.get_logger().info(
            f"flight starts: {self.n_steps} steps of {self.h_ns} ns, Iy/Iy0 = {self.model.iy_ratio:.4f},"
            f" mode {self.p['mode']}" + (f" at {self.p['realtime.speed']:g} x real time"
                                         if self.p["mode"] == "realtime" else ""))
        if self.p["mode"] == "realtime":  # the loop's thread first, so that its scheduling is said now
            self.pacer = Pacer(int(round(self.h_ns / self.p["realtime.speed"])), self.realtime_step,
                               priority=self.p["realtime.priority"], cpu=self.p["realtime.cpu"],
                               name="plant-realtime", on_error=self.loop_failed)
            self.get_logger().info(f"realtime loop: {self.target_rate_hz():g} steps a second, {self.pacer.prepare()}")
        # Whom this flight waited for: the others' writers hold their first message until those
        # reading it show in their graph (ReadyBook.expected_readers).
        self.pub_ready.publish(ready_message(self, self.book.heard_among(self.p["lockstep.wait_for"])))
        self.publish_step(np.zeros(1), np.zeros((1, 3)))
        if self.pacer is not None:
            self.pace_timer = wall_timer(self, 0.001, self.start_pacing)
            self.start_pacing()

    def start_pacing(self) -> None:
        """Realtime: the loop's clock starts once state 0 has gone out (its publishers hold a first
        message until they have matched every reader the graph knows and those the flight waited
        for, at most 2 s and 10 s)."""
        if self.pace_timer is None or any(pub.held for pub in (self.pub_state, self.pub_out, self.pub_true)):
            return
        assert self.pacer is not None  # start() sets pace_timer only beside a pacer
        self.pace_timer.cancel()
        self.pace_timer = None
        self.sent_ns[0] = time.monotonic_ns()  # the loop's time 0
        self.pacer.go()

    # -- inputs ------------------------------------------------------------------------------
    def on_command(self, raw: bytes) -> None:
        ns, position = T.decode_joint_state(raw)
        with self.lock:
            self._command(ns, position)

    def _command(self, ns: int, position) -> None:
        if not self.running or not self.inputs.accept(T.ELEVATOR_CMD.name, ns):
            return
        self.inputs.rejoined(T.ELEVATOR_CMD.name)
        good = len(position) == 1 and np.isfinite(position[0]) and abs(position[0]) <= T.ABSURD_ELEVATOR_RAD
        if not good:
            self.diag.count("rejected_commands", f"rejected elevator command {list(position)!r} stamped"
                            f" {ns * 1e-9:.6f} s (need one finite value within +-{T.ABSURD_ELEVATOR_RAD:g} rad):"
                            " holding the last good one")
        value = position[0] if good else float(self.u_last[0])
        self.inputs.command(ns, value, ns if good else self.u_src_ns)  # the stamp of the command the value came from

    def on_disturbance(self, raw: bytes) -> None:
        ns, v = T.decode_vector3_stamped(raw)
        with self.lock:
            self._disturbance(ns, v)

    def _disturbance(self, ns: int, v) -> None:
        if not self.running or not self.inputs.accept(T.DISTURBANCE.name, ns):
            return
        self.inputs.rejoined(T.DISTURBANCE.name)
        d = np.array([v])
        if not finite(d):
            self.diag.count("rejected_disturbances", f"rejected non-finite disturbance stamped {ns * 1e-9:.6f} s:"
                            " holding the last good one")
            d = self.d_last
        self.inputs.disturbance(ns, d)

    # -- stepping ----------------------------------------------------------------------------
    def halt_for_conflict(self, symptom: str) -> None:
        """A second publisher answered a step: fly no further step, and end the flight as a
        conflict once discovery has had :data:`CLASH_SETTLE_S` to show its cause (a second
        flight's plant: its injector answers our states too), else with ``symptom``."""
        if self.halted:
            return
        self.halted = True

        def settle() -> None:
            self.destroy_timer(timer)
            clash = self.clash()
            self.finish("conflict", clash if clash is not None and clash.startswith("another plant") else symptom)
        timer = wall_timer(self, CLASH_SETTLE_S, settle)

    def advance(self) -> None:
        """Lockstep: take step k if its inputs are in."""
        if self.halted:
            return
        assert isinstance(self.inputs, LockstepInputs)  # only lockstep's inputs and watchdog advance
        taken = self.inputs.take()
        if taken is None:
            return
        (value, self.u_src_ns), d = taken
        u = np.array([value])
        self.u_last, self.d_last = u, d
        if self.k >= self.n_steps:
            self.finish("completed")
            return
        self.integrate(u, d)

    def limit(self, u: np.ndarray) -> np.ndarray:
        """The elevator flown over this period: the command through the actuator."""
        v = self.actuator.fly(u)
        if (self.actuator.limit > 0.0 and abs(v[0]) >= self.actuator.limit) or \
                (self.actuator.step_rad > 0.0 and abs(v[0] - self.u_applied[0]) >= self.actuator.step_rad):
            self.saturated += 1
            self.diag.set("elevator_saturated_steps", self.saturated)
        return v

    def integrate(self, u: np.ndarray, d: np.ndarray) -> None:
        if self.dirty:
            self.rebuild()
            self.take_effect(self.k * self.h_ns)
        u = self.limit(u)
        self.u_applied = u
        self.u_applied_src_ns = self.u_src_ns
        x = self.stepper.step(self.x, u, d)
        t = (self.k + 1) * self.h_ns * 1e-9
        if not finite(x):
            self.finish("diverged", f"state became non-finite at t = {t:.6f} s; last good state {self.x[0].tolist()}")
            return
        if self.reference is not None and not abs(x[0, 2] - self.reference[2]) <= metrics.DIVERGED_RAD:
            self.x = x
            self.finish("diverged", f"theta departed at t = {t:.3f} s: {x[0, 2]:.3g} rad against a command of"
                        f" {self.reference[2]:.3g} rad, an error past the {metrics.DIVERGED_RAD:g} rad every table"
                        " calls diverged")
            return
        self.x = x
        self.k += 1
        self.publish_step(u, d)

    def publish_step(self, u: np.ndarray, d: np.ndarray) -> None:
        """``x_k`` and the outputs measured at ``t_k`` (with the inputs held over the last period)."""
        ns = self.k * self.h_ns
        self.progress_wall = time.monotonic()
        slot = self.k % SENT_RING
        self.sent_k[slot], self.sent_ns[slot] = self.k, time.monotonic_ns()
        self.theta[self.k] = self.x[0, 2]
        if self.pub_clock is not None and self.pub_clock.get_subscription_count():
            M.set_stamp(self._msg_clock.clock, ns)
            self.pub_clock.publish(self._msg_clock)
        y = outputs(self.x, u, d, self.model.a, self.model.b, self.model.vehicle)[0]
        measured, y[4] = self.sensors.measure(self.k, self.x, y[4])  # qdot: as its sensor gives it
        src = self.u_applied_src_ns if self.k > 0 else -1
        self.pub_out.send(ns, (*y.tolist(), float(u[0]), src * 1e-9 if src >= 0 else -1.0))
        if self.sensors.on:
            self.pub_true.send(ns, self.x[0].tolist())
        self.pub_state.send(ns, measured[0].tolist())

    def realtime_step(self, tick: int) -> bool:
        """Tick ``tick`` of the realtime loop (its thread): fly the step from ``t_k`` with the inputs
        held, or, one period after the last step, end the flight. False: the loop ends."""
        with self.lock:
            if not self.running:
                return False
            if self.k < self.n_steps:
                assert isinstance(self.inputs, RealtimeInputs)  # the pacer runs in realtime mode only
                self.inputs.step(self.k)
                self.integrate(self.u_last, self.d_last)
                return self.running
        self.finish("completed")
        return False

    def loop_failed(self, error: BaseException) -> None:
        """The realtime loop's step raised (its thread): the flight ends ``failed``, exit 1, with the
        error in the log and the report, as the same error ends a lockstep flight's process."""
        self.get_logger().error("the realtime loop failed:\n" + "".join(traceback.format_exception(error)))
        reason = f"the realtime loop failed at t = {self.k * self.h_ns * 1e-9:.3f} s: {error!r}"
        self.finish("failed", reason)
        if not self.finished.done():  # finish() itself raised after the flight had ended: end the process anyway
            self.exit_code = 1
            self.finished.set_result({"status": "failed", "reason": reason})

    def check(self) -> None:
        """Watchdog: a clash with another plant, late or silent inputs."""
        if not self.running:
            return
        clash = self.settled_clash()
        if clash is not None:
            self.finish("conflict", clash)
            return
        if self.halted:  # a conflict is being named (halt_for_conflict)
            return
        self.inputs.watchdog()
        pacer = self.pacer
        rate = pacer.achieved_rate_hz() if pacer is not None else None
        if rate is not None:
            assert pacer is not None and isinstance(self.inputs, RealtimeInputs)  # a rate: a realtime flight
            self.diag.set("achieved_rate_hz", f"{rate:.1f}")
            self.diag.set("target_rate_hz", f"{self.target_rate_hz():.1f}")
            self.diag.set("late_steps", self.inputs.late_steps)
            self.diag.set("overruns", pacer.overruns)

    # -- the end -----------------------------------------------------------------------------
    def stopped(self) -> None:
        """Asked to stop (SIGINT, SIGTERM; a launch shutting down) mid-flight: the end report says
        so, so that a bag being recorded ends with it."""
        # briefly: the readers are being stopped too, and launch allows 5 s before SIGTERM
        self.finish("interrupted", f"stopped by a signal at t = {self.k * self.h_ns * 1e-9:.3f} s", ack_s=0.3)

    def score_line(self) -> str:
        """theta's ts, ess and ov of the flight, as ``hfv-score`` gives them from a bag."""
        if self.reference is None:
            return "theta: no command heard on hfv/command, not scored"
        n = self.k + 1
        t = np.arange(n) * self.h_ns * 1e-9
        m = metrics.channel_metrics(t, self.theta[:n], float(self.reference[2]))
        ts = "diverged" if metrics.diverged(m) else "not settled" if not m.settled else f"{m.ts_s:.2f} s"
        ess = "-" if m.ess is None else f"{m.ess:.2e} rad"
        ov = "-" if m.ov_pct is None else f"{m.ov_pct:.2f} %"
        return f"theta ts {ts}, ess {ess}, ov {ov}"

    def finish(self, status: str, reason: str = "", *, ack_s: float = 3.0) -> None:
        """End the flight (once): the report on ``hfv/done``, the exit code. A realtime flight
        that reached its end without meeting its thresholds ends ``realtime_missed``. ``ack_s``:
        how long each last message may wait for its readers' acknowledgement."""
        with self.lock:
            if not self.running:
                return
            self.running = False
        if self.pace_timer is not None:  # ended before its clock started (a signal, a clash)
            self.pace_timer.cancel()
            self.pace_timer = None
        if self.pacer is not None:
            self.pacer.stop()
            # its last tick counted before the figures are (a no-op in its own thread); bounded, for a
            # caller holding the lock that the loop's step waits for
            self.pacer.join(timeout=min(1.0, max(0.05, 2e-9 * self.pacer.period_ns)))
        report = {"status": status, "steps": self.k, "t_s": self.k * self.h_ns * 1e-9,
                  "planned_steps": self.n_steps, "reason": reason, "elevator_saturated_steps": self.saturated,
                  **self.inputs.report()}
        if status == "completed" and "realtime" in report and not report["realtime"]["met"]:
            status = report["status"] = "realtime_missed"
            reason = report["reason"] = "not a realtime flight: " + "; ".join(report["realtime"]["missed"])
        elif status == "diverged" and "realtime" in report and not report["realtime"]["met"]:
            # late inputs are a delay the law never had: the departure may be the machine's
            reason = report["reason"] = (f"{reason}, in a flight that was not realtime up to there ("
                                         + "; ".join(report["realtime"]["missed"]) + "): the departure may be the"
                                         " machine's, not the law's (lockstep, or a lower realtime.speed, tells)")
        self.exit_code = 0 if status in ("completed", "interrupted") else 1  # a stop asked for is no failure
        if status == "conflict":
            self.get_logger().error(reason)
        elif status == "completed":
            self.get_logger().info(f"flight completed at t = {report['t_s']:.3f} s: {self.score_line()}")
        else:
            self.get_logger().error(f"flight {status} at t = {report['t_s']:.3f} s: {reason}")
        self.diag.set("status", status)
        if "realtime" in report:
            rt = report["realtime"]
            self.diag.set("achieved_rate_hz", f"{rt['achieved_rate_hz'] or 0:.1f}")
            self.diag.set("target_rate_hz", f"{rt['target_rate_hz']:.1f}")
        if status != "completed":
            self.diag.count(status, reason, level=ERROR)
        self.diag.publish()
        self.pub_done.publish(String(data=json.dumps(report)))
        # Before the process may exit, what is still in flight must reach the readers
        # (a recorder or collector behind a reader that died without unmatching can lag).
        try:
            for pub in (self.pub_state, self.pub_out, self.pub_done):
                pub.wait_for_all_acked(Duration(seconds=ack_s))
        except (Exception, KeyboardInterrupt):  # noqa: BLE001 - stopped (SIGINT) while waiting
            if self.context.ok():
                raise
        if status == "conflict":  # stay visible long enough for the other plant to see the clash
            wall_timer(self, CONFLICT_LINGER_S, lambda: self.finished.done() or self.finished.set_result(report))
        elif not self.finished.done():
            self.finished.set_result(report)


def main(args=None, *, known=None) -> int:
    """``known``: every parameter name of the graph's nodes (the executable gives the package's)."""
    return run_node(PlantNode, args, known=known)
