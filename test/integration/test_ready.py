"""The ready handshake's second half: a loop writer holds a flight's first message until every
node the plant waited for that reads its topic shows in the writer's own graph."""
from __future__ import annotations

import time

import rclpy
from rclpy.context import Context
from rclpy.node import Node

from hfv_plant import topics as T
from hfv_ros import messages as M
from hfv_ros.spin import Ready, ReadyBook, make_executor


def test_an_announcement_reads_back_as_written():
    for text in ["collector", "collector reads /hfv/elevator_cmd /hfv/state", "plant reads /hfv/ready waits",
                 "plant reads /hfv/ready waits controller collector"]:
        assert Ready.parse(text).text() == text
    plant = Ready.parse("plant reads /a waits controller collector")
    assert plant == Ready("plant", frozenset({"/a"}), ("controller", "collector"))
    assert Ready.parse("plant waits").waits == () and Ready.parse("observer").waits is None


def _spin(ex, until, timeout_s):
    deadline = time.monotonic() + timeout_s
    while not until() and time.monotonic() < deadline:
        ex.spin_once(timeout_sec=0.01)
    return until()


def test_the_first_message_waits_for_an_announced_reader_its_graph_does_not_show_yet(ros_domain):
    ctx = Context()
    rclpy.init(context=ctx)
    try:
        writer = Node("writer", context=ctx, enable_rosout=False)
        book = ReadyBook(writer)
        cmd = M.LoopPublisher(writer, T.ELEVATOR_CMD, timeout_s=0.1, expect=book.expected_readers,
                              expect_timeout_s=60.0)
        announcer = Node("announcer", context=ctx, enable_rosout=False)
        ready = M.publisher(announcer, T.READY)
        ghost = Node("ghost", context=ctx, enable_rosout=False)
        ex = make_executor(ctx)
        for n in (writer, announcer, ghost):
            ex.add_node(n)
        # No node publishing the states announces (a player, a plant of your own): the graph alone says who reads.
        assert book.expected_readers(cmd.topic_name) == set()
        # The plant's word that its flight waited for 'ghost', and ghost's that it reads the
        # command: ghost's reader itself does not exist yet (a graph that has not caught up).
        ready.publish(M.msg_type(T.READY)(data=Ready("ghost", frozenset({"/hfv/elevator_cmd"}), None).text()))
        ready.publish(M.msg_type(T.READY)(data=Ready("plant", frozenset(), ("ghost",)).text()))
        assert _spin(ex, lambda: book.expected_readers(cmd.topic_name) == {"ghost"}, 10.0)

        cmd.send(0, [0.25])
        _spin(ex, lambda: False, 0.5)  # well past the graph's own timeout_s
        assert cmd.held and not cmd.open, "the first command went out before ghost's reader showed"

        got = []
        ghost.create_subscription(M.msg_type(T.ELEVATOR_CMD), T.ELEVATOR_CMD.name,
                                  lambda m: got.append(T.stamp_ns(m.header.stamp)), M.qos(T.RECORD_SUB))
        assert _spin(ex, lambda: got, 10.0), "released, the held first command must reach ghost"
        assert got == [0] and cmd.open and not cmd.held

        # A writer joining a flight in progress (its first message past step 0) does not wait.
        book.on_ready(M.msg_type(T.READY)(data=Ready("plant", frozenset(), ("ghost", "absent")).text()))
        assert book.expected_readers(cmd.topic_name) is None
        late = M.LoopPublisher(writer, T.DISTURBANCE, timeout_s=0.1, expect=book.expected_readers)
        late.send(5_000_000, [0.0, 0.0, 0.0])
        assert late.open and not late.held
        ex.shutdown()
    finally:
        rclpy.try_shutdown(context=ctx)
