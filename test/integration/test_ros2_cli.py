"""The real ``ros2`` CLI against a flight's nodes (started with ``ros2 run`` from a colcon install),
and ``hfv-param`` beside it: the same answers. Skipped only where the ros2 CLI is absent.

The flight is realtime at a fiftieth of real time (``realtime.speed``: 20 steps a second, four
node processes that would otherwise keep half a core busy for the module's minute), long enough
to be flying through every test of the module; ``--no-daemon`` everywhere, so that no ros2 daemon outlives
the tests.
"""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml

from workspace import need_ros2

# the module's tests share one flight (``flight``): under pytest-xdist they run on one worker
pytestmark = pytest.mark.xdist_group("ros2_cli")

NODES = ("plant", "disturbance_injector", "observer", "controller")
HFV_PARAM = Path(sys.executable).parent / "hfv-param"


@pytest.fixture(scope="module")
def flight(workspace, tmp_path_factory, module_ros_domain):
    need_ros2()
    domain = module_ros_domain
    logs = tmp_path_factory.mktemp("ros2_cli")
    procs = []
    for name in NODES:
        cmd = ["ros2", "run", "hfv_control", name, "--ros-args", "--params-file",
               str(workspace.config / "paper_harsh.yaml"), "-p", "mode:=realtime", "-p", "realtime.speed:=0.02",
               "-p", "duration_s:=600.0"]
        procs.append(workspace.start(*cmd, log=logs / f"{name}.log", ROS_DOMAIN_ID=domain))
    deadline = time.monotonic() + 120
    while "flight starts" not in (logs / "plant.log").read_text():
        assert time.monotonic() < deadline, (logs / "plant.log").read_text()[-2000:]
        assert all(p.poll() is None for p in procs), [(n, (logs / f"{n}.log").read_text()[-500:]) for n in NODES]
        time.sleep(0.2)
    daemon = workspace.run("ros2", "daemon", "start", ROS_DOMAIN_ID=domain)
    assert daemon.returncode == 0, daemon.stderr
    yield workspace, domain, logs
    workspace.run("ros2", "daemon", "stop", ROS_DOMAIN_ID=domain)
    for p in procs:
        os.killpg(p.pid, signal.SIGINT)
    for p in procs:
        try:
            p.wait(timeout=20)
        except subprocess.TimeoutExpired:
            os.killpg(p.pid, signal.SIGKILL)
            p.wait()


def ros2(flight, *argv, timeout=60):
    """``ros2 ARGV``; the verbs that wait for a node wait up to 10 s (a loaded machine)."""
    ws, domain, _ = flight
    waits = ("--timeout", "10") if argv[:1] == ("param",) and argv[1] in ("get", "set", "describe", "dump", "load") \
        else ()
    return ws.run("ros2", *argv, *waits, timeout=timeout, ROS_DOMAIN_ID=domain)


def hfv_param(flight, *argv, timeout=60):
    ws, domain, _ = flight
    return subprocess.run([str(HFV_PARAM), *argv], capture_output=True, text=True, timeout=timeout,
                          env=ws.env(ROS_DOMAIN_ID=domain))


def test_describe_get_list_and_dump_answer_alike(flight):
    for verb in (["describe", "/controller", "cascade.w_theta", "law"], ["get", "/controller", "cascade.w_q"],
                 ["list", "/observer"]):
        theirs = ros2(flight, "param", *verb)
        ours = hfv_param(flight, *verb)
        assert theirs.returncode == 0 and ours.returncode == 0, (theirs.stderr, ours.stderr)
        assert ours.stdout == theirs.stdout, verb
    # every node: a fresh process listens for the whole --timeout before it lists (it knew no node at first)
    everyone = hfv_param(flight, "list")
    assert everyone.returncode == 0, everyone.stderr
    for node in NODES:
        assert f"/{node}:\n" in everyone.stdout, everyone.stdout[:2000]
    theirs = ros2(flight, "param", "list").stdout
    assert everyone.stdout == theirs, (everyone.stdout, theirs)
    described = hfv_param(flight, "describe", "/controller", "cascade.w_theta").stdout
    assert "Min value: 0.0" in described and "Max value: 1000.0" in described and "[1/s]" in described
    theirs = yaml.safe_load(ros2(flight, "param", "dump", "/controller").stdout)
    ours = yaml.safe_load(hfv_param(flight, "dump", "/controller").stdout)
    assert ours == theirs and ours["/controller"]["ros__parameters"]["cascade"]["w_q"] == 20.0


def test_set_and_load_take_effect_and_a_refusal_says_why(flight, tmp_path):
    ok = ros2(flight, "param", "set", "/controller", "cascade.w_q", "25")
    assert ok.stdout.strip() == "Set parameter successful", ok.stdout + ok.stderr  # 25 taken as 25.0
    assert hfv_param(flight, "get", "/controller", "cascade.w_q").stdout.strip() == "Double value is: 25.0"
    ours = hfv_param(flight, "set", "/controller", "cascade.w_q", "20.0")
    assert ours.returncode == 0 and ours.stdout.strip() == "Set parameter successful"
    refused = hfv_param(flight, "set", "/observer", "observer.eps", "0")
    theirs = ros2(flight, "param", "set", "/observer", "observer.eps", "0")
    assert refused.returncode == 1 and theirs.returncode == 0  # ros2 param prints the refusal and exits 0
    assert refused.stderr == theirs.stderr and refused.stderr.startswith("Setting parameter failed: ")
    assert "observer.eps" in refused.stderr
    f = tmp_path / "gains.yaml"
    f.write_text("/**:\n  ros__parameters:\n    cascade:\n      w_theta: 2.5\n")
    loaded = ros2(flight, "param", "load", "/controller", str(f))
    assert "Set parameter cascade.w_theta successful" in loaded.stdout, loaded.stdout + loaded.stderr
    assert hfv_param(flight, "get", "/controller", "cascade.w_theta").stdout.strip() == "Double value is: 2.5"
    f.write_text("/**:\n  ros__parameters:\n    cascade:\n      w_theta: 2.0\n")
    ours = hfv_param(flight, "load", "/controller", str(f))
    assert ours.returncode == 0 and ours.stdout.strip() == "Set parameter cascade.w_theta successful"


def test_topic_echo_once_shows_a_current_state(flight):
    out = ros2(flight, "topic", "echo", "--once", "/hfv/state")
    assert out.returncode == 0, out.stderr
    msg = yaml.safe_load(out.stdout.split("---")[0])
    assert set(msg["vector"]) == {"x", "y", "z"} and msg["header"]["stamp"]["sec"] >= 0
    # current data: the flight was flying for a while; the echo joined mid-flight (volatile topics)
    assert msg["header"]["stamp"]["sec"] * 1e9 + msg["header"]["stamp"]["nanosec"] > 0


def test_hfv_param_ends_within_its_bound_when_the_ros_teardown_hangs(ros_domain):
    """A teardown that never ends (here the executor's shutdown made to sleep; once, for real, the
    node's destruction after ``get`` had printed its answer): the process ends within the bound,
    status 1, the answer already out and every thread's stack on stderr saying where it hung."""
    code = ("import time\n"
            "from hfv_control.tools.param import Client\n"
            "c = Client()\n"
            "print('answer')\n"
            "c.executor.shutdown = lambda *a, **k: time.sleep(60)\n"
            "c.close(within_s=1.0)\n")
    t0 = time.monotonic()
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=30)
    assert r.returncode == 1 and r.stdout == "answer\n", r.stdout + r.stderr
    assert time.monotonic() - t0 < 20.0  # not the 60 s of the hang (start-up takes a few seconds)
    assert "Timeout (0:00:01)!" in r.stderr and "in close" in r.stderr, r.stderr
