"""Bad loop messages to the plant: stale, duplicated, out of order, from the future, empty,
wrong length, absurd. Each is handled as documented and the plant integrates exactly what
it says it does (checked against the core's stepper)."""
from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np
import pytest
from sensor_msgs.msg import JointState

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "integration"))

from hfv_plant.plant import period_ns  # noqa: E402
from hfv_ros.messages import set_stamp  # noqa: E402
from rosutil import harsh, spin_until  # noqa: E402
from test_diagnostics import started_plant  # noqa: E402


def raw_cmd(feeder, ns, positions):
    m = JointState(name=["elevator"] * len(positions), position=list(positions))
    set_stamp(m.header.stamp, ns)
    feeder.pub_cmd.publish(m)


def test_plant_survives_stale_duplicated_future_empty_and_absurd_commands(ros_context):
    p = harsh(1.0, **{"autostart": False, "x0": [0.01, 0.0, 0.02]})
    h = period_ns(p["control_rate_hz"])
    plant, feeder, diag, ex, stepper = started_plant(ros_context, p)
    d = (0.0, 0.01, 0.0)

    def expect(k, u):
        spin_until(ex, lambda: (k + 1) * h in feeder.states, what=f"state {k + 1}")
        x_k = np.array([feeder.states[k * h]])
        want = stepper.step(x_k, np.array([u]), np.array([d]))[0]
        assert np.array_equal(np.array(feeder.states[(k + 1) * h]), want), f"step {k}"

    # step 0: a good command; then the same stamp again (a duplicate) once the step is done
    raw_cmd(feeder, 0, [0.02])
    feeder.pub_dist.publish(feeder.vec(0, d))
    expect(0, 0.02)
    raw_cmd(feeder, 0, [0.5])  # duplicate of step 0, now stale: dropped
    # a command from the future (step 3) arrives first: buffered until step 3
    raw_cmd(feeder, 3 * h, [-0.01])
    # step 1: an empty JointState, then (same stamp) nothing else: the last good value is held
    raw_cmd(feeder, 1 * h, [])
    feeder.pub_dist.publish(feeder.vec(1 * h, d))
    expect(1, 0.02)
    # step 2: a wrong-length JointState: rejected, the last good value held
    raw_cmd(feeder, 2 * h, [0.01, 0.02])
    feeder.pub_dist.publish(feeder.vec(2 * h, d))
    expect(2, 0.02)
    # step 3: the buffered future command is used; an absurd one for step 4 is refused
    feeder.pub_dist.publish(feeder.vec(3 * h, d))
    expect(3, -0.01)
    raw_cmd(feeder, 4 * h, [1.0e6])
    feeder.pub_dist.publish(feeder.vec(4 * h, d))
    expect(4, -0.01)
    assert all(math.isfinite(v) for s in feeder.states.values() for v in s)
    assert diag.wait_for(ex, "plant", "rejected_commands", publish=plant.diag.publish, expect="3") == "3"
    assert diag.values["plant"]["stale_elevator_cmd"] == "1"


class FedObserver:
    """A realtime observer node in this process, its inputs fed by calling its callbacks with
    serialized messages (what DDS hands it), what it publishes recorded in ``published``
    ((stamp, dhat)), and the core's observer for the same parameters beside it (``ref``)."""

    def __init__(self, ros_context, p):
        from hfv_control.core.laws import observer_from_params
        from hfv_control.ros import observer_node
        from hfv_control.ros.runner import node_parameters
        from hfv_plant.model import nominal_model

        self.h = period_ns(p["control_rate_hz"])
        self.node = observer_node.ObserverNode(context=ros_context, enable_rosout=False,
                                               parameter_overrides=node_parameters(observer_node.SPECS, p))
        self.ref = observer_from_params(p, *nominal_model(p))
        self.published: list[tuple[int, list[float]]] = []
        self.node.pub.send = lambda ns, v: self.published.append((ns, list(v)))

    def outputs(self, ns: int, position) -> None:
        from rclpy.serialization import serialize_message
        m = JointState(position=list(position))
        set_stamp(m.header.stamp, ns)
        self.node.on_outputs(serialize_message(m))

    def report(self, ns: int, flown: float) -> None:
        """hfv/outputs stamped ``ns`` saying the plant flew ``flown`` over the last period."""
        from hfv_plant.model import OUTPUT_LABELS
        self.outputs(ns, [0.0] * len(OUTPUT_LABELS) + [flown, 0.0])

    def state(self, ns: int, x) -> None:
        from geometry_msgs.msg import Vector3Stamped
        from rclpy.serialization import serialize_message
        m = Vector3Stamped()
        set_stamp(m.header.stamp, ns)
        m.vector.x, m.vector.y, m.vector.z = (float(v) for v in np.ravel(x))
        self.node.on_state(serialize_message(m))

    def command(self, u: float) -> None:
        from rclpy.serialization import serialize_message
        self.node.on_command(serialize_message(JointState(name=["elevator"], position=[u])))


def test_realtime_observer_integrates_the_reported_elevator_and_counts_malformed_outputs(ros_context):
    """Realtime: z integrates with the elevator the plant reports for that step; a malformed
    report is counted and the elevator modelled from the command instead (the offline way)."""
    from hfv_plant.model import OUTPUT_LABELS

    fed = FedObserver(ros_context, harsh(1.0, mode="realtime", elevator_limit_deg=0.1))
    node, ref, h = fed.node, fed.ref, fed.h
    try:
        x0, x1, x2 = [0.01, 0.0, 0.02], [0.011, 0.001, 0.02], [0.012, 0.002, 0.021]
        fed.state(0, x0)
        ref.reset(np.array([x0]))
        ref.estimate(np.array([x0]))
        node.u_latest = 0.05  # a command far beyond the 0.1 deg limit
        fed.outputs(h, [0.0] * len(OUTPUT_LABELS) + [0.0012, 0.0])  # the plant reports what it flew
        fed.state(h, x1)
        ref.update(np.array([x0]), np.array([0.0012]))
        np.testing.assert_array_equal(node.dhat, ref.estimate(np.array([x1])))
        fed.outputs(2 * h, [0.0] * 3)  # malformed: too short
        assert node.diag.counts["rejected_outputs"] == 1
        fed.state(2 * h, x2)  # no report for this step: the command through the actuator model
        ref.update(np.array([x1]), np.clip(np.array([0.05]), -math.radians(0.1), math.radians(0.1)))
        np.testing.assert_array_equal(node.dhat, ref.estimate(np.array([x2])))
    finally:
        node.destroy_node()


def test_realtime_observer_takes_each_step_with_its_report_whichever_topic_comes_first(ros_context):
    """The plant sends a step's outputs just before its state, but a loaded machine delivers the
    two topics in either order. A state that comes before its report waits for it (the estimate
    then equals the outputs-first one, bit for bit); a report that never comes is replaced, at the
    next state, by the command the node had when the state came through the actuator model (which
    runs on every step's command, reports or not), counted as ``modelled_elevator``; a duplicated
    state is dropped. Checked against the core's observer fed the same elevators. (Before: the
    state that came first was taken at once with the modelled command; with the plant holding a
    rejected command, the estimate's q channel sat at -phi.)"""
    from rclpy.parameter import Parameter

    from hfv_control.ros import observer_node

    # a rate-limited elevator: the model's output depends on every command it has been fed
    p = harsh(1.0, mode="realtime", elevator_rate_limit_deg_s=20.0)
    fed = FedObserver(ros_context, p)
    node, ref, h, published = fed.node, fed.ref, fed.h, fed.published
    state, outputs, command = fed.state, fed.report, fed.command
    model = observer_node.actuator_model(p, h)  # the node's, from rest at the start
    try:
        xs = [np.array([[0.01 + 1e-3 * k, 2e-3 * k, 0.02 + 1e-3 * k * k]]) for k in range(7)]

        def want(k, flown):  # the core's estimate at step k after integrating step k-1 with ``flown``
            ref.update(xs[k - 1], np.array([flown]))
            return (k * h, ref.estimate(xs[k])[0].tolist())

        state(0, xs[0][0])
        ref.reset(xs[0])
        assert published == [(0, ref.estimate(xs[0])[0].tolist())]
        command(0.5)  # the command the plant will not fly (it holds another, say)
        outputs(h, 0.004)  # outputs first: the step at once
        state(h, xs[1][0])
        model.fly(np.array([0.5]))
        assert published[1] == want(1, 0.004)
        state(2 * h, xs[2][0])  # the state first: it waits for its report ...
        assert len(published) == 2
        outputs(2 * h, -0.003)  # ... and is taken with it
        model.fly(np.array([0.5]))
        assert published[2] == want(2, -0.003)
        state(2 * h, xs[2][0])  # a duplicate: dropped
        assert len(published) == 3 and node.diag.counts["stale_states"] == 1
        state(3 * h, xs[3][0])  # its report is lost ...
        command(0.0)  # (the controller's answer to it comes before the next state)
        assert len(published) == 3
        state(4 * h, xs[4][0])  # ... the next state takes it with the model, on the command it had: 0.5
        assert node.diag.counts["modelled_elevator"] == 1
        assert published[3] == want(3, float(model.fly(np.array([0.5]))[0]))
        assert len(published) == 4  # state 4 waits for its own report
        outputs(4 * h, 0.001)
        model.fly(np.array([0.0]))
        assert published[4] == want(4, 0.001)
        # the node's model ran on every step's command (three 0.5, then 0.0: up three rate limits, down one)
        np.testing.assert_array_equal(node.actuator.state, model.state)
        assert float(model.state[0, 0]) == pytest.approx(2 * math.radians(20.0) * 1e-3)
        # model.actuator off the plant: no waiting, no reports, the model on the latest command
        node.set_parameters([Parameter("model.actuator", value="none")])
        state(5 * h, xs[5][0])
        assert published[5] == want(5, 0.0)  # "none": the command itself
        assert node.diag.counts["modelled_elevator"] == 1
    finally:
        node.destroy_node()


def test_realtime_observer_ends_a_wait_on_its_wall_time_limit_and_when_the_model_leaves_the_plant(ros_context):
    """A state whose report never comes and after which nothing comes (the plant stopped) is
    taken with the model once it has waited ``WAIT_LIMIT_S`` of wall time, by the node's own wall
    timer (spun here); a waiting state is taken at once when ``model.actuator`` leaves the plant's.
    (Before: the last estimate of a flight whose last report was lost never went out.)"""
    import time

    from rclpy.executors import SingleThreadedExecutor
    from rclpy.parameter import Parameter

    from hfv_control.ros.observer_node import RealtimeSteps

    fed = FedObserver(ros_context, harsh(1.0, mode="realtime"))
    node, ref, h, published = fed.node, fed.ref, fed.h, fed.published
    ex = SingleThreadedExecutor(context=ros_context)
    ex.add_node(node)
    try:
        xs = [np.array([[0.01 + 1e-3 * k, 2e-3 * k, 0.02 + 1e-3 * k * k]]) for k in range(4)]

        def want(k, flown):
            ref.update(xs[k - 1], np.array([flown]))
            return (k * h, ref.estimate(xs[k])[0].tolist())

        fed.state(0, xs[0][0])
        ref.reset(xs[0])
        fed.command(0.02)
        fed.report(h, 0.01)
        fed.state(h, xs[1][0])
        assert published[1] == want(1, 0.01)
        fed.command(0.03)
        fed.state(2 * h, xs[2][0])  # its report is lost, and nothing else comes
        since = node.steps.waiting_since
        node.steps.expire(since + RealtimeSteps.WAIT_LIMIT_S - 1e-3)
        assert len(published) == 2  # still waiting just under the limit
        spin_until(ex, lambda: len(published) == 3, timeout_s=5.0, what="the node's wall timer to end the wait")
        assert time.monotonic() - since >= RealtimeSteps.WAIT_LIMIT_S
        assert published[2] == want(2, 0.03)  # harsh's actuator model flies the command
        assert node.diag.counts["modelled_elevator"] == 1
        fed.command(-0.01)
        fed.state(3 * h, xs[3][0])  # waits ...
        assert len(published) == 3
        node.set_parameters([Parameter("model.actuator", value="none")])  # ... until the model leaves the plant
        assert published[3] == want(3, -0.01)
        assert node.diag.counts["modelled_elevator"] == 1  # the plant's reports no longer the elevator flown
    finally:
        ex.remove_node(node)
        node.destroy_node()


def test_realtime_observer_joining_keeps_the_reports_ahead_and_models_the_plants_held_command(ros_context):
    """Joining mid-flight, the reports that came before the join state (outputs may run ahead) are
    the next steps' elevators; a state whose report is lost while a later one is there is taken at
    once with the model, and a report of a later step ends a wait the same way; a command beyond
    +-pi/2 is rejected, as the plant rejects it, and the model flies the last good one, which is
    what the plant holds. Checked against the core's observer fed the same elevators."""
    fed = FedObserver(ros_context, harsh(1.0, mode="realtime"))
    node, ref, h, published, command = fed.node, fed.ref, fed.h, fed.published, fed.command
    try:
        assert node.warmed.wait(60), "the kernels loaded (a join waits for them)"

        def outputs(k, flown):  # by step number
            fed.report(k * h, flown)

        def state(k, x):
            fed.state(k * h, x)

        xs = {k: np.array([[0.01 + 1e-3 * k, 2e-3 * (k - 10), 0.02 + 1e-4 * k * k]]) for k in range(10, 18)}

        def want(k, flown):
            ref.update(xs[k - 1], np.array([flown]))
            return (k * h, ref.estimate(xs[k])[0].tolist())

        outputs(10, 0.0)
        outputs(11, 0.002)  # ahead of the join
        state(10, xs[10])  # the join
        ref.reset(xs[10])
        assert published == [(10 * h, ref.estimate(xs[10])[0].tolist())]
        command(0.3)
        command(5.0)  # absurd: rejected, 0.3 kept
        assert node.diag.counts["rejected_commands"] == 1 and node.u_latest == 0.3
        outputs(12, 0.003)
        state(11, xs[11])  # its report came before the join
        assert published[1] == want(11, 0.002)
        state(12, xs[12])
        assert published[2] == want(12, 0.003)
        outputs(14, 0.005)  # 13's report is lost, 14's is early
        state(13, xs[13])  # no wait: the model, on 0.3 (harsh's actuator flies the command)
        assert published[3] == want(13, 0.3) and node.diag.counts["modelled_elevator"] == 1
        state(14, xs[14])
        assert published[4] == want(14, 0.005)
        state(15, xs[15])  # waits ...
        assert len(published) == 5
        outputs(16, 0.006)  # ... 15's report is lost: 16's ends the wait, with the model
        assert published[5] == want(15, 0.3) and node.diag.counts["modelled_elevator"] == 2
        state(16, xs[16])
        assert published[6] == want(16, 0.006)
        assert len({tuple(v) for _, v in published}) == len(published)  # every estimate moved
    finally:
        node.destroy_node()
