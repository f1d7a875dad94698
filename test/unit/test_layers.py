"""The layers point one way. Every module of the package has a rank (:data:`RANKS`, by the longest
prefix of its name); walk every import of every module (the AST: module level and inside
functions alike) and fail on

- an import of a module of a higher rank (a lower layer importing an upper one);
- an import between sub-packages of one rank in both directions (a cycle);
- a pure module (the model, the core, the simulations, the bag and report tools, the contract)
  that imports ROS (rclpy, a message package, ament_index_python, launch), directly or through
  another module of the package;
- an import cycle among the package's modules.

The checker runs on the real tree and, to show it would catch each violation, on a planted one.
"""
from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
PACKAGES = ("hfv_kernels", "hfv_plant", "hfv_ros", "hfv_control")
#: Every module's rank: a module may import the package's modules of its own rank or below.
#: The plant side's nodes sit above the ROS plumbing they run on; everything else of hfv_plant
#: below it (pure). Within a rank, sub-packages must not import each other both ways.
RANKS = {
    "hfv_kernels": 0,  # the compiled step
    "hfv_plant": 1,  # the model, schema, contract, metrics: pure
    "hfv_ros": 2,  # the ROS plumbing every node shares
    "hfv_plant.plant_node": 3, "hfv_plant.disturbance_node": 3,  # the plant side's nodes
    "hfv_control": 4, "hfv_control.topics": 4, "hfv_control.core": 4,  # the laws, the whole contract
    "hfv_control.sim": 5,  # offline flights, campaigns, analysis
    "hfv_control.io": 6,  # bags, reports, figures
    "hfv_control.ros": 7,  # the control side's nodes, the runner, the player
    "hfv_control.tools": 8,  # the command-line tools
}
#: Top-level modules that are ROS (a ROS distribution's, not on PyPI but its wheels' and launch).
ROS = {"rclpy", "rosidl_runtime_py", "builtin_interfaces", "std_msgs", "geometry_msgs", "sensor_msgs",
       "rosgraph_msgs", "diagnostic_msgs", "rcl_interfaces", "launch", "launch_ros", "launch_testing",
       "launch_pytest", "ament_index_python", "ros2cli", "composition_interfaces"}
#: The ROS-free modules: ranks 0, 1 and 4 to 6, and the plumbing's own pure helpers.
PURE_RANKS = {0, 1, 4, 5, 6}


def rank(module: str) -> int:
    best = max((p for p in RANKS if module == p or module.startswith(p + ".")), key=len)
    return RANKS[best]


def group(module: str) -> str:
    """The sub-package a module belongs to for the cycle rule (its rank's prefix)."""
    return max((p for p in RANKS if module == p or module.startswith(p + ".")), key=len)


def modules(root: Path) -> dict[str, Path]:
    out = {}
    for pkg in PACKAGES:
        for f in (root / pkg).rglob("*.py"):
            parts = f.relative_to(root).with_suffix("").parts
            out[".".join(parts[:-1] if parts[-1] == "__init__" else parts)] = f
    return out


def imports_of(name: str, path: Path, known: set[str]) -> set[str]:
    """Every module ``name`` imports: the package's own (resolved to a module) and foreign tops."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    is_pkg = path.name == "__init__.py"
    out: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            targets = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                parent = name.split(".")[: len(name.split(".")) - node.level + (1 if is_pkg else 0)]
                base = ".".join(parent + ([base] if base else []))
            targets = [base] + [f"{base}.{a.name}" for a in node.names]
        else:
            continue
        for t in targets:
            if t in known:
                out.add(t)
            elif t.split(".")[0] not in PACKAGES:
                out.add(t.split(".")[0])
    return {t for t in out if t != name}


def violations(root: Path) -> list[str]:
    mods = modules(root)
    graph = {m: imports_of(m, p, set(mods)) for m, p in mods.items()}
    found = []
    for m, deps in graph.items():
        for d in sorted(deps):
            if d in graph and rank(d) > rank(m):
                found.append(f"{m} (rank {rank(m)}) imports {d} (rank {rank(d)}): a lower layer imports an upper one")
    groups: dict[tuple[str, str], str] = {}
    for m, deps in graph.items():
        for d in deps:
            if d in graph and group(d) != group(m) and rank(d) == rank(m):
                groups.setdefault((group(m), group(d)), f"{m} -> {d}")
    for (a, b), example in sorted(groups.items()):
        if (b, a) in groups and a < b:
            found.append(f"sub-packages {a} and {b} import each other ({example}; {groups[(b, a)]})")
    for m in graph:
        if rank(m) not in PURE_RANKS:
            continue
        seen, stack, via = set(), [m], {}
        while stack:
            cur = stack.pop()
            for d in graph.get(cur, ()):
                if d in ROS:
                    chain = [cur]
                    while chain[-1] in via:
                        chain.append(via[chain[-1]])
                    found.append(f"{m}: a pure module imports ROS ({d} via {' <- '.join(chain)})")
                    stack = []
                    break
                if d in graph and d not in seen:
                    seen.add(d)
                    via[d] = cur
                    stack.append(d)
    state: dict[str, int] = {}

    def visit(m: str, path: list[str]) -> None:
        state[m] = 1
        for d in sorted(graph[m]):
            if d not in graph or d.rsplit(".", 1)[0] == m:
                continue  # a package importing its own submodule is not a cycle
            if state.get(d) == 1:
                found.append("import cycle: " + " -> ".join(path[path.index(d):] + [d]) if d in path
                             else f"import cycle through {d}")
            elif d not in state:
                visit(d, path + [d])
        state[m] = 2

    for m in sorted(graph):
        if m not in state:
            visit(m, [m])
    return found


def test_every_module_has_a_rank_and_the_layers_point_one_way():
    assert all(rank(m) >= 0 for m in modules(ROOT))
    assert violations(ROOT) == []


@pytest.fixture
def planted(tmp_path):
    """A small tree with one of each violation."""
    def write(rel: str, text: str = "") -> None:
        f = tmp_path / rel
        f.parent.mkdir(parents=True, exist_ok=True)
        f.write_text(text)
    write("hfv_plant/__init__.py")
    write("hfv_plant/model.py", "import numpy as np\n")
    write("hfv_plant/plant.py", "def f():\n    from hfv_control.core import laws  # upward, in a function\n")
    write("hfv_ros/__init__.py")
    write("hfv_ros/spin.py", "import rclpy\n")  # the plumbing may use ROS
    write("hfv_control/__init__.py")
    write("hfv_control/core/__init__.py")
    write("hfv_control/core/laws.py", "from hfv_control.core import helper\n")
    write("hfv_control/core/helper.py", "from hfv_ros import spin\n")  # ROS two modules down
    write("hfv_control/sim/__init__.py")
    write("hfv_control/sim/a.py", "from . import b\n")
    write("hfv_control/sim/b.py", "from hfv_control.sim import a\n")
    write("hfv_control/sim/scorecard.py", "from hfv_control.io import report\n")  # sim -> io: upward
    write("hfv_control/sim/scenarios.py", "from ament_index_python.packages import get_package_share_directory\n")
    write("hfv_control/io/__init__.py")
    write("hfv_control/io/report.py", "")
    return tmp_path


def test_the_checker_catches_each_planted_violation(planted):
    found = violations(planted)
    assert any(v.startswith("hfv_plant.plant (rank 1) imports hfv_control.core.laws (rank 4)") for v in found), found
    assert any(v.startswith("hfv_control.sim.scorecard (rank 5) imports hfv_control.io.report (rank 6)")
               for v in found), found
    # a lower rank may be imported (rank 4 -> 2), but not by a pure module, nor two modules down
    assert any(v.startswith("hfv_control.core.laws: a pure module imports ROS (rclpy") and "helper" in v
               for v in found), found
    assert any(v.startswith("hfv_control.sim.scenarios: a pure module imports ROS (ament_index_python")
               for v in found), found
    assert any("import cycle" in v and "hfv_control.sim.a" in v and "hfv_control.sim.b" in v for v in found), found
    assert not any(v.startswith("hfv_plant.model") or v.startswith("hfv_ros.spin") for v in found), found
