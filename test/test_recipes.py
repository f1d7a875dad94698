"""The README's and the docs' shell blocks, as a user types them.

Every command line of every ```bash block is checked against what it names: a tool's options
against its ``--help`` (a subcommand's for ``hfv-param``), every ``--set NAME=VALUE`` and ``-p
NAME:=VALUE`` against the parameter schema (the value too), scenarios and laws against the
package's, launch arguments against the launch file's, make targets against the Makefile. The
recipes docs/ros.md says are tested run as written: the realtime tuning session and the replay.
"""
from __future__ import annotations

import ast
import os
import re
import shlex
import subprocess
import sys
from functools import lru_cache
from pathlib import Path

import pytest

from hfv_control.core.base import LAWS
from hfv_control.core.specs import NODE_PARAMETERS
from hfv_control.sim.scenarios import SCENARIOS
from hfv_plant.schema import ParameterError, parse_value

ROOT = Path(__file__).resolve().parents[1]
BIN = Path(sys.executable).parent
DOCS = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]


def console_scripts() -> dict[str, str]:
    """setup.py's ``CONSOLE_SCRIPTS``: name -> ``module:function``."""
    tree = ast.parse((ROOT / "setup.py").read_text(encoding="utf-8"))
    value = next(n.value for n in tree.body if isinstance(n, ast.Assign) and n.targets[0].id == "CONSOLE_SCRIPTS")
    return dict((part.strip() for part in line.split("=")) for line in ast.literal_eval(value))


TOOLS = {name for name in console_scripts() if name.startswith("hfv-")}
NODES = set(console_scripts()) - TOOLS


def blocks(path: Path) -> list[tuple[int, str]]:
    """``(line number, text)`` of each ```bash block of ``path``."""
    text = path.read_text(encoding="utf-8")
    return [(text[:m.start()].count("\n") + 2, m.group(1)) for m in re.finditer(r"```bash\n(.*?)```", text, re.S)]


def commands(block: str) -> list[list[str]]:
    """The block's commands, as argv lists: comments, ``&``, ``;``-joined shell and redirections
    off; shell builtins and variables left out."""
    out = []
    for line in block.splitlines():
        line = re.sub(r"\s+#.*$", "", line).strip()
        if not line or line.startswith("#"):
            continue
        for part in re.split(r"\s*(?:;|&&|\|\||\|)\s*", line):
            part = part.rstrip("&").strip()
            try:
                argv = shlex.split(part)
            except ValueError:
                continue
            argv = [a for a in argv if not re.match(r"^\d?>", a)]  # redirections
            if "<" in argv:
                argv = argv[:argv.index("<")]
            if ">" in argv:
                argv = argv[:argv.index(">")]
            if argv:
                out.append(argv)
    return out


CASES = [(f"{p.relative_to(ROOT)}:{line}", argv) for p in DOCS for line, text in blocks(p) for argv in commands(text)]


@lru_cache(maxsize=None)
def help_of(*argv: str) -> str:
    r = subprocess.run([str(BIN / argv[0]), *argv[1:], "--help"], capture_output=True, text=True, timeout=120,
                       env=dict(os.environ, COLUMNS="200"))
    assert r.returncode == 0, r.stderr
    return r.stdout


@lru_cache(maxsize=None)
def launch_arguments() -> set[str]:
    tree = ast.parse((ROOT / "launch" / "hfv_sim.launch.py").read_text())
    declared = {n.args[0].value for n in ast.walk(tree) if isinstance(n, ast.Call)
                and getattr(n.func, "id", None) == "DeclareLaunchArgument" and n.args
                and isinstance(n.args[0], ast.Constant)}
    names = next(n.value for n in ast.walk(tree) if isinstance(n, ast.Assign)
                 and any(getattr(t, "id", None) == "OVERRIDES" for t in n.targets))
    return declared | {k.value for k in names.keys}


def check_parameter(name: str, text: str) -> None:
    assert name in NODE_PARAMETERS, f"unknown parameter {name!r}"
    if "$" not in text:
        try:
            NODE_PARAMETERS[name].validate(parse_value(text))
        except ParameterError as e:
            raise AssertionError(str(e)) from None


def check(argv: list[str]) -> None:
    prog = argv[0].removeprefix(".venv/bin/")
    if prog in TOOLS:
        args = argv[1:]
        sub = [args[0]] if prog == "hfv-param" and args and not args[0].startswith("-") else []
        text = help_of(prog, *sub)
        for a in args:
            if a.startswith("--") and "=" not in a:
                assert re.search(rf"(^|[\s\[,]){re.escape(a)}([\s\]=,]|$)", text, re.M), f"{prog}: no option {a}"
        for opt, value in zip(args, args[1:]):
            if opt == "--set":
                check_parameter(*value.split("=", 1))
            elif opt == "--scenario":
                assert value in SCENARIOS, value
            elif opt == "--law":
                assert value in LAWS, value
            elif opt == "--laws":
                assert set(value.split(",")) <= set(LAWS), value
    elif prog in NODES:
        for opt, value in zip(argv[1:], argv[2:]):
            if opt == "-p":
                check_parameter(*value.split(":=", 1))
    elif prog == "ros2" and argv[1:3] == ["launch", "hfv_control"]:
        for a in argv[4:]:
            if ":=" in a:
                assert a.split(":=")[0] in launch_arguments(), f"no launch argument {a}"
    elif prog == "ros2" and argv[1:3] == ["run", "hfv_control"]:
        check([argv[3], *argv[4:]])
    elif prog == "make":
        targets = re.findall(r"^([\w-]+):", (ROOT / "Makefile").read_text(), re.M)
        assert all(t in targets for t in argv[1:]), argv


@pytest.mark.parametrize("where, argv", CASES, ids=[f"{w} {' '.join(a)[:60]}" for w, a in CASES])
def test_every_command_of_the_docs_is_one_the_tools_take(where, argv):
    check(argv)


def test_the_checker_catches_a_wrong_option_parameter_and_launch_argument():
    for argv in (["hfv-sim", "--no-such-option"], ["hfv-sim", "--set", "cascade.w_thta=3"],
                 ["hfv-sim", "--set", "cascade.w_theta=-1"], ["ros2", "launch", "hfv_control", "hfv_sim.launch.py",
                                                              "sceario:=paper_ideal"]):
        with pytest.raises(AssertionError):
            check(argv)


def recipe(title: str) -> str:
    """The ```bash block of docs/ros.md that follows a paragraph starting with ``title``."""
    text = (ROOT / "docs" / "ros.md").read_text()
    at = text.index(title)
    return re.search(r"```bash\n(.*?)```", text[at:], re.S).group(1)


def run_recipe(block: str, tmp_path: Path, timeout: float) -> subprocess.CompletedProcess:
    """``block`` as a user's shell runs it (job control on: %1 names a background job), in a folder
    with this checkout's .venv and config."""
    (tmp_path / ".venv").symlink_to(ROOT / ".venv")
    (tmp_path / "config").symlink_to(ROOT / "config")
    (tmp_path / "bags").mkdir()
    return subprocess.run(["bash", "-c", "set -m\n" + block], cwd=tmp_path, capture_output=True, text=True,
                          timeout=timeout)


@pytest.mark.realtime
def test_the_realtime_tuning_session_runs_as_written(tmp_path, ros_domain):
    r = run_recipe(recipe("**A realtime tuning session, end to end**"), tmp_path, timeout=240)
    out = r.stdout + r.stderr
    assert "Set parameter successful" in out, out[-3000:]
    assert re.search(r"retuned at t = [\d.]+ s: /controller cascade.w_theta 2.0 -> 3.0", out), out[-3000:]
    # hfv-sim printed the flight, or said it was not a realtime one (a machine too busy for 100 steps a
    # second of wall time: 1 kHz at speed 0.1); hfv-score, the last command, exits 1 for such a bag
    assert "scenario paper_harsh, law hybrid" in out or "realtime_missed" in out, out[-3000:]
    assert r.returncode == (1 if "realtime_missed" in out else 0), out[-3000:]


# realtime: hfv-replay --rate 1 plays at the recorded pace, and the recipe's fixed 'sleep 5' must
# cover the observer's and the recorder's start-up: beside two other workers' tests they were not
# up in time once (the replayed bag held no estimate: max |dhat - recorded| nan)
@pytest.mark.realtime
def test_the_replay_recipe_runs_as_written_and_the_estimate_is_the_recorded_one(tmp_path, ros_domain):
    r = run_recipe(recipe("A worked example (tested as written"), tmp_path, timeout=240)
    m = re.search(r"max \|dhat - recorded\|: (\S+)", r.stdout)
    assert m is not None and r.returncode == 0, r.stdout[-2000:] + r.stderr[-2000:]
    assert float(m.group(1)) <= 1e-9  # the observer's own arithmetic on the same inputs


def test_the_tools_package_names_every_tool_setup_installs():
    import hfv_control.tools
    assert NODES == {"plant", "disturbance_injector", "observer", "controller", "recorder"}
    missing = sorted(t for t in TOOLS if t not in hfv_control.tools.__doc__)
    assert len(TOOLS) == 7 and not missing, f"hfv_control/tools/__init__.py does not name {missing}"
