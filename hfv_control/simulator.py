"""Offline simulator: one scenario through the discrete scheme of control.md 5."""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Mapping

import numpy as np

from hfv_plant.disturbance import disturbance_from_params
from hfv_plant.integrate import LinearRK4
from hfv_plant.model import Plant, aero_from_params, inertia_draw, outputs, vehicle_from_params

from . import metrics
from .laws import Law, period_ns, reference_from_params


def build_plant(p: Mapping[str, Any]) -> Plant:
    """Truth plant and nominal model of the run described by ``p``."""
    vehicle = vehicle_from_params(p)
    iy = inertia_draw(vehicle.iy0, p["delta_iy"], p["seed"])
    return Plant.build(vehicle, aero_from_params(p), iy=iy, delta_mu=math.radians(p["delta_mu_deg"]))


def step_count(p: Mapping[str, Any]) -> int:
    """Number of plant steps N; the run has N + 1 states ``x_0 .. x_N``."""
    return int(round(p["duration_s"] * 1e9 / period_ns(p["control_rate_hz"])))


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

    def score(self) -> dict:
        p = self.params
        return metrics.score(self.t, self.x, self.r, band_pct=p["metrics.band_pct"],
                             window_s=p["metrics.ess_window_s"], scored=p["metrics.channels"])


class PlantStepper:
    """The truth plant's step 4: RK4 over one period with ``u_k``, ``d_k`` held."""

    def __init__(self, plant: Plant, p: Mapping[str, Any]):
        h = period_ns(p["control_rate_hz"]) * 1e-9
        self.b = plant.b
        self.rk4 = LinearRK4(plant.a, h, p["physics_substeps"])

    def step(self, x: np.ndarray, u: np.ndarray, d: np.ndarray) -> np.ndarray:
        return self.rk4.step(x, u[:, None] * self.b + d)


def simulate(p: Mapping[str, Any]) -> Run:
    """Run the flight described by the validated parameters ``p``."""
    plant = build_plant(p)
    law = Law(p, plant.a0, plant.b0)
    stepper = PlantStepper(plant, p)
    dist = disturbance_from_params(p)
    r = reference_from_params(p)
    h_ns = period_ns(p["control_rate_hz"])
    n = step_count(p)

    t = np.arange(n + 1) * h_ns * 1e-9
    xs = np.empty((n + 1, 3))
    us = np.empty(n + 1)
    ds = np.empty((n + 1, 3))
    dh = np.empty((n + 1, 3))
    th1 = np.empty((n + 1, 3))
    th2 = np.empty(n + 1)
    xm = np.empty((n + 1, 3))

    x = np.array([p["x0"]], dtype=float)
    law.reset(x)
    for k in range(n + 1):
        u = law.step(x, r)
        d = dist((k * h_ns) * 1e-9)
        xs[k], us[k], ds[k], dh[k] = x[0], u[0], d, law.dhat[0]
        a1, a2, am = law.controller.adaptation()
        th1[k], th2[k], xm[k] = a1[0], a2[0], am[0]
        if k < n:
            x = stepper.step(x, u, d)
    y = outputs(xs, us, ds, plant.a, plant.b, plant.vehicle)
    return Run(dict(p), plant.iy_ratio, t, xs, us, ds, dh, th1, th2, xm, y, r)
