"""Run a scenario through the ROS nodes: in one process, or one process per node.

The runner adds a collector node that keeps every loop topic of the flight, so a ROS run
returns the same :class:`~hfv_control.sim.offline.Run` as the offline simulator (and, in
lockstep, the same numbers). The collector and, with a bag, the recorder join the ``ready``
handshake: the plant starts only once they have matched every loop publisher.
"""
from __future__ import annotations

import json
import sys
import tempfile
import time
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

import numpy as np
import rclpy
import yaml
from rclpy.context import Context
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.task import Future

from hfv_control import topics as T
from hfv_plant.plant import build_plant, period_ns, step_count
from hfv_ros import environment, messages as M, signals
from hfv_ros.params import ParamNode
from hfv_ros.spin import ReadyAnnouncer, make_executor
from hfv_ros.timers import wall_timer

from hfv_control.core.laws import LAWS, reference_from_params
from hfv_control.progress import progress_meter
from hfv_control.ros.children import NodeProcesses
from hfv_control.sim.offline import Run

ADAPT = T.ADAPTATION
OUT = T.OUTPUTS
APPLIED = OUT.index("elevator_applied")
MEASURED = slice(0, OUT.index("elevator_applied"))  # the model's outputs, without the elevator columns
#: What the collector keeps: the loop and the truth.
TOPICS = T.LOOP + (T.STATE_TRUE,)


#: The plant's end statuses of a flight flown to its end: ``realtime_missed`` is one whose realtime
#: figures missed their thresholds, returned (labelled) rather than raised, so that the tools can
#: say what it achieved.
FLOWN = ("completed", "realtime_missed")


class RosRun(Run):
    """A run flown through the ROS nodes: the offline :class:`~hfv_control.sim.offline.Run`,
    and what only a ROS run has (set by :func:`_result`). No dataclass of its own: its fields,
    comparison and series are Run's."""

    #: wall time of the stepping itself (the first state seen .. everything received), without start-up
    loop_wall_s: float
    #: the plant's end report (hfv/done)
    report: dict | None
    #: the retunes the nodes announced on hfv/applied (:func:`applied_changes`)
    retunes: list[dict]
    #: steps without a command (realtime only: the controller was down; the plant held the last one)
    missing_commands: int


class RunError(RuntimeError):
    """A ROS run that did not complete. ``report``: the plant's end report, where the plant ended
    it (a departure, a clash, a failed step), with its realtime figures in a realtime flight;
    ``retunes``: what the nodes had applied by then (:func:`applied_changes`)."""

    def __init__(self, message: str, report: dict | None = None, retunes: Sequence[dict] = ()):
        super().__init__(message)
        self.report = report
        self.retunes = list(retunes)


class RunInterrupted(RunError):
    """SIGINT or SIGTERM during a run (the bag, if any, is closed and readable)."""


class Collector(Node):
    """Keeps the loop topics of one flight; :meth:`unpack` fills arrays indexed by step.

    The subscriptions are raw and their callbacks are the buffers' ``append``: during the
    flight the collector only keeps the serialized bytes, so it costs the loop almost nothing
    (it takes 6 of the 15 deliveries of a step). The bytes are decoded between executor
    slices and at the end, so memory stays flat however long the flight.
    """

    #: Realtime: once the plant is done and every state is in, commands still missing after
    #: this long without a new one are taken as never sent (a controller that was down).
    DRAIN_S = 1.0
    #: wall time of the stepping (set once the run is complete, by _wait)
    loop_wall_s: float

    def __init__(self, n_steps: int, h_ns: int, realtime: bool = False, **kwargs):
        super().__init__("collector", **kwargs)
        self.h_ns = h_ns
        self.realtime = realtime
        self._cmd_seen = (-1, 0.0)  # (count, when it last changed)
        n = n_steps + 1
        self.n = n
        self.x = np.full((n, 3), np.nan)  # hfv/state: what the sensors gave
        self.x_true = np.full((n, 3), np.nan)  # hfv/state_true (the sensor models on)
        self.u = np.full(n, np.nan)
        self.d = np.full((n, 3), np.nan)
        self.dhat = np.full((n, 3), np.nan)
        self.adapt = np.full((n, len(ADAPT)), np.nan)
        self.y = np.full((n, len(OUT)), np.nan)
        self.raw: dict[str, list[bytes]] = {t.name: [] for t in TOPICS}
        self.decoded: dict[str, int] = {t.name: 0 for t in TOPICS}
        self.done: dict | None = None
        self.finished = Future()  # the plant's 'done' report arrived
        self.slice: Future | None = None  # _wait's current slice: ends on a tick or on 'done'
        self._tick_timer = None
        subs = [M.subscription(self, t, self.raw[t.name].append, T.RECORD_SUB, raw=True) for t in TOPICS]
        M.subscription(self, T.DONE, self.on_done, T.LATCHED_SUB)
        self.applied: list[bytes] = []  # hfv/applied: the retunes as the nodes applied them
        M.subscription(self, T.APPLIED, self.applied.append, T.RECORD_SUB, raw=True)
        self.ready = ReadyAnnouncer(self, lambda: all(s.get_publisher_count() >= 1 for s in subs))

    @property
    def counts(self) -> dict[str, int]:
        """Messages received so far (progress, completeness)."""
        return {"state": self.decoded[T.STATE.name] + len(self.raw[T.STATE.name]),
                "cmd": self.decoded[T.ELEVATOR_CMD.name] + len(self.raw[T.ELEVATOR_CMD.name])}

    def unpack(self) -> None:
        """Decode what was received so far into ``x, u, d, dhat, adapt, y`` and drop the bytes.

        Steps never received stay NaN. Safe to call repeatedly during the run.
        """
        into = {T.STATE.name: self.x, T.STATE_TRUE.name: self.x_true, T.DISTURBANCE.name: self.d,
                T.ESTIMATE.name: self.dhat, T.ADAPTATION_TOPIC.name: self.adapt, T.OUTPUTS_TOPIC.name: self.y,
                T.ELEVATOR_CMD.name: self.u[:, None]}
        for topic in TOPICS:
            buf = self.raw[topic.name]  # the subscription appends to this very list: empty it in place
            pending = buf.copy()
            buf.clear()
            self.decoded[topic.name] += len(pending)
            ns, values = T.decode_many(pending, topic.type_name)
            rows = into[topic.name]
            k = ns // self.h_ns
            if isinstance(values, np.ndarray):  # one layout: a step's last message wins, as one by one
                keep = (k >= 0) & (k < self.n)
                kk, vv = k[keep], values[keep]
                if values.shape[1] == rows.shape[1] and len(kk):
                    last = len(kk) - 1 - np.unique(kk[::-1], return_index=True)[1]
                    rows[kk[last]] = vv[last]
                continue
            for kk, v in zip(k, values):
                if 0 <= kk < self.n and len(v) == rows.shape[1]:
                    rows[kk] = v

    def on_done(self, m):
        self.done = json.loads(m.data)
        if not self.finished.done():
            self.finished.set_result(self.done)
        self.end_slice()

    def end_slice(self) -> None:
        if self.slice is not None and not self.slice.done():
            self.slice.set_result(True)

    def spin_slice(self, executor, slice_s: float) -> None:
        """Let ``executor`` run on its own until a timer tick (every ``slice_s``) or 'done'.

        ``spin_until_future_complete``'s own timeout does not end it while events keep coming
        (lockstep always has one), so a timer of this node ends it.
        """
        if self._tick_timer is None:
            self._tick_timer = wall_timer(self, slice_s, self.end_slice)
        self.slice = Future()
        executor.spin_until_future_complete(self.slice, timeout_sec=10 * slice_s)

    def complete(self) -> bool:
        """The plant is done and every step is in.

        Lockstep: every state and every command (the plant needs them all to step).
        Realtime: every state; the commands of a controller that was down while the plant
        flew on are never sent, so those still missing once none has come for :attr:`DRAIN_S`
        stay missing (NaN in the run, counted in ``missing_commands``).
        """
        c = self.counts
        if self.done is None or c["state"] < self.n:
            return False
        if c["cmd"] >= self.n or not self.realtime:
            return c["cmd"] >= self.n
        now = time.monotonic()
        if c["cmd"] != self._cmd_seen[0]:
            self._cmd_seen = (c["cmd"], now)
        return now - self._cmd_seen[1] > self.DRAIN_S


def node_parameters(specs, p: Mapping[str, Any]) -> list[Parameter]:
    """The run's values for the parameters one node declares."""
    return [Parameter(s.name, value=list(p[s.name]) if isinstance(p[s.name], tuple) else p[s.name]) for s in specs]


def _result(p: Mapping[str, Any], c: Collector) -> RosRun:
    c.unpack()
    plant = build_plant(p)
    n = c.n
    t = np.arange(n) * c.h_ns * 1e-9
    retunes = applied_changes(c.applied)
    # zeros for a flight no law with an observer flew (no estimate came); a switch to one keeps its estimate
    from hfv_control.io.bag import laws_flown
    flown = laws_flown(retunes, p["law"])
    dhat = c.dhat if any(LAWS[law].observer for law in flown if law in LAWS) else np.zeros((n, 3))
    r = reference_from_params(p)
    u_applied = np.full(n, np.nan)  # flown over [t_k, t_k+1]: reported with the outputs at t_k+1
    u_applied[:-1] = c.y[1:, APPLIED]
    truth = np.where(np.isnan(c.x_true), c.x, c.x_true)  # hfv/state is the truth while the sensors are ideal
    run = RosRun(dict(p), plant.iy_ratio, t, truth, c.u, c.d, dhat, c.adapt[:, 0:3], c.adapt[:, 3], c.adapt[:, 4:7],
              c.y[:, MEASURED], r, u_applied=u_applied, x_meas=c.x)
    run.loop_wall_s = getattr(c, "loop_wall_s", float("nan"))  # stepping only, without start-up
    run.report = c.done
    run.retunes = retunes
    run.missing_commands = int(np.isnan(c.u).sum())
    if run.missing_commands:
        # the runner's record, not the plant's flight: a realtime plant can have flown a command that
        # never reached the collector (its end report counts the steps it flew with a late one)
        sys.stderr.write(f"ros run: {run.missing_commands} of {n} steps have no command in the record (none"
                         " reached the runner for them)\n")
    return run


def applied_changes(raw: Sequence[bytes]) -> list[dict]:
    """The retunes the nodes announced on ``hfv/applied``: ``[{t_s, node, parameter, new}]`` in the
    order they came (``t_s``: the step from which each acts)."""
    from hfv_control.io.bag import parameter_value, typestore
    out = []
    for b in raw:
        ev = typestore().deserialize_cdr(bytes(b), T.APPLIED.type_name)
        for prm in ev.changed_parameters:
            out.append({"t_s": T.stamp_ns(ev.stamp) * 1e-9, "node": ev.node, "parameter": prm.name,
                        "new": parameter_value(prm.value)})
    return out


def realtime_summary(report: Mapping[str, Any]) -> str:
    """One line from the plant's end report of a realtime flight."""
    rt = report.get("realtime")
    if not rt or rt.get("achieved_rate_hz") is None:
        return "realtime: no step taken"
    late = ", ".join(f"{n} late {topic}" for topic, n in rt["late_inputs"].items() if n) or "no late input"
    lat = rt["tick_lateness_us"]
    speed = f" ({rt['speed']:g} x real time)" if rt["speed"] != 1.0 else ""
    return (f"realtime: {rt['achieved_rate_hz']:.1f} Hz achieved of {rt['target_rate_hz']:g} Hz{speed}; tick lateness"
            f" p50 {lat['p50']:.0f} us, p99 {lat['p99']:.0f} us, max {lat['max'] / 1e3:.2f} ms; {rt['overruns']}"
            f" overruns; {rt['late_steps']} steps ({rt['late_steps_pct']:.2f} %) with a late input ({late});"
            f" {rt['scheduling']}")


def _wait(executor, collector: Collector, p: Mapping[str, Any], timeout_s: float, progress: bool,
          alive=lambda: None, slice_s: float = 0.0) -> None:
    """Spin until the collector has the whole run (or raise RunError).

    ``slice_s`` > 0 (the in-process loop, where this thread runs every node): while
    stepping, the executor runs on its own for that long per call instead of returning to
    this loop after every callback: one step is 15 callbacks, and this loop's checks cost
    about as much as one of them. Not across processes: there this thread is mostly idle,
    and EventsExecutor's spin busy-waits when idle.
    """
    from rclpy.executors import ExternalShutdownException
    deadline = time.monotonic() + timeout_s
    t_first = None
    bar = progress_meter(round(p["duration_s"], 3), label="ros run", counter="t = {n:.2f} / {total:.2f} s",
                         show=progress, after_s=1.0)
    try:
        while not collector.complete():
            if t_first is None and collector.counts["state"]:
                t_first = time.monotonic()
            try:
                if slice_s > 0.0 and t_first is not None and not collector.finished.done():
                    collector.spin_slice(executor, slice_s)
                    collector.unpack()
                else:
                    executor.spin_once(timeout_sec=0.05)
                    if len(collector.raw[T.STATE.name]) >= 2000:
                        collector.unpack()
            except ExternalShutdownException:
                signals.request_stop()
            if signals.stop_requested() or not collector.context.ok():
                raise RunInterrupted(f"interrupted at step {collector.counts['state']} of {collector.n}")
            bar.update(min(round(collector.counts["state"] * collector.h_ns * 1e-9, 3), bar.total) - bar.n)
            if collector.done is not None and collector.done["status"] not in FLOWN:
                if collector.done["status"] == "conflict":  # stay in the graph: the other plant must see us
                    from hfv_plant.plant_node import CONFLICT_LINGER_S
                    linger = time.monotonic() + CONFLICT_LINGER_S
                    while time.monotonic() < linger and collector.context.ok() and not signals.stop_requested():
                        executor.spin_once(timeout_sec=0.05)
                raise RunError(f"the plant ended the run: {collector.done['status']}: {collector.done['reason']}",
                               report=collector.done, retunes=applied_changes(collector.applied))
            alive()  # raises RunError naming a node process that died
            if time.monotonic() > deadline:
                raise RunError(f"ROS run timed out after {timeout_s:.0f} s at step {collector.counts['state']}"
                               f" of {collector.n}")
    finally:
        bar.close()
    #: Wall time of the stepping itself (first state seen .. everything received), for benchmarks.
    collector.loop_wall_s = time.monotonic() - (t_first or time.monotonic())


def _recorder(bag: str | None, storage: str):
    """The recorder's factory (``f(context) -> Node``), or None without a bag."""
    if bag is None:
        return None

    def make(ctx):
        from hfv_control.ros.recorder_node import Recorder
        return Recorder(context=ctx, bag_dir=bag, storage=storage, enable_rosout=False,
                        parameter_overrides=[Parameter("recorder.describe_timeout_s", value=30.0)])
    return make


def _waited(p: Mapping[str, Any], bag: str | None) -> list[str]:
    """What the plant waits for: the nodes the run's parameters name, the collector, the recorder."""
    return list(p["lockstep.wait_for"]) + ["collector"] + (["recorder"] if bag is not None else [])


def run_in_process(p: Mapping[str, Any], *, timeout_s: float = 600.0, progress: bool = False,
                   extra_nodes=(), bag: str | None = None, storage: str = "mcap",
                   replace: Mapping[str, Callable[..., Node]] | None = None,
                   inspect: Callable[[dict[str, Node]], None] | None = None, quiet: bool = False) -> RosRun:
    """All four nodes and the collector in this process, one EventsExecutor.

    ``extra_nodes`` are factories ``f(context) -> Node`` spun with the others. ``replace``
    maps a node name (``plant``, ``disturbance_injector``, ``observer``, ``controller``) to a
    class used instead of the standard one, called as ``cls(parameter_overrides=...,
    context=..., enable_rosout=False)`` (tests use it to delay or silence an input).
    ``inspect`` is called with ``{name: node}`` after a completed run, before the nodes are
    destroyed.
    """
    from hfv_control.ros import controller_node, observer_node
    from hfv_plant import disturbance_node, plant_node

    # created in this order, their readers of a state are served in it: the controller's first, so
    # that the command (the input a realtime step waits for longest) goes out before the others work
    standard: dict[str, type[ParamNode]] = {
        "plant": plant_node.PlantNode, "controller": controller_node.ControllerNode,
        "disturbance_injector": disturbance_node.DisturbanceInjector, "observer": observer_node.ObserverNode}
    unknown = set(replace or ()) - set(standard)
    if unknown:
        raise ValueError(f"replace: unknown node(s) {', '.join(sorted(unknown))}:"
                         f" expected some of {', '.join(standard)}")
    specs = {name: cls.SPECS for name, cls in standard.items()}
    classes: dict[str, Callable[..., Node]] = {**standard, **(replace or {})}
    environment.configure()
    ctx = Context()
    signals.rclpy_init([], context=ctx)
    nodes: list[Node] = []
    try:
        factories = list(extra_nodes) + [f for f in (_recorder(bag, storage),) if f is not None]
        plant_p = dict(p, **{"lockstep.wait_for": tuple(_waited(p, bag))})
        kw = dict(context=ctx, enable_rosout=False)
        nodes = [classes[name](parameter_overrides=node_parameters(specs[name], plant_p if name == "plant" else p),
                               **kw) for name in specs]
        collector = Collector(step_count(p), period_ns(p["control_rate_hz"]), realtime=p["mode"] == "realtime",
                              context=ctx)
        nodes.append(collector)
        nodes.extend(f(ctx) for f in factories)
        if quiet:  # warnings and errors still show
            from rclpy.logging import LoggingSeverity
            for n in nodes:
                n.get_logger().set_level(LoggingSeverity.WARN)
        ex = make_executor(ctx)
        for n in nodes:
            ex.add_node(n)
        try:
            _wait(ex, collector, p, timeout_s, progress, slice_s=0.1)
            _drain_recorder(ex, nodes)
        finally:
            ex.shutdown()
        if inspect is not None:
            inspect({n.get_name(): n for n in nodes})
        return _result(p, collector)
    finally:
        for n in nodes:
            n.destroy_node()
        rclpy.try_shutdown(context=ctx)


def _drain_recorder(executor, nodes, timeout_s: float = 5.0) -> None:
    """Spin until a recorder among ``nodes`` has had the plant's end report (and closed its bag)."""
    recorders = [n for n in nodes if n.get_name() == "recorder" and hasattr(n, "finished")]
    deadline = time.monotonic() + timeout_s
    while recorders and not all(r.finished.done() for r in recorders) and time.monotonic() < deadline:
        executor.spin_once(timeout_sec=0.05)


# --- one process per node -------------------------------------------------------------------

def params_yaml(p: Mapping[str, Any]) -> dict:
    """Flat parameters as a ROS parameter file for every node (``/**``)."""
    tree: dict = {}
    for name, v in p.items():
        node = tree
        *parents, leaf = name.split(".")
        for part in parents:
            node = node.setdefault(part, {})
        node[leaf] = list(v) if isinstance(v, tuple) else v
    return {"/**": {"ros__parameters": tree}}


def run_multiprocess(p: Mapping[str, Any], *, timeout_s: float = 600.0, progress: bool = False,
                     bag: str | None = None, storage: str = "mcap", expendable: Sequence[str] = (),
                     hook: Callable[[NodeProcesses, int], None] | None = None,
                     keep_logs: str | None = None) -> RosRun:
    """Each node in its own process (its installed executable); the collector here.

    ``expendable`` names nodes whose death does not end the run (fault tests: the controller
    flies on without a dead observer); ``hook(procs, step)`` is called as the run goes (e.g.
    to kill a node at a step); ``keep_logs`` is a directory the nodes' logs are copied to.
    """
    import shutil
    environment.configure()
    with tempfile.TemporaryDirectory(prefix="hfv-run-") as tmp:
        pf = Path(tmp) / "params.yaml"
        pf.write_text(yaml.safe_dump(params_yaml(p), sort_keys=False))
        ctx = Context()
        signals.rclpy_init([], context=ctx)
        procs = None
        local = []
        try:
            collector = Collector(step_count(p), period_ns(p["control_rate_hz"]), realtime=p["mode"] == "realtime",
                                  context=ctx)
            recorder = _recorder(bag, storage)
            local = [collector] + ([recorder(ctx)] if recorder is not None else [])
            procs = NodeProcesses(str(pf), tmp, wait_for=_waited(p, bag))
            ex = make_executor(ctx)
            for n in local:
                ex.add_node(n)

            plant_exit: list[float] = []

            def alive() -> None:
                if hook is not None:
                    hook(procs, collector.counts["state"])
                for name in procs.dead():
                    if name in expendable:
                        continue
                    rc = procs.procs[name].returncode
                    if name == "plant" and (rc == 0 or (collector.done or {}).get("status") in FLOWN):
                        # The flight is over and the plant saw its 'done' acknowledged; what it
                        # published may still be queued here, behind a slower collector.
                        plant_exit.append(plant_exit[0] if plant_exit else time.monotonic())
                        if time.monotonic() - plant_exit[0] > 10.0:
                            collector.unpack()
                            gone = np.flatnonzero(np.isnan(collector.u))
                            raise RunError(f"the plant finished 10 s ago but the collector has only"
                                           f" {collector.counts} of {collector.n} steps: messages were lost"
                                           f" (commands of steps {gone[:5].tolist()}{' ...' if len(gone) > 5 else ''})")
                        continue
                    if collector.done is None or rc != 0:
                        raise RunError(f"node process '{name}' exited early (code {rc}): {procs.log_tail(name)}")
            try:
                _wait(ex, collector, p, timeout_s, progress, alive)
                _drain_recorder(ex, local)
            finally:
                ex.shutdown()
            return _result(p, collector)
        finally:
            if procs is not None:
                procs.stop()
                if keep_logs is not None:
                    Path(keep_logs).mkdir(parents=True, exist_ok=True)
                    for log in Path(tmp).glob("*.log"):
                        shutil.copy(log, Path(keep_logs) / log.name)
            for n in local:
                n.destroy_node()
            rclpy.try_shutdown(context=ctx)

