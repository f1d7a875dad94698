"""The paper's linear longitudinal model (docs/design.md section 1).

State ``x = [alpha, q, theta]`` (rad, rad/s, rad), perturbations about trim;
input ``u = delta_e`` (rad). Everything here is pure numpy.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, fields
from typing import Any, Mapping

import numpy as np

from hfv_plant.schema import ParamSpec

#: The paper's explicit degree factor (it uses 57.3, not 180/pi).
DEG_FACTOR = 57.3

VEHICLE_SPECS = (
    ParamSpec("vehicle.mass_kg", "double", 9295.44, "kg", "vehicle mass m (Table 2)", 0.0, 1.0e8, low_open=True),
    ParamSpec("vehicle.iy0_kg_m2", "double", 75673.8, "kg m^2", "nominal pitch inertia Iy0 (Table 2)", 0.0, 1.0e10,
              low_open=True),
    ParamSpec("vehicle.wing_area_m2", "double", 28.87, "m^2", "reference wing area S (Table 2)", 0.0, 1.0e4,
              low_open=True),
    ParamSpec("vehicle.span_m", "double", 9.144, "m", "reference length b (Table 2)", 0.0, 1.0e3, low_open=True),
    ParamSpec("vehicle.rho_kg_m3", "double", 1.22, "kg/m^3", "air density rho (Table 2)", 0.0, 100.0, low_open=True),
    ParamSpec("vehicle.speed_m_s", "double", 5104.41, "m/s", "flight speed V (Table 2; Mach 15)", 0.0, 1.0e5,
              low_open=True),
    ParamSpec("vehicle.gravity_m_s2", "double", 9.806, "m/s^2", "gravity g (Table 2)", 0.0, 100.0, low_open=True),
    ParamSpec("vehicle.thrust_p0", "double", 15.1, "N", "thrust P0 in Y_alpha (eq. 5)", 0.0, 1.0e9),
    ParamSpec("vehicle.alpha0_deg", "double", 3.25, "deg", "trim angle of attack alpha0", -30.0, 30.0),
    ParamSpec("vehicle.mu_ide_deg", "double", 0.0, "deg", "ideal track inclination mu_ide used by the nominal model",
              -30.0, 30.0),
    ParamSpec("vehicle.l_xs_m", "double", 0.0, "m", "overload sensor offset from the centre of gravity (Nys)",
              -50.0, 50.0),
)

AERO_SPECS = (
    ParamSpec("aero.cz_a", "double", 0.6203 / DEG_FACTOR, "1/deg", "lift slope Cz_alpha (winged cone, Mach 15)",
              -1.0, 1.0),
    ParamSpec("aero.cz_de", "double", 0.0, "1/deg", "lift due to elevator Cz_delta_e", -1.0, 1.0),
    ParamSpec("aero.cm_a", "double", 0.003446 / DEG_FACTOR, "1/deg",
              "pitch stiffness Cm_alpha (>0: statically unstable)", -1.0, 1.0),
    ParamSpec("aero.cm_de", "double", 0.0292 / DEG_FACTOR, "1/deg", "elevator effectiveness Cm_delta_e", -1.0, 1.0),
    ParamSpec("aero.cm_ad", "double", 0.0, "1/rad", "Cm_alphadot per normalised rate alphadot*b/V", -10.0, 10.0),
    ParamSpec("aero.cm_q", "double", -0.11685, "1/rad", "pitch damping Cm_q per normalised rate q*b/V", -10.0, 10.0),
)


@dataclass(frozen=True)
class Vehicle:
    """Table 2 of the paper (SI units, angles in rad)."""

    mass: float
    iy0: float
    wing_area: float
    span: float
    rho: float
    speed: float
    gravity: float
    thrust_p0: float
    alpha0: float
    mu_ide: float
    l_xs: float

    @property
    def qbar(self) -> float:
        """Dynamic pressure 0.5 rho V^2."""
        return 0.5 * self.rho * self.speed ** 2


@dataclass(frozen=True)
class Aero:
    """Aerodynamic coefficients in the paper's units (see docs/design.md table)."""

    cz_a: float
    cz_de: float
    cm_a: float
    cm_de: float
    cm_ad: float
    cm_q: float


def vehicle_from_params(p: Mapping[str, Any]) -> Vehicle:
    return Vehicle(
        mass=p["vehicle.mass_kg"], iy0=p["vehicle.iy0_kg_m2"], wing_area=p["vehicle.wing_area_m2"],
        span=p["vehicle.span_m"], rho=p["vehicle.rho_kg_m3"], speed=p["vehicle.speed_m_s"],
        gravity=p["vehicle.gravity_m_s2"], thrust_p0=p["vehicle.thrust_p0"],
        alpha0=math.radians(p["vehicle.alpha0_deg"]), mu_ide=math.radians(p["vehicle.mu_ide_deg"]),
        l_xs=p["vehicle.l_xs_m"])


def aero_from_params(p: Mapping[str, Any]) -> Aero:
    return Aero(**{f.name: p[f"aero.{f.name}"] for f in fields(Aero)})


@dataclass(frozen=True)
class Derivatives:
    """Dimensional derivatives of eqs. 5-10 (1/s, 1/s^2)."""

    y_a: float
    y_de: float
    mz_a: float
    mz_de: float
    mz_ad: float
    mz_q: float


def derivatives(vehicle: Vehicle, aero: Aero, iy: float | None = None) -> Derivatives:
    """Eqs. 5-10 with inertia ``iy`` (default: the nominal Iy0)."""
    v = vehicle
    iy = v.iy0 if iy is None else iy
    qs = v.qbar * v.wing_area
    half_rvsb2 = 0.5 * v.rho * v.speed * v.wing_area * v.span ** 2
    return Derivatives(
        y_a=(v.thrust_p0 * math.cos(v.alpha0) / DEG_FACTOR + DEG_FACTOR * aero.cz_a * qs) / (v.mass * v.speed),
        y_de=DEG_FACTOR * aero.cz_de * qs / (v.mass * v.speed),
        mz_a=DEG_FACTOR * aero.cm_a * qs * v.span / iy,
        mz_de=DEG_FACTOR * aero.cm_de * qs * v.span / iy,
        mz_ad=aero.cm_ad * half_rvsb2 / iy,
        mz_q=aero.cm_q * half_rvsb2 / iy,
    )


def state_matrices(vehicle: Vehicle, aero: Aero, *, mu: float | None = None,
                   iy: float | None = None) -> tuple[np.ndarray, np.ndarray]:
    """``A`` (3x3) and ``B`` (3,) for track inclination ``mu`` (rad) and inertia ``iy``."""
    mu = vehicle.mu_ide if mu is None else mu
    d = derivatives(vehicle, aero, iy)
    gs = vehicle.gravity / vehicle.speed * math.sin(mu)
    a0 = (-d.y_a + gs, 1.0, -gs)
    a1 = (d.mz_a - d.mz_ad * (d.y_a - gs), d.mz_q + d.mz_ad, -d.mz_ad * gs)
    b = (-d.y_de, d.mz_de - d.mz_ad * d.y_de, 0.0)
    # checked as floats, before any array is built: a campaign builds two pairs a run
    if not all(map(math.isfinite, (*a0, *a1, *b))):
        raise ValueError("the vehicle and aerodynamic parameters give a non-finite A or B")
    return np.array([a0, a1, (0.0, 1.0, 0.0)]), np.array(b)


def nominal_model(p: Mapping[str, Any]) -> tuple[np.ndarray, np.ndarray]:
    """``A0, B0``: what the controller and observer know of the vehicle (mu_ide, Iy0)."""
    return state_matrices(vehicle_from_params(p), aero_from_params(p))


OUTPUT_LABELS = ("alphadot", "alpha", "q", "theta", "qdot", "mu", "nys")


def outputs(x: np.ndarray, u: np.ndarray, d: np.ndarray, a: np.ndarray, b: np.ndarray,
            vehicle: Vehicle) -> np.ndarray:
    """Measured outputs ``[alphadot, alpha, q, theta, qdot, mu, Nys]``.

    The rates are the plant's true derivatives, disturbance included (what a rate sensor
    would see): ``y = C x + D u + [d0, 0, 0, 0, d1]`` with C and D of docs/design.md section
    1.3; the compiled :func:`hfv_kernels.step.outputs`, whose qdot is the one the incremental
    laws get offline.
    Works on a batch: ``x``, ``d`` of shape (..., 3), ``u`` of shape (...).
    """
    from hfv_kernels import K as kernels, rows
    f = lambda v: np.ascontiguousarray(v, dtype=float)  # noqa: E731
    x = f(x)
    shape = x.shape[:-1]
    xs = x.reshape(-1, 3)
    n = xs.shape[0]
    us = rows(u, shape).reshape(n)
    ds = rows(d, shape + (3,)).reshape(n, 3)
    out = np.empty((n, 7))
    a, b = f(a), f(b)
    if a.ndim == 2 and n == 1:  # one state (the plant node's step): no broadcast view to build
        a, b = a[None], b[None]
    else:
        a, b = np.broadcast_to(a, (n, 3, 3)), np.broadcast_to(b, (n, 3))
    kernels.outputs_batch(a, b, vehicle.speed / vehicle.gravity, vehicle.l_xs / vehicle.gravity, xs, us, ds, out)
    return out.reshape(shape + (7,))


def inertia_draw(iy0: float, delta_iy: float, seed: int) -> float:
    """``Iy = Iy0 (1 + dIy (2r - 1))`` with ``r ~ U(0,1)`` drawn from ``seed``.

    ``r`` is the first double of ``numpy.random.default_rng(seed)``.
    """
    r = np.random.default_rng(seed).random()
    return iy0 * (1.0 + delta_iy * (2.0 * r - 1.0))


@dataclass(frozen=True)
class Plant:
    """Truth plant and nominal model of one run."""

    vehicle: Vehicle
    aero: Aero
    iy: float
    mu_true: float
    a: np.ndarray
    b: np.ndarray
    a0: np.ndarray
    b0: np.ndarray

    @classmethod
    def build(cls, vehicle: Vehicle, aero: Aero, *, iy: float, delta_mu: float,
              nominal: tuple[np.ndarray, np.ndarray] | None = None) -> "Plant":
        """``nominal``: ``(A0, B0)`` of this vehicle and aerodynamics if already at hand (shared, not copied)."""
        a, b = state_matrices(vehicle, aero, mu=vehicle.mu_ide + delta_mu, iy=iy)
        a0, b0 = state_matrices(vehicle, aero) if nominal is None else nominal
        return cls(vehicle, aero, iy, vehicle.mu_ide + delta_mu, a, b, a0, b0)

    @property
    def iy_ratio(self) -> float:
        return self.iy / self.vehicle.iy0
