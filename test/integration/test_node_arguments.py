"""What a node gets from its command line: hfv_plant.ros_arguments held against rcl itself (a
node that declares every override it was given), and what the package's nodes refuse before
they start (a typo rclpy would take silently, a bad value)."""
from __future__ import annotations

import math

import pytest
import rclpy
from rclpy.context import Context

from hfv_plant import ros_arguments as arguments
from hfv_ros.spin import start_overrides
from hfv_plant.schema import ParameterError
from hfv_control.ros.controller_node import ControllerNode
from hfv_control.ros.observer_node import ObserverNode
from hfv_control.ros.recorder_node import Recorder

from argument_cases import CASES, write_files  # test/argument_cases.py

NODES = [ControllerNode, ObserverNode, Recorder]
OWN = {"use_sim_time", "start_type_description_service"}


def _rcl_view(args, name, domain):
    """(fully qualified name, {parameter: value}) rcl gives a node ``name`` for ``args``."""
    ctx = Context()
    rclpy.init(context=ctx, args=["x", "--ros-args", *args], domain_id=domain)
    try:
        node = rclpy.create_node(name, context=ctx, automatically_declare_parameters_from_overrides=True,
                                 start_parameter_services=False, enable_rosout=False)
        names = [n for n in node.list_parameters([], 0).names if n not in OWN]
        values = {n: node.get_parameter(n).value for n in names}
        fqn = node.get_fully_qualified_name()
        node.destroy_node()
    finally:
        rclpy.try_shutdown(context=ctx)
    return fqn, {k: list(v) if isinstance(v, (list, tuple)) or hasattr(v, "tolist") else v for k, v in values.items()}


@pytest.mark.parametrize("args, name", CASES)
def test_the_arguments_are_read_as_rcl_reads_them(ros_domain, tmp_path, args, name):
    args = [a.replace("{tmp}", str(tmp_path)) for a in args]

    write_files(tmp_path)
    fqn, rcl = _rcl_view(args, name, ros_domain)
    ros = arguments.parse(["--ros-args", *args])
    assert ros.name(name) == fqn
    ours = ros.overrides(fqn)
    assert sorted(ours) == sorted(rcl)
    for k, v in rcl.items():
        assert type(ours[k]) is type(v) and (ours[k] == v or (isinstance(v, float) and math.isnan(v))), k


def _argv(path):
    return ["node", "--ros-args", "--params-file", str(path)]


def _make(cls, argv, ctx):
    return cls(parameter_overrides=start_overrides(argv, cls.NODE_NAME), known=cls.KNOWN, context=ctx,
               enable_rosout=False)


@pytest.mark.parametrize("node", NODES, ids=lambda n: n.__name__)
def test_one_parameters_file_for_every_node_is_accepted(ros_context, tmp_path, node):
    """A ``/**:`` file holding the plant's, the laws' and the recorder's parameters: each node
    takes its own and leaves the others' (``ros2 launch`` with one file for the graph); a value
    given as an integer is taken as the double it is declared (rclpy alone would refuse it)."""
    f = tmp_path / "flight.yaml"
    f.write_text("/**:\n  ros__parameters:\n    law: nominal\n    theta_c_deg: 5\n    delta_iy: 0.1\n"
                 "    recorder.storage: sqlite3\n    recorder.describe_timeout_s: 30.0\n    use_sim_time: false\n"
                 f"    recorder.bag_dir: {tmp_path / 'bag'}\n")
    n = _make(node, _argv(f), ros_context)
    try:
        if "theta_c_deg" in n.schema:
            assert n.p["theta_c_deg"] == 5.0 and n.get_parameter("theta_c_deg").value == 5.0
    finally:
        n.destroy_node()


@pytest.mark.parametrize("node", NODES, ids=lambda n: n.__name__)
def test_a_typo_or_a_bad_value_is_refused(ros_context, tmp_path, node):
    f = tmp_path / "typo.yaml"
    f.write_text("/**:\n  ros__parameters:\n    recorder.storrage: mcap\n")
    with pytest.raises(ParameterError, match="unknown parameter 'recorder.storrage' .did you mean 'recorder.storage'"):
        _make(node, _argv(f), ros_context)
    # a value out of range is refused by every node that reads the file, its owner or not
    f.write_text("/**:\n  ros__parameters:\n    recorder.describe_timeout_s: -1.0\n")
    with pytest.raises(ParameterError, match="recorder.describe_timeout_s"):
        _make(node, _argv(f), ros_context)


def test_a_rule_for_the_node_by_name_starts_it(ros_context):
    """``controller --ros-args -p controller:law:=nominal``: valid rcl syntax (a node-prefixed
    rule), refused before as an unknown parameter 'controller:law'."""
    n = _make(ControllerNode, ["controller", "--ros-args", "-p", "controller:law:=nominal", "-p", "observer:law:=indi"],
              ros_context)
    try:
        assert n.p["law"] == "nominal" and n.get_parameter("law").value == "nominal"
    finally:
        n.destroy_node()
