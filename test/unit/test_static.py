"""The static checks a change must keep passing, run as tests so that ``make test`` and CI hold
them: ruff (pycodestyle's errors and warnings and pyflakes, ruff.toml) over every Python file of
the repository, and mypy (setup.cfg's ``[mypy]``) over the four packages. Each check is also run
on a planted violation, to show that it reads its configuration and can fail.

Both tools are pinned in requirements.txt; beside a ROS 2 install without them (docs/ros.md) the
tests are skipped and say why."""
from __future__ import annotations

import importlib.util
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


def tool(name: str, *args: str | Path, cwd: Path = ROOT) -> subprocess.CompletedProcess:
    if importlib.util.find_spec(name) is None:
        pytest.skip(f"{name} is not installed (pip install -r requirements.txt)")
    return subprocess.run([sys.executable, "-m", name, *map(str, args)], cwd=cwd, capture_output=True,
                          text=True, timeout=600)


def test_ruff_passes_on_the_tree():
    r = tool("ruff", "check", "--no-cache", ".")
    assert r.returncode == 0, r.stdout + r.stderr


def test_ruff_fails_on_a_planted_violation(tmp_path):
    bad = tmp_path / "bad.py"
    bad.write_text("import os\n" + "x = " + "1 + " * 40 + "1\n")
    r = tool("ruff", "check", "--no-cache", "--config", ROOT / "ruff.toml", bad)
    assert r.returncode == 1, r.stdout + r.stderr
    assert "F401" in r.stdout and "E501" in r.stdout, r.stdout


def test_mypy_passes_on_the_packages():
    r = tool("mypy")  # incremental: .mypy_cache makes a second run 5 times faster
    assert r.returncode == 0, r.stdout + r.stderr
    assert "no issues found in" in r.stdout


def test_mypy_fails_on_a_planted_violation(tmp_path):
    bad = tmp_path / "bad.py"
    bad.write_text("def f(x: int) -> str:\n    return x\n")
    r = tool("mypy", "--config-file", ROOT / "setup.cfg", "--cache-dir", tmp_path / "cache", bad)
    assert r.returncode == 1, r.stdout + r.stderr
    assert "Incompatible return value type" in r.stdout, r.stdout
