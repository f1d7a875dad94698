"""Soak: a 10-minute simulated flight at 1 kHz in lockstep, recorded (make soak).

Every step is in the bag (600,001 states), none missed or duplicated, and the
process's resident memory grows by less than 10 % between minute 1 and minute 10.
"""
from __future__ import annotations

import numpy as np
import pytest

from hfv_control.sim.scenarios import run_parameters

pytestmark = [pytest.mark.soak, pytest.mark.timeout(3600)]


def rss_bytes() -> int:
    with open("/proc/self/status", encoding="ascii") as f:
        for line in f:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) * 1024
    raise RuntimeError("no VmRSS")


def test_ten_minute_flight_loses_nothing_and_does_not_grow(tmp_path, ros_domain):
    from geometry_msgs.msg import Vector3Stamped
    from rclpy.node import Node
    from rosbags.rosbag2 import Reader

    from hfv_control.ros import runner
    from hfv_control.io.bag import header_stamp_ns
    from hfv_control import topics as T
    from hfv_ros.messages import qos

    samples = {}

    class Sampler(Node):
        def __init__(self, context):
            super().__init__("rss_sampler", context=context, enable_rosout=False)
            self.create_subscription(Vector3Stamped, T.STATE.name, self.on_state, qos(T.LOOP_SUB))

        def on_state(self, m):
            ns = T.stamp_ns(m.header.stamp)
            if ns in (60 * 10 ** 9, 600 * 10 ** 9):
                samples[ns] = rss_bytes()

    p = run_parameters("paper_harsh", law="hybrid", sets={"duration_s": 600.0})
    bag = tmp_path / "soak"
    run = runner.run_in_process(p, bag=str(bag), timeout_s=3000,
                                extra_nodes=[lambda ctx: Sampler(ctx)])
    assert np.isfinite(run.x).all()
    stamps = []
    with Reader(bag) as r:
        conns = [c for c in r.connections if c.topic == "/hfv/state"]
        for _, t, raw in r.messages(connections=conns):
            assert t == header_stamp_ns(raw)
            stamps.append(t)
    assert len(stamps) == 600_001
    np.testing.assert_array_equal(np.sort(stamps), np.arange(600_001, dtype=np.int64) * 1_000_000)
    growth = samples[600 * 10 ** 9] / samples[60 * 10 ** 9] - 1.0
    print(f"soak: RSS {samples[60 * 10 ** 9] / 2 ** 20:.1f} MiB at 1 min, "
          f"{samples[600 * 10 ** 9] / 2 ** 20:.1f} MiB at 10 min ({growth * 100:+.1f} %)")
    assert growth < 0.10
