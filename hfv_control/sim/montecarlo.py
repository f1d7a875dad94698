"""``hfv-montecarlo``: robustness campaigns, N runs per law, vectorised over runs.

Each run ``i`` (0 .. N-1) of a campaign with ``--seed S`` has the *draw seed*
``S + i``; every random quantity of the run comes from
``numpy.random.default_rng(S + i)``, always drawn in this order (whatever is
varied, so turning one variation on does not change the others' values)::

    r      = rng.random()      # inertia: the draw hfv-sim --seed S+i makes
    u_mu   = rng.random()      # modelling error
    u_phi  = rng.random(3)     # disturbance phases (alpha, q, theta channels)
    u_s    = rng.random()      # disturbance scale
    u_n    = rng.random()      # elevator transport delay
    u_w    = rng.random()      # elevator servo bandwidth
    u_e    = rng.random()      # sensor noise factor

``--vary`` chooses which of them replace the scenario's value (see
:data:`VARIATIONS`); anything not varied is what ``hfv-sim --seed S`` flies. The
actuator and sensor variations take an optional range, ``NAME=LO:HI``.

When the elevator is varied, the laws keep assuming the scenario's nominal actuator
(``model.actuator: custom`` with the scenario's values): what a designer knows is the
nominal servo, and a batch shares one law, so a per-run "assumed = true" would not
be the campaign the report describes. The rerun commands carry that setting.
Each run is a complete parameter set, so the worst run can be flown again with
the ``hfv-sim`` command the report prints (same numbers, to rounding).

The runs are split into chunks of ``--chunk-size`` consecutive runs; a chunk is
one :func:`hfv_control.sim.offline.simulate_batch` call (one compiled call that
flies its runs one after the other, or over numba's threads with ``--workers``),
and only theta's metrics and the elevator activity come back (streamed as each run
flies: constant memory per chunk). The chunks are drawn as they are flown (on Dask, a
window of them in flight), and with ``--per-run FILE.csv`` each chunk's rows of the per-run
table are written out as it completes, in run order, instead of kept: what a campaign then
holds grows only by the metric columns the statistics are taken on (49 bytes a run per
law). Each run is computed alone, so neither
``--workers``, ``--backend`` nor ``--chunk-size`` can change a single bit of the result.

The sensor noise is keyed by a run's ``seed``: ``S + i`` when ``delta_iy`` is varied, else
``S`` for every run, so ``--vary sensor_noise`` without ``delta_iy`` scales one noise
realisation instead of drawing a new one per run.

A run whose theta diverged (its error past 1 rad at some step, or not finite: ``hfv_plant.metrics``)
is counted (``diverged_rate``, the table's "diverged" column), is the law's worst run, and is
left out of the statistics of ess, ov and the activity, whose worst then reads "diverged":
statistics of the runs that stayed are never shown as the campaign's worst.
"""
from __future__ import annotations

import logging
import math
import shlex
import sys
import time
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Callable, Iterable, Iterator, Mapping

import numpy as np
from tqdm import tqdm

from hfv_plant.schema import ParameterError, did_you_mean, parse_assignment

from hfv_kernels import K
from hfv_control.progress import progress_meter
from hfv_control.sim.offline import ACTUATOR_KEYS
from hfv_control.sim.scenarios import check_scenario, run_parameters
from hfv_control.core.laws import LAWS
from hfv_control.core.specs import SCHEMA

if TYPE_CHECKING:
    from dask.typing import Key

#: What ``--vary`` can draw per run, and how (``S + i`` is the run's draw seed).
VARIATIONS: dict[str, str] = {
    "delta_iy": "inertia Iy = Iy0 (1 + delta_iy (2r - 1)), r ~ U(0, 1) the first double of "
                "default_rng(S + i), i.e. the run's seed is S + i and hfv-sim --seed S + i draws the same "
                "inertia; delta_iy itself keeps the scenario's value (0.2 in paper_harsh). "
                "Not varied: every run has the inertia of seed S",
    "delta_mu_deg": "modelling error delta_mu ~ U(-M, +M) deg, M = |delta_mu_deg| of the scenario (2 deg in "
                    "paper_harsh; --set delta_mu_deg=5 for the paper's whole +-5 deg). "
                    "Not varied: the scenario's delta_mu_deg",
    "disturbance_phase": "phase of each channel's disturbance sine ~ U(0, 2 pi), independent per channel "
                         "(disturbance.phase_rad). Not varied: the scenario's phases (0)",
    "disturbance_scale": "disturbance amplitude factor ~ U(0, s), s = disturbance_scale of the scenario (1). "
                         "Not varied: s",
    "elevator_delay_steps": "transport delay of the elevator, an integer ~ U{LO, ..., HI} control periods; "
                            "default range 0:n, n = the scenario's elevator_delay_steps (5 in paper_realistic). "
                            "The laws assume the scenario's nominal actuator",
    "elevator_bandwidth_rad_s": "servo natural frequency ~ U(LO, HI) rad/s; default range w/2:2w, w = the "
                                "scenario's elevator_bandwidth_rad_s (60 in paper_realistic). The laws assume the "
                                "scenario's nominal actuator",
    "sensor_noise": "every sensor noise standard deviation (sensor.noise_std, sensor.qdot_noise_std) times a "
                    "factor ~ U(LO, HI); default range 0:2. The realisation comes from the run's seed: a new one "
                    "per run only when delta_iy is varied too",
}
#: The variations that take a range ``NAME=LO:HI``; ``None``: the default depends on the scenario.
RANGED: dict[str, tuple[float, float] | None] = {"elevator_delay_steps": None, "elevator_bandwidth_rad_s": None,
                                                 "sensor_noise": (0.0, 2.0)}
DEFAULT_VARY = ("delta_iy",)
DEFAULT_LAWS = ("nominal", "adaptive", "hybrid")
DEFAULT_CHUNK = 250
BACKENDS = ("local", "dask")
#: Dask: chunks in flight per worker (submitted, not yet collected); the rest are not drawn yet.
DASK_WINDOW = 4
#: Where each completed chunk goes (its per-run rows: kept for the result, or written out).
Sink = Callable[["ChunkTask", Mapping[str, np.ndarray]], None]
#: How long ``--scheduler ADDR`` may take to answer before the campaign is refused.
CONNECT_TIMEOUT_S = 10.0

#: docs/design.md section 4's specification for the harsh hybrid case (printed "in spec"); the rate and
#: the choice of the worst run measure every law against them.
MARGINS = {"ts_s": 3.0, "ess": 1.5e-3, "ov_pct": 3.0}

METRICS = ("ts_s", "ess", "ov_pct")
#: Elevator activity per run: RMS of the elevator flown and of its rate.
ACTIVITY = ("u_rms_deg", "rate_rms_deg_s")
#: What a chunk brings back per run (:func:`run_chunk`) and the statistics are taken on.
COLUMNS = ("iy_ratio", "settled", "departed_s", "ts_s", "ess", "ov_pct", *ACTIVITY)
METRIC_LABELS = {"ts_s": "ts (s)", "ess": "ess (rad)", "ov_pct": "ov (%)", "u_rms_deg": "u rms (deg)",
                 "rate_rms_deg_s": "u' rms (deg/s)"}


def parse_vary(items: Iterable[str]) -> tuple[tuple[str, ...], dict[str, tuple[float, float]]]:
    """``--vary`` entries (``NAME`` or ``NAME=LO:HI``) as names and explicit ranges."""
    names, ranges = [], {}
    for item in items:
        name, sep, rng = item.partition("=")
        name = name.strip()
        if name not in VARIATIONS:
            raise ParameterError(f"--vary: unknown variation '{name}': allowed {', '.join(VARIATIONS)} or none"
                                 + did_you_mean(name, VARIATIONS))
        if name in names:
            raise ParameterError(f"--vary: '{name}' is listed twice")
        names.append(name)
        if not sep:
            continue
        if name not in RANGED:
            raise ParameterError(f"--vary {item}: '{name}' takes no range (those that do: {', '.join(RANGED)})")
        try:
            lo, hi = (float(v) for v in rng.split(":"))
        except ValueError:
            raise ParameterError(f"--vary {item}: the range must be LO:HI, two numbers") from None
        if not (math.isfinite(lo) and math.isfinite(hi)) or lo < 0 or hi < lo:
            raise ParameterError(f"--vary {item}: allowed 0 <= LO <= HI")
        if name == "elevator_delay_steps" and (lo != int(lo) or hi != int(hi)):
            raise ParameterError(f"--vary {item}: a delay range is in whole control periods")
        ranges[name] = (lo, hi)
    return tuple(names), ranges


# -- the campaign ------------------------------------------------------------

def yaml_value(v: Any) -> str:
    """A value as ``--set`` (YAML) reads it back exactly: floats keep a '.'."""
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(yaml_value(x) for x in v) + "]"
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        s = repr(v)
        if "e" in s and "." not in s.split("e")[0]:
            m, e = s.split("e")
            s = f"{m}.0e{e}"
        return s
    return str(v)


@dataclass
class Campaign:
    """What to fly: scenario, laws, runs and draws. ``sets`` are ``NAME=VALUE``
    overrides as on the command line (``--duration`` becomes ``duration_s=``)."""

    scenario: str = "paper_harsh"
    laws: tuple = DEFAULT_LAWS
    runs: int = 100
    seed: int = 0
    vary: tuple = DEFAULT_VARY
    sets: tuple = ()
    params_files: tuple = ()
    chunk_size: int = DEFAULT_CHUNK

    def __post_init__(self):
        self.laws = tuple(self.laws)
        self.vary = tuple(self.vary)
        self.sets = tuple(self.sets)
        self.params_files = tuple(self.params_files)
        check_scenario(self.scenario)
        if not self.laws:
            raise ParameterError("--laws: give at least one law")
        for law in self.laws:
            if law not in LAWS:
                raise ParameterError(f"--laws: unknown law '{law}': allowed one of {', '.join(LAWS)}"
                                     + did_you_mean(law, LAWS))
        if len(set(self.laws)) != len(self.laws):
            raise ParameterError("--laws: a law is listed twice")
        self.vary, explicit = parse_vary(self.vary)
        if isinstance(self.runs, bool) or not isinstance(self.runs, int) or self.runs < 1:
            raise ParameterError(f"--runs {self.runs!r}: allowed an integer >= 1")
        if isinstance(self.chunk_size, bool) or not isinstance(self.chunk_size, int) or self.chunk_size < 1:
            raise ParameterError(f"--chunk-size {self.chunk_size!r}: allowed an integer >= 1")
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0 \
                or self.seed + self.runs - 1 > 2 ** 63 - 1:
            raise ParameterError(f"--seed {self.seed!r}: allowed an integer >= 0 (seed + runs - 1 < 2^63)")
        self._parsed_sets = [parse_assignment(s) for s in self.sets]
        for name, _ in self._parsed_sets:
            if name in ("seed", "law"):
                raise ParameterError(f"--set {name}=...: use --seed / --laws")
        self._assumed: list[tuple[str, Any]] = []
        self._base = {law: self._base_params(law) for law in self.laws}
        self.ranges = self._ranges(explicit)
        if "delta_iy" in self.vary and self._base[self.laws[0]]["iy_ratio"] > 0:
            raise ParameterError("--vary delta_iy: iy_ratio fixes every run's inertia (set iy_ratio=0 to draw it)")
        if any(v in self.vary for v in ("elevator_delay_steps", "elevator_bandwidth_rad_s")):
            self._assume_nominal_actuator()

    def _base_params(self, law: str) -> dict[str, Any]:
        return run_parameters(self.scenario, law=law, params_files=self.params_files,
                              sets=[*self._parsed_sets, ("seed", self.seed), *self._assumed])

    def _ranges(self, explicit: Mapping[str, tuple[float, float]]) -> dict[str, tuple[float, float]]:
        base = self._base[self.laws[0]]
        out = {}
        for v in self.vary:
            if v not in RANGED:
                continue
            if v in explicit:
                out[v] = explicit[v]
            elif v == "elevator_delay_steps":
                out[v] = (0.0, float(base["elevator_delay_steps"]))
            elif v == "elevator_bandwidth_rad_s":
                w = base["elevator_bandwidth_rad_s"]
                if w == 0.0:
                    raise ParameterError("--vary elevator_bandwidth_rad_s: the scenario's servo is ideal (0 rad/s);"
                                         " give a range (elevator_bandwidth_rad_s=LO:HI) or --set a bandwidth")
                out[v] = (w / 2.0, 2.0 * w)
            else:
                fixed = RANGED[v]
                assert fixed is not None  # the names without a fixed range are those above
                out[v] = fixed
        lo, hi = out.get("elevator_bandwidth_rad_s", (1.0, 1.0))
        if lo == 0.0 and hi > 0.0:
            raise ParameterError("--vary elevator_bandwidth_rad_s: LO must be > 0 (0 is the ideal servo, not a"
                                 " slow one)")
        if "sensor_noise" in self.vary and not (any(base["sensor.noise_std"]) or base["sensor.qdot_noise_std"]):
            raise ParameterError("--vary sensor_noise: the scenario has no sensor noise to scale; --set"
                                 " sensor.noise_std=[...] (or fly paper_realistic)")
        return out

    def _assume_nominal_actuator(self) -> None:
        """The laws assume the scenario's actuator, fixed, while the truth varies (module docstring)."""
        base = self._base[self.laws[0]]
        if base["model.actuator"] != "plant":
            return
        self._assumed = [("model.actuator", "custom")] + [(f"model.{k}", base[k]) for k in ACTUATOR_KEYS]
        self._base = {law: self._base_params(law) for law in self.laws}

    def base_params(self, law: str) -> dict[str, Any]:
        """The validated parameters every run of ``law`` starts from."""
        return dict(self._base[law])

    def draw_seed(self, i: int) -> int:
        return self.seed + i

    def overrides(self, i: int) -> dict[str, Any]:
        """Run ``i``'s per-run parameters (the same for every law)."""
        base = self._base[self.laws[0]]
        rng = np.random.default_rng(self.draw_seed(i))
        rng.random()  # r of the inertia draw: hfv_plant.model.inertia_draw redraws it from the seed
        u_mu = rng.random()
        u_phi = rng.random(3)
        u_s = rng.random()
        u_n, u_w, u_e = (float(v) for v in rng.random(3))
        o: dict[str, Any] = {"seed": self.draw_seed(i) if "delta_iy" in self.vary else self.seed}
        if "delta_mu_deg" in self.vary:
            m = abs(base["delta_mu_deg"])
            o["delta_mu_deg"] = m * (2.0 * u_mu - 1.0)
        if "disturbance_phase" in self.vary:
            o["disturbance.phase_rad"] = tuple(float(v) for v in 2.0 * math.pi * u_phi)
        if "disturbance_scale" in self.vary:
            o["disturbance_scale"] = base["disturbance_scale"] * u_s
        if "elevator_delay_steps" in self.vary:
            lo, hi = self.ranges["elevator_delay_steps"]
            o["elevator_delay_steps"] = int(lo) + min(int(u_n * (hi - lo + 1)), int(hi - lo))
        if "elevator_bandwidth_rad_s" in self.vary:
            lo, hi = self.ranges["elevator_bandwidth_rad_s"]
            o["elevator_bandwidth_rad_s"] = lo + (hi - lo) * u_w
        if "sensor_noise" in self.vary:
            lo, hi = self.ranges["sensor_noise"]
            f = lo + (hi - lo) * u_e
            o["sensor.noise_std"] = tuple(f * v for v in base["sensor.noise_std"])
            o["sensor.qdot_noise_std"] = f * base["sensor.qdot_noise_std"]
        return o

    def chunks(self) -> list[tuple[int, int]]:
        """``[start, stop)`` of each chunk: fixed by ``runs`` and ``chunk_size`` only."""
        return [(a, min(a + self.chunk_size, self.runs)) for a in range(0, self.runs, self.chunk_size)]

    def order(self) -> list[tuple[str, int, int]]:
        """``(law, start, stop)`` of every chunk, in the order they are flown and reported."""
        return [(law, a, b) for law in self.laws for a, b in self.chunks()]

    def tasks(self) -> Iterator["ChunkTask"]:
        """Every law's chunks, each drawn when it is asked for: flown one after the other, a
        campaign holds one chunk's per-run parameters at a time, whatever its number of runs."""
        for chunk in self.order():
            yield self.task(*chunk)

    def task(self, law: str, start: int, stop: int) -> "ChunkTask":
        """Runs ``start .. stop - 1`` of ``law``, drawn now."""
        return ChunkTask(law, self.base_params(law), start, [self.overrides(i) for i in range(start, stop)],
                         [self.draw_seed(i) for i in range(start, stop)])

    def rerun_command(self, law: str, i: int) -> list[str]:
        """The ``hfv-sim`` command that flies run ``i`` of ``law`` alone."""
        o = self.overrides(i)
        cmd = ["hfv-sim", "--scenario", self.scenario, "--law", law]
        for f in self.params_files:
            cmd += ["--params-file", f]
        for s, (name, _) in zip(self.sets, self._parsed_sets):
            if name not in o:  # a per-run value replaces the campaign-wide one
                cmd += ["--set", s]
        cmd += ["--seed", str(o["seed"])]
        for name, value in self._assumed:
            cmd += ["--set", f"{name}={yaml_value(value)}"]
        for k in ("delta_mu_deg", "disturbance.phase_rad", "disturbance_scale", "elevator_delay_steps",
                  "elevator_bandwidth_rad_s", "sensor.noise_std", "sensor.qdot_noise_std"):
            if k in o:
                cmd += ["--set", f"{k}={yaml_value(o[k])}"]
        return cmd


@dataclass
class ChunkTask:
    """One unit of work: a law and consecutive runs ``start ..``, as plain data (picklable)."""

    law: str
    base: dict
    start: int
    overrides: list
    draw_seeds: list


#: The per-run table's columns: the run's draws, then its metrics (``CHANNELS`` expand a
#: per-channel draw into one column each in a CSV).
PER_RUN = ("draw_seed", "seed", "iy_ratio", "delta_mu_deg", "disturbance_phase_rad", "disturbance_scale",
           "elevator_delay_steps", "elevator_bandwidth_rad_s", "sensor_noise_std", "settled", "departed_s", *METRICS,
           *ACTIVITY)
CHANNELS = ("alpha", "q", "theta")
#: The per-run draws that are one value per channel.
PER_CHANNEL = ("disturbance_phase_rad", "sensor_noise_std")


def csv_columns() -> list[str]:
    """The per-run CSV's header: law, run, then :data:`PER_RUN` with a column per channel."""
    head = ["law", "run"]
    for k in PER_RUN:
        head += [f"{k}.{ch}" for ch in CHANNELS] if k in PER_CHANNEL else [k]
    return head


def per_run_table(task: ChunkTask, res: Mapping[str, np.ndarray]) -> dict[str, list]:
    """One chunk's rows of the per-run table (:data:`PER_RUN`), as plain JSON-ready lists."""
    base, over = task.base, task.overrides
    settled, ts = res["settled"], res["ts_s"]

    def finite(v) -> list:
        return [float(a) if np.isfinite(a) else None for a in v]
    return {
        "draw_seed": list(task.draw_seeds),
        "seed": [o["seed"] for o in over],
        "iy_ratio": res["iy_ratio"].tolist(),
        "delta_mu_deg": [o.get("delta_mu_deg", base["delta_mu_deg"]) for o in over],
        "disturbance_phase_rad": [list(o.get("disturbance.phase_rad", base["disturbance.phase_rad"])) for o in over],
        "disturbance_scale": [o.get("disturbance_scale", base["disturbance_scale"]) for o in over],
        "elevator_delay_steps": [o.get("elevator_delay_steps", base["elevator_delay_steps"]) for o in over],
        "elevator_bandwidth_rad_s": [o.get("elevator_bandwidth_rad_s", base["elevator_bandwidth_rad_s"])
                                     for o in over],
        "sensor_noise_std": [list(o.get("sensor.noise_std", base["sensor.noise_std"])) for o in over],
        "settled": settled.tolist(),
        "departed_s": finite(res["departed_s"]),
        "ts_s": [None if not s_ else float(t) for s_, t in zip(settled, ts)],
        "ess": finite(res["ess"]),
        "ov_pct": finite(res["ov_pct"]),
        **{m: finite(res[m]) for m in ACTIVITY},
    }


class PerRunCsv:
    """The per-run table streamed to a CSV file, a chunk at a time, in (law, run) order.

    Written to ``PATH.part`` and renamed to ``PATH`` once the campaign is whole: an interrupted
    campaign leaves no file that reads as a finished one. Chunks that complete out of order
    (Dask) wait in memory for the ones before them: at most a submission window's worth
    (:func:`_run_dask` submits no chunk further than that ahead of the first one not back).
    """

    def __init__(self, path, order: list[tuple[str, int, int]]):
        import csv
        from pathlib import Path
        self.path = Path(path).resolve()
        if self.path.is_dir():
            raise ParameterError(f"--per-run {path}: is a directory, give a file name")
        self.part = self.path.with_name(self.path.name + ".part")
        self.order = [(law, a) for law, a, _ in order]
        self.next = 0
        self.waiting: dict[tuple[str, int], list] = {}
        try:
            self.file = open(self.part, "w", newline="")
        except OSError as e:
            raise ParameterError(f"--per-run {path}: cannot write it ({e.strerror})") from None
        self.path.unlink(missing_ok=True)  # replaced: an interrupted campaign leaves no older table behind
        self.csv = csv.writer(self.file)
        self.csv.writerow(csv_columns())

    def add(self, task: ChunkTask, res: Mapping[str, np.ndarray]) -> None:
        table = per_run_table(task, res)
        rows = []
        for j in range(len(task.overrides)):
            row: list = [task.law, task.start + j]
            for k in PER_RUN:
                row += table[k][j] if k in PER_CHANNEL else [table[k][j]]
            rows.append(["" if v is None else v for v in row])
        self.waiting[(task.law, task.start)] = rows
        while self.next < len(self.order) and self.order[self.next] in self.waiting:
            self.csv.writerows(self.waiting.pop(self.order[self.next]))
            self.next += 1
        self.file.flush()

    def close(self, whole: bool) -> None:
        """Complete: the file takes its name. Not: the part is removed (quietly, so that the
        campaign's own error is the one reported)."""
        import contextlib
        import os
        self.file.close()
        if whole and self.next == len(self.order):
            os.replace(self.part, self.path)
        else:
            with contextlib.suppress(OSError):
                os.unlink(self.part)


def fly_chunk_of(c: Campaign, law: str, start: int, stop: int) -> dict[str, np.ndarray]:
    """:func:`run_chunk` of runs ``start .. stop - 1``, drawn where the chunk flies (a Dask
    worker): what the scheduler holds per chunk is its bounds, not its runs' parameters."""
    return run_chunk(c.task(law, start, stop))


def run_chunk(task: ChunkTask, *, parallel: bool = False) -> dict[str, np.ndarray]:
    """Fly one chunk (one compiled call; ``parallel``: over numba's threads) and score theta."""
    from hfv_control.sim.offline import simulate_batch  # imported here: workers import only what they run

    ps = [SCHEMA.resolve(o, base=task.base) for o in task.overrides]
    batch = simulate_batch(ps, record="theta", parallel=parallel)
    res = batch.theta_results
    settled = res[:, K.R_SETTLED] == K.SETTLED
    return {"iy_ratio": np.asarray(batch.iy_ratio, float), "settled": settled, "departed_s": res[:, K.R_DEPARTED],
            "ts_s": np.where(settled, res[:, K.R_TS], math.nan), "ess": res[:, K.R_ESS], "ov_pct": res[:, K.R_OV],
            "u_rms_deg": np.degrees(res[:, K.R_RMS_U]), "rate_rms_deg_s": np.degrees(res[:, K.R_RMS_RATE])}


# -- progress ----------------------------------------------------------------

def progress_bar(total: float, *, mode: str = "auto", stream=None, after_s: float = 2.0,
                 label: str = "hfv-montecarlo") -> tqdm:
    """The campaign's progress on stderr, in runs (:func:`hfv_control.progress.progress_meter`:
    a bar on a terminal, plain lines elsewhere).

    ``mode``: ``auto`` only on a terminal and once the campaign has run for ``after_s`` (short
    campaigns stay quiet, a log is left alone); ``on`` from the start, on a terminal or not;
    ``off`` never.
    """
    stream = sys.stderr if stream is None else stream
    tty = bool(getattr(stream, "isatty", lambda: False)())
    return progress_meter(total, label=label, counter="{n_fmt}/{total_fmt} runs", stream=stream,
                          show=mode == "on" or (mode == "auto" and tty),
                          after_s=after_s if mode == "auto" else 0.0)


# -- execution ---------------------------------------------------------------

def _run_local(tasks: Iterable[ChunkTask], workers: int, progress: tqdm, sink: Sink) -> None:
    """One chunk after the other in this process, each spread over ``workers`` numba threads."""
    import numba
    threads = numba.get_num_threads()
    numba.set_num_threads(min(workers, numba.config.NUMBA_NUM_THREADS))  # type: ignore[attr-defined]  # set at import
    try:
        for task in tasks:
            sink(task, run_chunk(task, parallel=workers > 1))
            progress.update(len(task.overrides))
    finally:
        numba.set_num_threads(threads)


def local_cluster(workers: int):
    """A Dask LocalCluster bound to 127.0.0.1, dashboard off, one thread per worker."""
    from distributed import LocalCluster

    return LocalCluster(n_workers=max(1, workers), threads_per_worker=1, processes=True,
                        host="127.0.0.1", dashboard_address=None, silence_logs=logging.ERROR)


def _run_dask(c: Campaign, workers: int, scheduler: str | None, progress: tqdm, sink: Sink) -> None:
    """The chunks on a Dask cluster, a window of them in flight at a time. A task is the
    campaign (sent once) and a chunk's bounds; the worker draws the chunk's runs, and this
    process draws them again only for the per-run rows of a chunk that has come back, so
    neither the scheduler nor this process holds the runs of chunks not yet flown or done."""
    try:
        from distributed import Client, as_completed
    except ImportError as e:  # pragma: no cover - depends on the install
        raise ParameterError(f"--backend dask needs the 'distributed' package ({e})") from None
    cluster = None
    if scheduler:
        try:
            client = Client(scheduler, timeout=CONNECT_TIMEOUT_S)
        except (OSError, TimeoutError) as e:
            raise ParameterError(f"--scheduler {scheduler}: cannot connect within {CONNECT_TIMEOUT_S:g} s"
                                 f" ({type(e).__name__}:"
                                 f" {str(e).splitlines()[0] if str(e) else 'no answer'})") from None
    else:
        cluster = local_cluster(workers)
        client = Client(cluster)
    try:
        import uuid
        window = DASK_WINDOW * max(workers, len(client.scheduler_info().get("workers", ())))
        campaign = client.scatter(c, broadcast=True)
        order = c.order()
        running = as_completed()
        index: dict[Key, int] = {}  # a future's key -> its chunk's place in the order
        back = [False] * len(order)
        first_out = submitted = 0  # the first chunk not back yet; how many were submitted
        tag = uuid.uuid4().hex

        def submit() -> None:
            nonlocal submitted
            while submitted < len(order) and submitted < first_out + window:  # no further ahead than that
                law, a, b = order[submitted]
                fut = client.submit(fly_chunk_of, campaign, law, a, b, key=f"hfv-mc-{law}-{a}-{tag}", pure=False)
                index[fut.key] = submitted
                running.add(fut)
                submitted += 1
        submit()
        for fut in running:
            j = index.pop(fut.key)
            task = c.task(*order[j])
            sink(task, fut.result())
            fut.release()
            progress.update(len(task.overrides))
            back[j] = True
            while first_out < len(order) and back[first_out]:
                first_out += 1
            submit()
    finally:
        client.close()
        if cluster is not None:
            cluster.close()


def run_campaign(c: Campaign, *, workers: int = 1, backend: str = "local", scheduler: str | None = None,
                 progress: str = "auto", per_run: str | None = None) -> dict:
    """Fly the campaign and return its result (plain JSON-ready data, see :func:`summarise`).

    ``per_run``: stream every run's row to this CSV file (:class:`PerRunCsv`) instead of
    keeping the per-run table in the result; what the campaign then holds grows by the
    metric columns the statistics are taken on (49 bytes a run per law), not by the table."""
    if backend not in BACKENDS:
        raise ParameterError(f"--backend {backend!r}: allowed one of {', '.join(BACKENDS)}")
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ParameterError(f"--workers {workers!r}: allowed an integer >= 1")
    columns = Columns(c)
    tables: dict[str, list] = {law: [] for law in c.laws}
    csv_out = None if per_run is None else PerRunCsv(per_run, c.order())

    def sink(task: ChunkTask, res: Mapping[str, np.ndarray]) -> None:
        columns.add(task, res)
        if csv_out is not None:
            csv_out.add(task, res)
        else:
            tables[task.law].append((task.start, per_run_table(task, res)))
    bar = progress_bar(c.runs * len(c.laws), mode=progress)
    t0 = time.perf_counter()
    whole = False
    try:
        if backend == "dask":
            _run_dask(c, workers, scheduler, bar, sink)
        else:
            _run_local(c.tasks(), workers, bar, sink)
        whole = True
    finally:
        bar.close()
        if csv_out is not None:
            csv_out.close(whole)
    elapsed = time.perf_counter() - t0
    res = summarise(c, columns.by_law, elapsed=elapsed, backend=backend,
                    workers=None if (backend == "dask" and scheduler) else workers, scheduler=scheduler,
                    per_run=None if csv_out is not None else tables)
    if csv_out is not None:
        res["per_run_file"] = str(csv_out.path)
    return res


# -- statistics --------------------------------------------------------------

class Columns:
    """Every run's metrics, per law, in one array per metric (:data:`COLUMNS`), filled chunk by
    chunk as each completes: 49 bytes a run, and nothing kept of a chunk once it is in."""

    def __init__(self, c: Campaign):
        self.runs = c.runs
        self._by_law = {law: {k: np.zeros(c.runs, bool) if k == "settled" else np.full(c.runs, math.nan)
                              for k in COLUMNS} for law in c.laws}
        self._filled = dict.fromkeys(c.laws, 0)

    def add(self, task: ChunkTask, res: Mapping[str, np.ndarray]) -> None:
        n = len(task.overrides)
        for k, col in self._by_law[task.law].items():
            col[task.start:task.start + n] = res[k]
        self._filled[task.law] += n

    @property
    def by_law(self) -> dict[str, dict[str, np.ndarray]]:
        for law, n in self._filled.items():
            if n != self.runs:
                raise RuntimeError(f"law {law}: got {n} runs back, expected {self.runs}")
        return self._by_law


def _stats(v: np.ndarray) -> dict:
    if v.size == 0:
        return {"mean": None, "p5": None, "p50": None, "p95": None, "worst": None}
    p5, p50, p95 = np.percentile(v, [5.0, 50.0, 95.0])
    return {"mean": float(np.mean(v)), "p5": float(p5), "p50": float(p50), "p95": float(p95),
            "worst": float(np.max(v))}


def margin_ratio(settled: np.ndarray, ts: np.ndarray, ess: np.ndarray, ov: np.ndarray) -> np.ndarray:
    """``max(ts / 3 s, ess / 1.5e-3 rad, ov / 3 %)`` per run (inf when not settled)."""
    r = np.maximum(ess / MARGINS["ess"], np.nan_to_num(ov, nan=0.0) / MARGINS["ov_pct"])
    return np.where(settled, np.maximum(r, np.nan_to_num(ts, nan=0.0) / MARGINS["ts_s"]), np.inf)


def departed(departed_s: np.ndarray) -> np.ndarray:
    """Per run: theta diverged (it has a departure time: ``hfv_plant.metrics.diverged``, as every
    table says)."""
    return np.isfinite(departed_s)


def worst_run(settled: np.ndarray, ts: np.ndarray, ess: np.ndarray, ov: np.ndarray, departed_s: np.ndarray) -> int:
    """Index of the worst run: a diverged one if any (the first), else an unsettled one (the
    largest ess/ov margin ratio), else the largest margin ratio of ts, ess and ov."""
    div = departed(departed_s)
    if div.any():
        return int(np.flatnonzero(div)[0])
    r_nots = np.maximum(ess / MARGINS["ess"], np.nan_to_num(ov, nan=0.0) / MARGINS["ov_pct"])
    if not settled.all():
        idx = np.flatnonzero(~settled)
        return int(idx[np.argmax(r_nots[idx])])
    return int(np.argmax(margin_ratio(settled, ts, ess, ov)))


def summarise(c: Campaign, columns: Mapping[str, Mapping[str, np.ndarray]], *, elapsed: float | None = None,
              backend: str = "local", workers: int | None = 1, scheduler: str | None = None,
              per_run: Mapping[str, list] | None = None) -> dict:
    """Per law (``columns``: :attr:`Columns.by_law`): settle rate, in-margins rate,
    mean/p5/p50/p95/worst of theta ts, ess, ov, the worst runs (per metric and overall) with
    their seeds and hfv-sim commands, and (given ``per_run``: each law's ``(start,
    per_run_table)`` of every chunk) every run's draws and metrics."""
    base = c.base_params(c.laws[0])
    out: dict[str, Any] = {
        "scenario": c.scenario, "laws": list(c.laws), "runs": c.runs, "seed": c.seed,
        "draw_seeds": [c.draw_seed(0), c.draw_seed(c.runs - 1)],
        "vary": list(c.vary), "variations": {v: VARIATIONS[v] for v in c.vary},
        "ranges": {v: list(r) for v, r in c.ranges.items()},
        "assumed_actuator": dict(c._assumed) or None,
        "sets": list(c.sets), "params_files": list(c.params_files),
        "duration_s": base["duration_s"], "rate_hz": base["control_rate_hz"],
        "chunk_size": c.chunk_size, "backend": backend, "workers": workers, "scheduler": scheduler,
        "elapsed_s": elapsed, "margins": dict(MARGINS), "results": {},
    }
    for law in c.laws:
        cat = columns[law]
        settled, ts, ess, ov = cat["settled"], cat["ts_s"], cat["ess"], cat["ov_pct"]
        ratio = margin_ratio(settled, ts, ess, ov)
        # a run that diverged (its error past 1 rad, or not finite) is counted, and left out of the
        # statistics of ess and ov, whose worst is then "diverged" (None), never the worst of the others
        dep = cat["departed_s"]
        div = departed(dep)
        kept = ~div
        stats = {"ts_s": _stats(ts[settled]), "ess": _stats(ess[kept]), "ov_pct": _stats(ov[kept & np.isfinite(ov)])}
        for m in ACTIVITY:
            stats[m] = _stats(cat[m][kept & np.isfinite(cat[m])])
        if not settled.all():
            stats["ts_s"]["worst"] = None  # "not settled"
        if div.any():
            for m in ("ess", "ov_pct", *ACTIVITY):
                stats[m]["worst"] = None  # "diverged"
        worst: dict[str, Any] = {}
        for m in (*METRICS, *ACTIVITY):
            if (m == "ts_s" and not settled.all()) or (m != "ts_s" and div.any()):
                i = worst_run(settled, ts, ess, ov, dep)  # the worst of the unsettled (or diverged) runs
            else:
                v = np.where(np.isfinite(cat[m]), cat[m], -np.inf)
                i = int(np.argmax(v))
            worst[m] = {"run": i, "seed": c.draw_seed(i), "value": None if not np.isfinite(cat[m][i]) else
                        float(cat[m][i])}
        iw = worst_run(settled, ts, ess, ov, dep)
        worst["overall"] = {"run": iw, "seed": c.draw_seed(iw), "settled": bool(settled[iw]),
                            "departed_s": float(dep[iw]) if np.isfinite(dep[iw]) else None,
                            "ts_s": None if not settled[iw] else float(ts[iw]),
                            "ess": float(ess[iw]) if np.isfinite(ess[iw]) else None,
                            "ov_pct": None if not np.isfinite(ov[iw]) else float(ov[iw]),
                            "iy_ratio": float(cat["iy_ratio"][iw]),
                            "command": shlex.join(c.rerun_command(law, iw))}
        out["results"][law] = {
            "settle_rate": float(settled.mean()),
            "diverged_rate": float(div.mean()),
            "in_margins_rate": float(np.mean(ratio <= 1.0)),
            "stats": stats,
            "worst": worst,
        }
        if per_run is not None:
            parts_ = [t for _, t in sorted(per_run[law], key=lambda st: st[0])]
            out["results"][law]["per_run"] = {k: [v for t in parts_ for v in t[k]] for k in PER_RUN}
    return out
