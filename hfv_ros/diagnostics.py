"""Each node's health on ``/diagnostics`` (absolute, where the diagnostic aggregator, rqt and
Foxglove look), once a second: counters and values as key/value pairs, a level and the latest
message. The level is the worst an event has raised it to (WARN: a rejected or stale input;
ERROR: a timeout, a lost observer), unless the node computes it itself (:attr:`level_of`).
"""
from __future__ import annotations

from typing import Any, Callable

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.node import Node

OK, WARN, ERROR = 0, 1, 2


class Diagnostics:
    """Counters and last messages of one node, published on ``/diagnostics``."""

    def __init__(self, node: Node, period_s: float = 1.0):
        from hfv_ros.messages import publisher
        from hfv_plant.topics import DIAGNOSTICS
        self.node = node
        self.counts: dict[str, int] = {}
        self.values: dict[str, str] = {}
        self.last: str = ""
        self.level = OK  # an int: DiagnosticStatus.OK/WARN/ERROR are bytes (octet) in rclpy
        #: If set, ``() -> (level, message or "")`` replaces the event level at each publish.
        self.level_of: Callable[[], tuple[int, str]] | None = None
        self.pub = publisher(node, DIAGNOSTICS)
        from hfv_ros.timers import wall_timer
        self.timer = wall_timer(node, period_s, self.publish)

    def count(self, key: str, message: str = "", *, level: int = WARN, log_every: int = 0) -> None:
        """Count ``key``; with a message, also raise the level and log the first (and every ``log_every``-th)."""
        n = self.counts.get(key, 0) + 1
        self.counts[key] = n
        if message:
            self.last = message
            self.level = max(self.level, level)
            if n == 1 or (log_every and n % log_every == 0):
                self.node.get_logger().warning(f"{message} (#{n})" if n > 1 else message)

    def set(self, key: str, value: Any) -> None:
        self.values[key] = str(value)

    def status(self) -> DiagnosticStatus:
        level, message = self.level, self.last
        if self.level_of is not None:
            computed, why = self.level_of()
            level = max(level, computed)
            message = why or message
        # named by the node's fully qualified name: two vehicles' controllers are told apart
        st = DiagnosticStatus(level=bytes([level]), name=self.node.get_fully_qualified_name(),
                              hardware_id="hfv_control", message=message or "ok")
        st.values = [KeyValue(key=k, value=str(v)) for k, v in {**self.counts, **self.values}.items()]
        return st

    def publish(self) -> None:
        if not self.node.context.ok():
            return
        msg = DiagnosticArray(status=[self.status()])
        msg.header.stamp = self.node.get_clock().now().to_msg()
        self.pub.publish(msg)
