"""Faults in multi-process runs: a dying observer, a dying controller, signals to the runner."""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from hfv_control import runner
from hfv_control.bag import read_bag
from hfv_control.config import run_parameters
from hfv_control.simulator import simulate

BIN = Path(sys.executable).parent


def killer(name: str, at_step: int, sig=signal.SIGKILL):
    state = {"done": False}

    def hook(procs, step):
        if not state["done"] and step >= at_step:
            procs.procs[name].send_signal(sig)
            state["done"] = True
    return hook


def test_observer_killed_mid_flight_controller_falls_back_and_the_flight_goes_on(tmp_path, ros_domain):
    p = run_parameters("paper_harsh", law="hybrid", sets={"duration_s": 3.0,
                                                           "controller.estimate_timeout_s": 0.5})
    run = runner.run_multiprocess(p, timeout_s=240, expendable=("observer",), hook=killer("observer", 1000),
                                  keep_logs=str(tmp_path / "logs"))
    assert np.isfinite(run.x).all() and np.isfinite(run.u).all()  # every step present, nothing lost
    log = (tmp_path / "logs" / "controller.log").read_text()
    assert "falling back to law 'hybrid' without the observer" in log
    assert "no hfv/disturbance_estimate stamped" in log
    # up to the kill it is the hybrid law exactly; after it, still a bounded adaptive flight
    ref = simulate(p)
    np.testing.assert_allclose(run.x[:900], ref.x[:900], atol=1e-9, rtol=0)
    assert np.max(np.abs(run.x[:, 2] - np.radians(3.27))) < 0.06


def test_controller_killed_the_plant_ends_the_run_naming_the_missing_topic(ros_domain):
    p = run_parameters("paper_harsh", law="hybrid", sets={"duration_s": 3.0, "step_timeout_s": 1.0})
    with pytest.raises(runner.RunError) as e:
        runner.run_multiprocess(p, timeout_s=240, expendable=("controller",), hook=killer("controller", 500))
    assert "timeout" in str(e.value) and "hfv/elevator_cmd" in str(e.value)


def test_controller_killed_with_hold_the_plant_flies_on_with_the_last_command(tmp_path, ros_domain):
    p = run_parameters("paper_harsh", law="hybrid", sets={"duration_s": 2.0, "step_timeout_s": 0.5,
                                                           "lockstep.on_timeout": "hold"})
    bag = tmp_path / "hold"
    # the collector waits for every command; with the controller gone it cannot have them all:
    # the run ends as 'completed' by the plant with the commands missing, which the runner reports.
    with pytest.raises(runner.RunError, match="messages were lost|timed out"):
        runner.run_multiprocess(p, timeout_s=60, expendable=("controller",), hook=killer("controller", 500),
                                bag=str(bag), keep_logs=str(tmp_path / "logs"))
    b = read_bag(bag)
    assert b["counts"]["/hfv/state"] == 2001  # the plant flew to the end
    k = int(np.flatnonzero(~np.isnan(b["u"]))[-1])
    assert 100 < k < 1000  # commands stop near the kill (step ~500; in-flight ones die with it)
    assert "holding the last hfv/elevator_cmd" in (tmp_path / "logs" / "plant.log").read_text()


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_signal_to_a_multiprocess_runner_stops_every_child_and_closes_the_bag(tmp_path, ros_domain, sig):
    bag = tmp_path / "mp"
    proc = subprocess.Popen([str(BIN / "hfv-sim"), "--ros", "--multiprocess", "--bag", str(bag), "--duration", "60"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, start_new_session=True)
    deadline = time.monotonic() + 90
    while time.monotonic() < deadline:
        files = list(bag.glob("*.mcap"))
        if files and files[0].stat().st_size > 100_000:
            break
        time.sleep(0.2)
    children: list[str] = []
    while time.monotonic() < deadline and len(children) < 4:
        children = subprocess.run(["pgrep", "-P", str(proc.pid)], capture_output=True, text=True).stdout.split()
        time.sleep(0.1)
    assert len(children) == 4, f"expected the four node processes, found {children}"
    proc.send_signal(sig)
    out, err = proc.communicate(timeout=90)
    assert proc.returncode == 130, err.decode()
    for pid in children:
        assert not Path(f"/proc/{pid}").exists() or "zombie" in Path(f"/proc/{pid}/status").read_text().lower()
    b = read_bag(bag)
    assert b["counts"]["/hfv/state"] > 0 and not np.isnan(b["x"]).any()
