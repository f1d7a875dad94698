"""Live parameters of the nodes: retunes mid-run, rejections, descriptors.

Changes go through the nodes' real ``set_parameters`` services, from a test
injector that holds back ``d_k`` until they are answered (rosutil.GatedInjector),
so "from the next step" is deterministic: sent after ``u_k``, in force at k + 1.
"""
from __future__ import annotations

import math

import numpy as np
import pytest
from rclpy.parameter import Parameter

from hfv_control.ros import runner
from hfv_plant.plant import period_ns
from hfv_control.sim.offline import simulate

from rosutil import ATOL_RAD, GatedInjector, assert_same_flight, harsh, node_loop

DURATION_S = 2.0
AT_STEP = 800  # the request goes out after u_800; the change is in force from step 801


def gated_run(p, requests, at_step: int = AT_STEP):
    """A lockstep run with ``requests`` sent at ``at_step``; returns (run, answers, nodes' values after)."""
    injector = {}
    after = {}

    def make(**kw):
        node = GatedInjector(at_ns=at_step * period_ns(p["control_rate_hz"]), requests=requests, **kw)
        injector["node"] = node
        return node

    def inspect(nodes):
        after.update({name: {prm: node.get_parameter(prm).value for prm in node.schema.specs}
                      for name, node in nodes.items() if hasattr(node, "schema")})
    run = runner.run_in_process(p, timeout_s=120, replace={"disturbance_injector": make}, inspect=inspect)
    assert injector["node"].sent, "the parameter requests were never sent"
    return run, injector["node"].results, after


@pytest.mark.parametrize("name, value", [("cascade.w_theta", 4.0), ("theta_c_deg", 5.0)])
def test_runtime_change_takes_effect_at_the_next_step(ros_domain, name, value):
    p = harsh(DURATION_S)
    run, answers, after = gated_run(p, [("controller", [Parameter(name, value=value)])])
    assert [r.successful for r in answers["controller"]] == [True]
    assert after["controller"][name] == value
    k = AT_STEP + 1
    unchanged = simulate(p)
    # Up to and including step k - 1, and the state x_k it leads to: the old tuning.
    assert_same_flight(run, unchanged, steps=slice(0, k))
    np.testing.assert_allclose(run.x[k], unchanged.x[k], rtol=0, atol=ATOL_RAD)
    # From step k on the command differs visibly (not by rounding), and the states follow.
    assert abs(run.u[k] - unchanged.u[k]) > 1e-6, "the change did not reach step k"
    assert np.max(np.abs(run.x[k + 2:, 2] - unchanged.x[k + 2:, 2])) > 1e-4
    # And it is exactly the flight in which the controller was retuned before its step k.
    assert_same_flight(run, node_loop(p, {k: {name: value}}))
    assert not np.allclose(node_loop(p, {k: {name: value}})["u"][k:], unchanged.u[k:], rtol=0, atol=1e-9)


def test_rejected_values_name_the_parameter_and_change_nothing(ros_domain):
    p = harsh(DURATION_S)
    controller_bad = [
        ("cascade.w_theta", Parameter("cascade.w_theta", value=-1.0)),       # negative gain
        ("cascade.w_q", Parameter("cascade.w_q", value="fast")),             # wrong type: a string for a double
        ("law", Parameter("law", value="bang_bang")),                       # unknown law
        ("adaptive.r1", Parameter("adaptive.r1", value=[0.5, math.nan, 0.5])),  # not finite
        ("theta_c_deg", Parameter("theta_c_deg", value=True)),               # wrong type: a bool
    ]
    observer_bad = [("observer.eps", Parameter("observer.eps", value=0.0))]  # eps = 0
    run, answers, after = gated_run(p, [("controller", [prm for _, prm in controller_bad]),
                                        ("observer", [prm for _, prm in observer_bad])])
    for node, bad in (("controller", controller_bad), ("observer", observer_bad)):
        assert len(answers[node]) == len(bad)
        for (name, prm), res in zip(bad, answers[node]):
            assert not res.successful, f"{node}: {name} = {prm.value!r} was accepted"
            # rclpy checks the descriptor first (type, range) with its own reasons, as for any ROS
            # node; the node's own checks name the parameter, the value and what is allowed
            if res.reason.startswith("Wrong parameter type"):
                assert "expected 'Type.DOUBLE'" in res.reason, res.reason
            else:
                assert name in res.reason, f"{node}: reason does not name {name}: {res.reason!r}"
            # the old (the run's) value stays
            expected = p[name]
            got = after[node][name]
            assert (list(got) if isinstance(got, (list, tuple)) or hasattr(got, "tolist") else got) == \
                (list(expected) if isinstance(expected, tuple) else expected), f"{node}: {name} changed"
    # ...and the flight is the untouched one
    assert_same_flight(run, simulate(p))


def test_integer_for_a_double_is_accepted(ros_domain):
    """``ros2 param set /controller cascade.w_theta 4`` sends an integer: it is taken as 4.0."""
    p = harsh(DURATION_S)
    run, answers, after = gated_run(p, [("controller", [Parameter("cascade.w_theta", value=4)])])
    assert [r.successful for r in answers["controller"]] == [True], answers
    assert after["controller"]["cascade.w_theta"] == 4.0
    assert isinstance(after["controller"]["cascade.w_theta"], float)
    assert_same_flight(run, node_loop(p, {AT_STEP + 1: {"cascade.w_theta": 4.0}}))


def test_integers_given_at_start_are_taken_as_doubles(ros_context, tmp_path):
    """``theta_c_deg: 5`` in a parameter file, ``-p cascade.w_theta:=4`` on the command line and
    ``observer.phi: [1, 2, 3]``: what a user writes. rclpy runs no pre-set callback when it
    declares and would refuse each ("expecting type 'DOUBLE'"); the node takes them as doubles,
    as a live ``ros2 param set`` is taken. A string for a double is still refused, by name."""
    from hfv_control.ros import controller_node, observer_node
    from hfv_plant.schema import ParameterError
    from rcl_interfaces.msg import ParameterType

    f = tmp_path / "ints.yaml"
    f.write_text("/**:\n  ros__parameters:\n    theta_c_deg: 5\n    observer.phi: [1, 2, 3]\n")
    args = ["--ros-args", "--params-file", str(f), "-p", "cascade.w_theta:=4"]
    node = controller_node.ControllerNode(context=ros_context, enable_rosout=False, cli_args=args)
    try:
        assert node.p["theta_c_deg"] == 5.0 and isinstance(node.p["theta_c_deg"], float)
        assert node.p["cascade.w_theta"] == 4.0 and isinstance(node.p["cascade.w_theta"], float)
        values = node.get_parameters(["theta_c_deg", "cascade.w_theta"])
        assert [v.type_.value for v in values] == [ParameterType.PARAMETER_DOUBLE] * 2
        assert node.r[2] == math.radians(5.0)  # the command it tracks
    finally:
        node.destroy_node()
    node = observer_node.ObserverNode(context=ros_context, enable_rosout=False, cli_args=args)
    try:
        assert node.p["observer.phi"] == (1.0, 2.0, 3.0)
        assert node.get_parameter("observer.phi").type_.value == ParameterType.PARAMETER_DOUBLE_ARRAY
    finally:
        node.destroy_node()
    with pytest.raises(ParameterError, match="theta_c_deg"):
        controller_node.ControllerNode(context=ros_context, enable_rosout=False,
                                       cli_args=["--ros-args", "-p", "theta_c_deg:=five"])


def test_every_parameter_has_a_descriptor(ros_context):
    """What ``ros2 param describe`` shows: a description (with unit) and the allowed values."""
    from hfv_control.ros import controller_node, observer_node
    from hfv_plant import disturbance_node, plant_node
    from rcl_interfaces.msg import ParameterType

    p = harsh(DURATION_S)
    classes = [plant_node.PlantNode, disturbance_node.DisturbanceInjector, observer_node.ObserverNode,
               controller_node.ControllerNode]
    specs = [plant_node.SPECS, disturbance_node.SPECS, observer_node.SPECS, controller_node.SPECS]
    # the read-only parameters docs/parameters.md lists (the recorder's three are not on these nodes)
    documented = {"control_rate_hz", "physics_substeps", "mode", "scenario", "publish_clock", "elevator_delay_steps",
                  "model.elevator_delay_steps", "sensor.delay_steps", "sensor.qdot_delay_steps", "realtime.speed",
                  "realtime.priority", "realtime.cpu"}
    for cls, sp in zip(classes, specs):
        node = cls(context=ros_context, enable_rosout=False, parameter_overrides=runner.node_parameters(sp, p))
        try:
            names = [s.name for s in sp]
            assert len(names) > 5
            described = node.describe_parameters(names)
            assert {d.name for d in described if d.read_only} == documented & set(names), node.get_name()
            for spec, d in zip(sp, described):
                where = f"{node.get_name()}: {spec.name}"
                assert d.name == spec.name, where
                assert d.type != ParameterType.PARAMETER_NOT_SET, where
                assert d.description.strip(), where
                if spec.unit:
                    assert f"[{spec.unit}]" in d.description, where
                assert d.additional_constraints.startswith("allowed: "), where
                assert len(d.additional_constraints) > len("allowed: "), where
                assert d.read_only == spec.read_only, where
                if spec.low is not None and spec.high is not None and spec.type == "double" \
                        and not (spec.low_open or spec.high_open):
                    assert len(d.floating_point_range) == 1, where
                    assert d.floating_point_range[0].from_value == spec.low, where
            for must in ("mode", "step_timeout_s"):
                assert must in names
            if cls is plant_node.PlantNode:
                # /clock's publisher is made at start: a live set would be taken and do nothing
                (res,) = node.set_parameters([Parameter("publish_clock", value=False)])
                assert not res.successful and "read-only" in res.reason, res.reason
                assert node.get_parameter("publish_clock").value is True and node.pub_clock is not None
        finally:
            node.destroy_node()
    # the tuning a user reaches for is there, with its range
    node = controller_node.ControllerNode(context=ros_context, enable_rosout=False,
                                          parameter_overrides=runner.node_parameters(controller_node.SPECS, p))
    try:
        (d,) = node.describe_parameters(["cascade.w_theta"])
        assert "1/s" in d.description and "> 0" in d.additional_constraints
    finally:
        node.destroy_node()
