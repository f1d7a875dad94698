"""The measured tables of README.md and docs/*.md, computed from the package (the offline core, the
analysis, the scorecard): :mod:`hfv_control.tools.docs` writes each between its markers and the tests
check that the files hold exactly what these functions return.

Each table keeps the layout and the rounding its document had when it was copied by hand, one
rule a column, so that a regenerated file differs only where the package's numbers did. The
computations are cached: a table shares its flights with the others in one process (the sentence
of both documents, the campaign rows of two tables).
"""
from __future__ import annotations

import contextlib
import functools
import io
import math
import textwrap
from typing import Any, Callable, Iterable, Mapping, Sequence

import numpy as np

from hfv_kernels import K
from hfv_plant.metrics import diverged
from hfv_plant.model import derivatives, nominal_model
from hfv_plant.plant import build_plant, period_ns

from hfv_control.core.base import LAWS
from hfv_control.core.laws import frozen_loop, make_controller
from hfv_control.io.report import fmt_ts, render
from hfv_control.io.scorecard import fmt_ms, margins_table, realistic_table
from hfv_control.sim import analysis
from hfv_control.sim.delay import first_unsettling_delay
from hfv_control.sim.offline import simulate, simulate_batch
from hfv_control.sim.scenarios import run_parameters
from hfv_control.sim.scorecard import AS_PRINTED, BOX, REALISTIC, scorecard

# --- number formats ---------------------------------------------------------------------------


def sci(v: float, digits: int) -> str:
    """``v`` in ``digits`` significant digits, the exponent unpadded: 1.28e-2, not 1.28e-02."""
    mantissa, exponent = format(v, f".{digits - 1}e").split("e")
    return f"{mantissa}e{int(exponent)}"


def sci_bound(v: float, digits: int = 2) -> str:
    """An upper bound of ``v``: its ``digits`` significant digits rounded up."""
    exponent = math.floor(math.log10(v)) - digits + 1
    return sci(math.ceil(v / 10.0 ** exponent - 1e-9) * 10.0 ** exponent, digits)


def sig(v: float, digits: int) -> str:
    """``digits`` significant digits, trailing zeros kept (1.990, 0.03464), never a trailing point (1053)."""
    return format(v, f"#.{digits}g").rstrip(".")


def decimals(v: float, digits: int, at_least: int = 0, at_most: int = 9) -> str:
    """``v`` to ``digits`` significant digits, with between ``at_least`` and ``at_most`` decimals; 0 is 0."""
    if v == 0:
        return "0"
    places = digits - 1 - math.floor(math.log10(abs(v)))
    return f"{v:.{min(at_most, max(at_least, places))}f}"


def _paragraph(text: str) -> str:
    """A sentence wrapped as the documents wrap theirs."""
    return textwrap.fill(text, width=95, break_on_hyphens=False)


def _join(cells: Sequence[str], sep: str) -> str:
    return cells[0] if len(set(cells)) == 1 else sep.join(cells)


# --- flights ----------------------------------------------------------------------------------


@functools.lru_cache(maxsize=None)
def _flight(scenario: str, law: str, seed: int = 0):
    run = simulate(run_parameters(scenario, law=law, sets={"seed": seed}))
    return run, run.score()["channels"]["theta"]


@functools.lru_cache(maxsize=None)
def _seeds(scenario: str, law: str, seeds: int) -> tuple[tuple[dict, ...], np.ndarray]:
    """Theta's metrics of seeds 0..seeds-1 and their inertia ratios (one batch)."""
    batch = simulate_batch([run_parameters(scenario, law=law, sets={"seed": s}) for s in range(seeds)],
                           record="theta")
    return tuple(batch.theta_metrics(i).as_dict() for i in range(seeds)), batch.iy_ratio


def _theta_row(scenario: str, laws: Sequence[str], *, sep: str, ts_places: int, ess_digits: int,
               ov: Callable[[float], str], still: bool = False) -> list[str]:
    """One row of a measured table: one law, or several whose cells are given once when they agree
    (their errors at rounding level, 2 digits, given as a bound when they do not); ``still``: say
    when theta never left 0."""
    ms = [_flight(scenario, law)[1] for law in laws]
    ts = [fmt_ts(m, ts_places, unit="") for m in ms]
    ts_cell = _join(ts, " / ")
    if all(c[0].isdigit() for c in ts):
        ts_cell += " s"
    if len(laws) == 1:
        ess = sci(ms[0]["ess"], ess_digits)
    else:
        cells = [sci(m["ess"], 2) for m in ms]
        ess = cells[0] if len(set(cells)) == 1 else "<= " + sci_bound(max(m["ess"] for m in ms))
    if still and all(not np.any(_flight(scenario, law)[0].x[:, 2]) for law in laws):
        ess += " (theta stays 0)"
    return [scenario, sep.join(laws), ts_cell, ess, _join([ov(m["ov_pct"]) + " %" for m in ms], " / ")]


#: (scenario, laws a row) of the README's table and of docs/design.md's
README_ROWS = (("paper_ideal", ("nominal", "adaptive", "hybrid")), ("paper_harsh", ("nominal",)),
               ("paper_harsh", ("adaptive",)), ("paper_harsh", ("hybrid",)), ("paper_harsh", ("indi_observer",)),
               ("paper_harsh", ("paper_literal",)))
DESIGN_ROWS = (("paper_ideal", ("nominal", "adaptive", "hybrid")), ("paper_ideal", ("indi", "indi_observer")),
               ("paper_ideal", ("paper_literal",)),
               *(("paper_harsh", (law,)) for law in ("nominal", "adaptive", "hybrid", "paper_literal", "indi",
                                                      "indi_observer")))
HEAD = ["scenario", "law", "ts", "ess (rad)", "ov"]


def readme_measured() -> str:
    """README.md: theta's metrics, seed 0, the laws the front page compares."""
    rows = [_theta_row(s, laws, sep=", ", ts_places=2, ess_digits=2, ov=lambda v: decimals(v, 2, at_least=1))
            for s, laws in README_ROWS]
    return render(HEAD, rows, markdown=True)


def design_measured() -> str:
    """docs/design.md section 4: theta's metrics, seed 0, every law in the paper's two scenarios."""
    rows = [_theta_row(s, laws, sep=" / ", ts_places=3, ess_digits=3, ov=lambda v: decimals(v, 3, at_most=2),
                       still=True) for s, laws in DESIGN_ROWS]
    return render(HEAD, rows, markdown=True)


#: The seeds the documents average over.
SEEDS = 10


def harsh_ratio() -> str:
    """README.md and docs/design.md alike: how much smaller the hybrid law's error is than the nominal law's."""
    nominal, _ = _seeds("paper_harsh", "nominal", SEEDS)
    hybrid, _ = _seeds("paper_harsh", "hybrid", SEEDS)
    ratios = [n["ess"] / h["ess"] for n, h in zip(nominal, hybrid)]
    return _paragraph(f"In paper_harsh theta's steady-state error (ess) under the nominal law is {ratios[0]:.1f}"
                      f" times the hybrid law's at seed 0, and {np.mean(ratios):.1f} times on average over seeds"
                      f" 0-{SEEDS - 1} ({min(ratios):.1f} to {max(ratios):.1f}).")


def design_seeds() -> str:
    """docs/design.md section 4: the hybrid and nominal laws over seeds 0-9."""
    hybrid, iy = _seeds("paper_harsh", "hybrid", SEEDS)
    nominal, _ = _seeds("paper_harsh", "nominal", SEEDS)
    if not all(m["settled"] for m in hybrid):
        raise ValueError("the hybrid law no longer settles at every seed of paper_harsh: the sentence says it does")

    def same(values: Iterable[str]) -> str:
        cells = sorted(set(values))
        return cells[0] if len(cells) == 1 else f"{cells[0]} to {cells[-1]}"
    ts = same(f"{m['ts_s']:.2f}" for m in hybrid)
    ess = same(sci(m["ess"], 3) for m in hybrid)
    ov = same(decimals(m["ov_pct"], 3, at_most=2) for m in hybrid)
    mean_ess, mean_ov = np.mean([m["ess"] for m in nominal]), np.mean([m["ov_pct"] for m in nominal])
    return _paragraph(f"Over seeds 0-{SEEDS - 1} (Iy/Iy0 from {min(iy):.2f} to {max(iy):.2f}) `hybrid` gives {ts} s,"
                      f" {ess} rad and {ov} % at every seed; `nominal` averages {sci(mean_ess, 3)} rad and"
                      f" {mean_ov:.1f} %.")


def readme_hfv_sim() -> str:
    """README.md: what ``hfv-sim --scenario paper_harsh --law hybrid`` prints."""
    from hfv_control.tools import sim
    argv = ["--scenario", "paper_harsh", "--law", "hybrid"]
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        if sim.main(argv) != 0:
            raise RuntimeError(f"hfv-sim {' '.join(argv)} failed")
    return "\n".join(["```", f"$ .venv/bin/hfv-sim {' '.join(argv)}", out.getvalue().rstrip("\n"), "```"])


def design_derivatives() -> str:
    """docs/design.md section 1.6: the model's derivatives and poles, nominal and paper_harsh's truth."""
    p = run_parameters("paper_harsh")
    plant = build_plant(p)
    nominal, truth = derivatives(plant.vehicle, plant.aero), derivatives(plant.vehicle, plant.aero, plant.iy)

    def poles(a: np.ndarray) -> str:
        # the short-period pair by value, theta's integrator (the one at or near 0) last
        ps = sorted(np.linalg.eigvals(a).real, key=lambda v: (abs(v) < 1e-2, -v))
        return ", ".join("0" if v == 0 else f"{v:+.3f}" if abs(v) >= 1e-3 else ("+" if v > 0 else "") + sci(v, 3)
                         for v in ps)

    def cells(d) -> list[str]:
        return [f"{d.y_a:.4f} 1/s, {d.y_de:g}", f"{d.mz_a:+.2f} 1/s^2", f"{d.mz_de:.2f} 1/s^2",
                f"{d.mz_ad:g}, {d.mz_q:.3f} 1/s"]
    ours, theirs = cells(nominal), cells(truth)
    if (nominal.y_a, nominal.y_de) == (truth.y_a, truth.y_de):
        theirs[0] = "same"
    head = ["", f"nominal (Iy0, mu = {p['vehicle.mu_ide_deg']:g})",
            f"truth, paper_harsh seed {p['seed']} (Iy/Iy0 = {plant.iy_ratio:.6g},"
            f" mu* = {p['vehicle.mu_ide_deg'] + p['delta_mu_deg']:g} deg)"]
    names = ["Y_a, Y_de", "Mz_a", "Mz_de", "Mz_ad, Mz_q"]
    rows = [[n, a, b] for n, a, b in zip(names, ours, theirs)] + [["open-loop poles", poles(plant.a0), poles(plant.a)]]
    return render(head, rows, markdown=True)


# --- margins ----------------------------------------------------------------------------------

#: docs/analysis.md's margins in paper_ideal: (label, law, sets, domains); a law with no margins in
#: either domain has one row, "both", and the note's gist
MARGIN_ROWS = (
    *((law, law, {}, analysis.DOMAINS) for law in ("nominal", "adaptive", "hybrid")),
    ("paper_literal", "paper_literal", {}, ("both",)),
    ("indi", "indi", {}, analysis.DOMAINS),
    ("indi (u_source command)", "indi", {"indi.u_source": "command"}, ("discrete",)),
    ("indi_observer", "indi_observer", {}, analysis.DOMAINS),
)
#: Why a law has no margins, as the table says it (and the analysis's note must say too).
NO_MARGINS = {"paper_literal": "free integrator"}


def analysis_margins() -> str:
    """docs/analysis.md: every law's margins in paper_ideal, both domains (``hfv-analyze --json``)."""
    head = ["law", "domain", "k low", "k high", "PM (deg)", "at (rad/s)", "delay margin (ms)", "disk alpha"]
    rows = []
    for label, law, sets, domains in MARGIN_ROWS:
        p = run_parameters("paper_ideal", law=law, sets=sets)
        if domains == ("both",):
            notes = [analysis.analyze(p, d).get("note") or "" for d in analysis.DOMAINS]
            gist = NO_MARGINS[law]
            if not all(gist in n for n in notes):
                raise ValueError(f"{law}: the table says it has no margins ({gist}); the analysis says {notes}")
            rows.append([label, "both", *["-"] * 5, f"note: {gist}"])
            continue
        for d in domains:
            m = analysis.analyze(p, d)
            if m.get("note"):
                raise ValueError(f"{label} ({d}): no margins: {m['note']}")
            hi = m["gain_margin_high"]
            rows.append([label, d, sig(m["gain_margin_low"], 4), "inf" if hi is None else sig(hi, 4),
                         f"{m['phase_margin_deg']:.2f}", sig(m["crossover_rad_s"], 4), fmt_ms(m["delay_margin_s"], 3),
                         f"{m['disk_margin']:.3f}"])
    return render(head, rows, markdown=True)


#: docs/analysis.md's delay table: (label, law, sets, what the prediction assumes); the bisection flies
#: up to :data:`DELAY_N_MAX` periods
DELAY_ROWS: tuple[tuple[str, str, Mapping[str, Any], str], ...] = (
    ("nominal", "nominal", {}, ""), ("hybrid", "hybrid", {}, ""),
    ("indi (u_source command)", "indi", {"indi.u_source": "command"}, ""), ("indi", "indi", {}, ""),
    ("indi_observer", "indi_observer", {}, ""), ("adaptive", "adaptive", {}, " (frozen)"))
DELAY_N_MAX = 400


def analysis_delay() -> str:
    """docs/analysis.md: the predicted (discrete) delay margin against the first delay with which the
    nonlinear paper_ideal flight no longer settles."""
    head = ["law", "predicted (discrete)", "first delay that does not settle", "error"]
    rows = []
    for label, law, sets, assumed in DELAY_ROWS:
        p = run_parameters("paper_ideal", law=law, sets=sets)
        h = period_ns(p["control_rate_hz"]) * 1e-9
        predicted = analysis.analyze(p, "discrete")["delay_margin_s"]
        n = first_unsettling_delay(p, n_max=DELAY_N_MAX)
        if n is None:
            raise ValueError(f"{label}: settles up to {DELAY_N_MAX} periods at least")
        error = 100.0 * (n * h - predicted) / predicted
        rows.append([label, f"{1e3 * predicted:.2f} ms{assumed}", f"{n} period{'s' if n != 1 else ''}",
                     f"{error:+.{1 if abs(error) < 10 else 0}f} %"])
    return render(head, rows, markdown=True)


#: docs/analysis.md: the frozen adaptive loop's delay margin against Theta1's q component (paper_ideal)
THETA1_Q = (0.0, -0.02, -0.05, -0.1)


def analysis_theta1_q() -> str:
    """docs/analysis.md: how fast the adaptive law's frozen-loop delay margin falls with ``Theta1_q``."""
    p = run_parameters("paper_ideal", law="adaptive")
    margins = [analysis.analyze(p, "discrete", theta=((0.0, q, 0.0), 1.0))["delay_margin_s"] for q in THETA1_Q]
    return render(["`Theta1_q`", *(f"{q:g}" for q in THETA1_Q)], [["delay margin (ms)", *map(fmt_ms, margins)]],
                  markdown=True)


#: docs/analysis.md: hybrid's loop frozen on paper_harsh's model of the airframe behind a servo and
#: nothing else: (the row's label, Theta2, the servo's bandwidth, 0 ideal)
INTERVAL_ROWS = (("1", 1.0, 60.0), ("0.5", 0.5, 60.0), ("2", 2.0, 60.0), ("1, ideal actuator", 1.0, 0.0))
#: How far from 0 each component is searched.
INTERVAL_LIMIT = 3.0


def stable_end(loop, component: int, theta2: float, sign: float, limit: float = INTERVAL_LIMIT) -> float | None:
    """How far ``Theta1[component]`` (the others 0) goes from 0 towards ``sign`` with ``loop`` frozen
    there stable: the first edge, stepped out to in 10 % steps and bisected; None past ``limit``."""
    def stable(v: float) -> bool:
        theta1 = [0.0, 0.0, 0.0]
        theta1[component] = sign * v
        return loop.radius(theta1, theta2) < 1.0
    inside, out = 0.0, 1e-4
    while stable(out):
        if out > limit:
            return None
        inside, out = out, 1.1 * out
    for _ in range(50):
        mid = 0.5 * (inside + out)
        inside, out = (mid, out) if stable(mid) else (inside, mid)
    return sign * inside


def analysis_box_intervals() -> str:
    """docs/analysis.md: where the frozen loop is stable along each component of Theta1."""
    rows = []
    for label, theta2, bandwidth in INTERVAL_ROWS:
        p = run_parameters("paper_harsh", law="hybrid", sets={"elevator_bandwidth_rad_s": bandwidth})
        a0, b0 = nominal_model(p)
        loop = frozen_loop(p, a0, b0, make_controller(p, a0, b0))
        cells = []
        for i in range(3):
            low, high = stable_end(loop, i, theta2, -1.0), stable_end(loop, i, theta2, 1.0)
            # the negative ends in 2 digits, the positive ones (where the adaptation goes) in 3
            cells.append(f"({f'< -{INTERVAL_LIMIT:g}' if low is None else sig(low, 2)},"
                         f" {f'> {INTERVAL_LIMIT:g}' if high is None else f'+{high:.3g}'})")
        rows.append([label, *cells])
    return render(["Theta2", "Theta1_alpha", "Theta1_q", "Theta1_theta"], rows, markdown=True)


# --- the scorecard ------------------------------------------------------------------------------


@functools.lru_cache(maxsize=None)
def _card() -> dict:
    return scorecard()


def scorecard_margins() -> str:
    """docs/scorecard.md: every law's margins and the largest delay up to which it settles."""
    return margins_table(_card(), markdown=True)


def scorecard_realistic() -> str:
    """docs/scorecard.md: paper_realistic flown by every law."""
    return realistic_table(_card(), markdown=True)


# --- campaigns on paper_realistic ------------------------------------------------------------------

#: Seeds of the campaigns of docs/scorecard.md's floor and docs/analysis.md's cures.
CAMPAIGN_SEEDS = 50
#: The adaptation frozen: Theta stays at (0, 1).
FROZEN = {"adaptive.r1": (0.0, 0.0, 0.0), "adaptive.r2": 0.0}
#: The schema's projection box (what paper_realistic narrows).
DEFAULT_BOX = {name: AS_PRINTED[name] for name in BOX}


def _key(sets: Mapping[str, Any]) -> tuple:
    return tuple(sorted(sets.items()))


def _realistic(law: str, key: tuple, seed: int = 0) -> dict:
    return run_parameters(REALISTIC, law=law, sets={**dict(key), "seed": seed})


@functools.lru_cache(maxsize=None)
def _campaign(law: str, key: tuple, full: bool) -> dict:
    """paper_realistic flown by ``law`` with the sets ``key``, seeds 0..CAMPAIGN_SEEDS-1: theta's metrics,
    the elevator rate's RMS (deg/s, mean over the flights) and, ``full``, Theta2's range after 2 s and the
    Theta each flight ends with (flown 10 at a time: the series of 50 flights are 200 MB)."""
    ps = [_realistic(law, key, s) for s in range(CAMPAIGN_SEEDS)]
    metrics, rates, low, high, final = [], [], [], [], []
    for chunk in ([ps[i:i + 10] for i in range(0, len(ps), 10)] if full else [ps]):
        batch = simulate_batch(chunk, record="full" if full else "theta")
        metrics += [batch.theta_metrics(i).as_dict() for i in range(len(chunk))]
        rates += list(batch.theta_results[:, K.R_RMS_RATE])
        if full:
            assert batch.theta1 is not None and batch.theta2 is not None  # an adaptive law's full record
            after = batch.theta2[np.searchsorted(batch.t, 2.0):]
            low.append(float(np.min(after)))
            high.append(float(np.max(after)))
            final += [(tuple(float(v) for v in batch.theta1[-1, i]), float(batch.theta2[-1, i]))
                      for i in range(len(chunk))]
    return {"metrics": metrics, "rate_rms_deg_s": float(np.degrees(np.mean(rates))),
            "theta2_after_2s": (min(low), max(high)) if full else None, "final": final}


@functools.lru_cache(maxsize=None)
def _final_margins(law: str, key: tuple, seeds: int) -> tuple[float | None, ...]:
    """The discrete delay margin of each of the first ``seeds`` flights' loops frozen at the Theta it
    ends with (None: that loop is unstable)."""
    out = []
    for seed, theta in enumerate(_campaign(law, key, True)["final"][:seeds]):
        if not all(math.isfinite(v) for v in (*theta[0], theta[1])):
            raise ValueError(f"{law} {dict(key)}, seed {seed}: the final Theta is not finite")
        m = analysis.analyze(_realistic(law, key, seed), "discrete", theta=theta)
        if m.get("note") and "unstable" not in m["note"]:
            raise ValueError(f"{law} {dict(key)}, seed {seed}: {m['note']}")
        out.append(m["delay_margin_s"])
    return tuple(out)


def _ess_pair(values: Sequence[float], decimal_from: float = math.inf) -> str:
    """Median (max) in 3 digits, from ``decimal_from`` up without an exponent."""
    def one(v: float) -> str:
        return f"{v:.3g}" if v >= decimal_from else sci(v, 3)
    return f"{one(float(np.median(values)))} ({one(max(values))})"


#: docs/scorecard.md's floor, the rows the package flies: (design, how, law, sets); "" repeats the design
FLOOR_ROWS: tuple[tuple[str, str, str, Mapping[str, Any]], ...] = (
    ("hybrid", "the scenario's gains", "hybrid", FROZEN),
    ("hybrid, adapting (hedged, leaky)", "paper_realistic's own", "hybrid", {}),
    ("faster q loop", "`cascade.w_q` 30", "hybrid", {**FROZEN, "cascade.w_q": 30.0}),
    ("", "`cascade.w_q` 40", "hybrid", {**FROZEN, "cascade.w_q": 40.0}),
    ("", "`cascade.w_q` 60", "hybrid", {**FROZEN, "cascade.w_q": 60.0}),
    ("", "`cascade.w_q` 80", "hybrid", {**FROZEN, "cascade.w_q": 80.0}),
    ("faster theta loop", "`cascade.w_theta` 8", "hybrid", {**FROZEN, "cascade.w_theta": 8.0}),
    ("", "`cascade.w_theta` 4, `cascade.w_q` 30", "hybrid", {**FROZEN, "cascade.w_theta": 4.0, "cascade.w_q": 30.0}),
    ("observer bandwidth", "`observer.eps` 0.005 (400 rad/s)", "hybrid", {**FROZEN, "observer.eps": 0.005}),
    ("", "`observer.eps` 0.02 (100 rad/s)", "hybrid", {**FROZEN, "observer.eps": 0.02}),
    ("filtered dhat derivative", "`cascade.dhat_dot_tau_steps` 10", "hybrid",
     {**FROZEN, "cascade.dhat_dot_tau_steps": 10}),
    ("", "and `cascade.w_q` 30", "hybrid", {**FROZEN, "cascade.dhat_dot_tau_steps": 10, "cascade.w_q": 30.0}),
    ("INDI, the elevator flown fed back", "`indi_observer`", "indi_observer", {}),
    ("", "synchronised filters, `indi.filter_tau_s` 5 ms", "indi_observer", {"indi.filter_tau_s": 0.005}),
    ("", "`cascade.w_q` 40", "indi_observer", {"cascade.w_q": 40.0}),
    ("", "`cascade.w_q` 40, filters 5 ms", "indi_observer", {"cascade.w_q": 40.0, "indi.filter_tau_s": 0.005}),
    ("", "`cascade.w_q` 60", "indi_observer", {"cascade.w_q": 60.0}),
    ("", "`cascade.w_q` 60, filters 5 ms", "indi_observer", {"cascade.w_q": 60.0, "indi.filter_tau_s": 0.005}),
    ("", "`cascade.w_q` 80", "indi_observer", {"cascade.w_q": 80.0}),
    ("an ideal servo", "`elevator_bandwidth_rad_s` 0 (what any compensation tends to)", "hybrid",
     {**FROZEN, "elevator_bandwidth_rad_s": 0.0}),
)


def _adapting(p: Mapping[str, Any]) -> bool:
    return LAWS[p["law"]].adaptive and (p["adaptive.r2"] != 0 or any(p["adaptive.r1"]))


def scorecard_floor() -> str:
    """docs/scorecard.md: the inner-loop designs the package flies against the theta disturbance."""
    head = ["design", "how", "ess median (max) rad", "settled", "DM ms", "u' rms deg/s"]
    rows = []
    for design, how, law, sets in FLOOR_ROWS:
        key = _key(sets)
        p = _realistic(law, key)
        m = analysis.analyze(p, "discrete")
        unstable = "unstable" in (m.get("note") or "")
        if m.get("note") and not unstable:
            raise ValueError(f"{law} {sets}: {m['note']}")
        run = _campaign(law, key, False)
        settled = sum(bool(x["settled"]) for x in run["metrics"])
        dm = fmt_ms(m["delay_margin_s"])
        if _adapting(p):
            finals = _final_margins(law, key, CAMPAIGN_SEEDS)
            stable = [f for f in finals if f is not None]
            dm += (" (unstable at a final Theta)" if len(stable) < len(finals) else
                   f" ({1e3 * min(stable):.1f} at the final Theta)")
        ess = "unstable" if unstable else _ess_pair([x["ess"] for x in run["metrics"]])
        rows.append([design, how, ess, str(settled), dm, sig(run["rate_rms_deg_s"], 3)])
    return render(head, rows, markdown=True)


#: docs/analysis.md's cures: (label, sets, the seeds whose final loop is analysed, bold)
CURES_ROWS: tuple[tuple[str, Mapping[str, Any], int, bool], ...] = (
    ("as printed", AS_PRINTED, 10, False),
    ("adaptation frozen (`adaptive.r1 = 0`, `r2 = 0`)", FROZEN, 10, False),
    ("hedging alone", {"adaptive.sigma": 0.0, **DEFAULT_BOX}, 10, False),
    ("hedging, sigma-modification 20 /s", DEFAULT_BOX, 10, False),
    ("hedging, e-modification 1", {"adaptive.sigma": 0.0, "adaptive.emod": 1.0, **DEFAULT_BOX}, 10, False),
    ("the actuator-aware box alone", {"adaptive.hedging": False, "adaptive.sigma": 0.0}, 10, False),
    ("hedging and the box, no leakage", {"adaptive.sigma": 0.0}, 10, False),
    ("paper_realistic: hedging, sigma 20 /s, the box", {}, CAMPAIGN_SEEDS, True),
)


def _theta2(v: float, p: Mapping[str, Any]) -> str:
    """Theta2 at its start or a bound exactly as it is; near 1 in 3 decimals (3 digits would read 1.00
    or 1.01), else 3 digits."""
    if v in (1.0, p["adaptive.theta2_min"], p["adaptive.theta2_max"]):
        return f"{v:g}"
    return f"{v:.3f}" if abs(v - 1.0) < 0.02 else sig(v, 3)


def _overshoot(v: float) -> str:
    return f"{v:.1f}" if v < 100 else f"{v:.0f}"


def analysis_cures() -> str:
    """docs/analysis.md: hybrid in paper_realistic as printed, with each addition and with them all."""
    head = ["hybrid in paper_realistic", "diverged", "ess median (max) rad", "overshoot median (max)",
            "Theta2 after 2 s", "final DM min / median"]
    rows = []
    for label, sets, seeds, bold in CURES_ROWS:
        key = _key(sets)
        p = _realistic("hybrid", key)
        run = _campaign("hybrid", key, True)
        gone = [m for m in run["metrics"] if diverged(m)]
        kept = [m for m in run["metrics"] if not diverged(m)]
        low, high = run["theta2_after_2s"]
        margins = _final_margins("hybrid", key, seeds)
        stable = [v for v in margins if v is not None]
        if not stable:
            final = "unstable"
        else:
            final = f"{1e3 * min(stable):.1f} / {1e3 * float(np.median(stable)):.1f} ms"
            if len(stable) < len(margins):
                final += f", unstable in {len(margins) - len(stable)} of {len(margins)}"
        ov = [m["ov_pct"] for m in kept]
        cells = [label, f"{len(gone)} / {len(run['metrics'])}" if gone else "0",
                 _ess_pair([m["ess"] for m in kept], decimal_from=0.1),
                 f"{_overshoot(float(np.median(ov)))} ({_overshoot(max(ov))}) %",
                 _theta2(low, p) if low == high else f"{_theta2(low, p)} .. {_theta2(high, p)}", final]
        rows.append([f"**{c}**" for c in cells] if bold else cells)
    return render(head, rows, markdown=True)
