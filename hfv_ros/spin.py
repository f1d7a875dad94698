"""How a node of the package runs: its executor, its ``main``, the ``ready`` handshake.

``run_node`` is every node executable's ``main``: the process policy (:mod:`.environment`),
the parameter files checked before anything starts, rclpy initialised without its own signal
handlers (:mod:`.signals`), the node spun until it is finished or asked to stop, then
destroyed and rclpy shut down, in that order, so nothing runs on a dead context.
"""
from __future__ import annotations

import contextlib
import os
import sys
import threading
import time
from typing import Any, Callable, NamedTuple, Protocol, Sequence

import rclpy
from rclpy.exceptions import InvalidParameterTypeException, InvalidParameterValueException
from rclpy.node import Node
from rclpy.parameter import Parameter
from std_msgs.msg import String

from hfv_plant import ros_arguments as arguments
from hfv_ros import environment, signals
from hfv_ros.messages import publisher, subscription
from hfv_ros.timers import wall_timer
from hfv_plant.topics import LATCHED_SUB, READY, STATE
from hfv_plant.schema import ParameterError, Schema


def make_executor(context=None):
    """The loop's executor: EventsExecutor (about 7x faster than single-threaded here)."""
    from rclpy.experimental import EventsExecutor
    return EventsExecutor(context=context)


def spin_until(executor, done: Callable[[], bool], *, context=None, poll_s: float = 0.1) -> None:
    """Spin ``executor`` until ``done()``, a stop request (SIGINT/SIGTERM) or a shutdown.

    Not ``EventsExecutor.spin()``: in this rclpy (7.1.6) it busy-waits on a CPU core while
    idle and returns neither on a signal nor on a shutdown; ``spin_once`` with a timeout sleeps.
    """
    context = context or rclpy.get_default_context()
    while context.ok() and not signals.stop_requested() and not done():
        executor.spin_once(timeout_sec=poll_s)


def warm_in_background(node: Node, warm: Callable[[], object]) -> threading.Event:
    """Run ``warm`` (the node's first use of its compiled kernels: importing numba and loading its
    cache take a second or two) in a thread while the node spins and is discovered; the event
    is set when it is done (a node announces ``ready`` only then)."""
    done = threading.Event()

    def run() -> None:
        try:
            warm()
            warm_logging()
        except Exception as e:  # noqa: BLE001 - the first real step will raise it again, in the node
            node.get_logger().error(f"loading the compiled kernels failed: {type(e).__name__}: {e}")
        finally:
            done.set()
    threading.Thread(target=run, name=f"{node.get_name()}-warm", daemon=True).start()
    return done


def arrival(node: Node, ns: int, joined: bool, warmed: threading.Event, *, finite: bool = True,
            afresh: str = "") -> str:
    """What a loop node makes of a state stamped ``ns`` (``joined``: it has joined this flight):
    ``"backlog"`` before it has joined while its kernels still load (a state queued from before,
    not one to join at: it joins at a later one); ``"start"`` for a new run (``ns`` 0) or, a
    finite state, to join a run in progress (said in a warning, with ``afresh``: what starts over);
    else ``"on"``."""
    if not joined and ns > 0 and not warmed.is_set():
        return "backlog"
    if (ns == 0 or not joined) and finite:
        if ns > 0:
            node.get_logger().warning(f"joining a run in progress at t = {ns * 1e-9:.6f} s"
                                      + (f": {afresh}" if afresh else ""))
        return "start"
    return "on"


def warm_logging() -> None:
    """Pay now, before the flight, what rclpy's logger pays on a node's first messages: each call
    looks its caller's source line up (``inspect.getframeinfo``), which reads the source file of
    every module it walks through and, on the first call, resolves the path of every module
    loaded: 35 ms here for the first message, in a realtime flight 35 late steps. The source
    lines of every module loaded go into ``linecache`` once (about 0.15 s, in the background
    while the node is discovered); a message then costs what rclpy's lookup of the caller costs
    (about 0.5 ms: the reason the loop's nodes log an event's first occurrence, then count it)."""
    import inspect
    import linecache
    for module in list(sys.modules.values()):
        path = getattr(module, "__file__", None)
        if isinstance(path, str) and path.endswith(".py"):
            linecache.getlines(path)
    frame = inspect.currentframe()  # None only where Python keeps no frames (not CPython)
    if frame is not None:
        inspect.getframeinfo(frame)


class Ready(NamedTuple):
    """One ``hfv/ready`` announcement: ``<name> reads <topic> ... [waits <name> ...]``."""

    name: str
    reads: frozenset[str]  # the resolved topics the node reads
    waits: tuple[str, ...] | None  # the plant's: the nodes its flight waited for

    @classmethod
    def parse(cls, text: str) -> "Ready":
        name, *rest = text.split() or [""]
        sections: dict[str, list[str]] = {"reads": []}
        key = None
        for token in rest:
            if token in ("reads", "waits"):
                key = token
                sections.setdefault(key, [])
            elif key is not None:
                sections[key].append(token)
        waits = sections.get("waits")
        return cls(name, frozenset(sections["reads"]), None if waits is None else tuple(waits))

    def text(self) -> str:
        return " ".join([self.name] + (["reads", *sorted(self.reads)] if self.reads else [])
                        + (["waits", *self.waits] if self.waits is not None else []))


class ReadyBook:
    """What ``hfv/ready`` has said: each announcing node's name and the topics it reads.

    A lockstep flight's first message on a loop topic must reach every node the plant waited
    for that reads the topic. Its writer cannot learn that from its own graph alone: discovery
    is not symmetric, and a passive reader (the collector, a recorder) can have matched a
    controller's writer while the controller's side has not seen the reader yet; a command
    sent then is lost to it. The plant says whom its flight waited for (``waits``), each of
    those says what it reads: :meth:`expected_readers` is then exact.
    """

    def __init__(self, node: Node):
        self.node = node
        self.heard: dict[str, Ready] = {}
        self.sub = subscription(node, READY, self.on_ready, LATCHED_SUB)

    def on_ready(self, msg: String) -> None:
        ready = Ready.parse(msg.data)
        self.heard[ready.name] = ready

    def names(self) -> set[str]:
        return set(self.heard)

    def unannounced_state_publishers(self) -> set[str]:
        """The nodes publishing the states and ``hfv/ready`` that have not announced yet (the
        package's plant before its flight starts)."""
        def nodes(topic: str) -> set[str]:
            return {i.node_name for i in self.node.get_publishers_info_by_topic(topic)}
        return (nodes(self.node.resolve_topic_name(STATE.name)) & nodes(self.sub.topic_name)) - set(self.heard)

    def expected_readers(self, topic_name: str, waits: Sequence[str] | None = None) -> set[str] | None:
        """The nodes a flight's first message on ``topic_name`` (resolved) must reach: those of
        ``waits`` (default: the plant's announced ``waits``) that announced reading it. None while
        that is not known yet: a waited-for node's announcement not heard, or the plant's, when
        the node publishing the states publishes ``hfv/ready`` and has not announced yet (a
        player, or a plant of your own that does not announce or announces no ``waits``, leaves
        nothing to expect: the graph alone says who reads)."""
        if waits is None:
            plants = [r.waits for r in self.heard.values() if r.waits is not None]
            if plants:
                waits = plants[0]
            elif self.unannounced_state_publishers():
                return None
            else:
                return set()
        if any(n not in self.heard for n in waits):
            return None
        return self.readers_among(topic_name, waits)

    def readers_among(self, topic_name: str, names: Sequence[str]) -> set[str]:
        """Those of ``names`` that announced reading ``topic_name``."""
        return {n for n in names if n in self.heard and topic_name in self.heard[n].reads}

    def heard_among(self, names: Sequence[str]) -> list[str]:
        return [n for n in names if n in self.heard]


class ReadyAnnouncer:
    """Announce ``<node name> reads <topics>`` on ``hfv/ready`` once this node's own endpoints
    match (the topics: those of the node's subscriptions then).

    Across processes a node cannot see whether the others' publishers matched it, so each
    one says so itself (latched: late joiners hear it). ``matched`` checks real matches
    (``get_subscription_count`` / ``get_publisher_count``), not the graph. The topics it reads
    let the writers hold a flight's first message until they have it (:class:`ReadyBook`).
    """

    def __init__(self, node: Node, matched: Callable[[], bool], period_s: float = 0.02,
                 warmed: threading.Event | None = None):
        self.node = node
        self.matched = matched
        self.warmed = warmed
        self.pub = publisher(node, READY)
        self.announced = False
        self.timer = wall_timer(node, period_s, self.poll)

    def poll(self) -> None:
        if (self.warmed is None or self.warmed.is_set()) and self.matched():
            self.announce()
            self.timer.cancel()

    def announce(self) -> None:
        self.pub.publish(ready_message(self.node))
        self.announced = True


def ready_message(node: Node, waits: Sequence[str] | None = None) -> String:
    """``node``'s announcement: its name, the topics of its subscriptions, whom it waited for."""
    return String(data=Ready(node.get_name(), frozenset(s.topic_name for s in node.subscriptions),
                             None if waits is None else tuple(waits)).text())


# --- main -------------------------------------------------------------------------------------

def start_overrides(args: Sequence[str], name: str, namespace: str = "/") -> list[Parameter]:
    """The values the command line ``args`` (program name first) gives the node created as
    ``name`` in ``namespace``, read as rcl reads them (:mod:`.arguments`), as rclpy Parameters
    for ``Node(parameter_overrides=...)``. Raises ArgumentError."""
    return [Parameter(k, value=v) for k, v in arguments.node_overrides(list(args[1:]), name, namespace).items()]


class NodeClass(Protocol):
    """What :func:`run_node` makes its node with: a node class, whose ``NODE_NAME`` is its default name."""

    NODE_NAME: str

    def __call__(self, **kwargs: Any) -> Node: ...


def run_node(factory: NodeClass, args: Sequence[str] | None = None, *,
             known: Schema | None = None, teardown_s: float = signals.TEARDOWN_S) -> int:
    """``main()`` of a node executable. Exit status: 0, or the node's ``exit_code`` when it
    has one (the plant: 1 for a flight that did not complete); 2 for bad parameters; 1, with
    every thread's stack on stderr, when tearing down takes over ``teardown_s``. The node
    (``factory``, whose ``NODE_NAME`` is its default name) gets the values its command line
    gives it (:func:`start_overrides`) as ``parameter_overrides``; ``known`` (default: the
    factory's ``KNOWN``): every name a node of the graph declares, to refuse the others
    (:class:`~hfv_ros.params.ParamNode`)."""
    environment.configure()
    args = list(sys.argv if args is None else args)
    prog = os.path.basename(args[0])
    if any(a in ("-h", "--help") for a in args[1:]) and "--ros-args" not in args:
        print(f"usage: {prog} [--ros-args -p NAME:=VALUE --params-file FILE ...]\n"
              f"{(factory.__doc__ or '').strip().splitlines()[0] if factory.__doc__ else ''}\n"
              f"Parameters: ros2 param describe while it runs, or docs/parameters.md of hfv_control.")
        return 0
    try:
        signals.rclpy_init(args)  # rcl reads the ROS arguments first: a malformed rule is its to refuse
    except Exception as e:  # noqa: BLE001 - rcl reports a malformed --ros-args here
        print(f"{prog}: error: cannot start: {str(e).strip().splitlines()[0]}", file=sys.stderr)
        return 2
    try:
        overrides = start_overrides(args, factory.NODE_NAME)
    except arguments.ArgumentError as e:
        print(f"{prog}: error: {e}", file=sys.stderr)
        rclpy.try_shutdown()
        return 2
    signals.install(keep=True)
    node = ex = None
    try:
        try:
            node = factory(parameter_overrides=overrides,
                           known=known if known is not None else getattr(factory, "KNOWN", None))
        except (ParameterError, InvalidParameterTypeException, InvalidParameterValueException) as e:
            print(f"{prog}: error: {e}", file=sys.stderr)
            return 2
        if signals.stop_requested():
            return 0
        ex = make_executor()
        ex.add_node(node)

        def finished() -> bool:
            future = getattr(node, "finished", None)
            return bool(future and future.done())
        spin_until(ex, finished)
        if signals.stop_requested() and hasattr(node, "stopped"):
            node.stopped()  # e.g. the plant says so in its end report
        drain_s = getattr(node, "DRAIN_S", 0.0)
        if signals.stop_requested() and drain_s > 0.0:
            drain(ex, finished, drain_s)
        return int(getattr(node, "exit_code", 0))
    finally:
        _teardown(node, ex, teardown_s)


def drain(executor, done: Callable[[], bool], seconds: float, *, context=None) -> None:
    """Asked to stop, take what has already arrived for up to ``seconds`` (until ``done()``): a
    recorder stopped as the flight ends (``ros2 launch`` stops every node when the plant exits)
    still has the end-of-flight report to write, which its reader has acknowledged."""
    context = context or rclpy.get_default_context()
    deadline = time.monotonic() + seconds
    while context.ok() and not done() and time.monotonic() < deadline:
        executor.spin_once(timeout_sec=0.05)


def _teardown(node: Node | None, ex, teardown_s: float) -> None:
    """Close what the node writes (the recorder's bag), however long that takes; then shut down
    the executor, destroy the node and shut rclpy down, each of which waits on DDS, under
    :func:`signals.exit_if_stuck`. Each step runs whatever the ones before it raised; an error
    is raised at the end, any earlier one as its context. The stop handlers stay: a process
    that has finished its flight and gets a SIGINT as it exits (``ros2 launch`` shutting down
    when the plant is done) ends with its own status, not killed by the signal (-2)."""
    with contextlib.ExitStack() as steps:  # callbacks run last-in first-out: read from the bottom up
        steps.callback(signals.cancel_exit_if_stuck)
        steps.callback(rclpy.try_shutdown)
        if node is not None:
            steps.callback(node.destroy_node)
        if ex is not None:
            steps.callback(ex.shutdown)
        steps.callback(signals.exit_if_stuck, teardown_s)
        if node is not None and hasattr(node, "close"):
            steps.callback(node.close)
