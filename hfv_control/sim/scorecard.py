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
#: The adaptive laws as the paper prints them: what paper_realistic sets for its actuator undone.
AS_PRINTED = {"adaptive.hedging": False,
              **{name: SCHEMA.defaults()[name] for name in ("adaptive.sigma", "adaptive.emod", "adaptive.theta1_max",
                                                            "adaptive.theta2_min", "adaptive.theta2_max")}}


def realistic_flights(law: str, runs: int, sets: Mapping[str, Any] = ()) -> dict[str, Any]:
    """paper_realistic flown by ``law`` (with ``sets``), seeds 0..runs-1: seed 0's theta, the shares
    that settle and diverge, the elevator activity and, adaptive laws, the final-Theta margin."""
    real = run_parameters(REALISTIC, law=law, sets=dict(sets))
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
    head2 = ["law", "theta ts s", "ess rad", "ov %", "settled", "diverged", "u rms deg", "u' rms deg/s",
             "DM ms (final Theta)"]
    rows1, rows2, notes = [], [], []
    for law, c in card["laws"].items():
        mc, md, mr = c["margins"]["continuous"], c["margins"]["discrete"], c["realistic_margins"]
        rows1.append([law, _gain(mc), _pm(mc), _ms(mc["delay_margin_s"]), _gain(md), _pm(md),
                      _ms(md["delay_margin_s"]), _ms(c["largest_settling_delay_s"]), _ms(mr["delay_margin_s"])])
        for label, r in ((law, c["realistic"]), (f"{law} (as printed)", c.get("realistic_as_printed"))):
            if r is None:
                continue
            s0 = r["seed0"]
            gone = diverged(s0)  # no ess or ov shown
            final = r.get("final_margins")
            rows2.append([label, fmt_ts(s0).removesuffix(" s"),
                          "-" if gone else f"{s0['ess']:.2e}",
                          "-" if gone or s0["ov_pct"] is None else f"{s0['ov_pct']:.2f}",
                          f"{100 * r['settle_rate']:.0f} %", f"{100 * r['diverge_rate']:.0f} %",
                          "-" if r["u_rms_deg"] is None else f"{r['u_rms_deg']:.3f}",
                          "-" if r["rate_rms_deg_s"] is None else f"{r['rate_rms_deg_s']:.2f}",
                          "-" if final is None else ("unstable" if "unstable" in (final.get("note") or "")
                                                     else _ms(final["delay_margin_s"]))])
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
           f"{card['realistic_scenario']} flown (seed 0; 'settled' and 'diverged' over seeds"
           f" 0..{card['runs'] - 1}; elevator activity: mean over those flights; the adaptive laws' delay margin"
           f" of the loop frozen at the Theta seed 0 ends with; 'as printed': the adaptive laws without hedging,"
           f" leakage or the scenario's projection box):",
           render(head2, rows2, left=(0,), markdown=markdown)]
    if notes:
        out += ["", *notes]
    return "\n".join(out)
