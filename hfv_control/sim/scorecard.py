"""The scorecard: every law judged the way GNC engineers judge laws, side by side.

Per law:

- its linear margins around paper_ideal's operating point, continuous (the design view) and
  discrete (what flies at 1 kHz), from :mod:`hfv_control.sim.analysis`;
- the largest transport delay up to which a paper_ideal flight settles, from the
  nonlinear simulation (:mod:`hfv_control.sim.delay`);
- the discrete margins again with paper_realistic's actuator and sensors in the loop;
- paper_realistic flown: theta's metrics of seed 0, the share of ``runs`` flights (seeds
  0..runs-1: inertia, and with it the noise realisation, drawn per seed) that settle, and the
  elevator activity (RMS of the elevator flown and of its rate, mean over those flights).
"""
from __future__ import annotations

import math
from typing import Any, Iterable

import numpy as np

from hfv_kernels import K
from hfv_plant.plant import period_ns

from hfv_control.core.laws import LAWS
from hfv_control.sim import analysis
from hfv_control.sim.delay import first_unsettling_delay
from hfv_control.sim.offline import simulate_batch
from hfv_control.sim.scenarios import run_parameters

DESIGN = "paper_ideal"
REALISTIC = "paper_realistic"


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
    real = run_parameters(REALISTIC, law=law)
    card["realistic_margins"] = analysis.analyze(real, "discrete")
    batch = simulate_batch([dict(real, seed=s) for s in range(runs)], record="theta")
    res = batch.theta_results
    card["realistic"] = {
        "seed0": batch.theta_metrics(0).as_dict(),
        "runs": runs,
        "settle_rate": float(np.mean(res[:, K.R_SETTLED] == K.SETTLED)),
        "u_rms_deg": _finite(np.degrees(np.mean(res[:, K.R_RMS_U]))),
        "rate_rms_deg_s": _finite(np.degrees(np.mean(res[:, K.R_RMS_RATE]))),
    }
    return card


def _finite(v) -> float | None:
    v = float(v)
    return v if math.isfinite(v) else None


def scorecard(laws: Iterable[str] = tuple(LAWS), *, runs: int = 100, n_max: int = 400) -> dict[str, Any]:
    """Every law's card, with what the numbers were measured on."""
    return {"design_scenario": DESIGN, "realistic_scenario": REALISTIC, "runs": runs, "n_max": n_max,
            "laws": {law: law_card(law, runs=runs, n_max=n_max) for law in laws}}


# -- presentation ---------------------------------------------------------------------------------
