"""The package's own timers."""
from __future__ import annotations

from typing import Callable

from rclpy.node import Node


def wall_timer(node: Node, period_s: float, callback: Callable[[], None]):
    """A timer on the steady (wall) clock, whatever ``use_sim_time`` says: the package's own
    timers (handshakes, watchdogs, diagnostics, the realtime step) must run before the plant
    publishes its first ``/clock``, and a node's simulation clock stands still until then."""
    from rclpy.clock import Clock, ClockType
    return node.create_timer(period_s, callback, clock=Clock(clock_type=ClockType.STEADY_TIME))
