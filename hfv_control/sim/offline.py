"""Offline simulator: the discrete scheme (docs/design.md), batched over runs.

:func:`simulate_batch` flies N runs in one compiled call (:func:`hfv_control.sim.flight.fly`),
which calls, step after step, the same compiled functions the nodes call. The runs share every
parameter except the per-run ones in :data:`PER_RUN_KEYS` (the inertia draw, the modelling
error, the disturbance phase and scale): the controller, observer and reference model (which
know only the nominal model) are shared and only the truth plant and the disturbance are per
run. :func:`simulate` is the N = 1 case.
"""
from __future__ import annotations

import operator
from dataclasses import dataclass, field
from typing import Any, Callable, Mapping, Sequence

import numpy as np

from hfv_kernels import K
from hfv_plant import metrics
from hfv_plant.actuator import Actuator
from hfv_plant.disturbance import disturbance_cfgs
from hfv_plant.model import outputs
from hfv_plant.plant import BatchPlant, period_ns, step_count
from hfv_plant.sensors import sensor_cfgs

from hfv_control.core.laws import Law, reference_from_params
from hfv_control.sim import flight

#: Parameters that may differ between the runs of one batch.
PER_RUN_KEYS = ("seed", "delta_iy", "delta_mu_deg", "disturbance.phase_rad", "disturbance_scale",
                "elevator_delay_steps", "elevator_bandwidth_rad_s", "elevator_damping", "sensor.noise_std",
                "sensor.qdot_noise_std")

#: The plant's actuator parameters (a law with ``model.actuator: plant`` assumes them).
ACTUATOR_KEYS = ("elevator_limit_deg", "elevator_rate_limit_deg_s", "elevator_delay_steps",
                 "elevator_bandwidth_rad_s", "elevator_damping")

#: What :func:`simulate_batch` can keep: every series, or only theta's metrics.
RECORDS = ("full", "theta")


@dataclass
class Run:
    """Time series of one run, one row per control step k = 0..N."""

    params: dict
    iy_ratio: float
    t: np.ndarray
    x: np.ndarray
    u: np.ndarray
    d: np.ndarray
    dhat: np.ndarray
    theta1: np.ndarray
    theta2: np.ndarray
    xm: np.ndarray
    y: np.ndarray = field(repr=False)
    r: np.ndarray = field(repr=False)
    #: The elevator flown over [t_k, t_k+1] (after the plant's actuator); NaN at k = N (never flown).
    u_applied: np.ndarray | None = field(default=None, repr=False)
    #: The state the controller and observer saw (the sensors' output; the truth is ``x``).
    x_meas: np.ndarray | None = field(default=None, repr=False)

    def score(self) -> dict:
        p = self.params
        return metrics.score(self.t, self.x, self.r, band_pct=p["metrics.band_pct"],
                             window_s=p["metrics.ess_window_s"], scored=p["metrics.channels"])


def check_batch(ps: Sequence[Mapping[str, Any]]) -> None:
    """Raise ValueError unless the runs differ only in :data:`PER_RUN_KEYS`."""
    if not ps:
        raise ValueError("simulate_batch needs at least one run")
    first = ps[0]
    shared = [k for k in first if k not in PER_RUN_KEYS]
    # one tuple comparison a run, the names only for the error (a tuple compares its items by
    # identity first: the very same NaN object is equal to itself there)
    values = operator.itemgetter(*shared) if shared else (lambda p: ())
    first_values = values(first)
    for i, p in enumerate(ps[1:], 1):
        if p.keys() != first.keys():
            raise ValueError(f"run {i} has a different parameter set from run 0")
        if values(p) != first_values:
            diff = [k for k in shared if p[k] != first[k]]
            raise ValueError(f"run {i} differs from run 0 in {', '.join(diff)}: only "
                             f"{', '.join(PER_RUN_KEYS)} may vary within a batch")
        if first.get("model.actuator") == "plant":
            diff = [k for k in ACTUATOR_KEYS if p[k] != first[k]]
            if diff:
                raise ValueError(f"run {i} differs from run 0 in {', '.join(diff)} while the laws assume the"
                                 f" plant's actuator (model.actuator: plant), one per batch: set model.actuator"
                                 f" custom (the assumed actuator) to vary the true one")


@dataclass
class BatchRun:
    """N runs. With ``record='full'`` the series are arrays (steps + 1, N, ...); with
    ``record='theta'`` only theta's metrics are kept (streamed as the runs flew)."""

    params: list
    plant: BatchPlant = field(repr=False)
    iy_ratio: np.ndarray
    t: np.ndarray
    r: np.ndarray
    #: theta's metrics and the elevator activity per run, as the kernel streams them: (N,
    #: RESULT_SIZE), offsets ``hfv_kernels.step.R_*``
    theta_results: np.ndarray = field(repr=False)
    x: np.ndarray | None = None
    x_meas: np.ndarray | None = None
    u: np.ndarray | None = None
    d: np.ndarray | None = None
    dhat: np.ndarray | None = None
    theta1: np.ndarray | None = None
    theta2: np.ndarray | None = None
    xm: np.ndarray | None = None
    u_applied: np.ndarray | None = None

    def __len__(self) -> int:
        return len(self.params)

    def run(self, i: int) -> Run:
        """Run ``i`` as a :class:`Run` (needs ``record='full'``)."""
        if self.x is None:
            raise ValueError("this batch kept only theta's metrics (record='theta')")
        # record='full' keeps every series (simulate_batch), not x alone
        assert (self.u is not None and self.d is not None and self.dhat is not None and self.theta1 is not None
                and self.theta2 is not None and self.xm is not None and self.u_applied is not None
                and self.x_meas is not None)
        xs, us, ds = self.x[:, i], self.u[:, i], self.d[:, i]
        plant = self.plant.plants[i]
        # measured at t_k with the inputs held over the period before it (none before t_0),
        # exactly what the plant node publishes on hfv/outputs
        ua = self.u_applied[:, i]
        u_held = np.concatenate([[0.0], ua[:-1]])
        d_held = np.vstack([np.zeros((1, 3)), ds[:-1]])
        y = outputs(xs, u_held, d_held, plant.a, plant.b, plant.vehicle)
        return Run(dict(self.params[i]), plant.iy_ratio, self.t, xs, us, ds, self.dhat[:, i],
                   self.theta1[:, i], self.theta2[:, i], self.xm[:, i], y, self.r, u_applied=ua,
                   x_meas=self.x_meas[:, i])

    def theta_metrics(self, i: int) -> metrics.ChannelMetrics:
        """Metrics of run ``i``'s theta channel (the functions :meth:`Run.score` uses)."""
        return metrics.from_kernel(self.theta_results[i])

    def activity(self, i: int) -> tuple[float, float]:
        """Run ``i``'s elevator activity: the RMS of the elevator flown (rad) and of its rate (rad/s)."""
        return float(self.theta_results[i, K.R_RMS_U]), float(self.theta_results[i, K.R_RMS_RATE])


def simulate_batch(ps: Sequence[Mapping[str, Any]], *, record: str = "full", parallel: bool = False,
                   progress: Callable[[int, int], None] | None = None) -> BatchRun:
    """Fly the N runs described by the validated parameters ``ps`` together.

    Args:
        ps: one parameter dict per run; they may differ only in :data:`PER_RUN_KEYS`.
        record: ``full`` keeps every series (:meth:`BatchRun.run` rebuilds each run's
            :class:`Run`); ``theta`` keeps only theta's metrics (Monte Carlo: constant memory).
        parallel: spread the runs over numba's threads (``record='theta'`` only).
        progress: called as ``progress(k, steps)`` before and after the flight.

    Run ``i`` gives the same numbers as ``simulate(ps[i])``.
    """
    if record not in RECORDS:
        raise ValueError(f"record {record!r}: expected one of {RECORDS}")
    check_batch(ps)
    p = ps[0]
    plant = BatchPlant(ps)
    law = Law(p, plant.a0, plant.b0)
    r = reference_from_params(p)
    h_ns = period_ns(p["control_rate_hz"])
    n = step_count(p)
    if progress is not None:
        progress(0, n)
    scfg, keys = sensor_cfgs(ps)
    acfg = np.stack([Actuator.from_params(q, h_ns).cfg for q in ps])
    batch = flight.pack(n, h_ns, np.asarray(p["x0"], float), r, plant, disturbance_cfgs(ps), acfg, scfg, keys, law,
                        p["metrics.band_pct"], p["metrics.ess_window_s"])
    rec, results = flight.fly(batch, record=record == "full", parallel=parallel)
    if progress is not None:
        progress(n, n)
    t = np.arange(n + 1) * h_ns * 1e-9
    out = BatchRun([dict(q) for q in ps], plant, plant.iy_ratio, t, r, results)
    if rec is not None:  # the kernel keeps (N, steps + 1, ...); a batch is (steps + 1, N, ...)
        for name, a in rec.items():
            setattr(out, name, np.swapaxes(a, 0, 1))
    return out


def simulate(p: Mapping[str, Any]) -> Run:
    """Run the flight described by the validated parameters ``p`` (a batch of one)."""
    return simulate_batch([p]).run(0)
