"""The scorecard: every law judged the way GNC engineers judge laws, side by side.

Per law:

- its linear margins around paper_ideal's operating point, continuous (the design view) and
  discrete (what flies at 1 kHz), from :mod:`hfv_control.sim.analysis`;
- the largest transport delay up to which a paper_ideal flight settles, from the
  nonlinear simulation (:mod:`hfv_control.sim.delay`);
- the discrete margins again with paper_realistic's actuator and sensors in the loop;
- paper_realistic flown: theta's metrics of seed 0, the share of ``runs`` flights (seeds
  0..runs-1: inertia, and with it the noise realisation, drawn per seed) that settle, that
  diverge, and the elevator activity (RMS of the elevator flown and of its rate, mean over those
  flights); for the adaptive laws also the delay margin of the loop frozen at the Theta seed 0's
  flight ends with, and the same flights of the law as the paper prints it (:data:`AS_PRINTED`:
  no hedging, no leakage, the default projection box) beside the scenario's own.
"""
from __future__ import annotations

import math
from typing import Any, Iterable, Mapping

import numpy as np

from hfv_kernels import K
from hfv_plant.plant import period_ns

from hfv_control.core.laws import LAWS
from hfv_control.core.specs import SCHEMA
from hfv_control.sim import analysis
from hfv_control.sim.delay import first_unsettling_delay
from hfv_control.sim.offline import simulate, simulate_batch
from hfv_control.sim.scenarios import run_parameters

DESIGN = "paper_ideal"
REALISTIC = "paper_realistic"
#: The projection box's parameters (paper_realistic narrows them).
BOX = ("adaptive.theta1_max", "adaptive.theta2_min", "adaptive.theta2_max")
#: The adaptive laws as the paper prints them: what paper_realistic sets for its actuator undone.
AS_PRINTED = {"adaptive.hedging": False,
              **{name: SCHEMA.defaults()[name] for name in ("adaptive.sigma", "adaptive.emod", *BOX)}}


def realistic_flights(law: str, runs: int, sets: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """paper_realistic flown by ``law`` (with ``sets``), seeds 0..runs-1: seed 0's theta, the shares
    that settle and diverge, the elevator activity and, adaptive laws, the final-Theta margin."""
    real = run_parameters(REALISTIC, law=law, sets=dict(sets or {}))
    batch = simulate_batch([dict(real, seed=s) for s in range(runs)], record="theta")
    res = batch.theta_results
    out = {
        "seed0": batch.theta_metrics(0).as_dict(),
        "runs": runs,
        "settle_rate": float(np.mean(res[:, K.R_SETTLED] == K.SETTLED)),
        "diverge_rate": float(np.mean(np.isfinite(res[:, K.R_DEPARTED]))),
        "u_rms_deg": _finite(np.degrees(np.mean(res[:, K.R_RMS_U]))),
        "rate_rms_deg_s": _finite(np.degrees(np.mean(res[:, K.R_RMS_RATE]))),
    }
    if LAWS[law].adaptive:
        out["final_margins"] = final_margins(real)
    return out


def final_margins(p: Mapping[str, Any]) -> dict[str, Any]:
    """The discrete margins of ``p``'s loop frozen at the Theta its offline flight ends with (a note
    instead when that Theta is not finite)."""
    run = simulate(p)
    theta1, theta2 = [float(v) for v in run.theta1[-1]], float(run.theta2[-1])
    if not all(math.isfinite(v) for v in (*theta1, theta2)):
        return {**dict.fromkeys(analysis.KEYS), "note": "the flight's final Theta is not finite"}
    return {**analysis.analyze(p, "discrete", theta=(theta1, theta2)), "theta1": theta1, "theta2": theta2}


def law_card(law: str, *, runs: int = 100, n_max: int = 400) -> dict[str, Any]:
    """One law's row of the scorecard (plain JSON-ready data)."""
    p = run_parameters(DESIGN, law=law)
    h = period_ns(p["control_rate_hz"]) * 1e-9
    card: dict[str, Any] = {"law": law, "margins": {d: analysis.analyze(p, d) for d in analysis.DOMAINS}}
    try:
        n = first_unsettling_delay(p, n_max=n_max)
        card["largest_settling_delay_s"] = None if n is None else (n - 1) * h
        card["delay_note"] = None if n is not None else f"settles up to {n_max} periods at least"
    except ValueError as e:
        card["largest_settling_delay_s"], card["delay_note"] = None, str(e)
    card["realistic_margins"] = analysis.analyze(run_parameters(REALISTIC, law=law), "discrete")
    card["realistic"] = realistic_flights(law, runs)
    if LAWS[law].adaptive:
        card["realistic_as_printed"] = realistic_flights(law, runs, AS_PRINTED)
    return card


def _finite(v) -> float | None:
    v = float(v)
    return v if math.isfinite(v) else None


def scorecard(laws: Iterable[str] = tuple(LAWS), *, runs: int = 100, n_max: int = 400) -> dict[str, Any]:
    """Every law's card, with what the numbers were measured on."""
    return {"design_scenario": DESIGN, "realistic_scenario": REALISTIC, "runs": runs, "n_max": n_max,
            "laws": {law: law_card(law, runs=runs, n_max=n_max) for law in laws}}
