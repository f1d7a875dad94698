"""Plant node: owns simulation time and integrates the truth model.

Lockstep: publish ``x_k`` (stamped ``t_k``), wait for ``u_k`` and ``d_k`` with that stamp,
integrate to ``t_{k+1}``, repeat. Realtime: step on a wall timer with the latest inputs held.
How inputs are taken is one policy object per mode (:class:`LockstepInputs`,
:class:`RealtimeInputs`); the stepping itself is the same.

One flight per graph: before its first step, and while it flies, the plant checks that no
other plant publishes its state topic (the same namespace on the same domain would answer
each other's steps) and refuses or stops with a message saying so.
"""
from __future__ import annotations

import json
import time
from typing import Any, Mapping

import numpy as np
from rclpy.duration import Duration
from rclpy.task import Future
from std_msgs.msg import String
from geometry_msgs.msg import Vector3Stamped

from hfv_plant import metrics
from hfv_plant.actuator import Actuator
from hfv_plant.model import AERO_SPECS, VEHICLE_SPECS, outputs
from hfv_plant.plant import PlantStepper, build_plant, period_ns, step_count
from hfv_plant import topics as T
from hfv_plant.ros import messages as M
from hfv_plant.ros.diagnostics import ERROR, OK, WARN
from hfv_plant.ros.environment import domain_id
from hfv_plant.ros.params import ParamNode
from hfv_plant.ros.spin import run_node, warm_in_background
from hfv_plant.ros.timers import wall_timer
from hfv_plant.sensors import SENSOR_SPECS, Sensors
from hfv_plant.specs import ACTUATOR_SPECS, LOOP_SPECS, PLANT_NODE_SPECS, RUN_SPECS, UNCERTAINTY_SPECS

SPECS = (VEHICLE_SPECS + AERO_SPECS + UNCERTAINTY_SPECS + RUN_SPECS + LOOP_SPECS + ACTUATOR_SPECS + SENSOR_SPECS
         + PLANT_NODE_SPECS)
#: Realtime health: an achieved rate below this share of the target, or late inputs in more
#: than this share of a diagnostics period's steps, is an ERROR (any shortfall is a WARN).
RATE_ERROR_SHARE = 0.9
LATE_ERROR_SHARE = 0.1
#: How long a plant that refused to fly (a clash) stays in the graph, so that the other
#: plant surely sees it and stops too.
CONFLICT_LINGER_S = 3.0
INPUTS = (T.ELEVATOR_CMD.name, T.DISTURBANCE.name)


def _short(topic: str) -> str:
    return topic.replace("hfv/", "")


class _HeldInputs:
    """What both input policies share: the inputs held at their last value (``held``)."""

    held: set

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

    def accept(self, topic: str, ns: int) -> bool:
        now_ns = self.plant.k * self.plant.h_ns
        if ns < now_ns:
            self.plant.diag.count("stale_" + _short(topic), f"dropped stale {topic} stamped {ns * 1e-9:.6f} s"
                                  f" (now at {now_ns * 1e-9:.6f} s)")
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

    Only an input older than the last accepted on its topic is dropped. A late one (stamped
    before the current step) is counted per topic; an input silent for ``step_timeout_s``
    (wall) is reported as held, and its return too.
    """

    def __init__(self, plant: "PlantNode"):
        self.plant = plant
        self.latest: dict[str, int] = {}
        self.heard = {t: time.monotonic() for t in INPUTS}
        self.late = {t: 0 for t in INPUTS}
        self.held: set[str] = set()
        self._window = (0, {t: 0 for t in INPUTS}, 0, time.monotonic())  # steps, late, ticks, wall at last look
        self.last: tuple[int, str] = (OK, "")

    def accept(self, topic: str, ns: int) -> bool:
        if ns < self.latest.get(topic, -1):
            self.plant.diag.count("stale_" + _short(topic), f"dropped out-of-order {topic} stamped {ns * 1e-9:.6f} s")
            return False
        self.latest[topic] = ns
        self.heard[topic] = time.monotonic()
        if ns < self.plant.k * self.plant.h_ns:
            self.late[topic] += 1
            self.plant.diag.set("late_" + _short(topic), self.late[topic])
        return True

    def command(self, ns: int, value: float, src: int) -> None:
        self.plant.u_last, self.plant.u_src_ns = np.array([value]), src

    def disturbance(self, ns: int, d: np.ndarray) -> None:
        self.plant.d_last = d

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
        """WARN for any late input or an achieved rate below the target over the last period;
        ERROR past :data:`LATE_ERROR_SHARE` / :data:`RATE_ERROR_SHARE`."""
        pl = self.plant
        steps0, late0, ticks0, wall0 = self._window
        now = time.monotonic()
        steps, ticks = pl.k - steps0, pl.rt_ticks - ticks0
        if now - wall0 <= 0 or steps <= 0:  # no step since the last look (not started, or over)
            return self.last
        late = {t: self.late[t] - late0[t] for t in INPUTS}
        self._window = (pl.k, dict(self.late), pl.rt_ticks, now)
        target = 1e9 / pl.h_ns
        rate = ticks / (now - wall0)
        worst_late = max(late.values()) / steps
        level = OK
        if rate < 0.99 * target or worst_late > 0:
            level = WARN
        if rate < RATE_ERROR_SHARE * target or worst_late > LATE_ERROR_SHARE:
            level = ERROR
        late_txt = ", ".join(f"{n} late {t}" for t, n in late.items() if n)
        self.last = (level, "" if level == OK else f"realtime: {rate:.0f} Hz of {target:.0f} Hz over the last"
                     f" period" + (f"; {late_txt} in {steps} steps" if late_txt else ""))
        return self.last

    def report(self) -> dict:
        pl = self.plant
        wall = time.monotonic() - pl.rt_t0
        return {"achieved_rate_hz": pl.rt_ticks / wall if wall > 0 else None, "target_rate_hz": 1e9 / pl.h_ns,
                "worst_overrun_s": pl.rt_worst_overrun, "late_inputs": {_short(t): n for t, n in self.late.items()}}


class PlantNode(ParamNode):
    """The truth plant: publishes /clock, state and outputs; integrates commanded elevator + disturbance."""

    NODE_NAME = "plant"
    SPECS = SPECS

    def __init__(self, **kwargs):
        super().__init__(self.NODE_NAME, SPECS, **kwargs)
        self.pub_state = M.LoopPublisher(self, T.STATE)
        #: the truth, published while the sensors are not ideal (else hfv/state is the truth)
        self.pub_true = M.LoopPublisher(self, T.STATE_TRUE)
        self.pub_out = M.LoopPublisher(self, T.OUTPUTS_TOPIC)
        self.pub_clock = (M.publisher(self, T.CLOCK)
                          if self.p["publish_clock"] else None)
        self.pub_done = M.publisher(self, T.DONE)
        self.sensors = Sensors(self.p)
        self.sub_cmd = M.subscription(self, T.ELEVATOR_CMD, self.on_command, T.LOOP_SUB, raw=True)
        self.sub_dist = M.subscription(self, T.DISTURBANCE, self.on_disturbance, T.LOOP_SUB, raw=True)
        M.subscription(self, T.READY, self.on_ready, T.LATCHED_SUB)
        M.subscription(self, T.COMMAND, self.on_tracked_command, T.LATCHED_SUB)
        self.ready: set[str] = set()
        self.finished = Future()
        self.exit_code = 0
        self.running = False
        self.reference: np.ndarray | None = None  # the command the controller tracks (hfv/command)
        self._msg_clock = M.msg_type(T.CLOCK)()
        self.rebuild()
        self.inputs = RealtimeInputs(self) if self.p["mode"] == "realtime" else LockstepInputs(self)
        self.diag.level_of = self.inputs.level
        self.start_timer = wall_timer(self, 0.02, self.maybe_start)
        self.watchdog = wall_timer(self, min(0.25, self.p["step_timeout_s"] / 4), self.check)
        self.rt_timer = None
        self.rt_ticks, self.rt_t0, self.rt_worst_overrun = 0, time.monotonic(), 0.0
        self.k = 0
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
        actuator = Actuator.from_params(p, self.h_ns)
        if getattr(self, "actuator", None) is not None:  # a retune keeps the servo's and the delay line's state
            actuator.state = self.actuator.state if actuator.state.shape == self.actuator.state.shape else actuator.state
        self.actuator = actuator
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
    def on_ready(self, msg: String) -> None:
        self.ready.add(msg.data)

    def on_tracked_command(self, msg: Vector3Stamped) -> None:
        v = msg.vector
        self.reference = np.array([v.x, v.y, v.z])

    def endpoints_matched(self) -> bool:
        """The inputs have publishers, and every node answering the states (publishing the
        command, the disturbance or the estimate: each reads ``hfv/state``) has its state
        reader in this node's graph. The state's writer holds its first message until it has
        matched every reader the graph knows (:class:`~hfv_plant.ros.messages.LoopPublisher`),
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
        """Another plant in this graph: the message saying so, or None."""
        topics = [self.pub_state.topic_name] + ([self.pub_clock.topic_name] if self.pub_clock is not None else [])
        for topic in topics:
            others = self.count_publishers(topic) - 1
            if others > 0:
                fix = ("set publish_clock:=false on all plants but one" if topic == T.CLOCK.name else
                       "give each flight its own ROS_DOMAIN_ID, or a namespace (--ros-args -r __ns:=/veh2)")
                return (f"another plant publishes {topic} on ROS domain {domain_id()}: two flights in one graph"
                        f" would answer each other's steps; {fix}")
        return None

    def maybe_start(self) -> None:
        if self.running or not self.p["autostart"] or self.finished.done():
            return
        if self.clash() is not None:  # refuse now: the other plant may leave before we are ready
            self.start()
            return
        waiting = [n for n in self.p["lockstep.wait_for"] if n not in self.ready]
        if waiting or not self.warmed.is_set() or not self.endpoints_matched():
            return
        self.start()

    def start(self) -> None:
        """Reset to ``x_0`` and publish step 0 (unless another plant is in the graph)."""
        self.start_timer.cancel()
        if self.dirty:
            self.rebuild()
        self.k = 0
        self.x = np.array([self.p["x0"]], dtype=float)
        self.theta = np.full(self.n_steps + 1, np.nan)  # the truth's theta, for the end-of-flight line
        self.u_last = np.zeros(1)
        self.u_applied = np.zeros(1)
        self.u_src_ns = -1  # stamp of the command held in u_last (-1: none received yet)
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
            self.finish("conflict", clash)
            return
        self.get_logger().info(
            f"flight starts: {self.n_steps} steps of {self.h_ns} ns, Iy/Iy0 = {self.model.iy_ratio:.4f},"
            f" mode {self.p['mode']}")
        self.publish_step(np.zeros(1), np.zeros((1, 3)))
        if self.p["mode"] == "realtime":
            self.rt_ticks, self.rt_t0, self.rt_worst_overrun = 0, time.monotonic(), 0.0
            self.rt_timer = wall_timer(self, self.h_ns * 1e-9, self.realtime_tick)

    # -- inputs ------------------------------------------------------------------------------
    def on_command(self, raw: bytes) -> None:
        ns, position = T.decode_joint_state(raw)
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
        if not self.running or not self.inputs.accept(T.DISTURBANCE.name, ns):
            return
        self.inputs.rejoined(T.DISTURBANCE.name)
        d = np.array([v])
        if not np.all(np.isfinite(d)):
            self.diag.count("rejected_disturbances", f"rejected non-finite disturbance stamped {ns * 1e-9:.6f} s:"
                            " holding the last good one")
            d = self.d_last
        self.inputs.disturbance(ns, d)

    # -- stepping ----------------------------------------------------------------------------
    def advance(self) -> None:
        """Lockstep: take step k if its inputs are in."""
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
        u = self.limit(u)
        self.u_applied = u
        self.u_applied_src_ns = self.u_src_ns
        x = self.stepper.step(self.x, u, d)
        if not np.all(np.isfinite(x)):
            self.finish("diverged", f"state became non-finite at t = {(self.k + 1) * self.h_ns * 1e-9:.6f} s;"
                        f" last good state {self.x[0].tolist()}")
            return
        self.x = x
        self.k += 1
        self.publish_step(u, d)

    def publish_step(self, u: np.ndarray, d: np.ndarray) -> None:
        """``x_k`` and the outputs measured at ``t_k`` (with the inputs held over the last period)."""
        ns = self.k * self.h_ns
        self.progress_wall = time.monotonic()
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

    def realtime_tick(self) -> None:
        if not self.running:
            return
        now = time.monotonic()
        self.rt_worst_overrun = max(self.rt_worst_overrun, now - (self.rt_t0 + (self.rt_ticks + 1) * self.h_ns * 1e-9))
        if self.k >= self.n_steps:
            self.finish("completed")
            return
        self.integrate(self.u_last, self.d_last)
        self.rt_ticks += 1
        wall = now - self.rt_t0
        if wall > 0:
            self.diag.set("achieved_rate_hz", f"{self.rt_ticks / wall:.1f}")
            self.diag.set("target_rate_hz", f"{1e9 / self.h_ns:.1f}")
            self.diag.set("worst_overrun_s", f"{self.rt_worst_overrun:.6f}")

    def check(self) -> None:
        """Watchdog: a clash with another plant, late or silent inputs."""
        if not self.running:
            return
        clash = self.clash()
        if clash is not None:
            self.finish("conflict", clash)
            return
        self.inputs.watchdog()

    # -- the end -----------------------------------------------------------------------------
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

    def finish(self, status: str, reason: str = "") -> None:
        if not self.running:
            return
        self.running = False
        self.exit_code = 0 if status == "completed" else 1
        if self.rt_timer is not None:
            self.rt_timer.cancel()
        report = {"status": status, "steps": self.k, "t_s": self.k * self.h_ns * 1e-9,
                  "planned_steps": self.n_steps, "reason": reason, "elevator_saturated_steps": self.saturated,
                  **self.inputs.report()}
        if status == "conflict":
            self.get_logger().error(reason)
        elif status == "completed":
            self.get_logger().info(f"flight completed at t = {report['t_s']:.3f} s: {self.score_line()}")
        else:
            self.get_logger().error(f"flight {status} at t = {report['t_s']:.3f} s: {reason}")
        self.diag.set("status", status)
        if status != "completed":
            self.diag.count(status, reason, level=ERROR)
        self.diag.publish()
        self.pub_done.publish(String(data=json.dumps(report)))
        # Before the process may exit, what is still in flight must reach the readers
        # (a recorder or collector behind a reader that died without unmatching can lag).
        try:
            for pub in (self.pub_state, self.pub_out, self.pub_done):
                pub.wait_for_all_acked(Duration(seconds=3.0))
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
