"""Non-finite inputs and lockstep timeouts: held values and /diagnostics.

The controller and the plant are spun alone here, fed by a test node that plays
the rest of the loop step by step, so each message is the one the test chose.
"""
from __future__ import annotations

import math
import time

import numpy as np
import pytest
from geometry_msgs.msg import Vector3Stamped
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_msgs.msg import String

from hfv_control.ros import runner
from hfv_control.ros.controller_node import ControllerNode
from hfv_plant.plant import period_ns
from hfv_plant import topics as T
from hfv_ros.messages import qos, set_stamp
from hfv_plant.plant import PlantStepper, build_plant
from hfv_plant.plant_node import PlantNode
from hfv_plant import plant_node

from rosutil import DiagnosticsListener, SilentInjector, harsh, make_executor_with, spin_until

NAN = float("nan")


class Feeder(Node):
    """Plays the rest of the loop: the plant's side (``plays="plant"``: publishes states and
    estimates, keeps the commands) or the controller's and injector's (publishes commands and
    disturbances, keeps the states). Only one side, as one flight's graph has one plant.
    Publishing the estimate, it announces ``ready`` as an observer does (unless ``announce=False``)."""

    def __init__(self, context, plays: str, announce: bool = True):
        super().__init__("feeder", context=context, enable_rosout=False, start_parameter_services=False)
        self.cmds: dict[int, list[float]] = {}
        self.states: dict[int, tuple[float, float, float]] = {}
        if plays == "plant":
            self.pub_state = self.create_publisher(Vector3Stamped, T.STATE.name, qos(T.LOOP_SUB))
            self.pub_est = self.create_publisher(Vector3Stamped, T.ESTIMATE.name, qos(T.LOOP_SUB))
            self.pub_ready = self.create_publisher(String, T.READY.name, qos(T.READY))
            if announce:
                self.announce()
            self.create_subscription(JointState, T.ELEVATOR_CMD.name, lambda m: self.cmds.__setitem__(
                T.stamp_ns(m.header.stamp), list(m.position)), qos(T.LOOP_SUB))
        else:
            self.pub_cmd = self.create_publisher(JointState, T.ELEVATOR_CMD.name, qos(T.LOOP_SUB))
            self.pub_dist = self.create_publisher(Vector3Stamped, T.DISTURBANCE.name, qos(T.LOOP_SUB))
            self.create_subscription(Vector3Stamped, T.STATE.name, lambda m: self.states.__setitem__(
                T.stamp_ns(m.header.stamp), (m.vector.x, m.vector.y, m.vector.z)), qos(T.LOOP_SUB))

    def announce(self) -> None:
        self.pub_ready.publish(String(data=self.get_name()))

    @staticmethod
    def vec(ns: int, v) -> Vector3Stamped:
        m = Vector3Stamped()
        set_stamp(m.header.stamp, ns)
        m.vector.x, m.vector.y, m.vector.z = (float(a) for a in v)
        return m

    def cmd(self, ns: int, u: float) -> None:
        m = JointState(name=["elevator"], position=[u])
        set_stamp(m.header.stamp, ns)
        self.pub_cmd.publish(m)


def test_controller_holds_the_last_good_command_on_a_nan_state(ros_context):
    p = harsh(1.0)
    h = period_ns(p["control_rate_hz"])
    ctrl = ControllerNode(context=ros_context, enable_rosout=False,
                          parameter_overrides=runner.node_parameters(ControllerNode_specs(), p))
    feeder, diag = Feeder(ros_context, plays="plant"), DiagnosticsListener(ros_context)
    ex = make_executor_with(ros_context, [ctrl, feeder, diag])
    spin_until(ex, lambda: ctrl.endpoints_matched() and ctrl.sub_est.get_publisher_count() >= 1
               and feeder.pub_state.get_subscription_count() >= 1, what="matching")

    def step(k, x, dhat):
        feeder.pub_state.publish(feeder.vec(k * h, x))
        feeder.pub_est.publish(feeder.vec(k * h, dhat))
        spin_until(ex, lambda: k * h in feeder.cmds, what=f"command {k}")
        return feeder.cmds[k * h]

    u0 = step(0, (0.01, 0.0, 0.0), (0.0, 0.0, 0.0))
    u1 = step(1, (NAN, 0.0, 0.0), (0.0, 0.0, 0.0))  # a NaN state
    u2 = step(2, (0.0, math.inf, 0.0), (0.0, 0.0, 0.0))  # an infinite one
    u3 = step(3, (0.01, 0.001, 0.001), (NAN, 0.0, 0.0))  # a good state, a NaN estimate
    for u in (u0, u1, u2, u3):
        assert len(u) == 1 and math.isfinite(u[0])
    assert u1 == u0 and u2 == u0, "the last good command is held"
    assert u3 != u0, "a good state with a bad estimate still steps (the last good estimate is held)"
    values = diag.wait_for(ex, "controller", "rejected_states", publish=ctrl.diag.publish, expect="2")
    assert values == "2"
    assert diag.values["controller"]["rejected_estimates"] == "1"
    st = diag.status["controller"]
    assert st.level[0] >= 1 and "non-finite" in st.message


def test_a_controller_with_an_observer_is_ready_only_once_the_observer_is(ros_context, monkeypatch):
    """The plant waits for the controller, not the observer: the controller's ``ready`` must
    stand for the estimate's publisher too (else state 0 can go out before the plant's writer
    has the observer's reader, and the observer joins at state 1: not the offline flight)."""
    ctrl = ControllerNode(context=ros_context, enable_rosout=False,
                          parameter_overrides=runner.node_parameters(ControllerNode_specs(), harsh(1.0)))
    assert ctrl.pending.uses_observer
    feeder = Feeder(ros_context, plays="plant", announce=False)
    ex = make_executor_with(ros_context, [ctrl, feeder])
    spin_until(ex, lambda: ctrl.sub_state.get_publisher_count() >= 1 and ctrl.sub_est.get_publisher_count() >= 1
               and ctrl.pub_cmd.get_subscription_count() >= 1 and ctrl.warmed.is_set(), what="matching")
    end = time.monotonic() + 0.3  # what the announcer polls (every 20 ms) has had its chances
    while time.monotonic() < end:
        ex.spin_once(timeout_sec=0.02)
    assert not ctrl.ready.announced, "ready before the estimate's publisher said it was"
    assert not ctrl.told_silent
    from hfv_control.ros import controller_node
    monkeypatch.setattr(controller_node, "SILENT_WARN_S", 0.1)
    spin_until(ex, lambda: ctrl.told_silent, what="the warning naming the silent publisher")
    feeder.announce()
    spin_until(ex, lambda: ctrl.ready.announced, what="the controller's ready after the observer's")


def test_a_controller_without_an_observer_does_not_wait_for_one(ros_context):
    ctrl = ControllerNode(context=ros_context, enable_rosout=False,
                          parameter_overrides=runner.node_parameters(ControllerNode_specs(),
                                                                     harsh(1.0, law="nominal")))
    assert not ctrl.pending.uses_observer
    feeder = Feeder(ros_context, plays="plant", announce=False)
    ex = make_executor_with(ros_context, [ctrl, feeder])
    spin_until(ex, lambda: ctrl.ready.announced, what="the controller's ready")


def ControllerNode_specs():
    from hfv_control.ros import controller_node
    return controller_node.SPECS


def started_plant(ros_context, p):
    """A plant alone (autostart off), matched with a Feeder and a DiagnosticsListener, at step 0."""
    plant = PlantNode(context=ros_context, enable_rosout=False,
                      parameter_overrides=runner.node_parameters(plant_node.SPECS, p))
    feeder, diag = Feeder(ros_context, plays="controller"), DiagnosticsListener(ros_context)
    ex = make_executor_with(ros_context, [plant, feeder, diag])
    spin_until(ex, lambda: plant.pub_state.get_subscription_count() >= 1 and plant.sub_cmd.get_publisher_count() >= 1
               and plant.sub_dist.get_publisher_count() >= 1 and feeder.pub_cmd.get_subscription_count() >= 1,
               what="matching")
    plant.start()
    spin_until(ex, lambda: 0 in feeder.states, what="state 0")
    return plant, feeder, diag, ex, PlantStepper(build_plant(p), p)


def test_plant_rejects_a_non_finite_command_and_holds_the_last_good_one(ros_context):
    p = harsh(1.0, **{"autostart": False, "x0": [0.01, 0.0, 0.02]})
    h = period_ns(p["control_rate_hz"])
    plant, feeder, diag, ex, stepper = started_plant(ros_context, p)
    d = (0.0, 0.01, 0.0)
    sent = [0.02, NAN, math.inf, -0.01]
    applied = [0.02, 0.02, 0.02, -0.01]  # what the plant must integrate with
    for k, u in enumerate(sent):
        feeder.cmd(k * h, u)
        feeder.pub_dist.publish(feeder.vec(k * h, d))
        spin_until(ex, lambda: (k + 1) * h in feeder.states, what=f"state {k + 1}")
        x_k = np.array([feeder.states[k * h]])
        expected = stepper.step(x_k, np.array([applied[k]]), np.array([d]))[0]
        assert np.all(np.isfinite(feeder.states[(k + 1) * h]))
        assert np.array_equal(np.array(feeder.states[(k + 1) * h]), expected), f"step {k}"
    assert diag.wait_for(ex, "plant", "rejected_commands", publish=plant.diag.publish, expect="2") == "2"
    assert "holding the last good one" in diag.status["plant"].message


def test_lockstep_timeout_names_the_missing_topic(ros_domain):
    """No disturbance ever comes (an injector that never publishes): the run ends and says which."""
    p = harsh(1.0, **{"step_timeout_s": 0.5, "lockstep.on_timeout": "end"})
    with pytest.raises(runner.RunError) as err:
        runner.run_in_process(p, timeout_s=30, replace={"disturbance_injector": SilentInjector})
    msg = str(err.value)
    assert "timeout" in msg and "hfv/disturbance" in msg, msg
    missing = msg.split("no ", 1)[1].split(" stamped")[0]
    assert missing == "hfv/disturbance", f"only the disturbance is missing, not: {missing}"
