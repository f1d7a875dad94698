"""``colcon build`` of the package into a temporary workspace, then its executables.

colcon-common-extensions and ros-jazzy-ament-package come from PyPI (pinned in
requirements.txt, installed in the venv); colcon runs with AMENT_PREFIX_PATH
set to the venv prefix, as on a machine without a ROS install. The build takes
a few seconds: not marked slow.
"""
from __future__ import annotations

import configparser
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

NODES = ("plant", "disturbance_injector", "observer", "controller")


def _env(workspace, **extra) -> dict:
    return workspace.env(**extra)


def installed_env(ws) -> list[str]:
    """Prefix of a command run in the workspace's install space (``source install/setup.bash``)."""
    return ws.command()


def console_scripts(ws: Path) -> list[str]:
    """The console scripts the build declared (its entry_points.txt)."""
    found = list((ws.prefix / "lib").glob("python3*/site-packages/hfv_control-*/entry_points.txt"))
    assert found, "no entry_points.txt in the install space"
    cp = configparser.ConfigParser()
    cp.read(found[0])
    return sorted(cp["console_scripts"])


def test_colcon_build_installs_every_executable_and_the_share_files(workspace):
    prefix = workspace.prefix
    lib = workspace.lib
    scripts = console_scripts(workspace)
    assert set(NODES) | {"hfv-sim", "hfv-score", "hfv-replay", "recorder"} <= set(scripts)
    for name in scripts:
        exe = lib / name
        assert exe.is_file() and os.access(exe, os.X_OK), f"{name} not installed in lib/hfv_control"
    assert (prefix / "share" / "ament_index" / "resource_index" / "packages" / "hfv_control").is_file()
    assert (prefix / "share" / "hfv_control" / "package.xml").is_file()
    assert (prefix / "share" / "hfv_control" / "config" / "paper_harsh.yaml").is_file()
    assert (prefix / "share" / "hfv_control" / "launch" / "hfv_sim.launch.py").is_file()


def test_the_install_space_is_what_runs(workspace):
    """Sourced, ``import hfv_control`` resolves to the install space, not this checkout."""
    out = subprocess.run(installed_env(workspace) + [sys.executable, "-c", "import hfv_control, hfv_plant;"
                                                     "print(hfv_control.__file__); print(hfv_plant.__file__)"],
                         env=_env(workspace), capture_output=True, text=True, timeout=60, cwd=workspace.root)
    assert out.returncode == 0, out.stderr
    for line in out.stdout.split():
        assert str(workspace.root / "install") in line, out.stdout


def test_every_executable_answers_help(workspace):
    lib = workspace.lib
    failures = []
    for name in console_scripts(workspace):
        out = subprocess.run(installed_env(workspace) + [str(lib / name), "--help"], env=_env(workspace),
                             cwd=workspace.root,
                             capture_output=True, text=True, timeout=120, stdin=subprocess.DEVNULL)
        if out.returncode != 0 or "usage" not in (out.stdout + out.stderr).lower():
            failures.append(f"{name}: exit {out.returncode}: {(out.stderr or out.stdout)[-500:]}")
    assert not failures, "\n".join(failures)


def test_every_node_executable_starts_and_stops_on_sigint(workspace, ros_domain):
    """Each node comes up with its parameters declared, idles, and exits cleanly (0) on Ctrl-C."""
    lib = workspace.lib
    params = workspace.config / "paper_harsh.yaml"
    procs = {}
    for name in NODES:
        cmd = installed_env(workspace) + [str(lib / name), "--ros-args", "--params-file", str(params)]
        if name == "plant":
            cmd += ["-p", "autostart:=false"]  # it would wait for the others' 'ready' anyway
        procs[name] = subprocess.Popen(cmd, env=_env(workspace, ROS_DOMAIN_ID=ros_domain), stdout=subprocess.PIPE,
                                       stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL, text=True,
                                       start_new_session=True, cwd=workspace.root)
    try:
        _wait_for_nodes(set(NODES), ros_domain, timeout_s=60)  # up, their parameters declared
        for name, pr in procs.items():
            assert pr.poll() is None, f"{name} exited early ({pr.returncode}): {pr.stdout.read()[-1000:]}"
        for pr in procs.values():
            pr.send_signal(signal.SIGINT)
        for name, pr in procs.items():
            out, _ = pr.communicate(timeout=10)
            assert pr.returncode == 0, f"{name}: exit {pr.returncode} after SIGINT:\n{out[-2000:]}"
            assert "Traceback" not in out, f"{name}:\n{out[-2000:]}"
    finally:
        for pr in procs.values():
            if pr.poll() is None:
                os.killpg(pr.pid, signal.SIGKILL)
                pr.wait()


def _wait_for_nodes(names: set[str], domain: int, timeout_s: float) -> None:
    """Until every one of ``names`` is in the graph of ``domain`` (a probe node's view)."""
    import rclpy
    from rclpy.context import Context
    ctx = Context()
    rclpy.init(context=ctx, args=[], domain_id=domain)
    try:
        probe = rclpy.create_node("colcon_probe", context=ctx, enable_rosout=False, start_parameter_services=False)
        deadline = time.monotonic() + timeout_s
        while not names <= {n for n, _ in probe.get_node_names_and_namespaces()}:
            assert time.monotonic() < deadline, f"not in the graph after {timeout_s:g} s: {names}"
            time.sleep(0.1)
        probe.destroy_node()
    finally:
        rclpy.try_shutdown(context=ctx)
