"""The controller's lockstep wait for the observer (hfv_control.ros.controller_node.LockstepInputs):
the timeout is for one step's estimate. A wall timer checks every 50 ms; when each check finds
the controller waiting for some step (a slow observer answering every step late, but within the
timeout), the law must not fall back: the waits are of different steps.
"""
from __future__ import annotations

import numpy as np

from hfv_control.ros import controller_node as C


class FakeNode:
    """The part of ControllerNode the input policy uses."""

    def __init__(self):
        self.k_ns, self.h_ns = 0, 1_000_000
        self.states: dict[int, np.ndarray] = {}
        self.p = {"controller.estimate_timeout_s": 1.0}
        self.fell_back: list[str] = []

    def fall_back(self, why: str) -> None:
        self.fell_back.append(why)

    def pump(self) -> None:
        pass


def run_checks(monkeypatch, steps_between_checks: int, checks: int, dt: float) -> FakeNode:
    node, clock = FakeNode(), [100.0]
    monkeypatch.setattr(C.time, "monotonic", lambda: clock[0])
    inputs = C.LockstepInputs(node)
    for _ in range(checks):
        node.states[node.k_ns] = np.zeros((1, 3))  # the state is there, its estimate not yet
        inputs.check_estimate()
        clock[0] += dt
        del node.states[node.k_ns]
        node.k_ns += steps_between_checks * node.h_ns  # the estimate came, the loop stepped on
    return node


def test_waits_of_different_steps_do_not_add_up(monkeypatch):
    # 40 checks 50 ms apart (2 s), each finding a later step waiting: no single step waited 1 s
    assert run_checks(monkeypatch, steps_between_checks=3, checks=40, dt=0.05).fell_back == []


def test_one_step_waiting_past_the_timeout_falls_back(monkeypatch):
    node = run_checks(monkeypatch, steps_between_checks=0, checks=22, dt=0.05)  # the same step for 1.1 s
    assert len(node.fell_back) == 1
    assert "no hfv/disturbance_estimate stamped 0.000000 s after 1.0 s" in node.fell_back[0]
