"""Realtime mode: wall-clock steps, late inputs held, achieved rate on /diagnostics.

No wall-clock rate is asserted (shared machines): only that the plant stepped
on without waiting, integrated with the inputs it held, and reported its rate.
"""
from __future__ import annotations

import functools
import re

import numpy as np
import pytest
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.parameter_client import AsyncParameterClient

from hfv_control.ros import runner
from hfv_plant import topics as T
from hfv_ros import messages as M
from hfv_ros.spin import make_executor
from hfv_plant.plant import PlantStepper, build_plant

from rosutil import DiagnosticsListener, LateInjector, RecordingPlant, harsh, node_loop

pytestmark = pytest.mark.realtime


def test_realtime_holds_late_inputs_and_reports_its_rate(ros_domain):
    rate_hz = 200.0  # 5 ms steps; the disturbance arrives 12 ms (2-3 steps) after its state
    p = harsh(1.0, **{"mode": "realtime", "control_rate_hz": rate_hz})
    h_ns = int(round(1e9 / rate_hz))
    seen = {}
    listener = {}

    def make_listener(ctx):
        listener["node"] = DiagnosticsListener(ctx)
        return listener["node"]

    def inspect(nodes):
        seen.update(nodes)
        diag = listener["node"]
        if "achieved_rate_hz" not in diag.values.get("plant", {}):  # not yet heard: ask once more
            ex = make_executor(nodes["plant"].context)
            ex.add_node(diag)
            diag.wait_for(ex, "plant", "achieved_rate_hz", publish=nodes["plant"].diag.publish)
            ex.shutdown()

    run = runner.run_in_process(
        p, timeout_s=60, extra_nodes=[make_listener], inspect=inspect,
        replace={"plant": RecordingPlant, "disturbance_injector": functools.partial(LateInjector, delay_s=0.012)})
    plant, injector = seen["plant"], seen["disturbance_injector"]
    n = len(run.t) - 1

    # The plant stepped on its own clock through the whole flight, every state published.
    assert [k for k, *_ in plant.used] == list(range(n))
    assert np.all(np.isfinite(run.x))

    # Which disturbance each step integrated with: the newest one received, held until the next.
    d_of = {ns: np.array(d) for ns, d in injector.published}
    arrivals = [ns for topic, ns in plant.arrivals if topic == "d"]
    assert arrivals, "no disturbance reached the plant"
    assert arrivals == sorted(arrivals)
    late = held = 0
    for k, x_k, u, d in plant.used:
        if np.all(d == 0.0):
            continue  # before the first disturbance arrived
        matches = [ns for ns in arrivals if np.array_equal(d[0], d_of[ns])]
        assert matches, f"step {k} integrated with a disturbance nobody sent"
        late += matches[0] < k * h_ns
        held += matches[0] < (k - 1) * h_ns
    assert late > n // 2, "the delayed disturbance should mostly be older than the step using it"
    assert held > 0, "an input late by more than a step must still be used (held), not dropped"
    first_used = next(i for i, (_, _, _, d) in enumerate(plant.used) if np.any(d != 0.0))
    assert all(np.any(d != 0.0) for _, _, _, d in plant.used[first_used:]), "a held disturbance fell back to zero"

    # What the plant integrated is what it held: x_{k+1} from x_k with the held u and d.
    stepper = PlantStepper(build_plant(p), p)
    for k, x_k, u, d in plant.used:
        assert np.array_equal(stepper.step(x_k, u, d)[0], run.x[k + 1]), f"step {k}"

    # Commands: held likewise (the newest received), finite.
    assert np.all(np.isfinite(run.u))

    # /diagnostics: the achieved rate (value not asserted) and the late inputs.
    values = listener["node"].values["plant"]
    assert float(values["achieved_rate_hz"]) > 0.0
    assert float(values["target_rate_hz"]) == rate_hz
    print(f"realtime: achieved {values['achieved_rate_hz']} Hz of {values['target_rate_hz']} Hz;"
          f" late disturbances {values.get('late_disturbance')}, late commands {values.get('late_elevator_cmd', 0)}")



def test_a_departure_in_a_flight_that_was_not_realtime_says_so(ros_domain):
    """hybrid at 50 Hz departs in any mode (offline at 0.16 s, test_cli's diverging run; through the
    nodes in lockstep at 0.24 s, test_cli_input's); here every disturbance comes 45 ms after its state
    (more than two 20 ms periods), so every step flies a late input, and the plant's reason says that
    the departure may be the machine's."""
    p = harsh(1.0, **{"mode": "realtime", "control_rate_hz": 50.0})
    with pytest.raises(runner.RunError) as e:
        runner.run_in_process(p, timeout_s=60,
                              replace={"disturbance_injector": functools.partial(LateInjector, delay_s=0.045)})
    msg = str(e.value)
    # the rate and the latest tick may have missed too (a dozen ticks, on a busy machine): other clauses
    m = re.search(r"diverged: theta departed at t = ([\d.]+) s: .* in a flight that was not realtime up to there"
                  r" \((?:[^()]*; )?(\d+) of (\d+) steps \([\d.]+ %\) flown with a late input, more than 0.1 %"
                  r"(?:; [^()]*)?\): the departure may be the machine's, not the law's", msg)
    assert m is not None, msg
    late, steps = int(m.group(2)), int(m.group(3))
    # the departing step is one of those flown (once it counted among the late ones only: "400 of 399")
    assert 0.1 <= float(m.group(1)) <= 0.5 and steps >= 5 and steps - 3 <= late <= steps, msg
    assert abs(float(m.group(1)) - steps / 50.0) < 1e-9, msg  # departed at the end of the last step flown


class Retuner(Node):
    """Sets ``cascade.w_theta`` 2 -> 3 on the controller when it hears the state of ``at_ns``, as a
    user's ``ros2 param set`` mid-flight would."""

    def __init__(self, context, at_ns: int):
        super().__init__("retuner", context=context, enable_rosout=False)
        self.at_ns, self.sent = at_ns, False
        self.client = AsyncParameterClient(self, "controller")
        M.subscription(self, T.STATE, self.on_state, T.LOOP_SUB, raw=True)

    def on_state(self, raw: bytes) -> None:
        if not self.sent and T.header_stamp_ns(raw) >= self.at_ns:
            self.sent = True
            self.client.set_parameters([Parameter("cascade.w_theta", value=3.0)])


def test_a_realtime_retune_flies_as_the_same_retune_in_lockstep(ros_domain):
    """cascade.w_theta 2 -> 3 half a second into a realtime flight at 200 Hz: the controller says
    from which step it applies it (hfv/applied), and over the 0.2 s after it the elevator equals,
    within 0.05 deg, the lockstep loop's with the retune at that step (rosutil.node_loop, the
    nodes' semantics without ROS). A retune once kicked the elevator to -0.62 deg here (the first
    log message of the controller's process, tens of ms, stalled the loop: rclpy's caller look-up),
    against -0.16 deg without one."""
    rate = 200.0
    p = harsh(1.5, mode="realtime", control_rate_hz=rate)
    run = runner.run_in_process(p, timeout_s=60, quiet=True,
                                extra_nodes=[lambda ctx: Retuner(ctx, at_ns=500_000_000)])
    if run.report["status"] == "realtime_missed":  # said so, as it must; but no realtime flight to compare
        pytest.skip(f"this machine did not keep 200 Hz in real time now: {run.report['reason']}")
    assert run.report["status"] == "completed", run.report
    (applied,) = [r for r in run.retunes if r["parameter"] == "cascade.w_theta"]
    assert applied["node"] == "/controller" and applied["new"] == 3.0 and applied["t_s"] >= 0.5
    k = int(round(applied["t_s"] * rate))
    ref = node_loop(p, changes={k: {"cascade.w_theta": 3.0}})
    window = slice(k, k + int(0.2 * rate))
    gap = np.max(np.abs(np.degrees(run.u[window]) - np.degrees(ref["u"][window])))
    assert gap < 0.05, gap
