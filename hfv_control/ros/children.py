"""Child processes of the tools: started so that they die with their parent, stopped by group.

Killing a runner by hand once left its nodes spinning. Every child here gets SIGTERM when its
parent dies, even by SIGKILL (``PR_SET_PDEATHSIG``), runs in its own process group, and is
stopped with SIGINT to that group, then SIGKILL after a grace period.
"""
from __future__ import annotations

import ctypes
import functools
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Callable, Mapping, Sequence

from hfv_ros import environment

#: prctl(2) option: the signal a child receives when its parent thread dies.
PR_SET_PDEATHSIG = 1

#: The loop's node executables, in the order they are started.
NODE_EXECUTABLES = ("plant", "disturbance_injector", "observer", "controller")


class ChildError(RuntimeError):
    """A child process that cannot be started."""


_PRCTL: Callable[..., int] | None
try:  # loaded here, not in the forked child: no dlopen between fork and exec
    _PRCTL = ctypes.CDLL("libc.so.6", use_errno=True).prctl
except OSError:  # not Linux (no libc.so.6): the process-group stop still applies
    _PRCTL = None


def die_with_parent(parent: int | None = None) -> None:
    """``preexec_fn`` of every child: SIGTERM when the parent dies (and exit at once if it
    died before this ran, which prctl cannot see)."""
    if _PRCTL is not None:
        _PRCTL(PR_SET_PDEATHSIG, signal.SIGTERM)
        if parent is not None and os.getppid() != parent:
            os._exit(1)


def find_executable(name: str) -> str:
    """An installed executable of the package: next to this interpreter, in ``lib/hfv_control``
    of this prefix or of an ament prefix, or on PATH."""
    candidates = [Path(sys.executable).parent / name, Path(sys.prefix) / "lib" / "hfv_control" / name]
    candidates += [Path(prefix) / "lib" / "hfv_control" / name
                   for prefix in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if prefix]
    for c in candidates:
        if c.is_file() and os.access(c, os.X_OK):
            return str(c)
    found = shutil.which(name)
    if found:
        return found
    raise ChildError(f"cannot find the executable '{name}' (is hfv_control installed?)")


def child_environment(extra: Mapping[str, str] | None = None) -> dict[str, str]:
    """This process's environment with the package's ROS policy, for a child."""
    env = dict(environment.configure(dict(os.environ)))
    env["PYTHONUNBUFFERED"] = "1"
    env.update(extra or {})
    return env


class Children:
    """Named child processes, each logging to ``<log_dir>/<name>.log``; :meth:`stop` stops them all."""

    def __init__(self, log_dir: str | Path, env: Mapping[str, str] | None = None):
        self.log_dir = Path(log_dir)
        self.env = child_environment(env)
        self.procs: dict[str, subprocess.Popen] = {}
        self.commands: dict[str, list[str]] = {}

    def start(self, name: str, command: Sequence[str], *, append: bool = False) -> None:
        self.commands.setdefault(name, list(command))
        with open(self.log_dir / f"{name}.log", "ab" if append else "wb") as log:
            self.procs[name] = subprocess.Popen(list(command), env=self.env, stdout=log, stderr=subprocess.STDOUT,
                                                stdin=subprocess.DEVNULL,
                                                preexec_fn=functools.partial(die_with_parent, os.getpid()),
                                                start_new_session=True)

    def dead(self) -> list[str]:
        return [n for n, pr in self.procs.items() if pr.poll() is not None]

    def stop(self, grace_s: float = 5.0) -> None:
        for pr in self.procs.values():
            if pr.poll() is None:
                try:
                    os.killpg(pr.pid, signal.SIGINT)
                except ProcessLookupError:
                    pass
        deadline = time.monotonic() + grace_s
        for pr in self.procs.values():
            try:
                pr.wait(timeout=max(0.1, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                try:
                    os.killpg(pr.pid, signal.SIGKILL)
                except ProcessLookupError:
                    pass
                pr.wait(timeout=5)
        if any(pr.returncode is not None and pr.returncode < 0 for pr in self.procs.values()):
            environment.clean_shared_memory()  # a child killed by a signal left its Fast DDS files

    def log_tail(self, name: str, lines: int = 5) -> str:
        try:
            text = (self.log_dir / f"{name}.log").read_text(errors="replace").strip().splitlines()
        except OSError:
            return ""
        return " | ".join(text[-lines:])


class NodeProcesses(Children):
    """The four loop nodes, each its installed executable, on one parameter file."""

    def __init__(self, params_file: str, log_dir: str, wait_for: Sequence[str], extra: Mapping[str, Sequence[str]]
                 | None = None):
        super().__init__(log_dir)
        for name in NODE_EXECUTABLES:
            cmd = [find_executable(name), "--ros-args", "--params-file", params_file]
            if name == "plant":
                cmd += ["-p", "lockstep.wait_for:=[" + ",".join(wait_for) + "]"]
            self.start(name, cmd + list((extra or {}).get(name, ())))

    def restart(self, name: str, parameters: Mapping[str, object] | None = None) -> None:
        """Start node ``name`` again with the same parameters, or with ``parameters`` overriding
        some (``-p NAME:=VALUE``); its log goes on in the same file."""
        if self.procs[name].poll() is None:
            raise ChildError(f"node process '{name}' is still running: stop it before restarting it")
        with open(self.log_dir / f"{name}.log", "ab") as log:
            log.write(f"--- restarted by the runner (exit code {self.procs[name].returncode}) ---\n".encode())
        extra = [a for k, v in (parameters or {}).items()
                 for a in ("-p", f"{k}:={str(v).lower() if isinstance(v, bool) else v}")]
        self.start(name, self.commands[name] + extra, append=True)
