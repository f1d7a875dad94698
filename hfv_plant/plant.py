"""The truth plant of a run: its matrices, its RK4 step, and the batch of N plants.

Time is integer nanoseconds everywhere: the control period is :func:`period_ns`
and ``t_k = k h_ns * 1e-9``.
"""
from __future__ import annotations

import math
from typing import Any, Mapping, Sequence

import numpy as np

from hfv_kernels import K as kernels, rows
from hfv_plant.integrate import LinearRK4
from hfv_plant.model import Plant, aero_from_params, inertia_draw, vehicle_from_params
from hfv_plant.schema import ParameterError

#: The smallest fixed ``iy_ratio`` (the smallest inertia ``delta_iy`` can draw).
IY_RATIO_MIN = 0.1


def period_ns(rate_hz: float) -> int:
    """The control period in whole nanoseconds (time is integer ns everywhere)."""
    return int(round(1e9 / rate_hz))


def build_plant(p: Mapping[str, Any], like: Plant | None = None) -> Plant:
    """Truth plant and nominal model of the run described by ``p``; the nominal model is
    ``like``'s if that plant has the same vehicle and aerodynamics (a batch's runs)."""
    vehicle, aero = vehicle_from_params(p), aero_from_params(p)
    ratio = p["iy_ratio"]
    if 0.0 < ratio < IY_RATIO_MIN:  # below any inertia delta_iy can draw (and 1/Iy without bound)
        raise ParameterError(f"iy_ratio {ratio!r}: allowed 0 (drawn from seed) or {IY_RATIO_MIN:g} to 10")
    iy = vehicle.iy0 * ratio if ratio > 0 else inertia_draw(vehicle.iy0, p["delta_iy"], p["seed"])
    nominal = None
    if like is not None and like.vehicle == vehicle and like.aero == aero:
        nominal = (like.a0, like.b0)
    return Plant.build(vehicle, aero, iy=iy, delta_mu=math.radians(p["delta_mu_deg"]), nominal=nominal)


def step_count(p: Mapping[str, Any]) -> int:
    """Number of plant steps N; the run has N + 1 states ``x_0 .. x_N``."""
    return int(round(p["duration_s"] * 1e9 / period_ns(p["control_rate_hz"])))


def _f(a) -> np.ndarray:
    return np.ascontiguousarray(a, dtype=float)


class PlantStepper:
    """The truth plant's step 5: RK4 over one period with ``u_k``, ``d_k`` held (the compiled
    :func:`hfv_kernels.step.plant_step`, as offline)."""

    def __init__(self, plant: Plant, p: Mapping[str, Any]):
        h = period_ns(p["control_rate_hz"]) * 1e-9
        self.b = plant.b
        # a stack of one: the same arithmetic as BatchPlant's for a batch of one (offline)
        rk4 = LinearRK4(_f(plant.a)[None], h, p["physics_substeps"])
        self.phi_t, self.gamma_t, self.b1 = _f(rk4.phi_t), _f(rk4.gamma_t), _f(plant.b)[None]

    def step(self, x: np.ndarray, u: np.ndarray, d: np.ndarray) -> np.ndarray:
        x = np.atleast_2d(_f(x))
        out = np.empty((1, 3))
        kernels.plant_step_batch(self.phi_t, self.gamma_t, self.b1, x, _f(u).reshape(-1),
                                 rows(d, x.shape), out)
        return out


class BatchPlant:
    """The N truth plants of a batch: per-run ``A`` (N, 3, 3), ``B`` (N, 3).

    Each run's period is the exact linear map of RK4 over its own ``A``
    (``phi_t``, ``gamma_t``: :class:`hfv_plant.integrate.LinearRK4` of the
    stack), which the compiled loop (``hfv_kernels.step.plant_step``) applies
    with the same operation order as :class:`PlantStepper`, so a single run gives
    the plant node's numbers bit for bit.
    """

    def __init__(self, ps: Sequence[Mapping[str, Any]]):
        first = build_plant(ps[0])
        self.plants = [first] + [build_plant(p, like=first) for p in ps[1:]]
        self.vehicle, self.a0, self.b0 = first.vehicle, first.a0, first.b0
        self.a = _f(np.stack([pl.a for pl in self.plants]))
        self.b = _f(np.stack([pl.b for pl in self.plants]))
        self.iy_ratio = np.array([pl.iy_ratio for pl in self.plants])
        p = ps[0]
        h = period_ns(p["control_rate_hz"]) * 1e-9
        #: per run: the transposed RK4 matrices of one period (LinearRK4 of the stack of truth models)
        rk4 = LinearRK4(self.a, h, p["physics_substeps"])
        self.phi_t, self.gamma_t = _f(rk4.phi_t), _f(rk4.gamma_t)

    def step(self, x: np.ndarray, u: np.ndarray, d: np.ndarray) -> np.ndarray:
        """Step 5 for all runs: ``x_{k+1}`` from ``x_k``, ``u_k``, ``d_k`` (held)."""
        x = np.atleast_2d(_f(x))
        out = np.empty_like(x)
        kernels.plant_step_batch(self.phi_t, self.gamma_t, self.b, x, rows(u, x.shape[:1]),
                                 rows(d, x.shape), out)
        return out
