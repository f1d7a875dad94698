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
from typing import Any, Iterable, Mapping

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

def _ms(v) -> str:
    return "-" if v is None else f"{1e3 * v:.2f}"


def _gain(m: Mapping[str, Any]) -> str:
    if m.get("note"):
        return "-"
    lo, hi = m["gain_margin_low"], m["gain_margin_high"]
    return f"{0 if lo is None else format(lo, '.3g')}..{'inf' if hi is None else format(hi, '.3g')}"


def _pm(m: Mapping[str, Any]) -> str:
    return "-" if m.get("note") or m["phase_margin_deg"] is None else \
        f"{m['phase_margin_deg']:.1f}@{m['crossover_rad_s']:.3g}"


def tables(card: Mapping[str, Any], *, markdown: bool = False) -> str:
    """The scorecard as two tables (margins; the realistic flight) and the notes."""
    from hfv_control.io.report import fmt_ts, render
    from hfv_plant.metrics import diverged
    head1 = ["law", "k range (cont)", "PM deg@rad/s (cont)", "DM ms (cont)", "k range (disc)",
             "PM deg@rad/s (disc)", "DM ms (disc)", "settles to ms", f"DM ms ({card['realistic_scenario']})"]
    head2 = ["law", "theta ts s", "ess rad", "ov %", "settled", "u rms deg", "u' rms deg/s"]
    rows1, rows2, notes = [], [], []
    for law, c in card["laws"].items():
        mc, md, mr = c["margins"]["continuous"], c["margins"]["discrete"], c["realistic_margins"]
        rows1.append([law, _gain(mc), _pm(mc), _ms(mc["delay_margin_s"]), _gain(md), _pm(md),
                      _ms(md["delay_margin_s"]), _ms(c["largest_settling_delay_s"]), _ms(mr["delay_margin_s"])])
        r, s0 = c["realistic"], c["realistic"]["seed0"]
        gone = diverged(s0)  # no ess or ov shown
        rows2.append([law, fmt_ts(s0).removesuffix(" s"),
                      "-" if gone else f"{s0['ess']:.2e}",
                      "-" if gone or s0["ov_pct"] is None else f"{s0['ov_pct']:.2f}",
                      f"{100 * r['settle_rate']:.0f} %", "-" if r["u_rms_deg"] is None else f"{r['u_rms_deg']:.3f}",
                      "-" if r["rate_rms_deg_s"] is None else f"{r['rate_rms_deg_s']:.2f}"])
        said: dict[str, list[str]] = {}
        for where, m in (("continuous", mc), ("discrete", md), (card["realistic_scenario"], mr)):
            if m.get("note"):
                said.setdefault(m["note"], []).append(where)
        notes += [f"{law} ({', '.join(where)}): {note}" for note, where in said.items()]
        if c.get("delay_note"):
            notes.append(f"{law} (delay): {c['delay_note']}")
    out = [f"Margins around {card['design_scenario']} (loop broken at the elevator, adaptation frozen;"
           f" k: gain range, PM: phase margin at the crossover, DM: delay margin; 'settles to': the largest"
           f" transport delay up to which the nonlinear {card['design_scenario']} flight settles):",
           render(head1, rows1, left=(0,), markdown=markdown), "",
           f"{card['realistic_scenario']} flown (seed 0; 'settled' over seeds 0..{card['runs'] - 1};"
           f" elevator activity: mean over those flights):",
           render(head2, rows2, left=(0,), markdown=markdown)]
    if notes:
        out += ["", *notes]
    return "\n".join(out)
