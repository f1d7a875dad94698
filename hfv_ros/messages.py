"""The topic contract (:mod:`hfv_plant.topics`) bound to rclpy: message classes, QoS profiles,
and the loop's publishers (serialized bytes from the contract's writers)."""
from __future__ import annotations

from typing import Any, Callable, Iterable

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import Vector3Stamped
from rcl_interfaces.msg import ParameterEvent
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import String

from hfv_plant.topics import Qos, Topic, Writer

TYPES = {cls.__module__.split(".")[0] + "/msg/" + cls.__name__: cls
         for cls in (Vector3Stamped, JointState, String, Clock, DiagnosticArray, ParameterEvent)}


def msg_type(topic: Topic) -> type:
    return TYPES[topic.type_name]


def qos(q: Qos | Topic) -> QoSProfile:
    q = q.qos if isinstance(q, Topic) else q
    history: dict[str, Any] = (dict(history=HistoryPolicy.KEEP_ALL) if q.depth is None
                               else dict(history=HistoryPolicy.KEEP_LAST, depth=q.depth))
    return QoSProfile(**history, reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL if q.latched else DurabilityPolicy.VOLATILE)


def publisher(node, topic: Topic):
    """``node``'s publisher of ``topic`` with the contract's type and QoS."""
    return node.create_publisher(msg_type(topic), topic.name, qos(topic))


def subscription(node, topic: Topic, callback, q: Qos, *, raw: bool = False):
    """``node``'s subscription to ``topic`` with reader QoS ``q``."""
    return node.create_subscription(msg_type(topic), topic.name, callback, qos(q), raw=raw)


def set_stamp(stamp, ns: int) -> None:
    stamp.sec, stamp.nanosec = divmod(ns, 1_000_000_000)


def fill_vector3(msg: Vector3Stamped, ns: int, v: Iterable[float]) -> Vector3Stamped:
    set_stamp(msg.header.stamp, ns)
    msg.vector.x, msg.vector.y, msg.vector.z = (float(a) for a in v)
    return msg


def deserialize(b: bytes, type_name: str):
    from rclpy.serialization import deserialize_message
    return deserialize_message(bytes(b), TYPES[type_name])


class LoopPublisher:
    """A loop topic's publisher whose first message waits until it has matched every reader
    the graph knows on its topic (at most ``timeout_s``) and, given ``expect``, every node
    ``expect(topic)`` names (at most ``expect_timeout_s``; None: not known yet).

    The loop's topics are volatile: a sample published before the writer has matched a reader
    never reaches it. A reader's own match (what its node's ``ready`` says) does not mean the
    writer has matched it yet, and the writer's graph may not show the reader yet either, so a
    passive reader (the collector, a recorder) could miss the first steps. ``expect`` (the
    readers :class:`~hfv_ros.spin.ReadyBook` knows the flight waited for) closes that gap.
    Holding back only the first message costs nothing in lockstep (nothing moves before it)
    and delays realtime's first step by at most ``timeout_s``; later readers (a ``ros2 topic
    echo``) get current data from when they join. In realtime only the plant's publishers gate
    (``gate=False`` for the others): there the flight moves on without an input that is held
    back, and the plant's first state already waited for the graph.
    """

    def __init__(self, node, topic: Topic, timeout_s: float = 2.0, poll_s: float = 0.005, gate: bool = True,
                 expect: Callable[[str], set[str] | None] | None = None, expect_timeout_s: float = 10.0):
        import copy
        self._copy = copy.deepcopy
        self.node = node
        self.pub = publisher(node, topic)
        self.writer = Writer(topic)  # the loop's messages go out serialized (rclpy's raw path)
        self.topic_name = self.pub.topic_name
        self.open = not gate
        self.held: list = []
        self.deadline: float | None = None
        self.timeout_s = timeout_s
        self.expect = expect
        self.expect_timeout_s = expect_timeout_s
        self.joining = False  # the first message is a later step's: a flight in progress is joined
        self.poll_s = poll_s
        self.timer = None

    def get_subscription_count(self) -> int:
        return self.pub.get_subscription_count()

    def wait_for_all_acked(self, timeout) -> bool:
        return self.pub.wait_for_all_acked(timeout)

    def matched_all(self) -> bool:
        return self.pub.get_subscription_count() >= self.node.count_subscribers(self.topic_name)

    def unmatched_expected(self) -> set[str] | None:
        """The nodes ``expect`` names that the graph does not show reading this topic yet
        (None: who to expect is not known yet)."""
        if self.expect is None or self.joining:
            return set()
        expected = self.expect(self.topic_name)
        if expected is None:
            return None
        return expected - {i.node_name for i in self.node.get_subscriptions_info_by_topic(self.topic_name)}

    def send(self, ns: int, values) -> None:
        """Publish this step's message: stamp ``ns``, ``values`` (a vector's x, y, z or a
        layout's positions). A first message past step 0 joins a flight in progress: whom its
        start waited for is moot then (one of them may be gone)."""
        if not self.open and not self.held:
            self.joining = ns > 0
        self.publish(self.writer.encode(ns, values))

    def publish(self, msg) -> None:
        if self.open:
            self.pub.publish(msg)
            return
        self.held.append(self._copy(msg))  # a message object may be refilled by its publisher
        if self.timer is None:
            import time
            self.deadline = time.monotonic() + self.timeout_s
            from hfv_ros.timers import wall_timer
            self.timer = wall_timer(self.node, self.poll_s, self._release)
        self._release()

    def _release(self) -> None:
        import time
        assert self.deadline is not None  # set with the timer, before the first call
        missing = self.unmatched_expected()
        late = time.monotonic() - self.deadline
        if missing == set():
            if not (self.matched_all() or late > 0):
                return
        elif late < self.expect_timeout_s - self.timeout_s:
            return
        else:
            self.node.get_logger().warning(
                f"{self.topic_name}: the flight's first message goes out though"
                f" {', '.join(sorted(missing)) if missing else 'the nodes the flight waited for'} did not show"
                f" reading it within {self.expect_timeout_s:g} s: it may miss the first steps")
        self.open = True
        self.node.destroy_timer(self.timer)
        for m in self.held:
            self.pub.publish(m)
        self.held.clear()
