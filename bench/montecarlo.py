"""Monte Carlo throughput and scale: the compiled campaign on 1 and 2 cores, 1k to 100k runs.

All in this one process, side by side (paper_harsh, hybrid law, 20 s at 1 kHz, varying the
inertia, the modelling error and the disturbance phases):

1. 1000 runs on 1 and on every core (numba threads): goal <= 1.5 s on 2 cores with a parallel
   speed-up >= 1.8x; where a run-step's time goes: the same campaign without the sines, then
   without the tanh too; the libm calls alone (the floor while a campaign equals ``simulate()``
   bit for bit); the shipped one-run loop against a twin compiled with numba's reference
   counting (why no kernel allocates);
2. how time grows with runs (1k, 10k, 100k on every core) and with the backend (Dask's
   LocalCluster, 1k and 10k), each streaming its per-run table to a CSV (``--per-run``), as a
   large campaign is run; the peak resident memory after each size (memory must not grow with
   the runs' length, and with their number only by the metric columns, 49 bytes a run);
   goal: 100,000 runs <= 3 min on 2 cores.

``--quick`` shortens every flight to 2 s and stops at 10k runs (a smoke test of the script);
``--max-runs N`` caps the scale series.
"""
from __future__ import annotations

import argparse
import math
import os
import resource
import statistics
import sys
import time

from hfv_control.sim.montecarlo import Campaign, run_campaign

VARY = ("delta_iy", "delta_mu_deg", "disturbance_phase")


def rss_mib() -> float:
    """Peak resident memory of this process so far (MiB)."""
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def campaign(runs: int, dur: float, workers: int, backend: str = "local", sets: tuple = (),
             per_run: str | None = None) -> float:
    c = Campaign(laws=("hybrid",), runs=runs, vary=VARY, sets=(f"duration_s={dur}", *sets), chunk_size=1000)
    t0 = time.perf_counter()
    run_campaign(c, workers=workers, backend=backend, progress="off", per_run=per_run)
    return time.perf_counter() - t0


def libm_floor(runs: int, steps: int, cores: int) -> float:
    """Seconds for the libm calls of ``runs`` x ``steps`` run-steps over ``cores`` threads: the
    disturbance's three ``sin`` (the paper's frequencies, a phase per run) and the observer's three
    ``tanh`` (arguments within +-1, as the sliding surface gives), and the few integer and
    float operations that make their arguments: an estimate of the floor, not a proof."""
    import numba
    import numpy as np
    from numba import njit, prange

    @njit(parallel=True, cache=False)
    def calls(runs, steps, out):
        for i in prange(runs):
            acc = 0.0
            for k in range(steps):
                t = (k * 1_000_000) * 1e-9
                acc += math.sin(0.1 * t + 0.001 * i) + math.sin(t + 0.002 * i) + math.sin(10.0 * t + 0.003 * i)
                s = ((k * 7919 + i) % 2001 - 1000) * 1e-3
                acc += math.tanh(s) + math.tanh(0.5 * s) + math.tanh(-0.25 * s)
            out[i] = acc

    out = np.empty(runs)
    threads = numba.get_num_threads()
    numba.set_num_threads(min(cores, numba.config.NUMBA_NUM_THREADS))
    try:
        calls(2, 2, out[:2])
        t0 = time.perf_counter()
        calls(runs, steps, out)
        return time.perf_counter() - t0
    finally:
        numba.set_num_threads(threads)


def refcount_twin(runs: int, n: int) -> tuple[float, float]:
    """Seconds for ``runs`` flights of ``n`` steps in one thread (paper_harsh, hybrid) through the
    JIT build of ``fly_serial`` (the AOT build is the same code) and through a twin compiled from
    the same source with numba's reference counting on: what ``_nrt=False`` saves."""
    import importlib.util
    import tempfile
    from pathlib import Path

    import numpy as np

    import hfv_kernels.step as step
    from hfv_control.sim import flight
    from hfv_control.sim.montecarlo import SCHEMA

    src = Path(step.__file__).read_text().replace("_nrt=False", "_nrt=True").replace("cache=True", "cache=False")
    with tempfile.TemporaryDirectory(prefix="hfv-bench-") as d:
        path = Path(d) / "step_refcounted.py"
        path.write_text(src)
        spec = importlib.util.spec_from_file_location("step_refcounted", path)
        twin = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(twin)
    c = Campaign(laws=("hybrid",), runs=runs, vary=VARY, sets=(f"duration_s={n / 1000}",), chunk_size=runs)
    task = c.task("hybrid", 0, runs)
    calls = {}

    def capture(*args):
        calls["args"] = args
    saved = flight.K.fly_serial
    flight.K.fly_serial = capture
    try:
        from hfv_control.sim.offline import simulate_batch
        simulate_batch([SCHEMA.resolve(o, base=task.base) for o in task.overrides], record="theta")
    finally:
        flight.K.fly_serial = saved
    args = calls["args"]
    results = args[-2]
    times, got = {}, {}
    for name, fn in (("twin", twin.fly_serial), ("shipped", step.fly_serial)):
        fn(*args)  # compile (the twin) or load from the cache
        best = math.inf
        for _ in range(3):
            t0 = time.perf_counter()
            fn(*args)
            best = min(best, time.perf_counter() - t0)
        times[name], got[name] = best, results.copy()
    if not np.array_equal(got["twin"], got["shipped"], equal_nan=True):
        raise AssertionError("the reference-counted twin flew other numbers")
    return times["twin"], times["shipped"]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="bench/montecarlo.py")
    ap.add_argument("--quick", action="store_true", help="2 s flights, up to 10k runs")
    ap.add_argument("--max-runs", type=int, default=100_000)
    args = ap.parse_args(argv)
    dur = 2.0 if args.quick else 20.0
    cores = os.cpu_count() or 1
    top = min(args.max_runs, 10_000 if args.quick else args.max_runs)
    campaign(20, 0.05, 1)  # warm: the kernels from numba's cache
    campaign(20, 0.05, cores)

    print(f"paper_harsh, hybrid, {dur:g} s flights at 1 kHz, varying {', '.join(VARY)}; {cores} cores")
    # three rounds, 1 worker then all, back to back: the machine's load moves single runs by 40 %,
    # and a round's ratio is taken over runs a few seconds apart
    rounds = [(campaign(1000, dur, 1), campaign(1000, dur, cores)) for _ in range(3)]
    t1 = statistics.median(a for a, _ in rounds)
    tn = statistics.median(b for _, b in rounds)
    speedup = statistics.median(a / b for a, b in rounds)
    steps = 1000 * (20001 if not args.quick else 2001)
    print(f"{'1000 runs, 1 worker':<40} {t1:8.2f} s  {steps / t1 / 1e6:6.2f} M run-steps/s"
          f"  (median of 3: {', '.join(f'{a:.2f}' for a, _ in rounds)})")
    print(f"{f'1000 runs, {cores} workers (threads)':<40} {tn:8.2f} s  {steps / tn / 1e6:6.2f} M run-steps/s"
          f"  (median of 3: {', '.join(f'{b:.2f}' for _, b in rounds)})")
    if not args.quick:
        print(f"goal: 1000 runs x 20 s <= 1.5 s on 2 cores: {tn:.2f} s ({'met' if tn <= 1.5 else 'not met'})")
    print(f"goal: parallel speed-up >= 1.8x: {speedup:.2f}x, the median of the rounds' "
          f"{', '.join(f'{a / b:.2f}' for a, b in rounds)} ({'met' if speedup >= 1.8 else 'not met'})")
    # the same campaign with one-step flights: what is not the compiled flight (drawing each run's
    # parameters, validating them, building its plant and configurations) runs in Python on one core
    setup = min(campaign(1000, 0.001, cores) for _ in range(3))
    print(f"{'1000 runs of one step (the set-up)':<40} {setup:8.2f} s"
          f"  ({100 * setup / tn:.0f} % of the 1000-run campaign)")
    # Where a run-step's time goes: the libm calls (the disturbance's three sines, the observer's
    # three tanh) are what the arithmetic cannot do without; the same campaign without them.
    no_sin = campaign(1000, dur, cores, sets=("disturbance_scale=0",))
    no_libm = campaign(1000, dur, cores, sets=("disturbance_scale=0", "observer.switching=sign"))
    print(f"{'1000 runs without the sines':<40} {no_sin:8.2f} s"
          f"  (the 3 sines: {(tn - no_sin) / steps * cores * 1e9:.0f} ns"
          f" of a run-step's {tn / steps * cores * 1e9:.0f} ns per core)")
    print(f"{'... and with sign for tanh':<40} {no_libm:8.2f} s"
          f"  (the 3 tanh: {(no_sin - no_libm) / steps * cores * 1e9:.0f} ns;"
          f" the rest of the step: {no_libm / steps * cores * 1e9:.0f} ns)")

    floor = libm_floor(1000, 20001 if not args.quick else 2001, cores)
    print(f"{'the libm calls alone (3 sin, 3 tanh)':<40} {floor:8.2f} s"
          f"  ({floor / steps * cores * 1e9:.0f} ns a run-step per core:"
          f" the least 1000 runs can take while a campaign's run equals simulate() bit for bit)")
    with_nrt, without = refcount_twin(100, 20000 if not args.quick else 2000)
    print(f"{'100 runs in one thread, fly_serial (JIT)':<40} {without:8.2f} s"
          f"  against {with_nrt:.2f} s for the same source "
          f"compiled with numba's reference counting (_nrt=True): {with_nrt / without:.2f}x")

    import tempfile
    scratch = tempfile.TemporaryDirectory(prefix="hfv-bench-")  # removed at exit, with the 100k-row CSV
    rows = os.path.join(scratch.name, "runs.csv")
    print(f"\nscale ({cores} workers, the per-run table streamed to a CSV; peak resident memory after each)")
    print(f"{'runs':>8} {'backend':>8} {'seconds':>9} {'s per 1k runs':>14} {'peak RSS MiB':>13}")
    sizes = [n for n in (1_000, 10_000, 100_000) if n <= top]
    times = {}
    for n in sizes:
        t = campaign(n, dur, cores, per_run=rows)
        times[n] = t
        print(f"{n:>8} {'local':>8} {t:>9.1f} {1000 * t / n:>14.2f} {rss_mib():>13.0f}")
    for n in [s for s in sizes if s <= 10_000]:
        t = campaign(n, dur, cores, backend="dask", per_run=rows)
        print(f"{n:>8} {'dask':>8} {t:>9.1f} {1000 * t / n:>14.2f} {rss_mib():>13.0f}")
    if 100_000 in times and not args.quick:
        t = times[100_000]
        print(f"goal: 100,000 runs x 20 s <= 3 min on 2 cores: {t:.0f} s ({'met' if t <= 180 else 'not met'})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
