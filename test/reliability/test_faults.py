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

from hfv_control.ros import runner
from hfv_control.io.bag import read_bag
from hfv_control.sim.scenarios import run_parameters
from hfv_control.sim.offline import simulate

BIN = Path(sys.executable).parent


def killer(name: str, at_step: int, sig=signal.SIGKILL):
    """A runner hook sending ``sig`` to node ``name`` once the runner has seen ``at_step``
    (its ``step`` attribute: the step seen then; on a loaded machine the plant may be ahead)."""
    def hook(procs, step):
        if hook.step is None and step >= at_step:
            procs.procs[name].send_signal(sig)
            hook.step = step
    hook.step = None
    return hook


def test_observer_killed_mid_flight_controller_falls_back_and_the_flight_goes_on(tmp_path, ros_domain):
    # 2 s: a starved machine (two busy processes beside the suite) delayed the first estimates past
    # 0.5 s, and the controller fell back from step 2; the kill is what is under test
    p = run_parameters("paper_harsh", law="hybrid", sets={"duration_s": 3.0,
                                                           "controller.estimate_timeout_s": 2.0})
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
    # step_timeout_s leaves a loaded machine time for the controller's first answer (a CI run with
    # 0.5 s held from step 0: no command at all); the hold after the kill is what is under test
    p = run_parameters("paper_harsh", law="hybrid", sets={"duration_s": 2.0, "step_timeout_s": 2.0,
                                                           "lockstep.on_timeout": "hold"})
    bag = tmp_path / "hold"
    # The vehicle is open-loop unstable (a pole at +5.3 /s): with its elevator frozen theta leaves
    # the command and the plant ends the flight where it departs (an error past 1 rad), 'diverged';
    # a flight that outlives the 2 s (a kill late on a loaded machine) ends with its commands
    # missing, which the runner reports.
    kill = killer("controller", 500)
    with pytest.raises(runner.RunError, match="diverged: theta departed|messages were lost|timed out"):
        runner.run_multiprocess(p, timeout_s=60, expendable=("controller",), hook=kill,
                                bag=str(bag), keep_logs=str(tmp_path / "logs"))
    b = read_bag(bag)
    n = b.counts["hfv/state"]
    assert n == 2001 or (b.done["status"] == "diverged" and "departed" in b.done["reason"]), b.done
    plant_log = (tmp_path / "logs" / "plant.log").read_text()
    assert not np.isnan(b.u).all(), plant_log
    k = int(np.flatnonzero(~np.isnan(b.u))[-1])
    # the commands stop at the kill: not before the step the runner saw then (in-flight ones die with
    # it), and before the end (the runner's view lags the plant's on a loaded machine: up to ~900 steps)
    assert kill.step is not None and kill.step - 50 < k < n - 1, (kill.step, k)
    assert "holding the last hfv/elevator_cmd" in plant_log
    # ... and the plant flew one command, the last it had, from the kill to the end (hfv/outputs:
    # the elevator flown; the hybrid law's command changes every step while the controller lives).
    # Not compared with the bag's last command: on a starved machine the recorder can miss the
    # last ones sent before the kill (seen: ~100; their repairs die with the controller's process).
    from hfv_control import topics as T
    applied = b.y[:, T.OUTPUTS.index("elevator_applied")]
    changes = np.flatnonzero(np.isfinite(applied[1:]) & np.isfinite(applied[:-1]) & (applied[1:] != applied[:-1]))
    last_change = int(changes[-1]) + 1
    assert kill.step - 50 < last_change < n - 100, (kill.step, last_change)
    assert np.isfinite(applied[last_change:]).sum() > 100 and applied[-1] != 0.0  # a command, not a zeroed elevator


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_signal_to_a_multiprocess_runner_stops_every_child_and_closes_the_bag(tmp_path, ros_domain, sig):
    bag = tmp_path / "mp"
    proc = subprocess.Popen([str(BIN / "hfv-sim"), "--ros", "--multiprocess", "--bag", str(bag), "--duration", "60"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, start_new_session=True)
    deadline = time.monotonic() + 150  # a loaded machine: four Python processes to start and discover each other
    children: list[str] = []
    grown = False
    while time.monotonic() < deadline and proc.poll() is None and not (grown and len(children) == 4):
        files = list(bag.glob("*.mcap"))
        grown = bool(files) and files[0].stat().st_size > 100_000
        children = subprocess.run(["pgrep", "-P", str(proc.pid)], capture_output=True, text=True).stdout.split()
        time.sleep(0.2)
    if proc.poll() is not None or not grown or len(children) != 4:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)  # its own session: the runner and every child
        out, err = proc.communicate(timeout=90)
        pytest.fail(f"flight not under way after 150 s (exit {proc.returncode}, bag grown: {grown},"
                    f" children {children}):\n{err.decode()[-3000:]}")
    proc.send_signal(sig)
    out, err = proc.communicate(timeout=90)
    assert proc.returncode == 130, err.decode()
    for pid in children:
        assert not Path(f"/proc/{pid}").exists() or "zombie" in Path(f"/proc/{pid}/status").read_text().lower()
    b = read_bag(bag)
    assert b.counts["hfv/state"] > 0 and not np.isnan(b.x).any()



@pytest.mark.realtime
@pytest.mark.parametrize("names", [("controller",), ("observer", "disturbance_injector")],
                         ids=["controller", "observer+disturbance_injector"])
def test_a_restarted_node_rejoins_a_realtime_run(tmp_path, ros_domain, names):
    """Kill a node mid-flight (SIGKILL) and start it again: the plant (realtime) flew on and takes it back.

    The observer and the injector are killed and restarted together, in one flight (each has its
    own checks below, and neither's depends on the other: the observer's estimate is replayed from
    the flight's own record); the controller, which flies without the disturbance and is restarted
    with a new command, in one of its own.

    The default airframe is statically unstable (short-period pole +5.2 /s, time
    constant 0.19 s): with the elevator frozen for the 1-4 s a Python node takes
    to restart and be discovered here, it departs (|alpha| in the hundreds of rad)
    before the controller is back. Even the mirror airframe (aero.cm_a < 0, stable)
    drifts under the disturbance, and a fresh hybrid law started ~9 deg off its
    command diverges (offline too). The controller case
    therefore flies the stable airframe without the disturbance, and restarts the
    controller with a new command (5 deg): only a controller that is flying again
    gets theta there, a frozen elevator keeps it at 3.27 deg.

    Every case flies indi_observer, not hybrid: a stable airframe does not make a stable
    loop. Hybrid's delay margin (6.8 ms at 1 kHz, docs/scorecard.md) is about one 200 Hz
    period, which realtime's latency on a starved machine exceeds: a CI run's restarted
    hybrid controller departed (|theta - theta_c| 3732 deg over the last second, elevator
    unlimited), and with the observer killed, hybrid's fallback (no estimate) drove its
    commands past +-pi/2 within 0.3 s in 3 of 3 runs with two CPU hogs (the plant held
    the last good one; theta ran away at 56 rad/s). indi_observer's margin is about 90 ms.
    """
    rate = 200.0
    sets = {"duration_s": 20.0, "mode": "realtime", "control_rate_hz": rate, "step_timeout_s": 0.5,
            "controller.estimate_stale_steps": 20}
    restart_with = None
    if names == ("controller",):
        sets.update({"aero.cm_a": -run_parameters("paper_harsh")["aero.cm_a"], "disturbance.enabled": False})
        restart_with = {"theta_c_deg": 5.0}
    else:
        # 2-6 s without the observer (or the disturbance) on the unstable airframe can depart: even
        # indi_observer did so in a CI run whose machine was starved (|x| 2.3e37). On the mirror
        # airframe it holds; a rejoin is what is under test here, the laws' robustness is docs/scorecard.md's
        sets.update({"aero.cm_a": -run_parameters("paper_harsh")["aero.cm_a"]})
    p = run_parameters("paper_harsh", law="indi_observer", sets=sets)
    theta_c = (restart_with or p)["theta_c_deg"]
    k_kill = int(3.0 * rate)  # settled by then (ts ~2.4 s)
    k_restart = k_kill + int(0.7 * rate)  # after step_timeout_s: the plant must have noticed
    state = {"killed": None, "restarted": None}

    def hook(procs, step):
        if state["killed"] is None and step >= k_kill:
            for name in names:
                procs.procs[name].send_signal(signal.SIGKILL)
            state["killed"] = step
        elif state["restarted"] is None and state["killed"] is not None and step >= k_restart:
            for name in names:
                procs.procs[name].wait(timeout=10)
                procs.restart(name, restart_with)
            state["restarted"] = step

    logs = tmp_path / "logs"
    run = runner.run_multiprocess(p, timeout_s=120, expendable=names, hook=hook, keep_logs=str(logs))
    assert state["restarted"] is not None
    n = len(run.t)
    last_s = int(1.0 * rate)
    assert np.isfinite(run.x).all(), "every state of the flight is present"  # the plant flew on
    plant_log = (logs / "plant.log").read_text()
    for name in names:
        node_log = (logs / f"{name}.log").read_text().split("--- restarted by the runner")
        assert len(node_log) == 2, "one restart"
        assert "joining a run in progress at t =" in node_log[1]
        joined_s = float(node_log[1].split("joining a run in progress at t = ")[1].split(" s")[0])
        k_join = int(round(joined_s * rate))
        # a restarted node takes 2-6 s here to import, load its kernels and be discovered (Fast DDS); a later
        # rejoin leaves too little flight
        assert k_restart <= k_join < n - 6 * rate, joined_s
        print(f"{name}: killed at {state['killed'] / rate:.2f} s, restarted at {state['restarted'] / rate:.2f} s,"
              f" joined at {joined_s:.2f} s (simulated = wall time)")
        if name == "controller":
            missing = np.isnan(run.u)
            assert run.missing_commands == missing.sum() > 0
            assert missing[k_kill + 20:k_join - 20].all(), "no command while the controller was down"
            assert "no hfv/elevator_cmd for" in plant_log and "holding the last one" in plant_log
            assert "hfv/elevator_cmd is published again at step" in plant_log
            applied_s = float(node_log[1].split("the plant flies this controller's commands again (since ")[1]
                              .split(" s")[0])
            assert joined_s <= applied_s < p["duration_s"] - 5.0, applied_s
            # each reader matches the restarted node's publisher on its own: the runner's collector can
            # match after the plant does, so its record resumes at its own first command after the
            # rejoin, and the first samples to a new reader can be ragged
            k_applied = int(round(applied_s * rate))
            k_first = k_applied + int(np.argmax(~missing[k_applied:]))
            assert not missing[k_first:].all(), "the collector has the restarted controller's commands again"
            assert k_first + int(rate) < n - 3 * rate, "... early enough to hold the last seconds of the flight"
            assert not missing[k_first + int(rate):].any(), "every command from shortly after that to the end"
            # before the kill the first controller held 3.27 deg, and the frozen elevator kept it there
            assert abs(np.degrees(run.x[k_kill, 2]) - p["theta_c_deg"]) < 0.1
        elif name == "disturbance_injector":
            missing = np.isnan(run.d[:, 0])
            assert "no hfv/disturbance for" in plant_log and "hfv/disturbance is published again" in plant_log
            k_again = int(plant_log.split("hfv/disturbance is published again at step ")[1].split(":")[0])
            assert k_join <= k_again < n - 5 * rate, k_again
            # the collector matches the restarted injector on its own (see the controller's case above)
            k_back = k_again + int(np.argmax(~missing[k_again:])) + int(rate)
            assert k_back < n - 3 * rate, "the collector has the restarted injector's disturbances again, in time"
            # the last step's disturbance may come after the realtime run is complete (the runner waits
            # for the states and the commands, not for it): seen once in CI, NaN there, honestly missing
            assert missing[k_kill + 20:k_join - 20].all() and not missing[k_back:n - 1].any()
            from hfv_plant.disturbance import disturbance_from_params
            profile = disturbance_from_params(p)
            for k in (k_back, n - 2):  # the restarted injector's d(t) is the profile's, exactly
                np.testing.assert_array_equal(run.d[k], profile(run.t[k]))
        else:
            # the controller flew on, without the estimate: every command in the record, but for the first
            # few in realtime, where the controller's writer publishes at once (it does not hold a first
            # message there) and can match the runner's collector a few steps after the plant (9 of 4001
            # steps once here; the record says so, the plant's own count of late steps is apart)
            missing = np.flatnonzero(np.isnan(run.u))
            assert run.missing_commands == missing.size and (missing < int(0.1 * rate)).all(), missing
            ctl_log = (logs / "controller.log").read_text()
            assert "falling back to law 'indi_observer' without the observer" in ctl_log
            assert "uses the observer again" in ctl_log
            # The restarted observer computes the observer's estimate again: what the core's observer
            # gives on this flight's record (the measured states, the elevator the plant reports it
            # flew), started afresh from the state it joined at, as the node does. Right after the
            # join they can differ (the node's readers match the plant's writers one by one, and until
            # the outputs match it models the elevator from the commands; with eps = 0.01 a small
            # difference in z saturates dhat), then the contraction of the sliding mode brings the two
            # together: equal to the bit over the last 3 s in 15 of 15 runs here, 10 of them with two CPU
            # hogs. The first observer, before the kill, is the same computation from step 0.
            # (Not |dhat - d| against its value before the kill, as before: dhat estimates the lumped
            # disturbance, whose model-mismatch part depends on the trajectory flown without it.)
            from hfv_control.core.laws import observer_from_params
            from hfv_plant.model import nominal_model

            def replay(k0: int, k1: int) -> np.ndarray:
                obs = observer_from_params(p, *nominal_model(p))
                obs.reset(run.x_meas[k0:k0 + 1])
                out = np.empty((k1 - k0, 3))
                for k in range(k0, k1):
                    out[k - k0] = obs.estimate(run.x_meas[k:k + 1])[0]
                    obs.update(run.x_meas[k:k + 1], run.u_applied[k:k + 1])
                return out
            tail = slice(n - 3 * int(rate), n - 1)  # the last step's estimate may come after the run completes
            assert np.isfinite(run.dhat[tail]).all(), "the collector has the restarted observer's estimates"
            np.testing.assert_allclose(run.dhat[tail], replay(k_join, n - 1)[tail.start - k_join:], rtol=0, atol=1e-9)
            # the runner kills on the collector's count of states: the last estimates before it may be missing
            before = slice(0, k_kill - int(0.1 * rate))
            got = np.isfinite(run.dhat[before, 0])
            assert got.mean() > 0.9, "the collector has the first observer's estimates"
            np.testing.assert_allclose(run.dhat[before][got], replay(0, before.stop)[got], rtol=0, atol=1e-9)
            assert np.abs(run.dhat[tail]).max() > 0.05  # an estimate, not two zeros
    # The loop is whole again: over the last second theta holds the command. For the controller
    # this is the rejoin's evidence: flying again it takes theta to its new 5 deg, frozen it stays
    # at 3.27 deg, and 0.5 deg is well inside half that 1.73 deg gap. For the others their own
    # checks above are (the estimate's error, d(t) equal to the profile); here the vehicle must
    # simply still be near its command. What realtime's latency leaves over the last second
    # varies with the machine's load: 0.03-0.13 deg measured here, 0.26 deg once in a loaded CI
    # run (indi_observer, the injector's case); offline at 200 Hz, hybrid 0.057 deg.
    theta_err = np.degrees(np.abs(run.x[-last_s:, 2] - np.radians(theta_c)).max())
    print(f"{'+'.join(names)}: |theta - theta_c| over the last second <= {theta_err:.3f} deg")
    assert theta_err < 0.5


def _segments_locked_by(pid: int) -> set[Path]:
    """The Fast DDS segments (``/dev/shm/fastrtps_<id>`` and its ``_el`` lock; not the ports')
    whose lock ``pid`` holds: a process's own, whoever else is on its domain (/proc/locks names
    the holder)."""
    inodes = set()
    for line in Path("/proc/locks").read_text().splitlines():
        f = line.split()
        if len(f) >= 6 and f[1] == "FLOCK" and f[4] == str(pid):
            inodes.add(int(f[5].split(":")[-1]))
    return {q for el in Path("/dev/shm").glob("fastrtps_*_el") if "port" not in el.name and el.stat().st_ino in inodes
            for q in (el, el.with_name(el.name[:-3]))}


@pytest.mark.skipif(not os.environ.get("RMW_IMPLEMENTATION", "rmw_fastrtps_cpp").startswith("rmw_fastrtps"),
                    reason="Fast DDS's shared memory only")
def test_the_shared_memory_a_killed_node_leaves_is_cleaned(ros_domain):
    """A process killed by SIGKILL leaves its Fast DDS shared-memory segment in /dev/shm (until
    the next reboot); ``clean_shared_memory`` (run by the runner after a child died by a signal,
    and at the end of the test session) removes it, and leaves alone what a live process holds."""
    from hfv_ros import environment

    code = ("import rclpy, sys, time; rclpy.init(); n = rclpy.create_node('shm_probe');"
            " print('up', flush=True); time.sleep(60)")
    child = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True,
                             env=environment.configure(dict(os.environ)))
    try:
        assert child.stdout.readline().strip() == "up"
        deadline = time.monotonic() + 10  # its transports open
        while len(files := _segments_locked_by(child.pid)) < 2 and time.monotonic() < deadline:
            time.sleep(0.05)
        assert len(files) == 2, f"the node's segment and its lock in /dev/shm: {files}"
        assert environment.clean_shared_memory() is not None
        assert all(f.exists() for f in files), "a live process's segment is left alone"
    finally:
        child.kill()
        child.wait(timeout=10)
    if not all(f.exists() for f in files):
        # SIGKILL itself leaves it
        pytest.skip("another session's (or pytest-xdist worker's) clean-up took the segment first")
    removed = environment.clean_shared_memory()
    if removed == 0 and not any(f.exists() for f in files):
        # the same race, between the check above and this clean-up: seen once with three workers
        pytest.skip("another session's (or pytest-xdist worker's) clean-up took the segment first")
    assert removed is not None and removed >= 1
    assert not any(f.exists() for f in files)
