"""Helpers of the ROS integration tests: reference loops, test nodes, spinning.

Nothing here is a test. The node classes are drop-ins for
``runner.run_in_process(replace=...)`` (called with ``parameter_overrides``,
``context`` and ``enable_rosout``), or are spun by the tests themselves.
"""
from __future__ import annotations

import time
from typing import Any, Callable, Mapping, Sequence

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import Vector3Stamped
from rcl_interfaces.srv import SetParameters
from rclpy.node import Node
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState

from hfv_control.sim.scenarios import run_parameters
from hfv_control.ros.controller_node import carry_state
from hfv_control.core.laws import Controller, observer_from_params, reference_from_params
from hfv_plant.plant import period_ns
from hfv_plant.model import nominal_model
from hfv_control import topics as T
from hfv_ros.messages import qos, set_stamp
from hfv_ros.spin import make_executor
from hfv_control.topics import decode_joint_state, decode_vector3_stamped, stamp_ns
from hfv_plant.plant import PlantStepper, build_plant, step_count
from hfv_plant.disturbance import disturbance_from_params
from hfv_plant.disturbance_node import DisturbanceInjector
from hfv_plant.plant_node import PlantNode

#: What "equal to the offline core" means for a lockstep run.
ATOL_RAD = 1e-9


def harsh(duration_s: float = 20.0, law: str = "hybrid", **sets: Any) -> dict[str, Any]:
    """paper_harsh parameters with ``sets`` (dotted names as keyword dict entries)."""
    return run_parameters("paper_harsh", law=law, sets={"duration_s": duration_s, **sets})


def assert_same_flight(ros, ref, *, atol: float = ATOL_RAD, steps: slice = slice(None)) -> None:
    """State, command and estimate series of ``ros`` equal ``ref``'s (a Run or a dict)."""
    get = (lambda r, k: r[k]) if isinstance(ref, dict) else getattr
    for name in ("x", "u", "dhat"):
        a = np.asarray(getattr(ros, name))[steps]
        b = np.asarray(get(ref, name))[steps]
        assert a.shape == b.shape, f"{name}: shape {a.shape} != {b.shape}"
        assert np.all(np.isfinite(a)), f"{name}: the ROS run has missing or non-finite steps"
        np.testing.assert_allclose(a, b, rtol=0, atol=atol, err_msg=f"series {name}")


def node_loop(p: Mapping[str, Any], changes: Mapping[int, Mapping[str, Any]] | None = None) -> dict[str, np.ndarray]:
    """The lockstep loop of the four nodes, without ROS, with controller retunes.

    ``changes[k]`` is applied to the controller before its step ``k``, with the
    node's semantics: a new :class:`Controller` from the changed parameters,
    filter and adaptation states carried over (``controller_node.carry_state``)
    when the law stays the same, reset to ``x_k`` otherwise; the reference is
    recomputed. The observer keeps its parameters. Same objects and the same
    float operations as the nodes (``PlantStepper``, ``Disturbance.__call__``),
    so a ROS run should equal this to rounding.
    """
    p = dict(p)
    changes = changes or {}
    plant = build_plant(p)
    stepper = PlantStepper(plant, p)
    dist = disturbance_from_params(p)
    a0, b0 = nominal_model(p)
    ctrl = Controller(p, a0, b0)
    obs = observer_from_params(p, a0, b0) if ctrl.uses_observer else None
    r = reference_from_params(p)
    h_ns = period_ns(p["control_rate_hz"])
    n = step_count(p)
    xs, us, ds, dh = np.empty((n + 1, 3)), np.empty(n + 1), np.empty((n + 1, 3)), np.zeros((n + 1, 3))
    x = np.array([p["x0"]], dtype=float)
    ctrl.reset(x)
    if obs is not None:
        obs.reset(x)
    for k in range(n + 1):
        if k in changes:
            p.update(changes[k])
            new = Controller(p, a0, b0)
            if new.spec == ctrl.spec:
                carry_state(new, ctrl)
            else:
                new.reset(x)
            ctrl = new
            r = reference_from_params(p)
        d = np.array([dist(k * h_ns * 1e-9)])
        dhat = obs.estimate(x) if obs is not None else np.zeros((1, 3))
        u = ctrl.step(x, r, dhat)
        if obs is not None:
            obs.update(x, u)
        xs[k], us[k], ds[k], dh[k] = x[0], u[0], d[0], dhat[0]
        if k < n:
            x = stepper.step(x, u, d)
    return {"x": xs, "u": us, "d": ds, "dhat": dh}


def spin_until(executor, predicate: Callable[[], bool], timeout_s: float = 10.0, what: str = "") -> None:
    deadline = time.monotonic() + timeout_s
    while not predicate():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out after {timeout_s} s waiting for {what or predicate}")
        executor.spin_once(timeout_sec=0.02)


# --- test nodes ------------------------------------------------------------------------

class DiagnosticsListener(Node):
    """Keeps the newest ``/diagnostics`` status of each node, as ``{key: value}`` dicts."""

    def __init__(self, context, name: str = "diagnostics_listener"):
        super().__init__(name, context=context, enable_rosout=False, start_parameter_services=False)
        self.status: dict[str, Any] = {}
        self.values: dict[str, dict[str, str]] = {}
        self.create_subscription(DiagnosticArray, T.DIAGNOSTICS.name, self.on_diag, 100)

    def on_diag(self, msg: DiagnosticArray) -> None:
        for st in msg.status:
            node = st.name.rsplit("/", 1)[-1]  # the status is named by the node's fully qualified name
            self.status[node] = st
            self.values[node] = {kv.key: kv.value for kv in st.values}

    def wait_for(self, executor, node: str, key: str, timeout_s: float = 5.0, publish=None,
                 expect: str | None = None) -> str:
        """The value of ``key`` in ``node``'s status; ``publish()`` asks for a fresh one. With
        ``expect`` (a counter's value), the value once it is that, else the last one seen within
        ``timeout_s``: a periodic status published before the fresh one can still be on its way,
        and came first once beside two other workers' tests (rejected_states 1 where 2 was due)."""
        if publish is not None:
            publish()
        spin_until(executor, lambda: key in self.values.get(node, {}), timeout_s,
                   f"/diagnostics of {node} with {key}")
        if expect is not None:
            try:
                spin_until(executor, lambda: self.values[node][key] == expect, timeout_s)
            except AssertionError:
                pass  # the caller's assert names the value seen
        return self.values[node][key]


class GatedInjector(DisturbanceInjector):
    """The disturbance injector, plus parameter requests sent at one chosen step.

    When command ``u_k`` (``k = at_step``) has been published, it sends every
    request (``(node name, [Parameter, ...])``) through that node's
    ``set_parameters`` service and holds back ``d_k`` until all are answered.
    Lockstep cannot pass step k without ``d_k``, so whatever was accepted is in
    force from step ``k + 1`` on, deterministically. The answers are kept in
    ``results`` (``{node name: [SetParametersResult, ...]}``).
    """

    def __init__(self, *, at_ns: int, requests: Sequence[tuple[str, Sequence[Parameter]]], **kwargs):
        super().__init__(**kwargs)
        self.at_ns = at_ns
        self.requests = list(requests)
        self.clients_ = {name: self.create_client(SetParameters, f"/{name}/set_parameters")
                         for name, _ in self.requests}
        self.sub_cmd = self.create_subscription(JointState, T.ELEVATOR_CMD.name, self.on_command, qos(T.LOOP_SUB))
        self.results: dict[str, list] = {}
        self.held: Vector3Stamped | None = None
        self.sent = False
        self.answered = 0
        matched = self.ready.matched
        self.ready.matched = lambda: matched() and all(c.service_is_ready() for c in self.clients_.values())

    def on_state(self, raw: bytes) -> None:
        if decode_vector3_stamped(raw)[0] != self.at_ns or self.sent:
            super().on_state(raw)
            return
        d = self.profile(self.at_ns * 1e-9)
        self.held = Vector3Stamped()
        set_stamp(self.held.header.stamp, self.at_ns)
        self.held.vector.x, self.held.vector.y, self.held.vector.z = d.tolist()

    def on_command(self, msg: JointState) -> None:
        if stamp_ns(msg.header.stamp) != self.at_ns or self.sent:
            return
        self.sent = True
        for name, params in self.requests:
            req = SetParameters.Request(parameters=[prm.to_parameter_msg() for prm in params])
            fut = self.clients_[name].call_async(req)
            fut.add_done_callback(lambda f, name=name: self.on_answer(name, f))

    def on_answer(self, name: str, fut) -> None:
        self.results.setdefault(name, []).extend(fut.result().results)
        self.answered += 1
        if self.answered == len(self.requests):
            assert self.held is not None, "command k arrived before state k"
            self.pub.publish(self.held)


class SilentInjector(DisturbanceInjector):
    """Announces itself and has its publisher, but never publishes a disturbance."""

    def on_state(self, raw: bytes) -> None:
        pass


class LateInjector(DisturbanceInjector):
    """Publishes each ``d(t_k)`` ``delay_s`` wall seconds after state ``k`` arrived (realtime tests)."""

    def __init__(self, *, delay_s: float, **kwargs):
        super().__init__(**kwargs)
        self.delay_s = delay_s
        self.queue: list[tuple[float, Vector3Stamped]] = []
        self.published: list[tuple[int, tuple[float, float, float]]] = []
        self.create_timer(0.001, self.flush)

    def on_state(self, raw: bytes) -> None:
        ns, _ = decode_vector3_stamped(raw)
        out = Vector3Stamped()
        set_stamp(out.header.stamp, ns)
        out.vector.x, out.vector.y, out.vector.z = self.profile(ns * 1e-9).tolist()
        self.queue.append((time.monotonic() + self.delay_s, out))

    def flush(self) -> None:
        now = time.monotonic()
        while self.queue and self.queue[0][0] <= now:
            _, out = self.queue.pop(0)
            self.pub.publish(out)
            self.published.append((stamp_ns(out.header.stamp), (out.vector.x, out.vector.y, out.vector.z)))


class RecordingPlant(PlantNode):
    """The plant, recording each input it accepts and the inputs each step integrates with."""

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.arrivals: list[tuple[str, int]] = []  # (topic, stamp ns) of accepted inputs, in order
        self.used: list[tuple[int, np.ndarray, np.ndarray, np.ndarray]] = []  # (k, x_k, u, d)

    def on_command(self, raw: bytes) -> None:
        before = self.u_last if self.running else None
        super().on_command(raw)
        if self.running and self.u_last is not before:
            self.arrivals.append(("u", decode_joint_state(raw)[0]))

    def on_disturbance(self, raw: bytes) -> None:
        before = self.d_last if self.running else None
        super().on_disturbance(raw)
        if self.running and self.d_last is not before:
            self.arrivals.append(("d", decode_vector3_stamped(raw)[0]))

    def integrate(self, u, d) -> None:
        self.used.append((self.k, self.x.copy(), np.array(u, dtype=float), np.array(d, dtype=float)))
        super().integrate(u, d)


def make_executor_with(context, nodes: Sequence[Node]):
    ex = make_executor(context)
    for n in nodes:
        ex.add_node(n)
    return ex
