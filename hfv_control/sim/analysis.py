"""Linear stability margins of the laws, the loop broken at the elevator (``hfv-analyze``).

For one parameter dict ``p`` (a scenario and a law) this builds the plant ``P``
(elevator command -> what the controller measures) and the controller ``K``
(measurements and command -> elevator), both linear, and the loop transfer

    L = -K_y P        (K_y: the controller from the measurements to u)

broken at the plant input, so that the real loop ``u = K_y P u`` is
``feedback(L, 1)`` with negative feedback and ``k L`` puts a gain ``k`` on the
elevator. Linearised how:

- adaptation frozen: ``u = Theta2 u_ndi + Theta1 . x`` with ``Theta1 = 0``,
  ``Theta2 = 1`` (or ``theta=``); the reference model then drives nothing;
- the observer in its boundary layer: ``tanh(s/eps) ~ s/eps``, so
  ``ups = -(phi/eps) s``; exact while ``|s| << eps``;
- actuator limits off (they are not linear); the delays and the servo that the
  parameters ``elevator_delay_steps``, ``elevator_bandwidth_rad_s``,
  ``elevator_damping``, ``sensor.delay_steps`` and ``sensor.qdot_delay_steps``
  describe are part of the linear loop: the command reaches the servo
  n periods late, the controller sees ``x_{k-n}`` and ``qdot_meas,k-n``;
- the observer integrates with the elevator the law assumes is flown: its own
  command through the law's actuator model (``model.actuator``: the plant's delay
  and servo, the ``model.elevator_*`` ones, or none), as the simulator does;
- INDI's previous input follows ``indi.u_source``: ``flown`` is the elevator the
  plant flew over the last period (an extra plant output, ``u_flown``, taken after
  the break point, so an extra delay at the break delays it too, as a transport
  delay does in the simulator), ``model`` the law's actuator model of its last
  command, ``command`` its last command;

Two domains:

- ``discrete``: what flies at the control rate, exactly the scheme of
  :mod:`hfv_control.sim.offline`: the plant's RK4 map of one period
  (:class:`hfv_plant.integrate.LinearRK4`, ``x_{k+1} = Phi x_k + Gamma B u_k``),
  the Euler observer, the filtered backward difference of ``dhat``, INDI's
  ``u_{k-1}`` as ``z^-1``; delays exact (``z^-n``); the servo sampled exactly
  (zero-order hold, :func:`hfv_plant.actuator.servo_map`, the map the simulator
  steps with) with the elevator flown over period k its position at the end of
  the period.
- ``continuous``: the design view: the plant ``(A, B)``, the observer
  ``z_dot = A0 x + B0 u + (phi/eps)(x - z)``, the ``dhat`` derivative as
  ``s/(tau s + 1)``, INDI from the elevator flown as the textbook continuous
  increment on the current measurements, from its own command (``command``,
  ``model``) as an integrator (see :func:`_indi`), the servo
  ``w^2/(s^2 + 2 zeta w s + w^2)``, each delay ``n h`` as a Pade approximant
  of order ``pade_order``.

Margins (:func:`margins`) use python-control; see there for each key.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Mapping, Sequence

import control
import numpy as np

from hfv_plant.actuator import servo_map
from hfv_plant.integrate import LinearRK4
from hfv_plant.plant import build_plant

from hfv_control.core.base import LAWS
from hfv_control.core.indi import IndiController
from hfv_control.core.laws import Controller, make_controller, observer_from_params

DOMAINS = ("continuous", "discrete")
#: What :func:`analyze` reports for one law and domain.
KEYS = ("gain_margin_low", "gain_margin_high", "phase_margin_deg", "crossover_rad_s", "delay_margin_s",
        "disk_margin")
#: Pade order of each continuous delay T: order 6 follows the delay's phase to 0.1 degree
#: up to omega = 6/T (1.4 degrees at 8/T), e.g. 1200 rad/s for five 1 ms periods, past
#: every crossover of these loops, for 6 states a delay.
PADE_ORDER = 6
#: Signal names: the measured state, the measured pitch acceleration, the command.
MEASURED = ("alpha", "q", "theta")
QDOT = "qdot"
FLOWN = "u_flown"
REFERENCE = ("alpha_c", "q_c", "theta_c")


class NotLinearisable(ValueError):
    """A law (or a law in one domain) that has no meaningful linearisation; the message says why."""


@dataclass(frozen=True)
class Loop:
    """The linear loop of one law in one domain.

    ``plant``: input ``u``, outputs :data:`MEASURED` (plus ``qdot`` for the indi
    laws). ``controller``: inputs the plant's outputs then :data:`REFERENCE`,
    output ``u``. Signals are named, so ``control.interconnect`` closes the real
    loop without any sign convention.
    """

    plant: control.StateSpace
    controller: control.StateSpace

    @property
    def open_loop(self) -> control.StateSpace:
        """``L = -K_y P``, from the elevator back to the elevator (SISO)."""
        ky = self.controller[:, list(range(self.plant.noutputs))]
        return -(ky * self.plant)


def build_loop(p: Mapping[str, Any], domain: str, *, theta: tuple[Sequence[float], float] | None = None,
               pade_order: int = PADE_ORDER) -> Loop:
    """The loop of ``p["law"]`` in ``domain``; raises :class:`NotLinearisable` (with the reason)
    for a law that cannot be linearised, :class:`hfv_control.core.adaptive.LawError` for a
    law the simulator would refuse too.

    Args:
        theta: ``(Theta1, Theta2)`` to freeze the MRAC at (adaptive laws only); default (0, 1).
        pade_order: order of each continuous delay's Pade approximant.
    """
    if domain not in DOMAINS:
        raise ValueError(f"domain {domain!r}: expected one of {DOMAINS}")
    law = p["law"]
    spec = LAWS[law]
    if spec.inversion == "paper_literal":
        raise NotLinearisable(
            "paper_literal does not feed theta back (B0^+ keeps only the q row): theta is a free integrator "
            "of q, a closed-loop pole at s = 0 (z = 1) that no gain moves, so there is no margin to report")
    if spec.observer and p["observer.switching"] == "sign":
        raise NotLinearisable(
            "observer.switching = sign has no linearisation (its gain is infinite at s = 0: it chatters); "
            "use tanh, linear in its boundary layer")
    if theta is not None and not spec.adaptive:
        raise ValueError(f"law {law!r} has no adaptation to freeze (theta is for the adaptive laws)")
    plant = build_plant(p)
    ctrl = make_controller(p, plant.a0, plant.b0)  # the gains as the simulator builds them (raises LawError)
    h = ctrl.h
    dt = h if domain == "discrete" else 0
    qdot = ctrl.needs_qdot
    flown = bool(qdot and p["indi.u_source"] == "flown")
    act = _actuator(p, h, dt, qdot)
    if dt:
        rk4 = LinearRK4(plant.a, h, p["physics_substeps"])
        phi, gam_b = rk4.phi_t.T, rk4.gamma_t.T @ plant.b
        if qdot:  # qdot_meas,k = A[1] x_k + B[1] u_flown,k-1: the actuator's second output
            c = np.vstack([np.eye(3), plant.a[1]] + ([np.zeros(3)] if flown else []))
            d_rows: list[Any] = [np.zeros((3, 2)), [0.0, plant.b[1]]] + ([[0.0, 1.0]] if flown else [])
            d = np.vstack(d_rows)
            air = control.ss(phi, np.column_stack([gam_b, np.zeros(3)]), c, d, dt)
        else:
            air = control.ss(phi, gam_b[:, None], np.eye(3), np.zeros((3, 1)), dt)
    else:
        c = np.vstack([np.eye(3), plant.a[1]] + ([np.zeros(3)] if flown else [])) if qdot else np.eye(3)
        d = np.concatenate([np.zeros(3), [plant.b[1]], [1.0] if flown else []]) if qdot else np.zeros(3)
        air = control.ss(plant.a, plant.b[:, None], c, d[:, None])
    n_x, n_q = int(p["sensor.delay_steps"]), int(p["sensor.qdot_delay_steps"])
    delay_u = _delay(int(p["elevator_delay_steps"]), h, dt, pade_order)
    outputs = MEASURED + ((QDOT,) if qdot else ()) + ((FLOWN,) if flown else ())
    lags = {QDOT: n_q, FLOWN: 0}  # the elevator's position is read without delay, as in the simulator
    sensors = [_delay(lags.get(name, n_x), h, dt, pade_order) for name in outputs]
    p_sys = control.append(*sensors) * air * act * delay_u  # states: delay_u, act, air, sensors
    states = (_labels("u_delay", delay_u.nstates) + _labels("actuator", act.nstates) + [f"x_{n}" for n in MEASURED]
              + sum((_labels(f"{n}_delay", s.nstates) for n, s in zip(outputs, sensors)), []))
    p_sys = control.ss(p_sys.A, p_sys.B, p_sys.C, p_sys.D, dt, inputs="u", outputs=outputs, states=states,
                       name="plant")
    model = _model_actuator(p, h, dt, pade_order)
    a_k, b_k, c_k, d_k, k_states = _controller(p, ctrl, plant.a0, plant.b0, dt, theta, flown, model)
    return Loop(p_sys, control.ss(a_k, b_k, c_k, d_k, dt, inputs=outputs + REFERENCE, outputs="u",
                                  states=k_states, name="controller"))


def _labels(name: str, n: int) -> list[str]:
    return [name] if n == 1 else [f"{name}[{i}]" for i in range(n)]


def _delay(n: int, h: float, dt: float, order: int) -> control.StateSpace:
    """``n`` control periods of pure delay: ``z^-n`` (a shift register) or its Pade approximant."""
    if n == 0:
        return control.ss([], [], [], [[1.0]], dt)
    if dt:
        return control.ss(np.eye(n, k=-1), np.eye(n, 1), np.eye(1, n, n - 1), [[0.0]], dt)
    # Pade of a unit delay, time-scaled to T = n h: the coefficients of pade(T) itself span
    # T^-order and give a badly scaled realisation.
    unit = control.ss(control.tf(*control.pade(1.0, order)))
    t = n * h
    return control.ss(unit.A / t, unit.B / t, unit.C, unit.D)


def _model_actuator(p: Mapping[str, Any], h: float, dt: float, pade_order: int) -> control.StateSpace:
    """The actuator the law assumes (``model.actuator``), command -> elevator flown over the period."""
    kind = p["model.actuator"]
    if kind == "none":
        return control.ss([], [], [], [[1.0]], dt)
    prefix = "model." if kind == "custom" else ""
    servo = _actuator(p, h, dt, False, prefix=prefix)
    return servo * _delay(int(p[prefix + "elevator_delay_steps"]), h, dt, pade_order)


def _actuator(p: Mapping[str, Any], h: float, dt: float, qdot: bool, prefix: str = "") -> control.StateSpace:
    """Command -> elevator flown (and, discrete with ``qdot``, the elevator flown over the last period).

    Discrete: the servo is sampled exactly (ZOH of the delayed command) by the map the simulator
    steps with (:func:`hfv_plant.actuator.servo_map`, state ``[delta, delta']``); the elevator
    flown over period k is its position at the end of the period, ``C xi_{k+1} =
    C Ad xi_k + C Bd u_k``, so an infinitely fast servo is the ideal actuator; the
    position at ``t_k``, ``C xi_k``, is what flew over period k-1 (INDI's qdot sees it).
    The ideal actuator is the same with ``Ad = 0, Bd = C = 1``.
    """
    w = float(p[prefix + "elevator_bandwidth_rad_s"])
    if w == 0.0:
        if not (dt and qdot):
            return control.ss([], [], [], [[1.0]], dt)
        ad, bd, cs = np.zeros((1, 1)), np.ones((1, 1)), np.ones((1, 1))
    else:
        zeta = float(p[prefix + "elevator_damping"])
        if not dt:
            return control.ss(control.tf([w * w], [1.0, 2.0 * zeta * w, w * w]))
        ad, bd = servo_map(w, zeta, h)
        bd, cs = bd[:, None], np.array([[1.0, 0.0]])
    if qdot:
        return control.ss(ad, bd, np.vstack([cs @ ad, cs]), np.vstack([cs @ bd, [[0.0]]]), dt)
    return control.ss(ad, bd, cs @ ad, cs @ bd, dt)


class _Affine:
    """Linear expressions over one vector ``v = [inputs, controller states]``: each signal is a
    matrix of rows over ``v``, so the law's equations are written as the code states them and
    the state-space matrices are read off at the end. States are allocated as they appear
    (room for :attr:`ROOM`; the unused columns are cut off)."""

    ROOM = 64

    def __init__(self, n_inputs: int):
        self.ni = n_inputs
        self.eye = np.eye(n_inputs + self.ROOM)
        self.next = np.zeros((self.ROOM, n_inputs + self.ROOM))
        self.labels: list[str] = []

    def inputs(self, start: int, n: int) -> np.ndarray:
        return self.eye[start:start + n]

    def states(self, name: str, n: int = 1) -> tuple[np.ndarray, slice]:
        """Allocate ``n`` states; returns their rows and where their update goes in :attr:`next`."""
        sl = slice(len(self.labels), len(self.labels) + n)
        self.labels += _labels(name, n)
        return self.eye[self.ni + sl.start:self.ni + sl.stop], sl

    def matrices(self, out: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, list[str]]:
        """``(A, B, C, D, state labels)`` with ``out`` (one row over ``v``) as the output."""
        ns, ni = len(self.labels), self.ni
        out = np.atleast_2d(out)
        return self.next[:ns, ni:ni + ns], self.next[:ns, :ni], out[:, ni:ni + ns], out[:, :ni], self.labels


def _controller(p: Mapping[str, Any], ctrl: Controller | IndiController, a0: np.ndarray, b0: np.ndarray,
                dt: float, theta: tuple[Sequence[float], float] | None, flown: bool, model: control.StateSpace
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, list[str]]:
    """``(A, B, C, D, state labels)`` of the controller: inputs the measured x (and qdot, and the
    elevator flown when INDI increments from it), then r; output u. ``model``: the law's actuator model."""
    h = ctrl.h
    qdot = ctrl.needs_qdot
    n_meas = 3 + qdot + flown
    f = _Affine(n_meas + 3)
    x, r = f.inputs(0, 3), f.inputs(n_meas, 3)
    if ctrl.uses_observer:
        obs = observer_from_params(p, a0, b0)
        gain = np.asarray(obs.phi, float)[:, None] / obs.eps  # -ups = (phi/eps) s in the boundary layer
        z, z_next = f.states("z", 3)
        dhat = gain * (x - z) - (a0 @ x if obs.form == "paper" else 0.0)
        if dt:
            dprev, dprev_next = f.states("dhat_prev", 3)
            dl, dl_next = f.states("delta_prev", 3)
            g = ctrl.gain
            delta = (1.0 - g) * dl + (g / h) * (dhat - dprev)
            f.next[dprev_next], f.next[dl_next] = dhat, delta
        else:
            tau = p["cascade.dhat_dot_tau_steps"] * h
            if tau == 0.0:
                raise NotLinearisable("cascade.dhat_dot_tau_steps = 0 differentiates dhat unfiltered: "
                                      "s/(tau s + 1) with tau = 0 is improper in continuous time")
            w, w_next = f.states("dhat_lag", 3)
            delta = (dhat - w) / tau  # s/(tau s + 1) dhat, with w = dhat/(tau s + 1)
            f.next[w_next] = delta
    else:
        dhat = delta = np.zeros_like(x)
    # u_ndi (cascade) or INDI's pitch-acceleration command nu: both affine in (x, r, dhat, delta)
    inv = ctrl.command if isinstance(ctrl, IndiController) else ctrl.inversion  # qdot: the indi laws
    nu = inv.kx @ x + inv.kr @ r + inv.kd @ dhat + inv.kdelta @ delta
    # the law's model of the actuator: states xi, fed with u below; y_prev its output of the last step
    needs_model = ctrl.uses_observer or (qdot and dt and p["indi.u_source"] == "model")
    if needs_model:
        xi, xi_next = f.states("model", model.nstates) if model.nstates else (np.zeros((0, f.eye.shape[1])), None)
        if qdot and dt:
            y_prev, y_prev_next = f.states("model_prev")
    if isinstance(ctrl, IndiController):  # qdot
        source = p["indi.u_source"] if dt or p["indi.u_source"] == "flown" else "command"
        before = {"flown": lambda: f.inputs(4, 1)[0], "model": lambda: y_prev[0], "command": lambda: None}[source]()
        u = _indi(f, ctrl, nu, f.inputs(3, 1)[0], dt, before)
    else:
        t1, t2 = (np.zeros(3), 1.0) if theta is None else (np.asarray(theta[0], float), float(theta[1]))
        u = t2 * nu + t1 @ x
    if needs_model:
        y = model.D[0, 0] * u + (model.C @ xi)[0] if model.nstates else model.D[0, 0] * u
        if model.nstates:
            f.next[xi_next] = model.A @ xi + np.outer(model.B[:, 0], u)
        if qdot and dt:
            f.next[y_prev_next] = y
    if ctrl.uses_observer:  # the observer integrates with the elevator the law assumes is flown (Law.step)
        zdot = np.outer(b0, y) + gain * (x - z) + (a0 @ x if obs.form == "standard" else 0.0)
        f.next[z_next] = z + h * zdot if dt else zdot
    return f.matrices(u)


def _indi(f: _Affine, ctrl: IndiController, nu: np.ndarray, q: np.ndarray, dt: float,
          before: np.ndarray | None = None) -> np.ndarray:
    """INDI's ``u`` (rows over ``v``); allocates its states in ``f``.

    Discrete, as :class:`hfv_control.core.indi.IndiController` steps:
    ``u_k = u_f,k + (nu_k - qdot_f,k)/B0[1]`` with ``u_f``, ``qdot_f`` the first-order
    filter (gain ``a``) of ``u_{k-1}`` and ``qdot_meas,k`` (without the filter ``u_f,k =
    u_{k-1}``, ``qdot_f,k = qdot_meas,k``). ``u_{k-1}`` is ``before`` (a row over ``v``: the
    elevator flown, or the actuator model's), or when None the controller's own last command.

    Continuous, from a measured elevator (``before``; ``indi.u_source: flown``): the textbook
    continuous INDI, ``u = u_f + (nu - qdot_f)/B0[1]`` with the current measurements, each
    through the filter ``1/(tau_f s + 1)`` (the period's lag is the discrete domain's business).

    Continuous, from its own command (``command``, and ``model``, whose algebraic loop through
    an ideal model would be singular): the backward-Euler equivalent, ``1 - z^-1 -> s h`` (the same mapping
    turns the filtered difference of ``dhat`` into ``s/(tau s + 1)`` and the filter into
    ``1/(tau_f s + 1)``): the per-step increment divided by h is a rate, so with no filter
    ``u_dot = (nu - qdot_meas)/(h B0[1])``, and in general
    ``(tau_f + h) B0[1] s u = (tau_f s + 1) nu - qdot_meas``, i.e.
    ``u = i + tau_f nu/((tau_f + h) B0[1])``, ``i_dot = (nu - qdot_meas)/((tau_f + h) B0[1])``.
    """
    b0q = ctrl.b0q
    if not dt and before is not None:  # u = u_f + (nu - qdot_f)/B0[1], u_f, qdot_f the measurements filtered
        tau_f = ctrl.filter_tau
        if tau_f == 0.0:
            return before + (nu - q) / b0q
        uf, uf_next = f.states("u_f")
        qf, qf_next = f.states("qdot_f")
        f.next[uf_next] = (before - uf[0]) / tau_f
        f.next[qf_next] = (q - qf[0]) / tau_f
        return uf[0] + (nu - qf[0]) / b0q
    if not dt:
        i, i_next = f.states("u_int")
        tau_f = ctrl.filter_tau
        f.next[i_next] = (nu - q) / ((tau_f + ctrl.h) * b0q)
        return i[0] + tau_f / ((tau_f + ctrl.h) * b0q) * nu
    if before is None:
        up, up_next = f.states("u_prev")
    else:
        up, up_next = before[None], None
    if ctrl.filter_gain == 1.0:
        u = up[0] + (nu - q) / b0q
    else:
        a = ctrl.filter_gain
        ufp, ufp_next = f.states("u_f")
        qfp, qfp_next = f.states("qdot_f")
        uf = (1.0 - a) * ufp[0] + a * up[0]
        qf = (1.0 - a) * qfp[0] + a * q
        f.next[ufp_next], f.next[qfp_next] = uf, qf
        u = uf + (nu - qf) / b0q
    if up_next is not None:
        f.next[up_next] = u
    return u


#: Frequency-grid density for the margins (points per decade): python-control interpolates
#: the response between them (FRD, smooth), so crossings come out far finer than the grid.
POINTS_PER_DECADE = 200


def frequency_grid(loop: control.StateSpace) -> np.ndarray:
    """Frequencies (rad/s) that bracket every crossing of ``loop``: two decades either side
    of its poles' and zeros' natural frequencies, up to just below Nyquist when discrete."""
    pz = np.concatenate([loop.poles(), loop.zeros()]).astype(complex)
    if loop.isdtime():
        pz = pz[np.abs(pz) > 1e-12]
        nat = np.abs(np.log(pz)) / loop.dt
    else:
        nat = np.abs(pz)
    nat = nat[np.isfinite(nat) & (nat > 1e-9)]
    lo = nat.min() / 100.0 if nat.size else 1e-2
    hi = np.pi / loop.dt * (1.0 - 1e-9) if loop.isdtime() else (nat.max() * 100.0 if nat.size else 1e4)
    return np.logspace(math.log10(lo), math.log10(hi), int(POINTS_PER_DECADE * math.log10(hi / lo)) + 1)


def closed_loop_stable(loop: control.StateSpace, gain: float = 1.0) -> bool:
    """Whether ``feedback(gain L, 1)`` (negative feedback) is asymptotically stable."""
    poles = control.feedback(gain * loop, 1).poles()
    return bool(np.all(np.abs(poles) < 1.0)) if loop.isdtime() else bool(np.all(poles.real < 0.0))


def margins(loop: control.StateSpace) -> dict[str, float | None]:
    """The :data:`KEYS` of the loop transfer ``L`` (SISO, closed loop ``feedback(L, 1)`` stable).

    - ``gain_margin_low``, ``gain_margin_high``: the range of ``k`` around 1 over which
      ``k L`` stays stable (None: unbounded, i.e. down to 0 or up to infinity). Stability
      can only change where ``k L`` passes through -1, i.e. at ``k = 1/|L|`` at a phase
      crossover (python-control's ``stability_margins`` with ``returnall``, plus the real
      ends of the frequency axis); the closed loop is checked between those gains and the
      stable stretches around 1 are joined. The airframe is open-loop unstable, so the
      lower bound is finite.
    - ``phase_margin_deg``, ``crossover_rad_s``: the gain crossover with the smallest |PM|.
    - ``delay_margin_s``: the smallest extra delay that brings a gain crossover onto -1,
      ``(PM mod 360 deg)/omega_c`` over all crossovers (a pure delay turns the phase only).
    - ``disk_margin``: python-control's balanced (skew 0) disk margin alpha, the
      minimum over :func:`frequency_grid`.

    The crossings are found on python-control's interpolated frequency response (FRD) of
    a dense grid: its polynomial method loses them for the discrete loops, whose poles
    crowd z = 1 at a 1 kHz rate.

    Raises:
        RuntimeError: the stability of ``k L`` disagrees with the gain range found (a
            crossing was missed); never expected, but no wrong number is reported.
    """
    omega = frequency_grid(loop)
    gm, pm, _, _, wgc, _ = control.stability_margins(control.frd(loop, omega, smooth=True), returnall=True)
    ends = [loop.dcgain(), loop(-1.0) if loop.isdtime() else loop.D[0, 0]]  # L real at omega = 0 and the top
    ends = [complex(v).real for v in ends if np.isfinite(v) and complex(v).real < 0.0]
    gains = sorted({float(g) for g in (*gm, *(-1.0 / v for v in ends)) if 0.0 < g < np.inf})
    edges = [0.0, *gains, np.inf]
    stable = [closed_loop_stable(loop, _inside(a, b)) for a, b in zip(edges, edges[1:])]
    i = next(j for j, (a, b) in enumerate(zip(edges, edges[1:])) if a < 1.0 < b)
    lo, hi = i, i
    while lo > 0 and stable[lo - 1]:
        lo -= 1
    while hi < len(stable) - 1 and stable[hi + 1]:
        hi += 1
    low, high = edges[lo], edges[hi + 1]
    probes = np.geomspace(low * 1.001 if low else 1e-3, high / 1.001 if high < np.inf else 1e3, 25)
    outside = [g for g in (low / 1.001, high * 1.001) if 0.0 < g < np.inf]
    if not (all(closed_loop_stable(loop, g) for g in probes) and not any(closed_loop_stable(loop, g)
                                                                         for g in outside)):
        raise RuntimeError("the gain margins disagree with the closed loop's poles: a phase crossover was missed")
    pm, wgc = np.asarray(pm, float), np.asarray(wgc, float)
    j = int(np.argmin(np.abs(pm))) if pm.size else None
    delay = np.radians(np.remainder(pm, 360.0)) / wgc if pm.size else np.array([])
    return {
        "gain_margin_low": low or None,
        "gain_margin_high": None if high == np.inf else high,
        "phase_margin_deg": None if j is None else float(pm[j]),
        "crossover_rad_s": None if j is None else float(wgc[j]),
        "delay_margin_s": float(delay.min()) if delay.size else None,
        "disk_margin": float(control.disk_margins(loop, omega, skew=0.0)[0]),
    }


def _inside(a: float, b: float) -> float:
    """A gain strictly between ``a`` and ``b`` (either may be 0 or infinite)."""
    if a == 0.0:
        return 1.0 if b == np.inf else b / 2.0
    return 2.0 * a if b == np.inf else math.sqrt(a * b)


def analyze(p: Mapping[str, Any], domain: str, *, theta: tuple[Sequence[float], float] | None = None,
            pade_order: int = PADE_ORDER) -> dict[str, Any]:
    """:func:`margins` of ``p["law"]`` in ``domain``, or, when there are none to report (the law
    cannot be linearised, or its closed loop is unstable), every key None and a ``note`` why."""
    try:
        loop = build_loop(p, domain, theta=theta, pade_order=pade_order).open_loop
    except NotLinearisable as e:
        return {**dict.fromkeys(KEYS), "note": str(e)}
    if not closed_loop_stable(loop):
        worst = control.feedback(loop, 1).poles()
        worst = worst[np.argmax(np.abs(worst) if loop.isdtime() else worst.real)]
        where = "z" if loop.isdtime() else "s"
        return {**dict.fromkeys(KEYS), "note": f"the closed loop is unstable (a pole at {where} = {worst:.4g})"}
    return margins(loop)
