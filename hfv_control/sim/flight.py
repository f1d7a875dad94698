"""Whole flights in one compiled call: the discrete scheme (docs/design.md) for every run of a
batch, step after step (:func:`hfv_kernels.step.fly_one`), calling the same compiled functions
as the nodes in the same order.

:func:`pack` lays a batch out as the whole-flight kernels take it (:class:`Packed`, the
layouts ``F_*``, ``P_*``, ``RUN_*``, ``L_*`` of :mod:`hfv_kernels.step`); :func:`fly` flies
it. Both are what :func:`hfv_control.sim.offline.simulate_batch` and the Monte Carlo campaign
run. A run's theta metrics are streamed as it flies (constant memory, nothing kept per step
unless the records are asked for); ``parallel`` spreads the runs over numba's threads
(``numba.set_num_threads``).
"""
from __future__ import annotations

from typing import NamedTuple

import numpy as np

from hfv_kernels import K
from hfv_plant.schema import ParameterError

from hfv_control.core.laws import U_SOURCES, Law


class Packed(NamedTuple):
    """A batch as :func:`hfv_kernels.step.fly_serial` and ``fly_parallel`` take it (their first
    arguments, in this order)."""

    #: what every run shares (F_SIZE,)
    flight: np.ndarray
    #: per run its truth plant (N, P_ROWS, 3)
    plants: np.ndarray
    #: per run its disturbance, actuator and sensors (N, RUN_SIZE)
    runs: np.ndarray
    #: per run its noise key (N,), uint64
    keys: np.ndarray
    #: the law (L_SIZE,)
    law: np.ndarray


def law_cfg(law: Law) -> np.ndarray:
    """``law`` as the whole-flight kernels take it (L_SIZE,); the parts it does not use are zero."""
    c = law.controller
    indi = c.spec.inversion == "indi"
    cfg = np.zeros(K.L_SIZE)
    cfg[K.L_KIND] = K.INDI if indi else K.AFFINE
    cfg[K.L_GAINS:K.L_GAINS + K.G_SIZE] = c.command.k if indi else c.inversion.k
    cfg[K.L_DGAIN], cfg[K.L_H] = c.gain, c.h
    if c.mrac is not None:
        cfg[K.L_MRAC] = 1.0
        cfg[K.L_M:K.L_M + K.M_SIZE] = c.mrac.cfg
    if law.observer is not None:
        cfg[K.L_OBS] = 1.0
        cfg[K.L_O:K.L_O + K.O_SIZE] = law.observer.cfg
    # without INDI, a neutral filter and B0[1]: the kernel reads them only for INDI
    cfg[K.L_IGAIN], cfg[K.L_B0Q] = (c.filter_gain, c.b0q) if indi else (1.0, 1.0)
    cfg[K.L_MODEL:K.L_MODEL + K.A_SIZE] = law.actuator.cfg
    cfg[K.L_USOURCE] = U_SOURCES.index(law.u_source)
    return cfg


def pack(n: int, h_ns: int, x0, r, plant, dcfg, acfg, scfg, keys, law: Law, band_pct: float,
         window_s: float) -> Packed:
    """A batch of ``n`` plant steps of ``h_ns`` from ``x0`` tracking ``r``: ``plant`` (per run:
    ``phi_t``, ``gamma_t``, ``a``, ``b``: a :class:`hfv_plant.plant.BatchPlant`), the
    disturbances ``dcfg`` (N, D_SIZE), actuators ``acfg`` (N, A_SIZE) and sensors ``scfg``
    (N, N_SIZE) with their noise ``keys`` (N,), flown with ``law``; theta's metrics with the
    band ``band_pct`` and over the last ``window_s``."""
    flight = np.empty(K.F_SIZE)
    flight[K.F_N], flight[K.F_H_NS] = n, h_ns
    flight[K.F_X0:K.F_X0 + 3], flight[K.F_R:K.F_R + 3] = x0, r
    flight[K.F_BAND], flight[K.F_WINDOW] = band_pct, window_s
    if flight[K.F_N] != n or flight[K.F_H_NS] != h_ns:
        raise ValueError(f"{n} steps of {h_ns} ns: not exact in a float64")
    count = plant.phi_t.shape[0]
    plants = np.empty((count, K.P_ROWS, 3))
    plants[:, K.P_PHI:K.P_PHI + 3], plants[:, K.P_GAMMA:K.P_GAMMA + 3] = plant.phi_t, plant.gamma_t
    plants[:, K.P_A:K.P_A + 3], plants[:, K.P_B] = plant.a, plant.b
    runs = np.empty((count, K.RUN_SIZE))
    runs[:, K.RUN_DIST:K.RUN_DIST + K.D_SIZE] = dcfg
    runs[:, K.RUN_ACT:K.RUN_ACT + K.A_SIZE] = acfg
    runs[:, K.RUN_SENS:K.RUN_SENS + K.N_SIZE] = scfg
    return Packed(flight, plants, runs, np.ascontiguousarray(keys, dtype=np.uint64), law_cfg(law))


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
    need = 2 * runs * steps * K.REC_SIZE * 8  # the records, and the series scored and written from them
    have = available_memory()
    if have is not None and need > have:
        raise ParameterError(f"recording {runs} run(s) of {steps} steps needs about {need / 2 ** 30:.1f} GiB,"
                             f" more than the {have / 2 ** 30:.1f} GiB available: fly a shorter duration_s or a lower"
                             " control_rate_hz (a campaign, hfv-montecarlo, records nothing per step)")


def series(recs: np.ndarray) -> dict[str, np.ndarray]:
    """The records ``recs`` (N, steps + 1, REC_SIZE) by name, as views (N, steps + 1, ...)."""
    def vec(at):
        return recs[:, :, at:at + 3]
    return {"x": vec(K.REC_X), "x_meas": vec(K.REC_XMEAS), "u": recs[:, :, K.REC_U], "d": vec(K.REC_D),
            "dhat": vec(K.REC_DHAT), "theta1": vec(K.REC_TH1), "theta2": recs[:, :, K.REC_TH2],
            "xm": vec(K.REC_XM), "u_applied": recs[:, :, K.REC_UA]}


def fly(batch: Packed, *, record: bool, parallel: bool = False) -> tuple[dict | None, np.ndarray]:
    """Fly every run of ``batch``. Returns the records (:func:`series`, or None) and per run
    theta's metrics and the elevator activity (N, RESULT_SIZE)."""
    count = batch.runs.shape[0]
    results = np.empty((count, K.RESULT_SIZE))
    size = K.work_size(batch.runs, batch.law)
    if not record:
        if parallel:
            K.fly_parallel(*batch, results, np.empty((count, size)))
        else:
            K.fly_serial(*batch, np.empty((1, 0, K.REC_SIZE)), results, np.empty((1, size)))
        return None, results
    steps = int(batch.flight[K.F_N]) + 1
    check_record_fits(count, steps)
    recs = np.empty((count, steps, K.REC_SIZE))
    # what a run writes nothing into: Theta and xm without MRAC, the elevator after the last step
    recs[:, :, K.REC_TH1:K.REC_TH1 + 3] = 0.0
    recs[:, :, K.REC_TH2] = 1.0
    recs[:, :, K.REC_XM:K.REC_XM + 3] = np.nan
    recs[:, :, K.REC_UA] = np.nan
    K.fly_serial(*batch, recs, results, np.empty((1, size)))
    return series(recs), results
