"""Whole flights in one compiled call: the discrete scheme (docs/design.md) for every run of a
batch, step after step (:func:`hfv_kernels.step.fly_one`), calling the same compiled functions
as the nodes in the same order.

:func:`fly` is what :func:`hfv_control.sim.offline.simulate_batch` and the Monte Carlo
campaign run. A run's theta metrics are streamed as it flies (constant memory, nothing kept
per step unless the records are asked for); ``parallel`` spreads the runs over numba's
threads (``numba.set_num_threads``).
"""
from __future__ import annotations

import numpy as np

from hfv_kernels import K
from hfv_plant.schema import ParameterError

#: Doubles a recorded run keeps per step (x, x_meas, u, d, dhat, theta1, theta2, xm, u_applied).
RECORD_DOUBLES = 21


def available_memory() -> int | None:
    """Bytes the kernel says can be allocated without swapping (``MemAvailable``), None if unknown."""
    try:
        with open("/proc/meminfo", encoding="ascii") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        return None
    return None


def check_record_fits(runs: int, steps: int) -> None:
    """Refuse, before anything is allocated, a recording larger than the memory available: the
    schema allows a 1e6 s flight, whose 1e9 recorded steps the process died of (killed)."""
    need = 2 * runs * steps * RECORD_DOUBLES * 8  # the records, and the series scored and written from them
    have = available_memory()
    if have is not None and need > have:
        raise ParameterError(f"recording {runs} run(s) of {steps} steps needs about {need / 2 ** 30:.1f} GiB, more than the"
                             f" {have / 2 ** 30:.1f} GiB available: fly a shorter duration_s or a lower control_rate_hz"
                             f" (a campaign, hfv-montecarlo, records nothing per step)")


def fly(n: int, h_ns: int, x0, r, plant, dcfg, acfg, scfg, keys, law, band_pct: float, window_s: float, *,
        record: bool, parallel: bool = False) -> tuple[dict | None, np.ndarray]:
    """Fly every run of a batch: ``plant`` (per run: ``phi_t``, ``gamma_t``, ``a``, ``b``), the
    disturbances ``dcfg`` (N, D_SIZE), actuators ``acfg`` (N, A_SIZE) and sensors ``scfg``
    (N, N_SIZE) with their noise ``keys`` (N,), and the law's arrays ``law``
    (:meth:`hfv_control.core.laws.Law.kernel_args`). Returns the records (arrays (N, n + 1, ...),
    or None) and per run theta's metrics and the elevator activity (N, RESULT_SIZE)."""
    f = lambda v: np.ascontiguousarray(v, dtype=float)  # noqa: E731
    N = plant.phi_t.shape[0]
    results = np.empty((N, K.RESULT_SIZE))
    args = (n, h_ns, f(x0), f(r), plant.phi_t, plant.gamma_t, plant.a, plant.b, f(dcfg), f(acfg), f(scfg),
            np.ascontiguousarray(keys, dtype=np.uint64), *law, float(band_pct), float(window_s))
    *_, model_cfg, _u_source = law  # the actuator the law assumes (Law.kernel_args)
    size = K.work_size(acfg, model_cfg, scfg)
    if not record:
        if parallel:
            K.fly_parallel(*args, results, np.empty((N, size)))
        else:
            z2, z1 = np.empty((1, 0, 3)), np.empty((1, 0))
            K.fly_serial(*args, False, z2, z2, z1, z2, z2, z2, z1, z2, z1, results, np.empty((1, size)))
        return None, results
    check_record_fits(N, n + 1)
    rec = {"x": np.empty((N, n + 1, 3)), "x_meas": np.empty((N, n + 1, 3)), "u": np.empty((N, n + 1)),
           "d": np.empty((N, n + 1, 3)), "dhat": np.empty((N, n + 1, 3)), "theta1": np.zeros((N, n + 1, 3)),
           "theta2": np.ones((N, n + 1)), "xm": np.full((N, n + 1, 3), np.nan),
           "u_applied": np.full((N, n + 1), np.nan)}
    K.fly_serial(*args, True, rec["x"], rec["x_meas"], rec["u"], rec["d"], rec["dhat"], rec["theta1"],
                 rec["theta2"], rec["xm"], rec["u_applied"], results, np.empty((1, size)))
    return rec, results
