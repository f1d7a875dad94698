"""launch/hfv_sim.launch.py with the real ``ros2 launch`` (Jazzy's launch and launch_ros): a
flight recorded with the arguments asked for, a failed flight's exit status, Ctrl-C.

Skipped only where the ros2 CLI is absent (a venv without ../shared/ros2-tools; a Jazzy install
has it). The functions the launch file runs at launch time are also checked on their own.
"""
from __future__ import annotations

import importlib.util
import os
import signal
import time
from pathlib import Path

import numpy as np
import pytest

from workspace import need_ros2

ROOT = Path(__file__).resolve().parents[2]
LAUNCH_FILE = ROOT / "launch" / "hfv_sim.launch.py"
NODES = ("plant", "disturbance_injector", "observer", "controller")
ARGUMENTS = {"scenario", "params_file", "law", "seed", "duration_s", "mode", "namespace", "bag", "publish_clock",
             "use_sim_time"}


def _module():
    need_ros2()
    spec = importlib.util.spec_from_file_location("hfv_sim_launch", LAUNCH_FILE)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_the_launch_description_declares_every_argument():
    ld = _module().generate_launch_description()
    assert {a.name for a in ld.get_launch_arguments()} == ARGUMENTS


def test_scenario_names_files_and_typed_arguments(tmp_path):
    mod = _module()
    share = tmp_path / "share"
    (share / "config").mkdir(parents=True)
    for name in ("paper_harsh", "paper_ideal"):
        (share / "config" / f"{name}.yaml").write_text("/**:\n  ros__parameters: {}\n")
    assert mod.scenario_file("paper_ideal", str(share)) == str(share / "config" / "paper_ideal.yaml")
    own = tmp_path / "mine.yaml"
    own.write_text("/**:\n  ros__parameters: {}\n")
    assert mod.scenario_file(str(own), str(share)) == str(own)
    with pytest.raises(mod.FlightFailed, match="scenario:=paper_hars: not one of paper_harsh, paper_ideal"):
        mod.scenario_file("paper_hars", str(share))
    with pytest.raises(mod.FlightFailed, match="no such file"):
        mod.scenario_file(str(tmp_path / "missing.yaml"), str(share))
    given = {"law": "nominal", "seed": "3", "duration_s": "2", "mode": ""}
    assert mod.overrides(given.get) == {"law": "nominal", "seed": 3, "duration_s": 2.0}
    with pytest.raises(mod.FlightFailed, match="seed:=x: not an integer"):
        mod.overrides({"law": "", "seed": "x", "duration_s": "", "mode": ""}.get)


def _launch(workspace, ros_domain, *args, timeout=180):
    return workspace.run("ros2", "launch", "hfv_control", "hfv_sim.launch.py", *args, timeout=timeout,
                         ROS_DOMAIN_ID=ros_domain)


def test_a_flight_recorded_with_the_arguments_asked_for_equals_the_offline_core(workspace, ros_domain, tmp_path):
    """``bag:=`` works (the plant's list parameter survives launch_ros's parameter files, which
    rcl reads and yaml.safe_load refused); ``scenario``, ``law``, ``seed`` and ``duration_s``
    reach every node: the bag is that flight, step for step the offline core's."""
    need_ros2()
    from hfv_control.io.bag import read_bag, score_bag
    from hfv_control.sim.offline import simulate
    from hfv_control.sim.scenarios import run_parameters

    bag = tmp_path / "bag"
    out = _launch(workspace, ros_domain, f"bag:={bag}", "scenario:=paper_ideal", "law:=nominal", "seed:=3",
                  "duration_s:=2")
    assert out.returncode == 0, out.stdout[-3000:] + out.stderr[-2000:]
    res = score_bag(bag)
    assert res["complete"] and (res["scenario"], res["law"], res["seed"], res["duration_s"]) == (
        "paper_ideal", "nominal", 3, 2.0), res
    f = read_bag(bag)
    ref = simulate(run_parameters("paper_ideal", law="nominal", sets={"seed": 3, "duration_s": 2.0}))
    np.testing.assert_array_equal(f.x, ref.x)
    np.testing.assert_array_equal(f.u, ref.u)
    assert "process has died" not in out.stdout and "exit code" not in out.stdout, out.stdout[-3000:]


@pytest.mark.parametrize("recorded", [False, True])
def test_a_flight_that_fails_makes_ros2_launch_exit_1(workspace, ros_domain, tmp_path, recorded):
    """A realtime flight that misses its thresholds (none is met with a 0 ms overrun allowed)
    ends realtime_missed: the plant exits 1, and so does ``ros2 launch``, naming it; with a bag
    too, though the recorder, done at the plant's end report, exits 0 before the plant does. At a
    tenth of real time, which any machine keeps: at 1 kHz a slower machine's four processes flew
    every step late and the flight departed at 0.4 s (diverged, not the ending under test)."""
    need_ros2()
    from hfv_control.io.bag import score_bag
    strict = tmp_path / "strict.yaml"
    strict.write_text("/**:\n  ros__parameters:\n    realtime.max_overrun_ms: 0.0\n    realtime.speed: 0.1\n")
    bag = tmp_path / "bag"
    out = _launch(workspace, ros_domain, "mode:=realtime", "duration_s:=0.5", f"params_file:={strict}",
                  *([f"bag:={bag}"] if recorded else []))
    assert out.returncode == 1, out.stdout[-3000:]
    assert "realtime_missed" in out.stdout and "plant-1 exited with status 1" in out.stdout, out.stdout[-3000:]
    if recorded:
        res = score_bag(bag)
        assert res["status"] == "realtime_missed" and not res["complete"], res


def ctrl_c_trials(workspace, ros_domain, tmp_path, trials: int) -> None:
    """SIGINT to ``ros2 launch`` mid-flight, ``trials`` times: every node ends on launch's own
    SIGINT (no SIGTERM, no SIGKILL after launch's 5 s), and the bag is closed and scored as
    incomplete, its end report saying 'interrupted'."""
    need_ros2()
    from hfv_control.io.bag import score_bag
    for trial in range(trials):
        bag, log = tmp_path / f"bag{trial}", tmp_path / f"launch{trial}.log"
        pr = workspace.start("ros2", "launch", "hfv_control", "hfv_sim.launch.py", f"bag:={bag}", "duration_s:=60",
                             log=log, ROS_DOMAIN_ID=ros_domain)
        try:
            deadline = time.monotonic() + 120
            while "flight starts" not in log.read_text() and time.monotonic() < deadline:
                time.sleep(0.1)
            time.sleep(1.0)
            pr.send_signal(signal.SIGINT)
            rc = pr.wait(timeout=30)
        finally:
            if pr.poll() is None:
                os.killpg(pr.pid, signal.SIGKILL)
                pr.wait()
        text = log.read_text()
        assert rc == 0, text[-3000:]
        assert text.count("process has finished cleanly") == 5, text[-3000:]
        assert "SIGTERM" not in text and "SIGKILL" not in text and "Traceback" not in text, text[-3000:]
        res = score_bag(bag)
        assert not res["complete"] and res["status"] == "interrupted", res
        assert res["ends_at_s"] > 0.0


def test_ctrl_c_ends_every_node_within_the_grace_and_the_bag_is_readable(workspace, ros_domain, tmp_path):
    ctrl_c_trials(workspace, ros_domain, tmp_path, 2)


@pytest.mark.soak
@pytest.mark.timeout(1800)
def test_ctrl_c_twenty_times(workspace, ros_domain, tmp_path):
    """The same, 20 of 20 trials (make soak)."""
    ctrl_c_trials(workspace, ros_domain, tmp_path, 20)
