"""The player node: publishes a recorded flight's topics (and ``/clock``) so nodes can fly against it.

Messages go out as the recorded bytes, in log-time (simulation-stamp) order, on the
contract's relative names (so they land in the player's namespace): ``rate`` paces them at
that factor of the recorded time, ``rate=None`` does not wait. The first goes out once every
topic played has a reader and every node of the package reading one has announced ``hfv/ready``
(its kernels loaded), at most ``wait_subscribers_s``. The ``hfv/done`` and
``/parameter_events`` records are not replayed: they describe the recorded flight, not the
one being flown now.
"""
from __future__ import annotations

import time
from typing import Sequence

from rclpy.node import Node

from hfv_control import topics as T
from hfv_ros import environment, messages as M, signals
from hfv_ros.spin import ReadyBook, make_executor

from hfv_control.io.bag import BagError, open_storage, read_bag

#: Replaying fast must not overwrite unacknowledged samples.
REPLAY_QOS = T.Qos(10000)
REPLAYED = tuple(t for t in T.RECORDED if t not in (T.DONE, T.PARAMETER_EVENTS, T.APPLIED))


def load_messages(path: str, topics: Sequence[str] | None = None) -> list[tuple[int, T.Topic, bytes]]:
    """``(log time ns, topic, bytes)`` of the bag, sorted by log time (stable). ``topics``: contract
    names (``hfv/state``, ``/hfv/state``) or the bag's own; one the bag does not have, or that is
    not replayed, is a BagError naming it and the bag's replayable topics, before anything is read.
    A storage cut short is a BagError too: what is played is a whole recording (salvage it first)."""
    flight = read_bag(path)  # validates the bag with one clear error
    if flight.damage:
        raise BagError(f"{path}: {flight.damage}: hfv-replay plays whole bags; `hfv-score --salvage {path} OUT`"
                       " writes one of what it holds")
    namespace = flight.info.get("namespace", "/")
    replayed = {T.absolute(t.name, namespace): t for t in REPLAYED}
    names = {t.name for t in REPLAYED}
    # a contract name in the bag's namespace, as before; any other name as the bag spells it
    asked = {n: T.absolute(n.lstrip("/") if n.lstrip("/") in names else n, namespace) for n in topics or ()}
    out = []
    try:
        with open_storage(path) as storage:
            in_bag = {t.topic for t in storage.topics}
            for n, resolved in asked.items():
                if resolved not in replayed or resolved not in in_bag:
                    why = ("not in the bag" if resolved not in in_bag
                           else "not replayed (it describes the recorded flight)")
                    raise BagError(f"{path}: topic {n}: {why}; the bag's replayable topics:"
                                   f" {', '.join(sorted(in_bag & replayed.keys())) or '(none)'}")
            by_name = {k: t for k, t in replayed.items() if k in in_bag and (not asked or k in asked.values())}
            for topic, stamp, raw in storage.messages():
                if topic.topic in by_name:
                    out.append((stamp, by_name[topic.topic], bytes(raw)))
    except BagError:
        raise
    except Exception as e:  # noqa: BLE001
        raise BagError(f"{path}: unreadable bag ({type(e).__name__}: {e})") from None
    out.sort(key=lambda m: m[0])
    return out


class Player(Node):
    """Publishes recorded messages with their clock."""

    def __init__(self, messages: list[tuple[int, T.Topic, bytes]], *, rate: float | None, **kwargs):
        super().__init__("player", **kwargs)
        self.messages = messages
        self.rate = rate
        topics = {t.name: t for _, t, _ in messages}
        self.pubs = {name: self.create_publisher(M.msg_type(t), t.name, M.qos(REPLAY_QOS))
                     for name, t in topics.items()}
        self.pub_clock = self.create_publisher(M.msg_type(T.CLOCK), T.CLOCK.name, M.qos(REPLAY_QOS))
        self.i = 0
        self.clock = M.msg_type(T.CLOCK)()
        self.book = ReadyBook(self)  # the nodes that announced hfv/ready

    def matched(self, subscribers: int = 1) -> bool:
        """Every topic played has ``subscribers`` readers or more, and each reader the graph shows for
        it is matched to this player's writer: one reader matched (a recorder's) says nothing of
        another's (an observer's), and a reader not matched yet loses what comes before it is."""
        def readers(pub) -> int:
            return len(self.get_subscriptions_info_by_topic(pub.topic_name))
        return all(p.get_subscription_count() >= max(subscribers, readers(p)) for p in self.pubs.values())

    def unready(self) -> list[str]:
        """The package's nodes reading what is played that have not announced ``hfv/ready`` (a
        node of the package drops what comes before its kernels are loaded, then joins late)."""
        ours = {"plant", "disturbance_injector", "observer", "controller", "recorder"}
        readers = {i.node_name for p in self.pubs.values() for i in self.get_subscriptions_info_by_topic(p.topic_name)}
        return sorted((readers & ours) - self.book.names())

    def readers_ready(self) -> bool:
        return not self.unready()

    def publish_due(self, t0_wall: float) -> bool:
        """Publish every message due by now; False when all are out."""
        t_first = self.messages[0][0] if self.messages else 0
        now = time.monotonic()
        while self.i < len(self.messages):
            ns, topic, data = self.messages[self.i]
            if self.rate is not None and (ns - t_first) * 1e-9 / self.rate > now - t0_wall:
                return True
            M.set_stamp(self.clock.clock, ns)
            self.pub_clock.publish(self.clock)
            self.pubs[topic.name].publish(data)
            self.i += 1
            if self.rate is None:
                return True  # one message at a time: the executor delivers it before the next
        return False


def replay(path: str, *, rate: float | None = 1.0, topics=None, context=None, extra_nodes=(),
           wait_subscribers_s: float = 10.0, timing: dict | None = None) -> int:
    """Play a bag; returns the number of messages published. Stops early on SIGINT/SIGTERM
    (with :mod:`hfv_ros.signals` installed). ``timing``, if given, receives the recorded
    span published and the wall time it took (``recorded_s``, ``wall_s``)."""
    msgs = load_messages(path, topics)
    own = context is None
    if own:
        environment.configure()
        signals.rclpy_init([])
    try:
        player = Player(msgs, rate=rate, context=context)
        ex = make_executor(context)
        ex.add_node(player)
        for n in extra_nodes:
            ex.add_node(n)
        deadline = time.monotonic() + wait_subscribers_s
        while not (player.matched() and player.readers_ready()) and time.monotonic() < deadline \
                and not signals.stop_requested():
            ex.spin_once(timeout_sec=0.05)
        if player.unready():
            player.get_logger().warning(f"playing though {', '.join(player.unready())} never announced hfv/ready"
                                        f" in {wait_subscribers_s:g} s: they may miss the first messages")
        t0 = time.monotonic()
        while not signals.stop_requested() and player.publish_due(t0):
            for _ in range(1 if rate is not None else 4):
                ex.spin_once(timeout_sec=0.0005 if rate is not None else 0.0)
        if timing is not None:
            span = msgs[player.i - 1][0] - msgs[0][0] if player.i else 0
            timing.update(recorded_s=span * 1e-9, wall_s=time.monotonic() - t0)
        end = time.monotonic() + 0.5
        while time.monotonic() < end and not signals.stop_requested():
            ex.spin_once(timeout_sec=0.05)
        ex.shutdown()
        player.destroy_node()
        return player.i
    finally:
        if own:
            import rclpy
            rclpy.try_shutdown()
