"""Second, independent implementations of docs/design.md, written from the spec only.

Nothing here imports the code under test except to read the *validated
parameter dict* (a plain mapping of numbers). The tests compare the core
against these straightforward, unvectorised versions.
"""
from __future__ import annotations

import math

import numpy as np

K57 = 57.3  # the paper's explicit degree factor (docs/design.md section 1)


def spec_derivatives(p, iy=None):
    """Eqs. 5-10 of docs/design.md section 1 from the flat parameter dict ``p``."""
    m, iy0 = p["vehicle.mass_kg"], p["vehicle.iy0_kg_m2"]
    iy = iy0 if iy is None else iy
    s, b, rho, v = p["vehicle.wing_area_m2"], p["vehicle.span_m"], p["vehicle.rho_kg_m3"], p["vehicle.speed_m_s"]
    p0, a0 = p["vehicle.thrust_p0"], math.radians(p["vehicle.alpha0_deg"])
    qbar = 0.5 * rho * v * v
    return dict(
        y_a=(p0 * math.cos(a0) / K57 + K57 * p["aero.cz_a"] * qbar * s) / (m * v),
        y_de=K57 * p["aero.cz_de"] * qbar * s / (m * v),
        mz_a=K57 * p["aero.cm_a"] * qbar * s * b / iy,
        mz_de=K57 * p["aero.cm_de"] * qbar * s * b / iy,
        mz_ad=p["aero.cm_ad"] * 0.5 * rho * v * s * b * b / iy,
        mz_q=p["aero.cm_q"] * 0.5 * rho * v * s * b * b / iy,
    )


def spec_ab(p, mu_rad, iy=None):
    """A(mu*, Iy), B(Iy) element by element as printed in docs/design.md section 1."""
    d = spec_derivatives(p, iy)
    gs = p["vehicle.gravity_m_s2"] / p["vehicle.speed_m_s"] * math.sin(mu_rad)
    a = np.zeros((3, 3))
    a[0, 0] = -d["y_a"] + gs
    a[0, 1] = 1.0
    a[0, 2] = -gs
    a[1, 0] = d["mz_a"] - d["mz_ad"] * (d["y_a"] - gs)
    a[1, 1] = d["mz_q"] + d["mz_ad"]
    a[1, 2] = -d["mz_ad"] * gs
    a[2, 1] = 1.0
    bb = np.array([-d["y_de"], d["mz_de"] - d["mz_ad"] * d["y_de"], 0.0])
    return a, bb


def spec_cd(a, b):
    """``C`` (5x3) and ``D`` (5,) of ``y = [alphadot, alpha, q, theta, qdot]`` as printed in
    docs/design.md section 1.3: ``C = [A row 0; I3; A row 1]``, ``D = [B[0], 0, 0, 0, B[1]]``."""
    c = np.vstack([a[0], np.eye(3), a[1]])
    d = np.array([b[0], 0.0, 0.0, 0.0, b[1]])
    return c, d


def rk4(f, x, hs, n):
    """``n`` classical four-stage Runge-Kutta steps of ``hs`` on ``xdot = f(x)`` (docs/design.md
    section 3, step 5: the input and the disturbance held inside ``f``)."""
    for _ in range(n):
        k1 = f(x)
        k2 = f(x + 0.5 * hs * k1)
        k3 = f(x + 0.5 * hs * k2)
        k4 = f(x + hs * k3)
        x = x + hs / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
    return x


def lyapunov_kron(am, q0):
    """Solve Am^T P + P Am = -q0 I by the Kronecker (vec) form, not scipy's solver."""
    n = am.shape[0]
    eye = np.eye(n)
    # vec(Am^T P) = (I kron Am^T) vec P ; vec(P Am) = (Am^T kron I) vec P  (column-major vec)
    lhs = np.kron(eye, am.T) + np.kron(am.T, eye)
    vec_p = np.linalg.solve(lhs, (-q0 * eye).reshape(-1, order="F"))
    return vec_p.reshape(n, n, order="F")


def pitch_acceleration_command(x, r, dhat, delta, wt, wq, thetac_dot=0.0):
    """``nu`` of docs/design.md section 2.1, line by line (theta mode): the cascade's outer loop
    and its pitch-acceleration command, which INDI shares (section 2.5)."""
    alpha, q, theta = x
    q_cmd = thetac_dot - wt * (theta - r[2]) - dhat[2]
    qdot_cmd = -wt * (q + dhat[2] - thetac_dot) - delta[2]
    return qdot_cmd - wq * (q - q_cmd)


def cascade_u(x, r, dhat, delta, a0, b0, wt, wq, thetac_dot=0.0):
    """docs/design.md section 2.1, line by line (theta mode): ``nu`` through the q row of the
    nominal model."""
    nu = pitch_acceleration_command(x, r, dhat, delta, wt, wq, thetac_dot)
    return (nu - a0[1] @ x - dhat[1]) / b0[1]


def dhat_derivative(delta, dhat, dhat_prev, h, tau):
    """``delta_k`` of docs/design.md section 3, step 2: the backward difference of the estimate
    through a first-order filter of time constant ``tau``."""
    return delta + (h / (tau + h)) * ((dhat - dhat_prev) / h - delta)


def literal_u(x, r, dhat, a0, b0, k):
    """Eq. 15: u = B0^+ (v - A0 x - dhat), v = -K (x - xc) (commands constant)."""
    b0p = b0 / (b0 @ b0)  # pseudo-inverse of a single column
    v = -np.asarray(k) * (x - r)
    return b0p @ (v - a0 @ x - dhat)


def paper_disturbance(t, scale=1.0):
    return scale * np.array([0.05 * math.sin(0.1 * t), 0.1 * math.sin(t), 0.1 * math.sin(10.0 * t)])


class ReferenceActuator:
    """The elevator actuator of docs/design.md, written from the spec: the command of ``delay``
    periods ago drives the servo ``delta'' = w^2 (c - delta) - 2 zeta w delta'`` over the period
    (its exact map, the command held); the elevator flown is the position at the period's end,
    at most ``rate h`` from the last one and inside the deflection limit (the servo's rate held
    to the rate bound, and stopped against the deflection stop). ``prefix`` ``model.``: the
    actuator the laws assume (``model.actuator: custom``)."""

    def __init__(self, p, h, prefix=""):
        from scipy.linalg import expm
        self.limit = math.radians(p[prefix + "elevator_limit_deg"])
        self.rate = math.radians(p[prefix + "elevator_rate_limit_deg_s"])
        self.step_max = self.rate * h
        self.line = [0.0] * int(p[prefix + "elevator_delay_steps"])
        w, zeta = p[prefix + "elevator_bandwidth_rad_s"], p[prefix + "elevator_damping"]
        self.servo = w > 0.0
        if self.servo:
            m = np.array([[0.0, 1.0, 0.0], [-w * w, -2.0 * zeta * w, w * w], [0.0, 0.0, 0.0]])
            e = expm(m * h)  # [delta, delta', c] over one period, c held
            self.ad, self.bd = e[:2, :2], e[:2, 2]
        self.xi = np.zeros(2)
        self.prev = 0.0

    @classmethod
    def of_law(cls, p, h):
        """The actuator the laws assume (``model.actuator``); None for an ideal one."""
        kind = p["model.actuator"]
        return None if kind == "none" else cls(p, h, "model." if kind == "custom" else "")

    def fly(self, u):
        c = u
        if self.line:
            c = self.line.pop(0)
            self.line.append(u)
        v = c
        if self.servo:
            nxt = self.ad @ self.xi + self.bd * c
            v = nxt[0]
        if self.step_max > 0.0:
            v = min(max(v, self.prev - self.step_max), self.prev + self.step_max)
        if self.limit > 0.0:
            v = min(max(v, -self.limit), self.limit)
        if self.servo:
            vel = nxt[1] if self.rate == 0.0 else min(max(nxt[1], -self.rate), self.rate)
            if self.limit > 0.0 and v != nxt[0] and abs(v) >= self.limit:
                vel = 0.0
            self.xi = np.array([v, vel])
        self.prev = v
        return v


class ReferenceIndi:
    """The increment of docs/design.md section 2.5 (and hfv_control/core/indi.py's docstring),
    written from the text: ``u_k = u_f,k + (nu_k - qdot_f,k) / B0[1]``, ``qdot_f`` and ``u_f``
    the measured pitch acceleration and the previous input through the same first-order filter
    ``a = h / (tau + h)``, started at the first samples (``u_{-1} = 0``); no filter (tau = 0):
    ``u_f,k = u_{k-1}``, ``qdot_f,k = qdot_meas,k``. ``u_{k-1}`` is what :meth:`step` is given
    (the elevator flown, or the law's model of it), else the last command."""

    def __init__(self, p, b0, h):
        self.wt, self.wq = p["cascade.w_theta"], p["cascade.w_q"]
        self.b1 = b0[1]
        tau = p["indi.filter_tau_s"]
        self.a = h / (tau + h) if tau > 0.0 else None
        self.u_prev = 0.0
        self.qf = self.uf = None
        #: nu of the last step
        self.nu = None

    def step(self, x, r, dhat, delta, qdot, before=None):
        if before is not None:
            self.u_prev = before
        self.nu = pitch_acceleration_command(x, r, dhat, delta, self.wt, self.wq)
        if self.a is None or self.qf is None:
            self.qf, self.uf = qdot, self.u_prev
        else:
            self.qf = self.qf + self.a * (qdot - self.qf)
            self.uf = self.uf + self.a * (self.u_prev - self.uf)
        u = self.uf + (self.nu - self.qf) / self.b1
        self.u_prev = u
        return u


MASK64 = (1 << 64) - 1


def splitmix64(z):
    """splitmix64's output for the state ``z`` (Steele, Lea and Flood, OOPSLA 2014; Vigna's
    C reference, prng.di.unimi.it/splitmix64.c): the state advanced by the golden gamma, then
    the two xor-shift-multiply rounds and a final xor-shift, in 64-bit unsigned arithmetic."""
    z = (z + 0x9E3779B97F4A7C15) & MASK64
    z = ((z ^ (z >> 30)) * 0xBF58476D1CE4E5B9) & MASK64
    z = ((z ^ (z >> 27)) * 0x94D049BB133111EB) & MASK64
    return z ^ (z >> 31)


def noise_key(seed):
    """The sensor noise's key of run ``seed`` (hfv_plant/sensors.py: its own stream, not the
    inertia draw's): ``seed`` times the golden gamma plus a fixed odd offset, modulo 2^64."""
    return (seed * 0x9E3779B97F4A7C15 + 0x5EED5E0500000001) & MASK64


def gauss(key, k, channel):
    """The standard normal draw of (key, step ``k``, ``channel``) (docs/design.md section 3.1):
    the hash of the key and the counter ``8 k + channel`` gives a base, splitmix64 of the base and
    of the base + 1 two uniform doubles from their top 53 bits (the first in (0, 1], the second in
    [0, 1)), and Box-Muller's cosine branch turns them into a normal."""
    base = splitmix64(key ^ splitmix64((8 * k + channel) & MASK64))
    u1 = ((splitmix64(base) >> 11) + 1) / 2.0 ** 53
    u2 = (splitmix64((base + 1) & MASK64) >> 11) / 2.0 ** 53
    return math.sqrt(-2.0 * math.log(u1)) * math.cos(2.0 * math.pi * u2)


class ReferenceSensors:
    """What the sensors give (docs/design.md section 3.1), written from the spec: at step ``k``
    ``y_k = x_{k-m} + b + std * w_k`` per channel and ``qdot_{k-mq} + std_q * w_q,k`` (``x_0``,
    ``qdot_0`` before there is a delayed one), ``w`` the draws :func:`gauss` of channels 0-2
    and 3. :meth:`measure` is called once a step, from step 0."""

    def __init__(self, p):
        self.std, self.bias = list(p["sensor.noise_std"]), list(p["sensor.bias"])
        self.delay, self.qstd, self.qdelay = p["sensor.delay_steps"], p["sensor.qdot_noise_std"], \
            p["sensor.qdot_delay_steps"]
        self.key = noise_key(p["seed"])
        self.xs, self.qs = [], []

    def measure(self, k, x, qdot):
        self.xs.append(np.array(x, float))
        self.qs.append(float(qdot))
        old = self.xs[max(k - self.delay, 0)]
        y = np.array([old[i] + self.bias[i] + (self.std[i] * gauss(self.key, k, i) if self.std[i] else 0.0)
                      for i in range(3)])
        q = self.qs[max(k - self.qdelay, 0)]
        return y, q + (self.qstd * gauss(self.key, k, 3) if self.qstd else 0.0)


def reference_run(p, n_steps):
    """docs/design.md section 3 literally, one run, for every law of section 2.

    Supports disturbance.profile paper/none (no phases), both observer forms, tanh, the
    elevator actuator (:class:`ReferenceActuator`: the plant's, and the one the laws assume,
    which the observer integrates with, the reference model is hedged with and INDI may
    increment from), the leakage (sigma- and e-modification), INDI (:class:`ReferenceIndi`,
    every ``indi.u_source``) and the sensors (:class:`ReferenceSensors`: delays, bias, noise).
    Returns dict of arrays x (n+1,3), x_meas, u, dhat, theta1, theta2, xm, and u_applied (n,).
    Row k holds x_k, y_k, u_k, dhat_k and the adaptive state u_k was computed with (Theta_k,
    xm_k), which is the convention of the core's time series and of hfv/adaptation; row k of
    u_applied the elevator flown over period k.
    """
    law = p["law"]
    inversion = {"paper_literal": "paper_literal", "indi": "indi", "indi_observer": "indi"}.get(law, "cascade")
    adaptive = law in ("adaptive", "hybrid", "paper_literal")
    observer = law in ("hybrid", "paper_literal", "indi_observer")
    r_ = np.radians([p["alpha_c_deg"], p["q_c_deg_s"], p["theta_c_deg"]])
    rng_r = np.random.default_rng(p["seed"]).random()
    iy = p["vehicle.iy0_kg_m2"] * (p["iy_ratio"] if p["iy_ratio"] > 0 else 1 + p["delta_iy"] * (2 * rng_r - 1))
    mu_ide = math.radians(p["vehicle.mu_ide_deg"])
    a, b = spec_ab(p, mu_ide + math.radians(p["delta_mu_deg"]), iy)
    a0, b0 = spec_ab(p, mu_ide)
    h_ns = int(round(1e9 / p["control_rate_hz"]))
    h = h_ns * 1e-9
    tau = p["cascade.dhat_dot_tau_steps"] * h
    wt, wq = p["cascade.w_theta"], p["cascade.w_q"]
    k = p["literal.k"]
    phi, eps, form = np.array(p["observer.phi"]), p["observer.eps"], p["observer.form"]
    r1, r2 = np.array(p["adaptive.r1"]), p["adaptive.r2"]
    t1max = np.array(p["adaptive.theta1_max"])
    leak, emod = p["adaptive.sigma"], p["adaptive.emod"]
    plant_actuator = ReferenceActuator(p, h)
    model = ReferenceActuator.of_law(p, h)
    indi = ReferenceIndi(p, b0, h) if inversion == "indi" else None
    sensors = ReferenceSensors(p)
    if inversion == "paper_literal":
        def u_ndi(xx, dh, de):
            return literal_u(xx, r_, dh, a0, b0, k)
        am = None
    else:  # (the INDI laws do not adapt: neither is used for them)
        def u_ndi(xx, dh, de):
            return cascade_u(xx, r_, dh, de, a0, b0, wt, wq)
        # nominal closed loop: A0 + B0 * d u_ndi / dx
        am = a0 + np.outer(b0, [(u_ndi(e, np.zeros(3), np.zeros(3)) - u_ndi(np.zeros(3), np.zeros(3), np.zeros(3)))
                                for e in np.eye(3)])
    source = p["adaptive.p_source"]
    if source == "auto":
        source = "paper" if inversion == "paper_literal" else "lyapunov"
    pm = np.diag([15.0, 2.0, 0.0]) if source == "paper" else (lyapunov_kron(am, p["adaptive.q0"]) if adaptive else None)
    profile = p["disturbance.profile"]
    scale = p["disturbance_scale"] if (profile == "paper" and p["disturbance.enabled"]) else 0.0

    x = np.array(p["x0"], float)
    th1, th2 = np.zeros(3), 1.0
    dhat_prev, delta = np.zeros(3), np.zeros(3)
    u_flown, u_model, d_held = 0.0, 0.0, np.zeros(3)  # over the period before t_0: nothing
    out = {key: [] for key in ("x", "x_meas", "u", "dhat", "theta1", "theta2", "xm", "u_applied")}
    for kk in range(n_steps + 1):
        t = kk * h_ns * 1e-9
        # what a rate sensor reads at t_k: the truth's qdot with the last period's inputs held
        y, qdot = sensors.measure(kk, x, a[1] @ x + b[1] * u_flown + d_held[1])
        if kk == 0:  # the observer and the reference model start at the first measurement
            z, xm = y.copy(), y.copy()
        if observer:
            s = y - z
            ups = -phi * np.tanh(s / eps)
            dhat = -ups if form == "standard" else -(ups + a0 @ y)
        else:
            dhat = np.zeros(3)
        delta = dhat_derivative(delta, dhat, dhat_prev, h, tau)
        dhat_prev = dhat
        th1_k, th2_k, xm_k = th1, th2, xm
        if indi is not None:
            before = {"flown": u_flown, "model": u_model, "command": None}[p["indi.u_source"]]
            u = indi.step(y, r_, dhat, delta, qdot, before)
        else:
            un = u_ndi(y, dhat, delta)
            if adaptive:
                u = th2 * un + th1 @ y
                e1 = xm - y
                sigma = b0 @ pm @ e1
                th1 = np.clip(th1 + h * (sigma * y * r1 - (leak + emod * abs(sigma) * r1) * th1), -t1max, t1max)
                th2 = min(max(th2 + h * (r2 * sigma * un - (leak + emod * abs(sigma) * r2) * (th2 - 1.0)),
                              p["adaptive.theta2_min"]), p["adaptive.theta2_max"])
            else:
                u = un
        u_model = u if model is None else model.fly(u)  # what the law assumes is flown
        if adaptive:
            hedge = u - u_model if p["adaptive.hedging"] else 0.0
            xm_next = xm + h * (a0 @ xm + b0 * (u_ndi(xm, dhat, delta) - hedge) + dhat)
        else:
            xm_next = xm
        out["x"].append(x)
        out["x_meas"].append(y)
        out["u"].append(u)
        out["dhat"].append(dhat)
        out["theta1"].append(th1_k)
        out["theta2"].append(th2_k)
        out["xm"].append(xm_k)
        xm = xm_next
        if observer:
            zdot = b0 * u_model - ups + (a0 @ y if form == "standard" else 0.0)
            z = z + h * zdot
        if kk == n_steps:  # the last command is recorded, never flown
            break
        d = paper_disturbance(t, scale)
        n_sub = p["physics_substeps"]
        u_flown = plant_actuator.fly(u)
        out["u_applied"].append(u_flown)
        x = rk4(lambda xx: a @ xx + b * u_flown + d, x, h / n_sub, n_sub)
        d_held = d
    return {key: np.array(v) for key, v in out.items()}
