"""One control step, compiled (numba): the only implementation of the step's arithmetic.

The plant side (the disturbance, the elevator actuator, the truth's RK4 step, what the sensors
measure, the tracking metrics), the control side (the sliding-mode observer, the filtered
derivative of the estimate, the affine inversions, MRAC, INDI) and whole flights that chain
them in the order of the discrete scheme (docs/design.md). The nodes and the offline tools
reach these through the Python classes of :mod:`hfv_plant` and :mod:`hfv_control`, which hold
the states and call the per-run functions (or their ``*_batch`` loops); the offline simulator
and the Monte Carlo campaign call :func:`fly_serial` / :func:`fly_parallel`. So a lockstep ROS
flight, an offline flight and a campaign's run do the same arithmetic in the same order.

Everything is in this one file on purpose: numba's cache (``cache=True``) revalidates a
compiled function by its own source file only, so a kernel calling another file's kernel
could load a stale build after that file changed. The cache lives next to this file
(``__pycache__``) or, where that is not writable (an installed package), in numba's user cache
(``NUMBA_CACHE_DIR``, else ``~/.cache/numba``).

Configurations are flat float arrays whose layouts are the constants below (numba reads module
constants at compile time); per-run states are arrays updated in place. A whole flight takes
its arguments packed likewise: the flight (``F_*``), per run its plant (``P_*``), its
configurations (``RUN_*``) and noise key, the law (``L_*``), the records (``REC_*``). The per-step functions
are ``inline="always"``: called through numba's calling convention, their array arguments
cost reference counting on every call, several times the arithmetic of a step.

No kernel but the threaded campaign allocates: the callers hand in every state and every
scratch array (a run's is :func:`fly_one`'s ``w``, whose length it checks with the function
the callers size it with, :func:`scratch_layout`, as it checks every packed array's, since
nothing below is bounds-checked). So every function but :func:`fly_parallel` (whose ``prange`` needs
numba's runtime, and which makes two empty placeholders a call) is compiled without numba's
reference-counting runtime (``_nrt=False``; the AOT build likewise): even inlined, each array
a function body names is counted in and out with atomic operations through calls. A one-off
measurement here: an empty actuator step in a loop cost 44 ns with it, 5.5 ns without; the
bench compares the whole one-run loop with a twin compiled with it (``bench/montecarlo.py``).
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit, prange


# =================================== the plant side ===================================

# --- disturbance: d_i(t) = scale [t >= start] (bias_i + amp_i sin(omega_i t + phase_i)) ------------
D_ON, D_START, D_SCALE, D_BIAS, D_AMP, D_OMEGA, D_PHASE = 0, 1, 2, 3, 6, 9, 12
D_SIZE = 15


@njit(cache=True, inline="always", error_model="numpy", _nrt=False)
def disturbance(cfg, t, out):
    """``out[:] = d(t)`` for one run (zeros when off, before ``start`` or with scale 0)."""
    if cfg[D_ON] == 0.0 or t < cfg[D_START] or cfg[D_SCALE] == 0.0:
        out[0] = 0.0
        out[1] = 0.0
        out[2] = 0.0
        return
    s = cfg[D_SCALE]
    for i in range(3):
        out[i] = s * (cfg[D_BIAS + i] + cfg[D_AMP + i] * math.sin(cfg[D_OMEGA + i] * t + cfg[D_PHASE + i]))


@njit(cache=True, error_model="numpy", _nrt=False)
def disturbance_batch(cfgs, t, out):
    for n in range(cfgs.shape[0]):
        disturbance(cfgs[n], t, out[n])


# --- the truth's step over one period: x+ = Phi x + Gamma (B u + d) --------------------------------

@njit(cache=True, inline="always", error_model="numpy")
def linear_map(phi_t, gamma_t, x, w0, w1, w2, out):
    """``out = x Phi^T + w Gamma^T``: one period of RK4 as its exact linear map (``phi_t``,
    ``gamma_t``: the transposed matrices of :class:`hfv_plant.integrate.LinearRK4`)."""
    for j in range(3):
        out[j] = (x[0] * phi_t[0, j] + x[1] * phi_t[1, j] + x[2] * phi_t[2, j]) \
            + (w0 * gamma_t[0, j] + w1 * gamma_t[1, j] + w2 * gamma_t[2, j])


@njit(cache=True, inline="always", error_model="numpy")
def plant_step(phi_t, gamma_t, b, x, u, d, out):
    """The truth over one period, ``u`` and ``d`` held: ``w = B u + d``, then the RK4 map."""
    linear_map(phi_t, gamma_t, x, u * b[0] + d[0], u * b[1] + d[1], u * b[2] + d[2], out)


@njit(cache=True, error_model="numpy", _nrt=False)
def plant_step_batch(phi_t, gamma_t, b, x, u, d, out):
    """Per run ``n``: its own ``phi_t[n]``, ``gamma_t[n]``, ``b[n]`` (stacks, possibly broadcast)."""
    for n in range(x.shape[0]):
        plant_step(phi_t[n], gamma_t[n], b[n], x[n], u[n], d[n], out[n])


@njit(cache=True, error_model="numpy", _nrt=False)
def linear_map_batch(phi_t, gamma_t, x, w, out):
    for n in range(x.shape[0]):
        linear_map(phi_t[n], gamma_t[n], x[n], w[n, 0], w[n, 1], w[n, 2], out[n])


@njit(cache=True, inline="always", error_model="numpy")
def rate(a, b, x, u, d, i):
    """``xdot[i] = A[i] x + B[i] u + d[i]`` (with the input and the disturbance held)."""
    return (a[i, 0] * x[0] + a[i, 1] * x[1] + a[i, 2] * x[2]) + u * b[i] + d[i]


@njit(cache=True, inline="always", error_model="numpy")
def qdot(a, b, x, u_held, d_held):
    """The true pitch acceleration: what a rate sensor measures at ``t_k`` with the input and
    the disturbance held over the last period."""
    return rate(a, b, x, u_held, d_held, 1)


#: Outputs: alphadot, alpha, q, theta, qdot, mu, Nys (hfv_plant.model.OUTPUT_LABELS).
@njit(cache=True, inline="always", error_model="numpy")
def outputs(a, b, v_over_g, l_over_g, x, u, d, out):
    alphadot = rate(a, b, x, u, d, 0)
    qd = rate(a, b, x, u, d, 1)
    out[0] = alphadot
    out[1] = x[0]
    out[2] = x[1]
    out[3] = x[2]
    out[4] = qd
    out[5] = x[2] - x[0]
    out[6] = v_over_g * (x[1] - alphadot) + l_over_g * qd


@njit(cache=True, error_model="numpy", _nrt=False)
def outputs_batch(a, b, v_over_g, l_over_g, x, u, d, out):
    for n in range(x.shape[0]):
        outputs(a[n], b[n], v_over_g, l_over_g, x[n], u[n], d[n], out[n])


# --- the elevator actuator -------------------------------------------------------------------------
#: cfg: position limit (rad, 0 = off), rate limit per period (rad, 0 = off), transport delay
#: (periods), servo on (0/1), the servo's exact one-period map Ad (2x2, row-major) and Bd (2),
#: the servo's rate bound (rad/s, 0 = none).
A_LIMIT, A_STEP, A_DELAY, A_SERVO, A_AD, A_BD, A_RATE = 0, 1, 2, 3, 4, 8, 10
A_SIZE = 11
#: state: the elevator flown over the last period, the servo's position and rate, the next slot
#: of the delay line, the delay line (``delay`` commands).
S_PREV, S_POS, S_VEL, S_IDX, S_FIFO = 0, 1, 2, 3, 4


@njit(cache=True, inline="always", error_model="numpy")
def actuator_state_len(cfg):
    """The length of the state of the actuator ``cfg``: the fixed part and a slot a period of delay."""
    return S_FIFO + int(cfg[A_DELAY])


@njit(cache=True, error_model="numpy", _nrt=False)
def actuator_state_sizes(cfgs, out):
    """``out[n]``: the state length of actuator ``cfgs[n]`` (what ``hfv_kernels.actuator_state_size``
    sizes states with)."""
    for n in range(cfgs.shape[0]):
        out[n] = actuator_state_len(cfgs[n])


@njit(cache=True, inline="always", error_model="numpy")
def actuator(cfg, u, u_prev):
    """The limits alone: the elevator flown for ``u`` after ``u_prev`` was flown, the rate limit
    (at most ``step`` from the last), then the deflection limit."""
    v = u
    step = cfg[A_STEP]
    if step > 0.0:
        v = min(max(v, u_prev - step), u_prev + step)
    lim = cfg[A_LIMIT]
    if lim > 0.0:
        v = min(max(v, -lim), lim)
    return v


@njit(cache=True, inline="always", error_model="numpy")
def actuator_step(cfg, st, u):
    """The whole actuator over one period, command ``u`` in: the delay line gives the command of
    ``delay`` periods ago (0 before), the second-order servo moves towards it (the elevator
    flown over the period is its position at the period's end: with bandwidth -> infinity, the
    command itself), the limits bound it; returns the elevator flown."""
    n = int(cfg[A_DELAY])
    c = u
    if n > 0:
        i = int(st[S_IDX])
        c = st[S_FIFO + i]
        st[S_FIFO + i] = u
        st[S_IDX] = (i + 1) % n
    prev = st[S_PREV]
    if cfg[A_SERVO] != 0.0:
        pos = cfg[A_AD] * st[S_POS] + cfg[A_AD + 1] * st[S_VEL] + cfg[A_BD] * c
        vel = cfg[A_AD + 2] * st[S_POS] + cfg[A_AD + 3] * st[S_VEL] + cfg[A_BD + 1] * c
        v = actuator(cfg, pos, prev)
        rate = cfg[A_RATE]
        if rate > 0.0:
            vel = min(max(vel, -rate), rate)
        if v != pos and cfg[A_LIMIT] > 0.0 and abs(v) >= cfg[A_LIMIT]:
            vel = 0.0  # against the stop
        st[S_POS] = v
        st[S_VEL] = vel
    else:
        v = actuator(cfg, c, prev)
    st[S_PREV] = v
    return v


@njit(cache=True, error_model="numpy", _nrt=False)
def actuator_batch(cfg, u, u_prev, out):
    for n in range(u.shape[0]):
        out[n] = actuator(cfg, u[n], u_prev[n])


@njit(cache=True, error_model="numpy", _nrt=False)
def actuator_step_batch(cfg, st, u, out):
    for n in range(u.shape[0]):
        out[n] = actuator_step(cfg, st[n], u[n])


# --- the sensors -------------------------------------------------------------------------------------
#: cfg: any model on (0/1), white-noise std of alpha, q, theta (3), bias (3), delay (periods),
#: qdot's noise std, qdot's delay
N_ON, N_STD, N_BIAS, N_DELAY, N_QSTD, N_QDELAY = 0, 1, 4, 7, 8, 9
N_SIZE = 10
#: state: the next slot of the history rings, then the last delay + 1 true states (3 each), then
#: the last qdot-delay + 1 true qdots (sensor_state_len)
N_IDX = 0
N_HIST = 1


@njit(cache=True, inline="always", error_model="numpy")
def sensor_state_len(cfg):
    """The length of the state of the sensors ``cfg``: the ring index, the delay + 1 states, the
    qdot-delay + 1 qdots."""
    return N_HIST + 3 * (int(cfg[N_DELAY]) + 1) + int(cfg[N_QDELAY]) + 1


@njit(cache=True, error_model="numpy", _nrt=False)
def sensor_state_sizes(cfgs, out):
    """``out[n]``: the state length of sensors ``cfgs[n]`` (what ``hfv_kernels.sensor_state_size``
    sizes states with)."""
    for n in range(cfgs.shape[0]):
        out[n] = sensor_state_len(cfgs[n])


@njit(cache=True, inline="always", error_model="numpy")
def _mix(z):
    """splitmix64: a 64-bit counter to 64 well-mixed bits."""
    z = z + np.uint64(0x9E3779B97F4A7C15)
    z = (z ^ (z >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
    z = (z ^ (z >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
    return z ^ (z >> np.uint64(31))


@njit(cache=True, inline="always", error_model="numpy")
def gauss(key, k, channel):
    """A standard normal draw addressed by (the run's key, step ``k``, ``channel``): the same
    number wherever it is computed (the plant node, the offline flight, a campaign's thread)."""
    base = _mix(key ^ _mix(np.uint64(k) * np.uint64(8) + np.uint64(channel)))
    u1 = (float(_mix(base) >> np.uint64(11)) + 1.0) * (1.0 / 9007199254740992.0)  # (0, 1]
    u2 = float(_mix(base + np.uint64(1)) >> np.uint64(11)) * (1.0 / 9007199254740992.0)
    return math.sqrt(-2.0 * math.log(u1)) * math.cos(2.0 * math.pi * u2)


@njit(cache=True, inline="always", error_model="numpy")
def sense(cfg, st, key, k, x, qd, out):
    """What the sensors give at step ``k`` for the true state ``x`` and pitch acceleration
    ``qd``: ``out = x_{k-n} + bias + std * w_k`` (the state of ``n`` periods ago, ``x_0`` before
    there is one), and returns ``qdot_{k-m} + std_q * w_q,k``. Exact pass-through when every
    model is off."""
    if cfg[N_ON] == 0.0:
        out[0], out[1], out[2] = x[0], x[1], x[2]
        return qd
    n = int(cfg[N_DELAY])
    m = int(cfg[N_QDELAY])
    slot = int(st[N_IDX])
    qbase = N_HIST + 3 * (n + 1)
    if k == 0:  # the history before t_0 is x_0 (and qdot_0)
        for j in range(n + 1):
            for i in range(3):
                st[N_HIST + 3 * j + i] = x[i]
        for j in range(m + 1):
            st[qbase + j] = qd
    for i in range(3):
        st[N_HIST + 3 * (slot % (n + 1)) + i] = x[i]
    st[qbase + slot % (m + 1)] = qd
    old = (slot + 1) % (n + 1)  # the oldest of the n + 1 states held: x_{k-n}
    for i in range(3):
        v = st[N_HIST + 3 * old + i]
        if cfg[N_BIAS + i] != 0.0:
            v = v + cfg[N_BIAS + i]
        if cfg[N_STD + i] != 0.0:
            v = v + cfg[N_STD + i] * gauss(key, k, i)
        out[i] = v
    q = st[qbase + (slot + 1) % (m + 1)]
    if cfg[N_QSTD] != 0.0:
        q = q + cfg[N_QSTD] * gauss(key, k, 3)
    st[N_IDX] = slot + 1
    return q


@njit(cache=True, error_model="numpy", _nrt=False)
def sense_batch(cfg, st, keys, k, x, qd, out, qout):
    for n in range(x.shape[0]):
        qout[n] = sense(cfg, st[n], keys[n], k, x[n], qd[n], out[n])


# --- tracking metrics, streaming (one sample at a time, constant memory) ---------------------------
#: state: r, band, window start, n, y0, step, threshold, finite, outside at the last sample,
#: an outside sample since the last inside one, t after the last outside sample, ever outside,
#: ess, max of e * sign(step), when the channel departed (NaN: it has not)
T_R, T_BAND, T_WSTART, T_N, T_Y0, T_STEP, T_THR, T_FINITE, T_OUT, T_PENDING, T_TAFTER, T_EVER, T_ESS, T_OVMAX, \
    T_DEPARTED = range(15)
T_SIZE = 15
#: results of a channel: settled (1, 0, or -1: a regulation channel, no step), ts, ess, ov (NaN:
#: none), step, when it departed (NaN: it did not)
R_SETTLED, R_TS, R_ESS, R_OV, R_STEP, R_DEPARTED = range(6)
TRACK_SIZE = 6
SETTLED, NOT_SETTLED, NO_STEP = 1.0, 0.0, -1.0
#: A channel has *departed* from the first sample whose error exceeds this (rad; rad/s for q) or
#: that is not finite: every table says "diverged" of it, a campaign counts it apart, the plant
#: ends the flight there (hfv_plant.metrics).
DEPARTED_RAD = 1.0


@njit(cache=True, inline="always", error_model="numpy")
def track_init(st, r, band_pct, window_start):
    """Start the metrics of one channel tracking ``r``; samples at ``t >= window_start`` are the
    steady-state window (the last ``window_s`` of the run)."""
    st[:] = 0.0
    st[T_R] = r
    st[T_BAND] = band_pct
    st[T_WSTART] = window_start
    st[T_FINITE] = 1.0
    st[T_OVMAX] = -math.inf
    st[T_DEPARTED] = math.nan


@njit(cache=True, inline="always", error_model="numpy")
def track(st, t, y):
    """One sample ``y(t)``."""
    if not math.isfinite(y):
        st[T_FINITE] = 0.0
    e = y - st[T_R]
    if not abs(e) <= DEPARTED_RAD and math.isnan(st[T_DEPARTED]):  # NaN compares False: departed too
        st[T_DEPARTED] = t
    if st[T_N] == 0.0:
        st[T_Y0] = y
        st[T_STEP] = st[T_R] - y
        st[T_THR] = st[T_BAND] / 100.0 * abs(st[T_STEP])
        st[T_TAFTER] = t
    st[T_N] += 1.0
    if t >= st[T_WSTART] and abs(e) > st[T_ESS]:
        st[T_ESS] = abs(e)
    signed = e if st[T_STEP] >= 0.0 else -e
    if signed > st[T_OVMAX]:
        st[T_OVMAX] = signed
    outside = abs(e) > st[T_THR]
    if outside:
        st[T_PENDING] = 1.0
        st[T_EVER] = 1.0
    elif st[T_PENDING] != 0.0:
        st[T_TAFTER] = t
        st[T_PENDING] = 0.0
    st[T_OUT] = 1.0 if outside else 0.0


@njit(cache=True, inline="always", error_model="numpy")
def track_result(st, out):
    """``out[:TRACK_SIZE] = [settled, ts, ess, ov, step, departed]`` (see :data:`SETTLED` and
    :data:`DEPARTED_RAD`; NaN where there is no value):
    ts is the first time after which the error stays within the band, ess the largest error
    in the window, ov the overshoot beyond the command in % of the step; a diverged channel
    (a non-finite sample) is not settled and has no ess. Settled means within the band over
    the whole window (ess within it), not only at the last sample: a channel that limit-cycles
    through the band, or enters it in the window, is not settled."""
    step = st[T_STEP]
    out[R_STEP] = step
    out[R_DEPARTED] = st[T_DEPARTED]
    nan = math.nan
    if st[T_FINITE] == 0.0:
        out[R_SETTLED], out[R_TS], out[R_ESS], out[R_OV] = NOT_SETTLED, nan, nan, nan
        return
    out[R_ESS] = st[T_ESS]
    if abs(step) <= 1e-12:
        out[R_SETTLED], out[R_TS], out[R_OV] = NO_STEP, nan, nan
        return
    if st[T_OUT] != 0.0 or st[T_ESS] > st[T_THR]:
        out[R_SETTLED], out[R_TS] = NOT_SETTLED, nan
    else:
        out[R_SETTLED], out[R_TS] = SETTLED, st[T_TAFTER]
    out[R_OV] = max(0.0, st[T_OVMAX] / abs(step) * 100.0)


@njit(cache=True, error_model="numpy", _nrt=False)
def track_series(t, y, r, band_pct, window_s, st, out):
    """The metrics of a whole series (the streaming functions over it; ``st``: T_SIZE values of
    scratch)."""
    track_init(st, r, band_pct, t[t.shape[0] - 1] - window_s)
    for k in range(t.shape[0]):
        track(st, t[k], y[k])
    track_result(st, out)


# =================================== the control side ===================================

# --- the sliding-mode observer ----------------------------------------------------------------------
#: cfg: A0^T (9, row-major), B0 (3), phi (3), eps, h, form (0 standard, 1 paper), switching (0 tanh, 1 sign)
O_A0T, O_B0, O_PHI, O_EPS, O_H, O_FORM, O_SIGN = 0, 9, 12, 15, 16, 17, 18
O_SIZE = 19


@njit(cache=True, inline="always", error_model="numpy")
def _dot_a0t(cfg, base, x, j):
    """``(x . A0^T)[j]`` with ``A0^T`` stored row-major at ``cfg[base:]``."""
    return x[0] * cfg[base + j] + x[1] * cfg[base + 3 + j] + x[2] * cfg[base + 6 + j]


@njit(cache=True, inline="always", error_model="numpy")
def observer_estimate(cfg, z, ups, x, dhat):
    """Step 1: ``s = x - z``, ``ups = -phi tanh(s / eps)`` (or ``sign``), ``dhat`` from it."""
    for i in range(3):
        s = x[i] - z[i]
        if cfg[O_SIGN] == 0.0:
            ups[i] = -cfg[O_PHI + i] * math.tanh(s / cfg[O_EPS])
        else:
            ups[i] = -cfg[O_PHI + i] * (1.0 if s > 0.0 else (-1.0 if s < 0.0 else 0.0))
    for i in range(3):
        if cfg[O_FORM] == 0.0:
            dhat[i] = -ups[i]
        else:
            dhat[i] = -(ups[i] + _dot_a0t(cfg, O_A0T, x, i))


@njit(cache=True, inline="always", error_model="numpy")
def observer_update(cfg, z, ups, x, u):
    """Step 3: ``z += h (B0 u - ups [+ A0 x])`` with ``u`` the elevator flown."""
    for i in range(3):
        zdot = u * cfg[O_B0 + i] - ups[i]
        if cfg[O_FORM] == 0.0:
            zdot = zdot + _dot_a0t(cfg, O_A0T, x, i)
        z[i] = z[i] + cfg[O_H] * zdot


@njit(cache=True, error_model="numpy", _nrt=False)
def observer_estimate_batch(cfg, z, ups, x, dhat):
    for n in range(x.shape[0]):
        observer_estimate(cfg, z[n], ups[n], x[n], dhat[n])


@njit(cache=True, error_model="numpy", _nrt=False)
def observer_update_batch(cfg, z, ups, x, u):
    for n in range(x.shape[0]):
        observer_update(cfg, z[n], ups[n], x[n], u[n])


# --- the filtered derivative of the estimate ---------------------------------------------------------

@njit(cache=True, inline="always", error_model="numpy")
def dhat_rate(gain, h, delta, dhat_prev, dhat):
    """``delta += gain ((dhat - dhat_prev) / h - delta)``; ``dhat_prev = dhat``."""
    for i in range(3):
        delta[i] = delta[i] + gain * ((dhat[i] - dhat_prev[i]) / h - delta[i])
        dhat_prev[i] = dhat[i]


@njit(cache=True, error_model="numpy", _nrt=False)
def dhat_rate_batch(gain, h, delta, dhat_prev, dhat):
    for n in range(dhat.shape[0]):
        dhat_rate(gain, h, delta[n], dhat_prev[n], dhat[n])


# --- affine inversions: u_ndi = x.kx + dhat.kd + delta.kdelta + r.kr ------------------------------------
#: k: the gain vectors kx, kr, kd, kdelta one after another (a flat row, so that a flight's law
#: row holds them too).
G_X, G_R, G_D, G_DELTA = 0, 3, 6, 9
G_SIZE = 12


@njit(cache=True, inline="always", error_model="numpy")
def _dot3(a, k, at):
    """``a . k[at:at + 3]``."""
    return a[0] * k[at] + a[1] * k[at + 1] + a[2] * k[at + 2]


@njit(cache=True, inline="always", error_model="numpy")
def affine(k, x, r, dhat, delta):
    return ((_dot3(x, k, G_X) + _dot3(dhat, k, G_D)) + _dot3(delta, k, G_DELTA)) + _dot3(r, k, G_R)


@njit(cache=True, error_model="numpy", _nrt=False)
def affine_batch(k, x, r, dhat, delta, out):
    """``k`` (G_SIZE,); ``r`` (N, 3): one command per run (broadcast by the caller)."""
    for n in range(x.shape[0]):
        out[n] = affine(k, x[n], r[n], dhat[n], delta[n])


# --- MRAC ---------------------------------------------------------------------------------------------
#: cfg: A0^T (9), B0 (3), P B0 (3), r1 (3), r2, theta2 min, theta2 max, the bound of each |theta1_i| (3),
#: h, the sigma-modification rate (1/s), the e-modification gain, hedging on (0/1)
M_A0T, M_B0, M_PB, M_R1, M_R2, M_LO, M_HI, M_T1MAX, M_H, M_SIGMA, M_EMOD, M_HEDGE = \
    0, 9, 12, 15, 18, 19, 20, 21, 24, 25, 26, 27
M_SIZE = 28


@njit(cache=True, inline="always", error_model="numpy")
def mrac_control(theta1, theta2, x, u_ndi):
    """``u = Theta2 u_ndi + Theta1 . x``."""
    return theta2 * u_ndi + (theta1[0] * x[0] + theta1[1] * x[1] + theta1[2] * x[2])


@njit(cache=True, inline="always", error_model="numpy")
def mrac_update(cfg, theta1, theta2, xm, x, u_ndi, u_ndi_m, dhat):
    """Euler step of Theta (then the projection) and of the reference model; returns Theta2.

    With ``s = B0^T P e1``, the leakage ``l = sigma + emod |s| R`` pulls Theta1 toward 0 and
    Theta2 toward 1: ``Theta1_i += h (s x_i R1_i - l_i Theta1_i)``, ``Theta2 += h (R2 s u_ndi -
    l_2 (Theta2 - 1))``. Without leakage (both gains 0) the leakage terms are not computed, so
    the arithmetic is the unmodified law's."""
    h = cfg[M_H]
    sigma = (xm[0] - x[0]) * cfg[M_PB] + (xm[1] - x[1]) * cfg[M_PB + 1] + (xm[2] - x[2]) * cfg[M_PB + 2]
    hs = h * sigma
    leak, emod = cfg[M_SIGMA], cfg[M_EMOD]
    leaky = leak != 0.0 or emod != 0.0
    for i in range(3):
        t1 = theta1[i] + hs * x[i] * cfg[M_R1 + i]
        if leaky:
            t1 = t1 - h * (leak + emod * abs(sigma) * cfg[M_R1 + i]) * theta1[i]
        t1max = cfg[M_T1MAX + i]
        theta1[i] = min(max(t1, -t1max), t1max)
    t2 = theta2 + (h * cfg[M_R2]) * sigma * u_ndi
    if leaky:
        t2 = t2 - h * (leak + emod * abs(sigma) * cfg[M_R2]) * (theta2 - 1.0)
    theta2 = min(max(t2, cfg[M_LO]), cfg[M_HI])
    x0, x1, x2 = xm[0], xm[1], xm[2]
    for i in range(3):
        xdot = (x0 * cfg[M_A0T + i] + x1 * cfg[M_A0T + 3 + i] + x2 * cfg[M_A0T + 6 + i]) \
            + u_ndi_m * cfg[M_B0 + i] + dhat[i]
        xm[i] = xm[i] + h * xdot
    return theta2


@njit(cache=True, inline="always", error_model="numpy")
def mrac_hedge(cfg, xm, u, u_model):
    """Pseudo-control hedging of the reference model's step just taken: ``xm -= h B0 (u -
    u_model)``, the part of the command ``u`` the law's actuator model says was not flown
    (``u_model``), so that the reference model is slowed as the vehicle is and the actuator's lag
    is not read as a parameter error. Nothing is done when ``cfg`` does not hedge (hedging off,
    or an ideal actuator model, where ``u_model`` is ``u``)."""
    if cfg[M_HEDGE] == 0.0:
        return
    hedge = cfg[M_H] * (u - u_model)
    for i in range(3):
        xm[i] = xm[i] - hedge * cfg[M_B0 + i]


@njit(cache=True, error_model="numpy", _nrt=False)
def mrac_control_batch(theta1, theta2, x, u_ndi, out):
    for n in range(x.shape[0]):
        out[n] = mrac_control(theta1[n], theta2[n], x[n], u_ndi[n])


@njit(cache=True, error_model="numpy", _nrt=False)
def mrac_update_batch(cfg, theta1, theta2, xm, x, u_ndi, u_ndi_m, dhat):
    for n in range(x.shape[0]):
        theta2[n] = mrac_update(cfg, theta1[n], theta2[n], xm[n], x[n], u_ndi[n], u_ndi_m[n], dhat[n])


@njit(cache=True, error_model="numpy", _nrt=False)
def mrac_hedge_batch(cfg, xm, u, u_model):
    for n in range(xm.shape[0]):
        mrac_hedge(cfg, xm[n], u[n], u_model[n])


# --- INDI ---------------------------------------------------------------------------------------------
#: state: u_prev, u_f, qdot_f, started (0/1), nu
I_UPREV, I_UF, I_QF, I_STARTED, I_NU = 0, 1, 2, 3, 4
I_SIZE = 5


@njit(cache=True, inline="always", error_model="numpy")
def indi_step(k, filter_gain, b0q, st, x, r, dhat, delta, qdot, u_prev, use_u_prev):
    """``u_k = u_f + (nu - qdot_f) / B0[1]`` with the synchronised filter on qdot and u_{k-1}
    (``u_prev`` when ``use_u_prev``: the elevator flown, else the last command)."""
    if use_u_prev:
        st[I_UPREV] = u_prev
    if st[I_STARTED] == 0.0 or filter_gain == 1.0:
        st[I_QF] = qdot
        st[I_UF] = st[I_UPREV]
        st[I_STARTED] = 1.0
    else:
        st[I_QF] = st[I_QF] + filter_gain * (qdot - st[I_QF])
        st[I_UF] = st[I_UF] + filter_gain * (st[I_UPREV] - st[I_UF])
    nu = affine(k, x, r, dhat, delta)
    st[I_NU] = nu
    u = st[I_UF] + (nu - st[I_QF]) / b0q
    st[I_UPREV] = u
    return u


@njit(cache=True, error_model="numpy", _nrt=False)
def indi_step_batch(k, filter_gain, b0q, st, x, r, dhat, delta, qdot, u_prev, use_u_prev, out):
    for n in range(x.shape[0]):
        out[n] = indi_step(k, filter_gain, b0q, st[n], x[n], r[n], dhat[n], delta[n], qdot[n], u_prev[n],
                           use_u_prev)


# =================================== whole flights ===================================
# A whole flight's arguments are a few packed arrays whose layouts are the constants below, like
# the configurations above: a field added to a flight, a run or a law is one more offset here,
# not one more argument of every loop (hfv_control.sim.flight packs them).

#: A flight (``flight``: what every run of a batch shares): the plant steps n, the period
#: (ns; both integers, exact in a float64), the start state x0 (3), the command r (3), the
#: metrics' band (% of the step) and steady-state window (s, ending with the run).
F_N, F_H_NS, F_X0, F_R, F_BAND, F_WINDOW = 0, 1, 2, 5, 8, 9
F_SIZE = 10

#: A run's truth plant (``plant``, rows of 3, so that each matrix is a (3, 3) view): the
#: transposed RK4 map of one period phi_t and gamma_t (linear_map), A and B.
P_PHI, P_GAMMA, P_A, P_B = 0, 3, 6, 9
P_ROWS = 10

#: A run's configurations (``run``): its disturbance (D_*), actuator (A_*) and sensors (N_*);
#: its noise key is the uint64 beside it (``key``), its plant the rows above.
RUN_DIST, RUN_ACT, RUN_SENS = 0, D_SIZE, D_SIZE + A_SIZE
RUN_SIZE = D_SIZE + A_SIZE + N_SIZE

#: Law kinds (the inversion the controller runs).
AFFINE, INDI = 0, 1
#: Where INDI takes its previous input from (hfv_control.core.laws.U_SOURCES).
FLOWN, MODEL, COMMAND = 0, 1, 2
#: The law (``law``): its kind (AFFINE, INDI), its gains (G_*: the affine inversion's, or INDI's
#: pitch-acceleration command), the dhat filter's gain and the period h, MRAC on (0/1) and its
#: cfg (M_*), the observer on (0/1) and its cfg (O_*), INDI's filter gain and B0[1], the actuator
#: the law assumes (A_*), where INDI takes its previous input from (FLOWN, MODEL, COMMAND).
L_KIND = 0
L_GAINS = L_KIND + 1
L_DGAIN = L_GAINS + G_SIZE
L_H = L_DGAIN + 1
L_MRAC = L_H + 1
L_M = L_MRAC + 1
L_OBS = L_M + M_SIZE
L_O = L_OBS + 1
L_IGAIN = L_O + O_SIZE
L_B0Q = L_IGAIN + 1
L_MODEL = L_B0Q + 1
L_USOURCE = L_MODEL + A_SIZE
L_SIZE = L_USOURCE + 1

#: A run's records, a row a control step k (``rec``): the truth, the measurement, the command,
#: the disturbance, the estimate, Theta1, Theta2 and the reference model (the values u_k is
#: computed with), the elevator flown over the period after t_k. Written where the run has a
#: value: the caller's stand where it has none (Theta and xm of a law without MRAC, the
#: elevator at the last step).
REC_X, REC_XMEAS, REC_U, REC_D, REC_DHAT, REC_TH1, REC_TH2, REC_XM, REC_UA = 0, 3, 6, 7, 10, 13, 16, 17, 20
REC_SIZE = 21

#: A run's scratch (``w``): its 3-vectors, INDI's and the metrics' states, then (from W_FIXED)
#: the plant's actuator, the law's model of it and the sensors, sized by their configurations
#: (scratch_layout).
W_X = 0                  # the truth
W_XN = W_X + 3           # the next truth
W_XS = W_XN + 3          # the measurement
W_D = W_XS + 3           # the disturbance
W_DH = W_D + 3           # the disturbance held over the last period
W_DHAT = W_DH + 3        # the law's: the estimate,
W_DELTA = W_DHAT + 3     # its filtered rate,
W_DPREV = W_DELTA + 3    # its last value,
W_Z = W_DPREV + 3        # the observer's state,
W_UPS = W_Z + 3          # its switching term,
W_TH1 = W_UPS + 3        # MRAC's Theta1,
W_XM = W_TH1 + 3         # its reference model,
W_I = W_XM + 3           # INDI's state (I_*)
W_T = W_I + I_SIZE       # the metrics of theta (T_*)
W_FIXED = W_T + T_SIZE

#: What a run returns besides its records: theta's results (R_*), then the RMS of the elevator
#: flown and of its rate (what the actuator is asked to do).
R_RMS_U, R_RMS_RATE = TRACK_SIZE, TRACK_SIZE + 1
RESULT_SIZE = TRACK_SIZE + 2


@njit(cache=True, inline="always", error_model="numpy")
def scratch_layout(run, law):
    """Where the plant's actuator (``W_FIXED``), the law's model of it and the sensors sit in the
    scratch row of ``run`` flown with ``law``: ``(the model's start, the sensors' start, the end)``."""
    model = W_FIXED + actuator_state_len(run[RUN_ACT:RUN_ACT + A_SIZE])
    sensors = model + actuator_state_len(law[L_MODEL:L_MODEL + A_SIZE])
    return model, sensors, sensors + sensor_state_len(run[RUN_SENS:RUN_SENS + N_SIZE])


@njit(cache=True, error_model="numpy", _nrt=False)
def scratch_sizes(runs, law, out):
    """``out[n]``: the scratch row run ``runs[n]`` needs (what ``hfv_kernels.work_size`` sizes it with)."""
    if runs.shape[1] < RUN_SIZE or law.shape[0] < L_SIZE:
        raise ValueError("scratch_sizes: runs or law is shorter than its layout")
    for n in range(runs.shape[0]):
        out[n] = scratch_layout(runs[n], law)[2]


@njit(cache=True, error_model="numpy", _nrt=False)
def fly_one(flight, plant, run, key, law, rec, result, w):
    """One run of ``n`` plant steps (``n + 1`` control steps), the discrete scheme in order:
    the sensors, the observer's estimate, the law (and its adaptation), the law's model of the
    actuator (and the reference model's hedge) and the observer's update with it, the plant's
    actuator, the truth's RK4 step.

    ``flight`` (F_*), ``plant`` (P_*), ``run`` (RUN_*), ``key`` (the run's noise key) and ``law``
    (L_*): what is flown; the law's model of the actuator (L_MODEL) is what the observer
    integrates with, what a hedging MRAC hedges its reference model with and, with INDI's source
    MODEL, what INDI increments from. Records a row a
    step into ``rec`` (REC_*) when it has rows (``n + 1`` of them; none: no record); returns
    theta's metrics and the elevator activity in ``result`` (RESULT_SIZE). ``w``: scratch of at
    least the length :func:`scratch_layout` gives, the run's states (every one set here)."""
    # no bounds checks below: a short array would be overrun
    if (flight.shape[0] < F_SIZE or plant.shape[0] < P_ROWS or plant.shape[1] < 3 or run.shape[0] < RUN_SIZE
            or law.shape[0] < L_SIZE or result.shape[0] < RESULT_SIZE):
        raise ValueError("fly_one: flight, plant, run, law or result is shorter than its layout")
    n = int(flight[F_N])
    h_ns = int(flight[F_H_NS])
    record = rec.shape[0] > 0
    if record and (rec.shape[0] < n + 1 or rec.shape[1] < REC_SIZE):
        raise ValueError("fly_one: the record needs n + 1 rows of REC_SIZE")
    model_at, sensors_at, end = scratch_layout(run, law)
    if w.shape[0] < end:
        raise ValueError("fly_one: the scratch row is shorter than this run needs (hfv_kernels.work_size)")
    x0, r = flight[F_X0:F_X0 + 3], flight[F_R:F_R + 3]
    band_pct, window_s = flight[F_BAND], flight[F_WINDOW]
    phi_t, gamma_t, a, b = plant[P_PHI:P_PHI + 3], plant[P_GAMMA:P_GAMMA + 3], plant[P_A:P_A + 3], plant[P_B]
    dcfg, acfg, scfg = run[RUN_DIST:RUN_DIST + D_SIZE], run[RUN_ACT:RUN_ACT + A_SIZE], run[RUN_SENS:RUN_SENS + N_SIZE]
    kind, k, gain, h = int(law[L_KIND]), law[L_GAINS:L_GAINS + G_SIZE], law[L_DGAIN], law[L_H]
    adaptive, mcfg = law[L_MRAC] != 0.0, law[L_M:L_M + M_SIZE]
    use_obs, ocfg = law[L_OBS] != 0.0, law[L_O:L_O + O_SIZE]
    filter_gain, b0q = law[L_IGAIN], law[L_B0Q]
    model_cfg, u_source = law[L_MODEL:L_MODEL + A_SIZE], int(law[L_USOURCE])
    x, xn, xm_, d, d_held = w[W_X:W_X + 3], w[W_XN:W_XN + 3], w[W_XS:W_XS + 3], w[W_D:W_D + 3], w[W_DH:W_DH + 3]
    dhat, delta, dhat_prev = w[W_DHAT:W_DHAT + 3], w[W_DELTA:W_DELTA + 3], w[W_DPREV:W_DPREV + 3]
    z, ups, theta1, xm = w[W_Z:W_Z + 3], w[W_UPS:W_UPS + 3], w[W_TH1:W_TH1 + 3], w[W_XM:W_XM + 3]
    ist, tr = w[W_I:W_I + I_SIZE], w[W_T:W_T + T_SIZE]
    ast, mst, sst = w[W_FIXED:model_at], w[model_at:sensors_at], w[sensors_at:end]
    for i in range(end):
        w[i] = 0.0
    for i in range(3):
        x[i] = x0[i]
        z[i] = x0[i]
        xm[i] = x0[i]
    theta2 = 1.0
    track_init(tr, r[2], band_pct, (n * h_ns) * 1e-9 - window_s)
    sum_u2 = 0.0
    sum_rate2 = 0.0
    u_held = 0.0
    u_model = 0.0
    for step in range(n + 1):
        t = (step * h_ns) * 1e-9
        disturbance(dcfg, t, d)
        # step 0 (docs/design.md section 3): what the sensors give
        qd = sense(scfg, sst, key, step, x, qdot(a, b, x, u_held, d_held), xm_)
        if step == 0:  # the observer and the reference model start from the first measurement
            for i in range(3):
                z[i] = xm_[i]
                xm[i] = xm_[i]
        if record and adaptive:  # Theta_k and xm_k: the values u_k is computed with
            for i in range(3):
                rec[step, REC_TH1 + i] = theta1[i]
                rec[step, REC_XM + i] = xm[i]
            rec[step, REC_TH2] = theta2
        # step 1: the observer's estimate
        if use_obs:
            observer_estimate(ocfg, z, ups, xm_, dhat)
        # step 2: the law
        dhat_rate(gain, h, delta, dhat_prev, dhat)
        if kind == INDI:
            before = u_held if u_source == FLOWN else u_model
            u = indi_step(k, filter_gain, b0q, ist, xm_, r, dhat, delta, qd, before, u_source != COMMAND)
        else:
            u_ndi = affine(k, xm_, r, dhat, delta)
            if adaptive:
                u = mrac_control(theta1, theta2, xm_, u_ndi)
                u_ndi_m = affine(k, xm, r, dhat, delta)
                theta2 = mrac_update(mcfg, theta1, theta2, xm, xm_, u_ndi, u_ndi_m, dhat)
            else:
                u = u_ndi
        # step 3: the actuator the law assumes (the plant's own is flown below), and with it the
        # reference model's hedge
        u_model = actuator_step(model_cfg, mst, u)
        if adaptive:
            mrac_hedge(mcfg, xm, u, u_model)
        # step 4: the observer integrates with the elevator the law assumes is flown
        if use_obs:
            observer_update(ocfg, z, ups, xm_, u_model)
        track(tr, t, x[2])
        if record:
            for i in range(3):
                rec[step, REC_X + i] = x[i]
                rec[step, REC_XMEAS + i] = xm_[i]
                rec[step, REC_D + i] = d[i]
                rec[step, REC_DHAT + i] = dhat[i]
            rec[step, REC_U] = u
        # step 3 for the plant: its actuator; step 5: the truth over the period
        if step < n:
            u_fly = actuator_step(acfg, ast, u)
            sum_u2 += u_fly * u_fly
            rate = (u_fly - u_held) / h
            sum_rate2 += rate * rate
            if record:
                rec[step, REC_UA] = u_fly
            plant_step(phi_t, gamma_t, b, x, u_fly, d, xn)
            for i in range(3):
                x[i] = xn[i]
            u_held = u_fly
        for i in range(3):
            d_held[i] = d[i]
    track_result(tr, result)
    result[R_RMS_U] = math.sqrt(sum_u2 / max(n, 1))
    result[R_RMS_RATE] = math.sqrt(sum_rate2 / max(n, 1))


@njit(cache=True, error_model="numpy", _nrt=False)
def fly_serial(flight, plants, runs, keys, law, recs, results, work):
    """Run after run in this thread: run ``i`` is ``plants[i]``, ``runs[i]``, ``keys[i]``, its
    results ``results[i]``; ``recs``: (N, n + 1, REC_SIZE) records, or (1, 0, REC_SIZE) for
    none; ``work``: (1, :func:`hfv_kernels.work_size`) of scratch."""
    count = runs.shape[0]
    if plants.shape[0] < count or keys.shape[0] < count or results.shape[0] < count:
        raise ValueError("fly_serial: plants, keys and results need a row per run")
    record = recs.shape[1] > 0
    if recs.shape[0] < (count if record else 1):
        raise ValueError("fly_serial: recs needs a record per run, or one empty record")
    if work.shape[0] < 1:
        raise ValueError("fly_serial: work needs one scratch row")
    for i in range(count):
        fly_one(flight, plants[i], runs[i], keys[i], law, recs[i if record else 0], results[i], work[0])


@njit(cache=True, parallel=True, error_model="numpy")
def fly_parallel(flight, plants, runs, keys, law, results, work):
    """Runs over numba's threads, as :func:`fly_serial` records none; ``work``: (N,
    :func:`hfv_kernels.work_size`) of scratch, a row a run."""
    count = runs.shape[0]
    if plants.shape[0] < count or keys.shape[0] < count or results.shape[0] < count:
        raise ValueError("fly_parallel: plants, keys and results need a row per run")
    if work.shape[0] < count:
        raise ValueError("fly_parallel: work needs a scratch row per run")
    none = np.empty((0, REC_SIZE))
    for i in prange(count):
        fly_one(flight, plants[i], runs[i], keys[i], law, none, results[i], work[i])
