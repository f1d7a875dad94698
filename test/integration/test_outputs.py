"""hfv/outputs carries the elevator the plant flew and the stamp of its command, labelled by name."""
from __future__ import annotations

import numpy as np
from rclpy.node import Node
from sensor_msgs.msg import JointState

from hfv_control.ros import runner
from hfv_plant import topics as T
from hfv_plant.model import OUTPUT_LABELS
from hfv_ros.messages import qos
from hfv_ros.spin import ReadyAnnouncer

from rosutil import harsh


class OutputsListener(Node):
    """A passive reader that must not miss the start: it joins the ready handshake."""

    def __init__(self, ctx):
        super().__init__("outputs_listener", context=ctx, enable_rosout=False)
        self.rows: list[tuple[int, list[float]]] = []
        self.labels: list[str] = []
        sub = self.create_subscription(JointState, T.OUTPUTS_TOPIC.name, self.on, qos(T.RECORD_SUB))
        self.ready = ReadyAnnouncer(self, lambda: sub.get_publisher_count() >= 1)

    def on(self, m):
        self.labels = list(m.name)
        self.rows.append((T.stamp_ns(m.header.stamp), list(m.position)))


def test_outputs_report_the_applied_elevator_after_the_limits_and_its_command_stamp(ros_domain):
    limit_deg = 0.05  # the hybrid asks for more than this at the step: the plant clips
    p = harsh(0.5, elevator_limit_deg=limit_deg, **{"lockstep.wait_for": ("controller", "disturbance_injector",
                                                                         "outputs_listener")})
    seen = {}
    run = runner.run_in_process(p, timeout_s=60, extra_nodes=[lambda ctx: seen.setdefault("l", OutputsListener(ctx))])
    listener = seen["l"]
    assert listener.labels == list(T.OUTPUTS.labels)
    assert listener.labels[-2:] == ["elevator_applied", "elevator_cmd_stamp_s"]
    rows = sorted(listener.rows)
    assert len(rows) == len(run.t)
    np.testing.assert_array_equal(np.array([ns for ns, _ in rows]) * 1e-9, run.t)
    data = np.array([v for _, v in rows])
    np.testing.assert_array_equal(data[:, :len(OUTPUT_LABELS)], run.y)
    applied, stamp = data[:, -2], data[:, -1]
    # at t_k: the command of step k-1 as flown (clipped to the limit), stamped t_{k-1}; none before t_1
    lim = np.radians(limit_deg)
    np.testing.assert_array_equal(applied[1:], np.clip(run.u[:-1], -lim, lim))
    assert (np.abs(run.u[:-1]) > lim).any(), "the test must saturate"
    assert applied[0] == 0.0 and stamp[0] == -1.0
    np.testing.assert_allclose(stamp[1:], run.t[:-1], rtol=0, atol=1e-12)
