"""A colcon workspace of the package, built once a session (once for all of pytest-xdist's
workers), and how to run its install space.

colcon-common-extensions and ros-jazzy-ament-package come from PyPI (pinned in requirements.txt);
colcon runs with AMENT_PREFIX_PATH set to the venv, as on a machine without a ROS install. The
install space is a copy of the package: its compiled kernels are this checkout's ahead-of-time
build, handed to it through the kernels' user cache (``XDG_CACHE_HOME``; the build's name is a
hash of the kernels' source, which the copy shares), so its nodes fly at full speed without
compiling anything. Not a test module.
"""
from __future__ import annotations

import fcntl
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
VENV = Path(sys.prefix)
COLCON = VENV / "bin" / "colcon"
ROS2 = VENV / "bin" / "ros2"
#: Not the package's own: kept out of the copied source.
IGNORE = shutil.ignore_patterns(".venv", ".git", "build", "install", "log", "bags", "*.egg-info", "__pycache__",
                                ".pytest_cache", ".hypothesis", "_aot_*")


class Workspace:
    def __init__(self, root: Path, cache: Path):
        self.root, self.cache = root, cache
        self.prefix = root / "install" / "hfv_control"
        self.lib = self.prefix / "lib" / "hfv_control"
        self.config = self.prefix / "share" / "hfv_control" / "config"

    def env(self, **extra) -> dict:
        """The environment of a command run in the install space (``source install/setup.bash``
        does the rest, :meth:`command`)."""
        env = dict(os.environ, AMENT_PREFIX_PATH=str(VENV), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
                   PATH=f"{VENV / 'bin'}{os.pathsep}{os.environ.get('PATH', '')}", XDG_CACHE_HOME=str(self.cache),
                   PYTHONUNBUFFERED="1")
        env.pop("PYTHONPATH", None)
        env.update({k: str(v) for k, v in extra.items()})
        return env

    def command(self, *argv: str) -> list[str]:
        """``argv`` run after ``source install/setup.bash``."""
        return ["bash", "-c", f'source "{self.root}/install/setup.bash" && exec "$0" "$@"', *argv]

    def run(self, *argv: str, timeout: float = 120, **env) -> subprocess.CompletedProcess:
        return subprocess.run(self.command(*argv), env=self.env(**env), cwd=self.root, capture_output=True,
                              text=True, timeout=timeout, stdin=subprocess.DEVNULL)

    def start(self, *argv: str, log: Path, **env) -> subprocess.Popen:
        """``argv`` in its own process group (a Ctrl-C goes to it alone), its output into ``log``."""
        return subprocess.Popen(self.command(*argv), env=self.env(**env), cwd=self.root, stdout=open(log, "w"),
                                stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL, start_new_session=True)


def build(tmp_path_factory) -> Workspace:
    """The session's workspace. Under pytest-xdist its workers share one: the first to ask builds
    it (a colcon build is some 10 s here), the others wait for it on a lock and use it."""
    if not COLCON.exists():
        pytest.skip(f"colcon is not installed in {VENV} (pip install -r requirements.txt)")
    if not os.environ.get("PYTEST_XDIST_WORKER"):
        ws = tmp_path_factory.mktemp("colcon_ws")
        _build(ws)
        return Workspace(ws, ws / "cache")
    shared = tmp_path_factory.getbasetemp().parent  # the session's base, every worker's basetemp under it
    ws = shared / "colcon_ws"
    with open(shared / "colcon_ws.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        if not (ws / "built").exists():
            shutil.rmtree(ws, ignore_errors=True)  # a build that failed in another worker
            ws.mkdir()
            _build(ws)
            (ws / "built").touch()
    return Workspace(ws, ws / "cache")


def _build(ws: Path) -> None:
    shutil.copytree(ROOT, ws / "src" / "hfv_control", ignore=IGNORE)
    cache = ws / "cache"
    (cache / "hfv_kernels").mkdir(parents=True)
    for f in (ROOT / "hfv_kernels").glob("_aot_*"):  # the session's build (test/conftest.py makes it)
        shutil.copy(f, cache / "hfv_kernels" / f.name)
    t0 = time.monotonic()
    env = dict(os.environ, AMENT_PREFIX_PATH=str(VENV), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
               PATH=f"{VENV / 'bin'}{os.pathsep}{os.environ.get('PATH', '')}")
    env.pop("PYTHONPATH", None)
    proc = subprocess.run([str(COLCON), "build", "--base-paths", "src", "--event-handlers", "console_cohesion+"],
                          cwd=ws, env=env, capture_output=True, text=True, timeout=600)
    took = time.monotonic() - t0
    assert proc.returncode == 0, f"colcon build failed ({took:.0f} s):\n{proc.stdout[-4000:]}\n{proc.stderr[-4000:]}"


def need_ros2() -> None:
    """Skip unless the real ``ros2`` CLI and launch are installed (make venv does where the
    ros2-tools archives are, docs/ros.md; a Jazzy install has them)."""
    if not ROS2.exists() and shutil.which("ros2") is None:
        pytest.skip("the ros2 CLI is not installed here (../shared/ros2-tools/install.sh .venv, or a Jazzy install)")
