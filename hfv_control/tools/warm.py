"""Compile the kernels once: ``python -m hfv_control.tools.warm``.

Two builds of the compiled step (:mod:`hfv_kernels.step`), both kept on disk: the ahead-of-time
module the nodes and offline flights load without numba (:mod:`hfv_kernels.aot`, about a
minute to build), and numba's JIT cache for what the AOT build has not (the threaded
campaign) or everything when there is no AOT build (no C compiler, ``HFV_KERNELS=jit``). A cold
JIT cache costs tens of seconds in the first process that needs it. ``make venv`` and the test
session run this first, with the argument types the tools and nodes use, so that no later
process pays either.
"""
from __future__ import annotations

import sys
import time
import warnings

import numpy as np


def warm() -> float:
    """Fly what every path of the package flies, briefly; returns the seconds it took."""
    from hfv_control.core.laws import LAWS, Law, reference_from_params
    from hfv_control.sim.offline import simulate, simulate_batch
    from hfv_control.sim.scenarios import run_parameters
    from hfv_plant.actuator import Actuator
    from hfv_plant.sensors import Sensors
    from hfv_plant.disturbance import disturbance_from_params
    from hfv_plant.model import outputs
    from hfv_plant.integrate import LinearRK4
    from hfv_plant.plant import PlantStepper, build_plant

    from hfv_control.core.projection import ProjectionWarning

    t0 = time.perf_counter()
    with warnings.catch_warnings():  # the boxes of these throwaway laws are not flown
        warnings.simplefilter("ignore", ProjectionWarning)
        for law in LAWS:
            p = run_parameters("paper_harsh", law=law, sets={
                "duration_s": 0.01, "elevator_limit_deg": 1.0, "elevator_bandwidth_rad_s": 60.0,
                "elevator_delay_steps": 2, "sensor.noise_std": 1e-3, "sensor.delay_steps": 1,
                "adaptive.sigma": 1.0, "adaptive.emod": 0.5})
            simulate(p).score()  # the whole-flight kernel, the metrics
            simulate_batch([p, dict(p, seed=1)], record="theta", parallel=True)  # campaigns
            plant = build_plant(p)
            law_ = Law(p, plant.a0, plant.b0)  # the nodes' per-step path
            x = np.zeros((1, 3))
            law_.reset(x)
            law_.step(x, reference_from_params(p), qdot=np.zeros(1), u_prev=np.zeros(1))
            law_.step(x, reference_from_params(p), qdot=np.zeros(1), u_prev=None)
    stepper = PlantStepper(plant, p)
    stepper.step(x, np.zeros(1), np.zeros((1, 3)))
    outputs(x, np.zeros(1), np.zeros((1, 3)), plant.a, plant.b, plant.vehicle)
    disturbance_from_params(p)(0.0)
    Actuator(0.1, 0.01, 2, 60.0).fly(np.zeros(1))
    Actuator(0.1, 0.01).apply(np.zeros(1), np.zeros(1))
    Sensors(p).measure(0, x, 0.0)
    LinearRK4(plant.a, 1e-3, 2).step(x, np.ones((1, 3)))  # the bare RK4 map
    return time.perf_counter() - t0


def build_aot() -> str:
    """The AOT build (:func:`hfv_kernels.aot.build`); on failure a warning, and the JIT serves."""
    from hfv_kernels import aot
    if aot.jit_asked_for():
        return "not used (HFV_KERNELS=jit or NUMBA_DISABLE_JIT=1)"
    try:
        return str(aot.build())
    except Exception as e:  # noqa: BLE001 - the JIT path works without it
        print(f"hfv_control: warning: no AOT build of the kernels, nodes will start about a second slower"
              f" ({e})", file=sys.stderr)
        return "failed"


def main(argv=None) -> int:
    t0 = time.perf_counter()
    built = build_aot()
    t1 = time.perf_counter()
    from hfv_kernels import K
    seconds = warm()
    print(f"hfv_control: kernels built ahead of time: {built} ({t1 - t0:.1f} s); {K.source} serves the steps,"
          f" JIT cache warm ({seconds:.1f} s)", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
