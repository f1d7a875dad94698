"""The ROS arguments read as rcl reads them (hfv_plant.ros_arguments), without rclpy: the
rules of rcl_yaml_param_parser and rclpy's node matching written as cases. The same cases are
held against rcl itself in test/integration/test_node_arguments.py."""
from __future__ import annotations

import math

import pytest

from argument_cases import FILES  # test/argument_cases.py: shared with the test held against rcl
from hfv_plant import ros_arguments as A
from hfv_plant.schema import ParameterError, load_params_file

#: launch_ros writes a list parameter as a tuple, which PyYAML's safe loader refuses.
LAUNCH_FILE = FILES["launch.yaml"]


@pytest.mark.parametrize("text, value", [
    ("5", 5), ("-5", -5), ("5.0", 5.0), ("1e-3", 1e-3), ("0x10", 16), ("010", 8), ("yes", True), ("Off", False),
    ("TRUE", True), ("tRue", "tRue"), ("1_000", "1_000"), ("~", "~"), ("null", "null"), (".inf", math.inf),
    ("-.INF", -math.inf), ("nominal", "nominal"), ("9223372036854775808", 9.223372036854775808e18),
])
def test_a_scalar_is_typed_as_rcl_types_it(text, value):
    # rcl: quoted or !!str -> string; bool words in three cases; strtoll (base prefixes, octal);
    # strtod; else a string (no YAML null, no YAML 1.1 underscores); an integer past int64 is a double
    assert A.scalar(text) == value and type(A.scalar(text)) is type(value)
    assert A.scalar(text, quoted=True) == text


def test_nan_and_quoted_values():
    assert math.isnan(A.scalar(".nan")) and math.isnan(A.scalar("nan"))
    ros = A.parse(["--ros-args", "-p", "a:='5'", "-p", 'b:="yes"', "-p", "c:=[1, 2]", "-p", "d:=[a, b]"])
    assert ros.overrides("/x") == {"a": "5", "b": "yes", "c": [1, 2], "d": ["a", "b"]}


def test_launch_ros_tuples_and_node_sections(tmp_path):
    f = tmp_path / "launch_params.yaml"
    f.write_text(LAUNCH_FILE)
    ros = A.parse(["--ros-args", "--params-file", str(f)])
    wildcard = {"law": "hybrid", "a": 5, "lockstep.wait_for": ["controller", "recorder"]}
    assert ros.overrides("/plant") == wildcard
    assert ros.overrides("/veh1/controller") == {**wildcard, "b": 1.5, "c": "x"}
    assert ros.overrides("/veh2/controller") == {**wildcard, "c": "x"}  # '/*': one token
    assert ros.overrides("/controller") == {**wildcard, "d": [1, 2]}  # '/*' is one token, not none


def test_a_node_prefixed_rule_is_for_that_name_in_the_root_namespace_only():
    ros = A.parse(["x", "--ros-args", "-p", "controller:law:=nominal", "--", "other", "--ros-args", "-p", "seed:=3"])
    assert ros.overrides("/controller") == {"law": "nominal", "seed": 3}
    assert ros.overrides("/observer") == {"seed": 3}
    assert ros.overrides("/veh1/controller") == {"seed": 3}


def test_precedence_is_by_the_first_appearance_of_each_node_pattern(tmp_path):
    """rcl keeps one table of node patterns, each where it first appeared; rclpy applies them in
    that order. So a node's own rule wins over a later '/**' file only if '/**' came first."""
    f = tmp_path / "f.yaml"
    f.write_text("/**:\n  ros__parameters:\n    law: hybrid\n")
    first = A.parse(["--ros-args", "--params-file", str(f), "-p", "controller:law:=nominal"])
    assert first.overrides("/controller")["law"] == "nominal"
    after = A.parse(["--ros-args", "-p", "controller:law:=nominal", "--params-file", str(f)])
    assert after.overrides("/controller")["law"] == "hybrid"
    assert A.parse(["--ros-args", "-p", "law:=adaptive", "--params-file", str(f)]).overrides("/c")["law"] == "hybrid"


def test_renames_first_rule_wins():
    assert A.parse(["--ros-args", "-r", "__node:=c2", "-r", "__node:=c3"]).name("controller") == "/c2"
    renamed = A.parse(["--ros-args", "-r", "observer:__node:=o2", "-r", "__ns:=veh1"])
    assert renamed.name("controller") == "/veh1/controller"
    assert A.parse(["--ros-args", "-r", "controller:__name:=c4"]).name("controller") == "/c4"
    # the arguments of other flags are skipped, not read as rules
    assert A.parse(["--ros-args", "--log-level", "debug", "-e", "/e", "-p", "a:=1"]).overrides("/n") == {"a": 1}


def test_a_bad_parameter_file_is_one_line_naming_where(tmp_path):
    f = tmp_path / "bad.yaml"
    f.write_text("/**:\n  ros__parameters:\n    law: [hybrid\n")  # 3 lines, the error at the end of the file
    with pytest.raises(A.ArgumentError,
                       match=r"params file .*bad.yaml: not valid YAML at the end, after line 3 [(]expected"):
        A.parse(["--ros-args", "--params-file", str(f)])
    f.write_text("/**:\n  law: hybrid\n")
    with pytest.raises(A.ArgumentError, match="section '/\\*\\*/law' has no 'ros__parameters'"):
        A.parameter_file(str(f))
    with pytest.raises(A.ArgumentError, match="cannot read"):
        A.parameter_file(str(tmp_path / "missing.yaml"))


def test_the_tools_read_parameter_files_the_same_way(tmp_path):
    f = tmp_path / "launch_params.yaml"
    f.write_text(LAUNCH_FILE)
    assert load_params_file(str(f))["lockstep.wait_for"] == ["controller", "recorder"]
    assert load_params_file(str(f), node_names=["plant"]) == {"law": "hybrid", "a": 5,
                                                              "lockstep.wait_for": ["controller", "recorder"]}
    f.write_text("/**:\n  ros__parameters:\n    law: [hybrid\n")
    with pytest.raises(ParameterError, match="not valid YAML at the end, after line 3"):
        load_params_file(str(f))
