"""Parameters of the plant side: vehicle, aerodynamics, uncertainty, run timing."""
from __future__ import annotations

from .disturbance import DISTURBANCE_SPECS
from .model import AERO_SPECS, VEHICLE_SPECS
from .schema import ParamSpec

UNCERTAINTY_SPECS = (
    ParamSpec("delta_iy", "double", 0.2, "", "inertia uncertainty: Iy = Iy0 (1 + delta_iy (2r - 1)), r ~ U(0,1) from seed",
              0.0, 0.9),
    ParamSpec("delta_mu_deg", "double", 2.0, "deg", "modelling error: true track inclination mu* = mu_ide + delta_mu",
              -5.0, 5.0),
    ParamSpec("seed", "integer", 0, "", "seed of the run's random draws (inertia)", 0, 2 ** 63 - 1),
)

RUN_SPECS = (
    ParamSpec("control_rate_hz", "double", 1000.0, "Hz", "control (and lockstep) rate; the period is rounded to whole ns",
              1.0, 1.0e5),
    ParamSpec("physics_substeps", "integer", 2, "", "RK4 substeps per control period", 1, 1000),
    ParamSpec("duration_s", "double", 20.0, "s", "simulated flight time", 0.0, 1.0e6, low_open=True),
    ParamSpec("x0", "double_array", (0.0, 0.0, 0.0), "rad, rad/s, rad", "initial state [alpha, q, theta]",
              -1.0, 1.0, length=3),
)

PLANT_SPECS = VEHICLE_SPECS + AERO_SPECS + UNCERTAINTY_SPECS + RUN_SPECS + DISTURBANCE_SPECS
