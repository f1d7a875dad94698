"""Recorder node: a flight's topics into a rosbag2 bag, with the flight's own parameters.

Before the flight starts, the recorder asks each node of the loop (``recorder.nodes``, in
its own namespace) for all its parameters through the node's parameter services (what
``ros2 param dump`` does), so the bag describes the flight the nodes fly, whoever started
them (``ros2 run``, ``ros2 launch``, the runner, in one process or several). Only then does
it announce ``ready``: add ``recorder`` to the plant's ``lockstep.wait_for`` and the bag holds
the whole flight. Live retunes arrive on ``/parameter_events`` and are recorded as they
happen. When the plant reports the flight done, the bag is closed and the recorder exits; with
``recorder.after_flight: next`` it opens a new bag when the next flight's first state arrives
(a plant started again) and describes that flight while it starts, so a retune in its first
milliseconds may be missed and a bag that missed the first steps is scored as incomplete.

Log time is the message's simulation stamp (for ``hfv/applied``, the step from which a retune
acts); for the latched and other event topics (``/parameter_events``) it is the flight time the
recorder had reached when they arrived.
"""
from __future__ import annotations

import datetime
import json
import time
from typing import Any, Mapping

from rclpy.parameter import parameter_value_to_python
from rclpy.parameter_client import AsyncParameterClient
from rclpy.task import Future

from hfv_control import topics as T
from hfv_ros import messages as M
from hfv_ros.params import ParamNode
from hfv_ros.spin import ReadyAnnouncer, run_node
from hfv_ros.timers import wall_timer

from hfv_control.core.specs import LOOP_NODES, NODE_PARAMETERS, RECORDER_SPECS, SCHEMA
from hfv_control.io.bag import BagError, BagWriter, rosbag2_qos

#: A parameter request unanswered for this long is sent again (see Recorder.describe_nodes).
ASK_AGAIN_S = 1.0
SPECS = RECORDER_SPECS
#: Topics every flight publishes: the recorder is ready once it has matched all of them.
REQUIRED = (T.STATE, T.OUTPUTS_TOPIC, T.DISTURBANCE, T.ELEVATOR_CMD, T.ADAPTATION_TOPIC)
LATCHED = (T.COMMAND, T.DONE)


def default_bag_dir() -> str:
    return "bags/" + datetime.datetime.now().strftime("%Y%m%d-%H%M%S")


def offered(endpoints) -> list:
    """rosbag2's ``offered_qos_profiles`` from the graph's publisher endpoints."""
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, ReliabilityPolicy
    out = []
    for e in endpoints:
        q = e.qos_profile
        out.append(rosbag2_qos(None if q.history == HistoryPolicy.KEEP_ALL else q.depth,
                               reliable=q.reliability == ReliabilityPolicy.RELIABLE,
                               latched=q.durability == DurabilityPolicy.TRANSIENT_LOCAL))
    return out


def describe(nodes: Mapping[str, dict], missing: list[str], namespace: str) -> dict:
    """The run description of a bag: every node's parameters as it reported them, and the
    flight's: the package's parameters (rclpy's own left out), each from the first node in
    :data:`LOOP_NODES` order that declares it, with the names on which the nodes differ."""
    merged: dict[str, Any] = {}
    owner: dict[str, str] = {}
    disagree: dict[str, dict] = {}
    for fqn, params in nodes.items():
        for name, value in params.items():
            if name not in SCHEMA:
                continue
            if name not in merged:
                merged[name], owner[name] = value, fqn
            elif merged[name] != value:
                disagree.setdefault(name, {owner[name]: merged[name]})[fqn] = value
    plant = next((p for n, p in nodes.items() if n.endswith("/plant")), {})
    controller = next((p for n, p in nodes.items() if n.endswith("/controller")), {})
    return {"scenario": plant.get("scenario"), "law": controller.get("law"), "seed": plant.get("seed"),
            "namespace": namespace, "parameters": merged, "nodes": dict(nodes), "missing_nodes": missing,
            "disagreements": disagree}


class Recorder(ParamNode):
    """Records a flight's topics and parameters to a rosbag2 bag (MCAP or sqlite3)."""

    NODE_NAME = "recorder"
    SPECS = SPECS
    KNOWN = NODE_PARAMETERS
    #: Asked to stop, how long the recorder still takes what has arrived (the end-of-flight report
    #: that came as the launch was stopping it) before closing the bag (hfv_ros.spin.drain).
    DRAIN_S = 1.0
    #: At the plant's end report, how long (wall) the answers to its last state may still come:
    #: the plant has them (it ends a lockstep flight once they are in), but each comes to the
    #: recorder from its own writer, and the report can overtake the controller's last command.
    LAST_ANSWERS_S = 1.0
    #: The loop topics that answer a state, each stamped with the state's time.
    ANSWERS = (T.ELEVATOR_CMD, T.DISTURBANCE, T.ESTIMATE, T.ADAPTATION_TOPIC)

    def __init__(self, *, bag_dir: str | None = None, storage: str | None = None, **kwargs):
        super().__init__(self.NODE_NAME, SPECS, **kwargs)
        self.base_dir = bag_dir or self.p["recorder.bag_dir"] or default_bag_dir()
        self.storage = storage or self.p["recorder.storage"]
        self.flights = 0
        self.awaiting_next = False
        self.finished = Future()
        self.subs = {t.name: M.subscription(self, t, self._loop_callback(t), T.RECORD_SUB, raw=True)
                     for t in T.LOOP + (T.STATE_TRUE,)}
        self.subs[T.REFERENCE.name] = M.subscription(self, T.REFERENCE, self._event_callback(T.REFERENCE),
                                                     T.RECORD_SUB, raw=True)
        for t in LATCHED:
            self.subs[t.name] = M.subscription(self, t, self._event_callback(t), T.LATCHED_SUB, raw=True)
        self.subs[T.PARAMETER_EVENTS.name] = M.subscription(self, T.PARAMETER_EVENTS,
                                                            self._event_callback(T.PARAMETER_EVENTS),
                                                            T.PARAMETER_EVENTS_QOS, raw=True)
        self.subs[T.APPLIED.name] = M.subscription(self, T.APPLIED, self._event_callback(T.APPLIED), T.RECORD_SUB,
                                                   raw=True)
        self.param_clients = {name: AsyncParameterClient(self, name) for name in self.p["recorder.nodes"]}
        self.new_bag()
        self.ready = ReadyAnnouncer(self, self.ready_to_record)
        wall_timer(self, 0.05, self.describe_nodes)

    # -- the bag ---------------------------------------------------------------------------------
    def new_bag(self) -> None:
        """Open the next bag and start describing the flight afresh."""
        self.flights += 1
        self.bag_dir = self.base_dir if self.flights == 1 else f"{self.base_dir}-{self.flights}"
        self.writer: BagWriter | None = BagWriter(self.bag_dir, storage=self.storage,
                                                  namespace=self.get_namespace()).__enter__()
        self.described: dict[str, dict] = {}
        self.missing: list[str] = []
        self.asked: dict[str, float] = {}  # node -> when its parameters were last asked for
        self.run_set = False
        self.t0: float | None = None  # when the flight's topics had publishers: the give-up clock starts
        self.opened = time.monotonic()
        self.said_waiting = False
        self.flight_ns = 0
        self.latest_ns: dict[str, int] = {}  # each loop topic's latest stamp in this flight
        self.ending: tuple[Any, float] | None = None  # the end report, and until when to wait for the last answers
        self.topics_added = False
        self.get_logger().info(f"recording to {self.bag_dir}")

    def close(self) -> None:
        if self.writer is not None:
            writer, self.writer = self.writer, None  # closed once, even if closing fails
            writer.close()
            self.get_logger().info(f"bag closed: {self.bag_dir} ({writer.count} messages)")

    def destroy_node(self):
        self.close()
        return super().destroy_node()

    def _loop_callback(self, topic):
        def record(data):
            ns = T.header_stamp_ns(data)
            if self.ending is not None and ns == 0 and topic is T.STATE:  # the next flight's first state
                self.end_when_answered(now=True)
            if self.writer is None:
                if not (self.awaiting_next and ns == 0 and topic is T.STATE):
                    return
                self.awaiting_next = False
                self.new_bag()
            assert self.writer is not None  # new_bag() opened one
            self.flight_ns = max(self.flight_ns, ns)
            self.latest_ns[topic.name] = max(self.latest_ns.get(topic.name, -1), ns)
            self.writer.write(topic, ns, data)
            if self.ending is not None:
                self.end_when_answered()
        return record

    def _event_callback(self, topic):
        def record(data):
            if self.writer is None:
                return
            own_stamp = topic is T.COMMAND or topic is T.APPLIED  # the step it is for; the others, when heard
            self.writer.write(topic, T.header_stamp_ns(data) if own_stamp else self.flight_ns, data)
            if topic is T.DONE:
                self.flight_done(data)
        return record

    def flight_done(self, data) -> None:
        from std_msgs.msg import String
        from rclpy.serialization import deserialize_message
        try:
            report = json.loads(deserialize_message(bytes(data), String).data)
        except ValueError:
            report = {}
        self.get_logger().info(f"the plant reports the flight {report.get('status', 'done')}")
        if report.get("status") not in ("completed", "realtime_missed"):  # ended early: the rest is not coming
            self.end_flight(report)
            return
        if self.ending is None:  # a second end report changes nothing
            self.ending = (report, time.monotonic() + self.LAST_ANSWERS_S)
            self.end_timer = wall_timer(self, 0.01, self.end_when_answered)
        self.end_when_answered()

    def unanswered(self) -> list[str]:
        """The answer topics heard in this flight whose answer to its last state has not come."""
        return [t.name for t in self.ANSWERS if -1 < self.latest_ns.get(t.name, -1) < self.flight_ns]

    def end_when_answered(self, now: bool = False) -> None:
        """Close the bag once every answer to the last state is in it, or the wait is over (or
        ``now``: the next flight has begun)."""
        if self.ending is None:
            return
        report, until = self.ending
        late = self.unanswered()
        if late and time.monotonic() < until and not now:
            return
        self.ending = None
        self.destroy_timer(self.end_timer)
        if late:
            self.get_logger().warning(f"closing the bag without the answer to the last state on {', '.join(late)}"
                                      f" ({self.LAST_ANSWERS_S:g} s after the plant's end report)")
        self.end_flight(report)

    def end_flight(self, report) -> None:
        self.close()
        if self.p["recorder.after_flight"] == "next":
            self.awaiting_next = True
        elif not self.finished.done():
            self.finished.set_result(report)

    # -- the flight's description ----------------------------------------------------------------
    def describe_nodes(self) -> None:
        """Ask every node for its parameters (list, then get); give up on one after the timeout,
        counted from when the topics a flight needs have publishers (the plant's, the injector's
        and the controller's: the loop is up, so each node should answer at once). Before that
        the flight cannot start, and nodes started by hand, one command after another, may take
        a while to come; a recorder still waiting for them after the timeout says which."""
        if self.writer is None or self.run_set:
            return
        now = time.monotonic()
        timeout = self.p["recorder.describe_timeout_s"]
        if self.t0 is None:
            silent = self.unpublished()
            if not silent:
                self.t0 = now
            elif now - self.opened > timeout and not self.said_waiting:
                self.said_waiting = True
                self.get_logger().warning(f"no publisher on {', '.join(silent)} after {timeout:g} s: waiting for"
                                          " the flight's nodes (the bag describes them once they are up)")
        for name, client in self.param_clients.items():
            if name in self.described or name in self.missing:
                continue
            if name in self.asked and now - self.asked[name] < ASK_AGAIN_S:
                continue
            if self.t0 is not None and now - self.t0 > timeout:
                self.missing.append(name)
                why = "no answer from the parameter services" if name in self.asked else "no parameter services"
                self.get_logger().warning(f"{why} of node '{name}' after {timeout:g} s: the bag records it as"
                                          " missing")
            elif client.services_are_ready():
                # A request (or its response: rmw's 'failed to send response') can be lost while
                # discovery is still matching the service's endpoints: ask again until answered.
                self.asked[name] = now
                client.list_parameters(callback=lambda f, n=name, g=self.flights: self._listed(n, g, f))
        if self.ready_described():
            order = [n for n in LOOP_NODES if n in self.described] + [n for n in self.described if n not in LOOP_NODES]
            nodes = {self._fqn(n): self.described[n] for n in order}
            self.writer.set_run(describe(nodes, self.missing, self.get_namespace()))
            self.run_set = True

    def _fqn(self, name: str) -> str:
        ns = self.get_namespace().rstrip("/")
        return f"{ns}/{name}"

    def _wanted(self, name: str, flight: int) -> bool:
        """An answer still wanted: asked for this flight's bag, the node not yet described or
        given up on (answers to a request asked again, or to an earlier flight, are dropped)."""
        return flight == self.flights and self.writer is not None and name not in self.described \
            and name not in self.missing

    def _listed(self, name: str, flight: int, fut) -> None:
        if not self._wanted(name, flight):
            return
        names = list(fut.result().result.names)
        self.asked[name] = time.monotonic()
        self.param_clients[name].get_parameters(names, callback=lambda f: self._got(name, flight, names, f))

    def _got(self, name: str, flight: int, names: list[str], fut) -> None:
        if not self._wanted(name, flight):
            return
        values = [parameter_value_to_python(v) for v in fut.result().values]
        self.described[name] = {k: (list(v) if isinstance(v, (list, tuple)) or hasattr(v, "tolist") else v)
                                for k, v in zip(names, values)}
        self.asked.pop(name, None)

    def unpublished(self) -> list[str]:
        """The topics a flight needs that have no publisher yet."""
        return [t.name for t in REQUIRED if self.subs[t.name].get_publisher_count() < 1]

    def ready_described(self) -> bool:
        return len(self.described) + len(self.missing) == len(self.param_clients)

    def ready_to_record(self) -> bool:
        """Every node described and every loop topic matched: declare the topics with the QoS
        their publishers offer, and say so."""
        if not self.run_set or self.unpublished() or self.writer is None:
            return False
        if not self.topics_added:
            for t in T.RECORDED:
                self.writer.add(t, offered(self.get_publishers_info_by_topic(self.subs[t.name].topic_name)))
            self.topics_added = True
        return True


def main(args=None) -> int:
    try:
        return run_node(Recorder, args)
    except BagError as e:
        import sys
        print(f"recorder: error: {e}", file=sys.stderr)
        return 2
