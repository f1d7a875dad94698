"""Runs and bags that never mislead: the flight's own parameters in every bag, live
retunes recorded, incomplete flights flagged, one flight per graph, volatile loop topics,
realtime health, clean shutdowns."""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import yaml
from rclpy.parameter import Parameter

from hfv_control.io.bag import read_bag, score_bag
from hfv_control.ros import runner
from hfv_control.ros.children import Children, find_executable
from hfv_control.sim.offline import simulate
from hfv_control.sim.scenarios import run_parameters
from hfv_plant.plant import period_ns

from rosutil import GatedInjector, harsh
from test_cli import cascade_ts  # the analytic settling time (test/test_cli.py)

BIN = Path(sys.executable).parent


def test_a_live_recorder_bag_holds_the_flights_own_parameters(tmp_path, ros_domain):
    """The four node executables and the recorder executable (as with `ros2 run`), a non-default
    law, command, seed and gain: the bag scores as `hfv-sim --offline` with those settings. The
    recorder is started first and the nodes only after its describe timeout (as when they are
    typed one after another): it gives up on a node only that long after the loop is up."""
    p = run_parameters("paper_ideal", law="nominal", sets={"duration_s": 5.0, "theta_c_deg": 5.0, "seed": 7,
                                                           "cascade.w_theta": 3.0})
    pf = tmp_path / "params.yaml"
    pf.write_text(yaml.safe_dump(runner.params_yaml(p), sort_keys=False))
    bag = tmp_path / "live"
    kids = Children(tmp_path)
    try:
        kids.start("recorder", [find_executable("recorder"), "--ros-args", "-p", f"recorder.bag_dir:={bag}",
                                "-p", "recorder.describe_timeout_s:=3.0"])  # 3 requests before a node is missing
        deadline = time.monotonic() + 60
        while "recording to" not in kids.log_tail("recorder", 50) and time.monotonic() < deadline:
            time.sleep(0.1)
        time.sleep(4.0)  # the recorder up past its timeout, before any node is there
        assert "no publisher on hfv/state" in kids.log_tail("recorder", 50)  # it says what it waits for
        for name in ("plant", "disturbance_injector", "observer", "controller"):
            extra = ["-p", "lockstep.wait_for:=[controller,disturbance_injector,recorder]"] if name == "plant" else []
            kids.start(name, [find_executable(name), "--ros-args", "--params-file", str(pf), *extra])
        kids.procs["recorder"].wait(timeout=120)  # it closes the bag and exits when the plant reports done
        assert kids.procs["recorder"].returncode == 0, kids.log_tail("recorder")
        kids.procs["plant"].wait(timeout=30)
    finally:
        kids.stop()
    scored = score_bag(bag)
    offline = simulate(p).score()
    assert scored["complete"] and scored["law"] == "nominal" and scored["scenario"] == "paper_ideal"
    assert scored["seed"] == 7 and scored["retunes"] == []
    for ch in ("theta", "alpha", "q", "mu"):
        ours, ref = scored["channels"][ch], offline["channels"][ch]
        assert ours["settled"] == ref["settled"] and ours["ts_s"] == ref["ts_s"], ch
        assert ours["ess"] == pytest.approx(ref["ess"], abs=1e-9), ch
    assert scored["command_rad"][2] == pytest.approx(np.radians(5.0), abs=1e-15)
    info = read_bag(bag).info
    assert info["parameters"]["cascade.w_theta"] == 3.0 and "use_sim_time" not in info["parameters"]
    assert set(info["nodes"]) == {"/plant", "/controller", "/observer", "/disturbance_injector"}
    # the end-of-flight line of the plant gives the numbers the scorer gives
    th = scored["channels"]["theta"]
    # the cascade's 2 % time with w_theta 3 (analysis: about 1.36 s), before the 3 s window
    assert th["settled"] is True and th["ts_s"] == pytest.approx(cascade_ts(3.0), abs=5e-3)
    line = f"theta ts {th['ts_s']:.2f} s, ess {th['ess']:.2e} rad, ov {th['ov_pct']:.2f} %"
    assert line in (tmp_path / "plant.log").read_text()
    meta = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert meta["ros_distro"] == "jazzy"
    offered = {t["topic_metadata"]["name"]: t["topic_metadata"]["offered_qos_profiles"]
               for t in meta["topics_with_message_count"]}
    state = offered["/hfv/state"][0]  # as the graph reports it (DDS discovery carries no history depth)
    assert state["durability"] in (2, "volatile") and state["reliability"] in (1, "reliable")
    assert offered["/hfv/done"][0]["durability"] in (1, "transient_local")


def test_a_retune_mid_flight_is_in_the_bag_and_the_score(tmp_path, ros_domain):
    p = harsh(1.0)
    at = 400
    bag = tmp_path / "retuned"

    def make(**kw):
        return GatedInjector(at_ns=at * period_ns(p["control_rate_hz"]),
                             requests=[("controller", [Parameter("cascade.w_theta", value=3.0)])], **kw)
    runner.run_in_process(p, bag=str(bag), timeout_s=120, replace={"disturbance_injector": make})
    (change,) = score_bag(bag)["retunes"]
    assert change["node"] == "/controller" and change["parameter"] == "cascade.w_theta"
    assert change["old"] == 2.0 and change["new"] == 3.0
    # in force from step at + 1 (GatedInjector), and the controller says so on hfv/applied: the bag's
    # time of the retune is that step's, not when the recorder heard the set (set_s, at most it)
    assert change["applied"] and change["t_s"] == (at + 1) * period_ns(p["control_rate_hz"]) * 1e-9
    assert change["set_s"] <= change["t_s"]
    r = subprocess.run([str(BIN / "hfv-score"), str(bag)], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0 and "retuned at t = 0.401" in r.stdout and "cascade.w_theta 2.0 -> 3.0" in r.stdout


def test_a_law_switched_mid_flight_is_labelled_by_what_flew(tmp_path, ros_domain):
    """hybrid -> nominal at step 401: the run and the bag say 'hybrid -> nominal at 0.401 s', and
    no paper row goes beside it (it is no flight of the scenario as configured)."""
    p = harsh(1.0)
    at = 400
    bag = tmp_path / "switched"

    def make(**kw):
        return GatedInjector(at_ns=at * period_ns(p["control_rate_hz"]),
                             requests=[("controller", [Parameter("law", value="nominal")])], **kw)
    run = runner.run_in_process(p, bag=str(bag), timeout_s=120, replace={"disturbance_injector": make})
    from hfv_control.tools.sim import result_dict
    assert result_dict(run)["law"] == "hybrid -> nominal at 0.401 s"
    res = score_bag(bag)
    assert res["law"] == "hybrid -> nominal at 0.401 s"
    r = subprocess.run([str(BIN / "hfv-score"), str(bag)], capture_output=True, text=True, timeout=60)
    assert "hybrid -> nominal at 0.401 s" in r.stdout and "paper" not in r.stdout.split("ours")[-1], r.stdout


@pytest.mark.parametrize("name", ["controller2", "controller"], ids=["another name", "the same name"])
def test_a_second_controller_left_running_is_a_conflict_naming_both(ros_domain, name):
    """A leftover controller (another law) answering the same states would have the plant fly a
    mix of two laws: the plant refuses, naming the publishers, from the graph (another name) or
    from a second command for one step (a twin of the same name)."""
    from hfv_control.ros.controller_node import ControllerNode

    p = harsh(1.0)

    def second(ctx):
        return ControllerNode(context=ctx, enable_rosout=False, cli_args=["--ros-args", "-r", f"__node:={name}"],
                              parameter_overrides=runner.node_parameters(ControllerNode.SPECS, dict(p, law="nominal")))
    with pytest.raises(runner.RunError, match="conflict") as e:
        runner.run_in_process(p, timeout_s=60, extra_nodes=[second])
    msg = str(e.value)
    assert "/hfv/elevator_cmd" in msg and "/controller" in msg and f"/{name}" in msg, msg


def _interrupted_bag(tmp_path: Path) -> Path:
    bag = tmp_path / "cut"
    proc = subprocess.Popen([str(BIN / "hfv-sim"), "--ros", "--bag", str(bag), "--duration", "20"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and not (list(bag.glob("*.mcap")) and
                                               next(bag.glob("*.mcap")).stat().st_size > 300_000):
        time.sleep(0.2)
    proc.send_signal(signal.SIGINT)
    proc.communicate(timeout=60)
    assert proc.returncode == 130
    return bag


def test_an_interrupted_flight_is_scored_as_incomplete(tmp_path, ros_domain):
    bag = _interrupted_bag(tmp_path)
    res = score_bag(bag)
    assert res["complete"] is False and res["planned_duration_s"] == 20.0 and 0 < res["ends_at_s"] < 20.0
    assert res["status"] is None  # no end-of-flight report: the plant never finished
    th = res["channels"]["theta"]
    assert th["settled"] is None and th["ts_s"] is None and th["ess"] is None
    r = subprocess.run([str(BIN / "hfv-score"), str(bag), "--json", str(tmp_path / "s.json")], capture_output=True,
                       text=True, timeout=60)
    assert r.returncode == 1, r.stderr
    assert f"incomplete: no end-of-flight report; ends at t = {res['ends_at_s']:.2f} s of 20 s" in r.stdout
    assert "settled" not in r.stdout.split("incomplete")[0].splitlines()[-1]
    (js,) = json.loads((tmp_path / "s.json").read_text())
    assert js["complete"] is False and js["ends_at_s"] == res["ends_at_s"] and js["planned_duration_s"] == 20.0


def test_a_bag_with_missing_steps_says_how_many_and_where(tmp_path):
    """Drop 25 states from the reference bag: the gap is found, the flight is incomplete."""
    from rosbags.rosbag2 import Reader, Writer

    from hfv_control.io.bag import RUN_KEY
    src = Path(__file__).resolve().parents[2] / "bags" / "reference" / "paper_harsh-hybrid-2s"
    dst = tmp_path / "gappy"
    custom = yaml.safe_load((src / "metadata.yaml").read_text())["rosbag2_bagfile_information"]["custom_data"]
    with Reader(src) as r, Writer(dst, version=9) as w:
        conns = {c.id: w.add_connection(c.topic, c.msgtype, typestore=None, msgdef=c.msgdef.data,
                                        rihs01=c.digest, offered_qos_profiles=c.ext.offered_qos_profiles)
                 for c in r.connections}
        w.set_custom_data(RUN_KEY, custom[RUN_KEY])
        for c, t, raw in r.messages():
            if not (c.topic == "/hfv/state" and 1000 <= t // 1_000_000 < 1025):
                w.write(conns[c.id], t, raw)
    res = score_bag(dst)
    assert res["complete"] is False and res["gaps"] == [{"from_s": 1.0, "steps": 25}]
    r = subprocess.run([str(BIN / "hfv-score"), str(dst)], capture_output=True, text=True, timeout=60)
    assert r.returncode == 1 and "25 steps missing from t = 1.000 s" in r.stdout


def test_a_bag_with_parameters_not_all_known_is_labelled_and_exits_1(tmp_path):
    """A node's parameters missing, or the nodes differing on one: the flight is scored (its states
    are what they are), but its row and a note say its parameters are not known, it is not set beside
    the paper, and exit 1."""
    import shutil

    from hfv_control.io.bag import RUN_KEY
    src = Path(__file__).resolve().parents[2] / "bags" / "reference" / "paper_harsh-hybrid-2s"
    ok = subprocess.run([str(BIN / "hfv-score"), str(src)], capture_output=True, text=True, timeout=60)
    assert ok.returncode == 0 and "(parameters?)" not in ok.stdout, ok.stderr
    assert "ours" in ok.stdout  # set beside the paper (Table 3)
    for change, note in (({"missing_nodes": ["/disturbance_injector"]}, "no parameters from /disturbance_injector"),
                         ({"disagreements": {"control_rate_hz": {"/plant": 1000.0, "/controller": 500.0}}},
                          "the nodes differ on control_rate_hz")):
        dst = tmp_path / next(iter(change))
        shutil.copytree(src, dst)
        meta = yaml.safe_load((dst / "metadata.yaml").read_text())
        custom = meta["rosbag2_bagfile_information"]["custom_data"]
        custom[RUN_KEY] = json.dumps({**json.loads(custom[RUN_KEY]), **change}, sort_keys=True)
        (dst / "metadata.yaml").write_text(yaml.safe_dump(meta, sort_keys=False))
        r = subprocess.run([str(BIN / "hfv-score"), str(dst)], capture_output=True, text=True, timeout=60)
        assert r.returncode == 1, r.stderr
        assert "hybrid (parameters?)" in r.stdout and note in r.stdout
        assert "ours" not in r.stdout, "a flight of unknown parameters set beside the paper's"
        assert score_bag(dst)["complete"] is True  # the flight itself is whole


def test_a_folder_of_bags_scores_each(tmp_path):
    ref = Path(__file__).resolve().parents[2] / "bags" / "reference" / "paper_harsh-hybrid-2s"
    import shutil
    for name in ("a", "b"):
        shutil.copytree(ref, tmp_path / name)
    r = subprocess.run([str(BIN / "hfv-score"), str(tmp_path), "--json", "-"], capture_output=True, text=True,
                       timeout=60)
    assert r.returncode == 0, r.stderr
    assert [Path(x["bag"]).name for x in json.loads(r.stdout)] == ["a", "b"]


def test_a_second_flight_in_the_same_domain_refuses_and_the_first_stops(tmp_path, ros_domain):
    """Two `hfv-sim --ros` at once on one domain: the second refuses before its first step,
    naming the topic, the domain and the fix; the first stops with the same kind of message."""
    first = subprocess.Popen([str(BIN / "hfv-sim"), "--ros", "--duration", "30"], stdout=subprocess.PIPE,
                             stderr=subprocess.PIPE, text=True)
    seen = []
    deadline = time.monotonic() + 90
    while not any("flight starts" in line for line in seen) and time.monotonic() < deadline:  # the first is flying
        line = first.stderr.readline()
        if not line:
            break
        seen.append(line)
    assert any("flight starts" in line for line in seen), "".join(seen)
    t0 = time.monotonic()
    second = subprocess.run([str(BIN / "hfv-sim"), "--ros", "--duration", "30"], capture_output=True, text=True,
                            timeout=120)
    took = time.monotonic() - t0
    out1, err1 = first.communicate(timeout=120)
    err1 = "".join(seen) + err1
    print(f"second flight refused after {took:.1f} s: {second.stderr.strip().splitlines()[-1]}")
    assert second.returncode != 0
    msg = [line for line in second.stderr.splitlines() if line.startswith("hfv-sim: error:")]
    assert len(msg) == 1 and "conflict" in msg[0] and "another plant publishes /hfv/state" in msg[0]
    assert f"ROS domain {ros_domain}" in msg[0] and "ROS_DOMAIN_ID" in msg[0] and "namespace" in msg[0]
    assert first.returncode != 0 and "another plant publishes /hfv/state" in err1
    assert "lockstep timeout" not in err1 + second.stderr


def test_two_namespaced_flights_in_one_domain_each_equal_their_offline_run(ros_domain):
    """One namespace per vehicle, /clock from one of them: both fly, neither sees the other."""
    from hfv_control.ros import controller_node, observer_node
    from hfv_plant import disturbance_node, plant_node
    import rclpy
    from rclpy.context import Context
    from hfv_plant.plant import step_count
    from hfv_ros.spin import make_executor

    ps = {"/veh1": harsh(1.0, law="hybrid"), "/veh2": harsh(1.0, law="nominal", seed=3, publish_clock=False)}
    ctx = Context()
    rclpy.init(context=ctx, args=[])
    nodes, collectors = [], {}
    try:
        for ns, p in ps.items():
            for cls in (plant_node.PlantNode, disturbance_node.DisturbanceInjector, observer_node.ObserverNode,
                        controller_node.ControllerNode):
                q = dict(p, **{"lockstep.wait_for": ("controller", "disturbance_injector", "collector")}) \
                    if cls is plant_node.PlantNode else p
                nodes.append(cls(context=ctx, namespace=ns, enable_rosout=False,
                                 parameter_overrides=runner.node_parameters(cls.SPECS, q)))
            collectors[ns] = runner.Collector(step_count(p), period_ns(p["control_rate_hz"]), context=ctx, namespace=ns)
            nodes.append(collectors[ns])
        ex = make_executor(ctx)
        for n in nodes:
            ex.add_node(n)
        deadline = time.monotonic() + 120
        while not all(c.complete() for c in collectors.values()):
            assert time.monotonic() < deadline, {ns: c.counts for ns, c in collectors.items()}
            ex.spin_once(timeout_sec=0.05)
        ex.shutdown()
        for ns, p in ps.items():
            ros = runner._result(p, collectors[ns])
            ref = simulate(p)
            assert collectors[ns].done["status"] == "completed", collectors[ns].done
            for name in ("x", "u", "dhat"):
                np.testing.assert_array_equal(getattr(ros, name), getattr(ref, name), err_msg=f"{ns} {name}")
        # /diagnostics names each status by its node's fully qualified name: a monitor tells them apart
        assert sorted(n.diag.status().name for n in nodes if n.get_name() == "controller") == [
            "/veh1/controller", "/veh2/controller"]
    finally:
        for n in nodes:
            n.destroy_node()
        rclpy.try_shutdown(context=ctx)


def test_a_late_subscriber_sees_current_data(ros_domain):
    """`ros2 topic echo --once` joining mid-flight: a current sample, no replayed history. The
    echo adapts to what the publisher offers, so the test subscribes with the durability the
    graph reports for the publisher (TRANSIENT_LOCAL would replay history; it must be VOLATILE)."""
    from geometry_msgs.msg import Vector3Stamped
    from rclpy.qos import DurabilityPolicy, QoSProfile

    from hfv_control import topics as T
    from hfv_plant.plant_node import PlantNode

    class Echoing(PlantNode):
        """Subscribes to its own state topic at step 1000, as a late `ros2 topic echo` would."""

        first: list = []
        offered: list = []

        def publish_step(self, u, d):
            super().publish_step(u, d)
            if self.k == 1000:
                (info,) = self.get_publishers_info_by_topic(T.STATE.name)
                self.offered.append(info.qos_profile.durability)
                self.create_subscription(Vector3Stamped, T.STATE.name,
                                         lambda m: self.first or self.first.append(T.stamp_ns(m.header.stamp)),
                                         QoSProfile(depth=10, durability=info.qos_profile.durability))

    Echoing.first, Echoing.offered = [], []
    p = harsh(2.0)
    runner.run_in_process(p, timeout_s=120, replace={"plant": Echoing})
    assert Echoing.offered == [DurabilityPolicy.VOLATILE]
    (first_ns,) = Echoing.first
    assert first_ns >= 1000 * period_ns(p["control_rate_hz"]), first_ns  # nothing from before it subscribed


@pytest.mark.realtime
def test_realtime_late_inputs_are_warned_reported_and_the_flight_is_not_completed(ros_domain):
    """A disturbance 12 ms late at 5 ms steps: nearly every step flies a late one. /diagnostics
    says ERROR, and the flight, flown to its end, is not a realtime flight: ``realtime_missed``
    with the figures and the threshold it missed, never ``completed``."""
    import functools

    from rosutil import LateInjector
    p = harsh(1.0, mode="realtime", control_rate_hz=200.0)
    status = {}

    def inspect(nodes):  # the plant's health over the whole flight, as /diagnostics shows it for a period
        pl = nodes["plant"]
        pl.inputs._window = (0, 0, 0, pl.pacer.first_ns * 1e-9 - pl.h_ns * 1e-9)
        status["st"] = pl.diag.status()
    run = runner.run_in_process(p, timeout_s=60, inspect=inspect,
                                replace={"disturbance_injector": functools.partial(LateInjector, delay_s=0.012)})
    rep = run.report
    rt = rep["realtime"]
    assert rep["status"] == "realtime_missed" and not rt["met"], rep
    assert rt["target_rate_hz"] == 200.0 and rt["tick_lateness_us"]["max"] >= 0.0
    # Ticks on absolute deadlines (anchor + i x 5 ms, each late by 0..max; hfv_ros.pacing): the achieved
    # rate, ticks over the first-to-last span, is off the target only by the last tick's lateness and
    # each overrun's re-anchoring (at most max each), over a span of about the flight's 1 s. A period
    # timer's drift (each tick due a period after the last one ran) is not.
    shift_s = rt["tick_lateness_us"]["max"] * 1e-6 * (1 + rt["overruns"])
    assert abs(rt["achieved_rate_hz"] - 200.0) <= 200.0 * shift_s / (0.99 - shift_s) + 1e-9, rt
    assert rt["late_inputs"]["disturbance"] > 0.5 * 200  # 12 ms at 5 ms steps: nearly every one is late
    assert rt["late_steps"] >= rt["late_inputs"]["disturbance"] and "flown with a late input" in rep["reason"]
    assert rt["first_late_steps"] == [0, 1, 2, 3, 4]  # late from the first step: 12 ms is more than a period
    st = status["st"]
    assert st.level[0] == 2, st  # late in more than 10 % of the steps: ERROR
    assert "flown with a late input" in st.message, st.message


def test_sigint_to_the_node_executables_prints_no_fatal_and_no_traceback(tmp_path, ros_domain):
    p = harsh(30.0)
    pf = tmp_path / "params.yaml"
    pf.write_text(yaml.safe_dump(runner.params_yaml(p), sort_keys=False))
    kids = Children(tmp_path)
    try:
        for name in ("plant", "disturbance_injector", "observer", "controller"):
            kids.start(name, [find_executable(name), "--ros-args", "--params-file", str(pf)])
        deadline = time.monotonic() + 60
        while "flight starts" not in (tmp_path / "plant.log").read_text() and time.monotonic() < deadline:
            time.sleep(0.2)
        assert "flight starts" in (tmp_path / "plant.log").read_text(), kids.log_tail("plant")
        # SIGUSR1: every thread's stack on stderr, and the node flies on (signals.install)
        os.kill(kids.procs["controller"].pid, signal.SIGUSR1)
        deadline = time.monotonic() + 10
        while "most recent call first" not in (tmp_path / "controller.log").read_text() \
                and time.monotonic() < deadline:
            time.sleep(0.1)
        assert "most recent call first" in (tmp_path / "controller.log").read_text()
        time.sleep(1.0)
        assert all(pr.poll() is None for pr in kids.procs.values())
        for pr in kids.procs.values():
            os.killpg(pr.pid, signal.SIGINT)
        for name, pr in kids.procs.items():
            try:
                pr.wait(timeout=30)
            except subprocess.TimeoutExpired:  # where it is stuck, in the failure's message
                os.kill(pr.pid, signal.SIGUSR1)
                time.sleep(2.0)
                pytest.fail(f"{name} still running 30 s after SIGINT: {kids.log_tail(name, 60)}")
    finally:
        kids.stop()
    for name in kids.procs:
        log = (tmp_path / f"{name}.log").read_text()
        assert "FATAL" not in log and "Traceback" not in log and "context is invalid" not in log, (name, log[-2000:])
        # a node stuck in its teardown exits 1 after 20 s with every thread's stack (signals.exit_if_stuck)
        stuck = log.find("Timeout (")
        assert kids.procs[name].returncode == 0, (name, log[stuck:] if stuck >= 0 else log[-1000:])


STUCK_NODE = """
import sys, threading, time
from rclpy.node import Node
from rclpy.task import Future
from hfv_ros import spin

class Stuck(Node):
    \"\"\"a node whose teardown never returns\"\"\"
    NODE_NAME = "stuck"
    def __init__(self, parameter_overrides=(), known=None):
        super().__init__("stuck_" + sys.argv[1], parameter_overrides=parameter_overrides)
        self.finished = Future()
        self.finished.set_result(None)  # done at once: straight to the teardown

    def close(self):  # what a node writes (the recorder's bag) is closed outside the watchdog
        print("closed", flush=True)

    def destroy_node(self):
        if sys.argv[1] == "stuck":
            threading.Event().wait()  # a call that never returns
        return super().destroy_node()

rc = spin.run_node(Stuck, ["stuck"], teardown_s=float(sys.argv[2]))
time.sleep(2.0 * float(sys.argv[2]))  # the watchdog was disarmed: nothing fires after run_node
sys.exit(rc)
"""


@pytest.mark.parametrize("how", ["stuck", "fine"])
def test_a_stuck_teardown_exits_1_with_its_stacks_and_a_finished_one_disarms_the_watchdog(ros_domain, how):
    """run_node's teardown runs under faulthandler's watchdog: stuck for teardown_s, the
    process prints every thread's stack and exits 1; a teardown that returns disarms it (the
    process lives on past teardown_s and exits 0)."""
    t0 = time.monotonic()
    r = subprocess.run([sys.executable, "-c", STUCK_NODE, how, "2.0"], capture_output=True, text=True, timeout=60)
    took = time.monotonic() - t0
    assert r.stdout.splitlines()[:1] == ["closed"], r.stdout
    if how == "stuck":
        assert r.returncode == 1, r.stderr[-2000:]
        assert "Timeout (0:00:02)!" in r.stderr and "in destroy_node" in r.stderr and "in _teardown" in r.stderr
        assert took < 30, took
    else:
        assert r.returncode == 0 and "Timeout" not in r.stderr, r.stderr[-2000:]


def test_bad_input_exits_2(tmp_path):
    # a typo: the plant's and the injector's executables know every name the package's nodes declare
    typo = tmp_path / "typo.yaml"
    typo.write_text("/**:\n  ros__parameters:\n    delta_iy: 0.1\n    cascade.w_theta: 3.0\n    delta_iyy: 0.5\n")
    for name in ("plant", "disturbance_injector"):
        for args in (["-p", "disturbnce.profile:=none"], ["--params-file", str(typo)]):
            r = subprocess.run([find_executable(name), "--ros-args", *args], capture_output=True, text=True, timeout=60)
            assert r.returncode == 2 and "unknown parameter" in r.stderr and "Traceback" not in r.stderr, \
                (name, r.stderr)
    existing = tmp_path / "bag"
    existing.mkdir()
    r = subprocess.run([str(BIN / "hfv-sim"), "--ros", "--bag", str(existing)], capture_output=True, text=True,
                       timeout=60)
    assert r.returncode == 2 and "already exists" in r.stderr and "Traceback" not in r.stderr
    t0 = time.monotonic()
    r = subprocess.run([str(BIN / "hfv-montecarlo"), "--runs", "2", "--duration", "0.1", "--backend", "dask",
                        "--scheduler", "tcp://127.0.0.1:9", "--progress", "off"], capture_output=True, text=True,
                       timeout=120)
    assert r.returncode == 2 and "Traceback" not in r.stderr, r.stderr[-2000:]
    assert len(r.stderr.strip().splitlines()) == 1 and "cannot connect" in r.stderr
    assert time.monotonic() - t0 < 40


def test_use_sim_time_follows_the_plants_clock_and_diagnostics_are_absolute(ros_domain):
    """/clock and /diagnostics keep their absolute names under a namespace; a node with
    use_sim_time takes its time (and its log stamps) from the plant's /clock."""
    from hfv_control.ros.controller_node import ControllerNode

    def sim_time_controller(**kw):
        kw["parameter_overrides"] = list(kw["parameter_overrides"]) + [Parameter("use_sim_time", value=True)]
        return ControllerNode(**kw)

    p = harsh(1.0)
    seen = {}

    def inspect(nodes):
        ctl, plant = nodes["controller"], nodes["plant"]
        seen.update(active=ctl.get_clock().ros_time_is_active, now=ctl.get_clock().now().nanoseconds,
                    names=(plant.pub_clock.topic_name, plant.diag.pub.topic_name))
    runner.run_in_process(p, timeout_s=60, replace={"controller": sim_time_controller}, inspect=inspect)
    assert seen["active"]
    assert seen["now"] == 1_000_000_000  # the last /clock: t_N = 1 s
    assert seen["names"] == ("/clock", "/diagnostics")
