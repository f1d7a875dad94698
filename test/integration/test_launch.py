"""launch/hfv_sim.launch.py: the four nodes on one parameter file.

ROS 2 ``launch`` / ``launch_ros`` are not on PyPI, so on a pip-only machine the
launch description cannot be built: that test skips, saying so. The static
checks below run everywhere.
"""
from __future__ import annotations

import ast
import importlib.util
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
LAUNCH_FILE = ROOT / "launch" / "hfv_sim.launch.py"
NODES = ("plant", "disturbance_injector", "observer", "controller")


def test_launch_file_names_the_four_executables_and_the_default_params_file():
    tree = ast.parse(LAUNCH_FILE.read_text())  # also: it is valid Python
    strings = {n.value for n in ast.walk(tree) if isinstance(n, ast.Constant) and isinstance(n.value, str)}
    assert set(NODES) <= strings
    assert {"hfv_control", "config", "paper_harsh.yaml", "params_file"} <= strings
    funcs = {n.name for n in ast.walk(tree) if isinstance(n, ast.FunctionDef)}
    assert "generate_launch_description" in funcs
    setup = (ROOT / "setup.py").read_text()
    assert 'glob("launch/*.py")' in setup, "setup.py must install launch/*.py into share/hfv_control/launch"


def _calls(tree, func):
    """The first argument (a string constant) of every call of ``func`` in ``tree``."""
    return {n.args[0].value for n in ast.walk(tree) if isinstance(n, ast.Call)
            and getattr(n.func, "id", getattr(n.func, "attr", None)) == func
            and n.args and isinstance(n.args[0], ast.Constant)}


def test_every_launch_argument_used_is_declared_and_typed_values_stay_typed():
    """What a Jazzy user types: every ``LaunchConfiguration`` is a declared argument (use_sim_time
    among them), and the bag's name and use_sim_time go through ``ParameterValue`` with a type:
    launch_ros reads an untyped substitution as YAML, so ``bag:=20241217`` reached the recorder
    as an integer, which refused it while the plant waited for it."""
    tree = ast.parse(LAUNCH_FILE.read_text())
    used, declared = _calls(tree, "LaunchConfiguration"), _calls(tree, "DeclareLaunchArgument")
    assert used <= declared, f"used but not declared: {sorted(used - declared)}"
    assert {"params_file", "namespace", "bag", "publish_clock", "use_sim_time"} <= declared
    typed = [n for n in ast.walk(tree) if isinstance(n, ast.Call) and getattr(n.func, "id", None) == "ParameterValue"]
    kinds = {ast.unparse(n.args[0]): ast.unparse(next(k.value for k in n.keywords if k.arg == "value_type"))
             for n in typed}
    assert kinds == {"bag": "str", "LaunchConfiguration('use_sim_time')": "bool"}, kinds
    # a node other than the plant that fails ends the launch, naming it; the plant's exit always does
    handlers = _handlers(tree)
    failed, done = Exited(2, "controller-3"), Exited(0, "controller-3")
    assert handlers["_shutdown_on_error"](failed, None) == [("EmitEvent", ("Shutdown", "controller-3 exited with status 2"))]
    assert handlers["_shutdown_on_error"](done, None) is None
    assert handlers["_shutdown_after_plant"](Exited(0, "plant-1"), None) == [
        ("EmitEvent", ("Shutdown", "the plant finished the flight"))]
    assert handlers["_shutdown_after_plant"](Exited(1, "plant-1"), None) == [
        ("EmitEvent", ("Shutdown", "plant-1 exited with status 1"))]


class Exited:
    """What launch hands an ``OnProcessExit`` callable: a ProcessExited event's two fields used."""

    def __init__(self, returncode, process_name):
        self.returncode, self.process_name = returncode, process_name


def _handlers(tree):
    """The launch file's exit handlers, run with stand-ins for launch's EmitEvent and Shutdown
    (launch is not on PyPI): what they would emit, as plain tuples."""
    funcs = [n for n in tree.body if isinstance(n, ast.FunctionDef) and n.name.startswith("_shutdown")]
    scope = {"EmitEvent": lambda event: ("EmitEvent", event), "Shutdown": lambda reason: ("Shutdown", reason)}
    exec(compile(ast.Module(body=funcs, type_ignores=[]), str(LAUNCH_FILE), "exec"), scope)  # noqa: S102
    return {f.name: scope[f.name] for f in funcs}


def test_launch_description():
    launch = pytest.importorskip("launch", reason="ROS 2 'launch' is not installed (not on PyPI): needs a Jazzy install")
    if not hasattr(launch, "LaunchDescription"):
        pytest.skip("ROS 2 'launch' is not installed (not on PyPI; only this repository's launch/ folder imports"
                    " as a namespace package): needs a Jazzy install")
    pytest.importorskip("launch_ros", reason="ROS 2 'launch_ros' is not installed (not on PyPI): needs a Jazzy install")
    from launch_ros.actions import Node

    spec = importlib.util.spec_from_file_location("hfv_sim_launch", LAUNCH_FILE)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    ld = mod.generate_launch_description()
    nodes = [e for e in ld.entities if isinstance(e, Node)]
    # the plant twice (with and without the recorder in its wait list, by the `bag` argument)
    assert sorted(n.node_executable for n in nodes) == sorted(NODES + ("plant", "recorder"))
    assert all(n.node_package == "hfv_control" for n in nodes)
    args = {a.name: a for a in ld.get_launch_arguments()}
    assert {"params_file", "namespace", "bag", "publish_clock", "use_sim_time"} <= set(args)
