"""The hybrid law's 20 s flight: our offline core against python-control.

The same discrete-time closed loop (docs/design.md section 3: sliding-mode observer,
cascade NDI, MRAC with projection, reference model, RK4 plant with 2 substeps)
is written a second time, independently, as one ``control.nlsys`` with
``dt = h`` (19 states: x, z, xm, Theta1, Theta2, the dhat-derivative filter and
the previous dhat; input: the disturbance d(t_k); output: x) and flown with
``control.input_output_response``. The two trajectories must agree to 1e-9 rad;
the wall times are measured side by side in this process and printed as a ratio.

A second line compares per-flight cost when our core flies a batch of flights at
once (python-control's nlsys flies one).
"""
from __future__ import annotations

import sys
import time

import numpy as np
from scipy.linalg import solve_continuous_lyapunov

from hfv_control.sim.scenarios import run_parameters
from hfv_plant.plant import period_ns
from hfv_control.core.specs import SCHEMA
from hfv_control.sim.offline import simulate, simulate_batch
from hfv_plant.plant import build_plant, step_count
from hfv_plant.disturbance import disturbance_from_params

TOL = 1e-9
BATCH = 100


def python_control_system(p):
    """The closed loop of ``p`` (hybrid law) as one discrete-time control.nlsys."""
    import control

    plant = build_plant(p)
    a, b, a0, b0 = plant.a, plant.b, plant.a0, plant.b0
    h = period_ns(p["control_rate_hz"]) * 1e-9
    sub = p["physics_substeps"]
    hs = h / sub
    wt, wq = p["cascade.w_theta"], p["cascade.w_q"]
    g = h / (p["cascade.dhat_dot_tau_steps"] * h + h)
    phi, eps = np.asarray(p["observer.phi"]), p["observer.eps"]
    r1, r2 = np.asarray(p["adaptive.r1"]), p["adaptive.r2"]
    lo, hi, t1max = p["adaptive.theta2_min"], p["adaptive.theta2_max"], np.asarray(p["adaptive.theta1_max"])
    theta_c = np.radians(p["theta_c_deg"])
    # nominal closed loop of the cascade (u = kx x + ...): Am = A0 + B0 kx, P from Lyapunov
    kx = (np.array([0.0, -(wt + wq), -wq * wt]) - a0[1]) / b0[1]
    am = a0 + np.outer(b0, kx)
    pm = solve_continuous_lyapunov(am.T, -p["adaptive.q0"] * np.eye(3))
    pm = 0.5 * (pm + pm.T)
    pb = pm @ b0

    def u_ndi(xx, dhat, delta):
        q_cmd = -wt * (xx[2] - theta_c) - dhat[2]
        qdot_cmd = -wt * (xx[1] + dhat[2]) - delta[2]
        nu = qdot_cmd - wq * (xx[1] - q_cmd)
        return (nu - a0[1] @ xx - dhat[1]) / b0[1]

    def f(xx, w):
        return a @ xx + w

    def update(t, s, d, params):
        x, z, xm, th1, th2 = s[0:3], s[3:6], s[6:9], s[9:12], s[12]
        delta, dprev = s[13:16], s[16:19]
        ups = -phi * np.tanh((x - z) / eps)  # observer, step 1
        dhat = -ups
        delta = delta + g * ((dhat - dprev) / h - delta)  # step 2
        un = u_ndi(x, dhat, delta)
        u = th2 * un + th1 @ x
        unm = u_ndi(xm, dhat, delta)
        sigma = (xm - x) @ pb
        th1n = np.clip(th1 + h * sigma * x * r1, -t1max, t1max)
        th2n = min(max(th2 + h * r2 * sigma * un, lo), hi)
        xmn = xm + h * (a0 @ xm + b0 * unm + dhat)
        zn = z + h * (a0 @ x + b0 * u - ups)  # step 4
        w = b * u + d  # step 5: RK4, u and d held
        # the baseline's own RK4, written out: a baseline must not call the code it is compared
        # with (the core steps with hfv_plant.integrate.LinearRK4's map)
        for _ in range(sub):
            k1 = f(x, w)
            k2 = f(x + 0.5 * hs * k1, w)
            k3 = f(x + 0.5 * hs * k2, w)
            k4 = f(x + hs * k3, w)
            x = x + hs / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
        return np.concatenate([x, zn, xmn, th1n, [th2n], delta, dhat])

    def output(t, s, d, params):
        return s[0:3]

    sys_ = control.nlsys(update, output, inputs=3, outputs=3, states=19, dt=h, name="hybrid_closed_loop")
    x0 = np.asarray(p["x0"], float)
    s0 = np.concatenate([x0, x0, x0, np.zeros(3), [1.0], np.zeros(3), np.zeros(3)])
    return control, sys_, s0


def main(argv=None) -> int:
    p = run_parameters("paper_harsh", law="hybrid", sets={"duration_s": 20.0, "seed": 0})
    n = step_count(p)
    h = period_ns(p["control_rate_hz"]) * 1e-9
    t = np.arange(n + 1) * period_ns(p["control_rate_hz"]) * 1e-9
    dist = disturbance_from_params(p)
    d = np.array([dist(tk) for tk in t]).T  # (3, n + 1)

    control, sys_, s0 = python_control_system(p)
    simulate(run_parameters("paper_harsh", law="hybrid", sets={"duration_s": 0.05}))  # warm-up

    t0 = time.perf_counter()
    ours = simulate(p)
    t_core = time.perf_counter() - t0
    # the compute alone: the compiled whole-flight call (simulate() adds the Python set-up of the run)
    from hfv_control.core.laws import Law
    from hfv_control.sim import flight
    from hfv_plant.actuator import Actuator
    from hfv_plant.disturbance import disturbance_cfgs
    from hfv_plant.plant import BatchPlant
    from hfv_plant.sensors import sensor_cfgs
    bp = BatchPlant([p])
    h_ns = period_ns(p["control_rate_hz"])
    scfg, keys = sensor_cfgs([p])
    batch = flight.pack(n, h_ns, np.asarray(p["x0"], float), np.radians([0.0, 0.0, p["theta_c_deg"]]),
                        bp, disturbance_cfgs([p]), Actuator.from_params(p, h_ns).cfg[None], scfg, keys,
                        Law(p, bp.a0, bp.b0), 2.0, 2.0)
    computes = []
    for _ in range(5):
        t0 = time.perf_counter()
        flight.fly(batch, record=True)
        computes.append(time.perf_counter() - t0)
    t_compute = min(computes)
    bare = []  # the same call keeping only the metrics: the step alone, no series written
    for _ in range(5):
        t0 = time.perf_counter()
        flight.fly(batch, record=False)
        bare.append(time.perf_counter() - t0)
    t_bare = min(bare)

    t0 = time.perf_counter()
    resp = control.input_output_response(sys_, t, d, s0)
    t_pc = time.perf_counter() - t0
    x_pc = np.asarray(resp.outputs).T  # (n + 1, 3)

    diff = float(np.max(np.abs(x_pc - ours.x)))
    ok = diff <= TOL

    base = dict(p)
    ps = [SCHEMA.resolve({"seed": s}, base=base) for s in range(BATCH)]
    t0 = time.perf_counter()
    simulate_batch(ps, record="theta")
    t_batch = (time.perf_counter() - t0) / BATCH

    print(f"hybrid law, paper_harsh seed 0, 20 s at {1 / h:g} Hz ({n + 1} steps); python-control {control.__version__}")
    print(f"trajectories agree: max |x_core - x_python_control| = {diff:.2e} rad "
          f"({'<=' if ok else '>'} {TOL:g}: {'ok' if ok else 'FAILED'})")
    print(f"{'':<46} {'s/flight':>9} {'us/step':>8} {'ratio':>7}")
    print(f"{'python-control nlsys + input_output_response':<46} {t_pc:>9.3f} {t_pc / (n + 1) * 1e6:>8.1f} "
          f"{1.0:>6.2f}x")
    print(f"{'our core, one flight (simulate)':<46} {t_core:>9.3f} {t_core / (n + 1) * 1e6:>8.1f} "
          f"{t_pc / t_core:>6.2f}x")
    print(f"{f'our core, per flight in a batch of {BATCH}':<46} {t_batch:>9.3f} {t_batch / (n + 1) * 1e6:>8.1f} "
          f"{t_pc / t_batch:>6.2f}x")
    print(f"{'our core, one flight, the compiled call alone (best of 5)':<46} {t_compute:>9.4f} "
          f"{t_compute / (n + 1) * 1e6:>8.3f} {t_pc / t_compute:>6.0f}x")
    print(f"{'our core, one flight, the compiled call without records (best of 5)':<46} {t_bare:>9.4f} "
          f"{t_bare / (n + 1) * 1e6:>8.3f} {t_pc / t_bare:>6.0f}x")
    print(f"goal: one 20 s flight >= 50x python-control on the same loop: {t_pc / t_core:.0f}x with simulate()"
          f" ({'met' if t_pc / t_core >= 50 else 'not met'})")
    print(f"goal: <= 20 ms of compute for one 20 s flight: {1e3 * t_compute:.1f} ms"
          f" ({'met' if t_compute <= 0.020 else 'not met'}; simulate() with its set-up {1e3 * t_core:.1f} ms)")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
