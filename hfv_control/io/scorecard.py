"""The scorecard (:func:`hfv_control.sim.scorecard.scorecard`) as text or markdown tables."""
from __future__ import annotations

from typing import Any, Mapping

from hfv_plant.metrics import diverged

from hfv_control.io.report import fmt_ts, render


def fmt_ms(v: float | None, places: int = 2) -> str:
    """Seconds as milliseconds (``places`` decimals), '-' for none."""
    return "-" if v is None else f"{1e3 * v:.{places}f}"


def _gain(m: Mapping[str, Any]) -> str:
    if m.get("note"):
        return "-"
    lo, hi = m["gain_margin_low"], m["gain_margin_high"]
    return f"{0 if lo is None else format(lo, '.3g')}..{'inf' if hi is None else format(hi, '.3g')}"


def _pm(m: Mapping[str, Any]) -> str:
    return "-" if m.get("note") or m["phase_margin_deg"] is None else \
        f"{m['phase_margin_deg']:.1f}@{m['crossover_rad_s']:.3g}"


def margins_table(card: Mapping[str, Any], *, markdown: bool = False) -> str:
    """The scorecard's first table: each law's margins and the largest delay up to which it settles."""
    head = ["law", "k range (cont)", "PM deg@rad/s (cont)", "DM ms (cont)", "k range (disc)",
            "PM deg@rad/s (disc)", "DM ms (disc)", "settles to ms", f"DM ms ({card['realistic_scenario']})"]
    rows = []
    for law, c in card["laws"].items():
        mc, md, mr = c["margins"]["continuous"], c["margins"]["discrete"], c["realistic_margins"]
        rows.append([law, _gain(mc), _pm(mc), fmt_ms(mc["delay_margin_s"]), _gain(md), _pm(md),
                     fmt_ms(md["delay_margin_s"]), fmt_ms(c["largest_settling_delay_s"]), fmt_ms(mr["delay_margin_s"])])
    return render(head, rows, left=(0,), markdown=markdown)


def realistic_table(card: Mapping[str, Any], *, markdown: bool = False) -> str:
    """The scorecard's second table: the realistic scenario flown by each law (and the adaptive laws
    as printed)."""
    head = ["law", "theta ts s", "ess rad", "ov %", "settled", "diverged", "u rms deg", "u' rms deg/s",
            "DM ms (final Theta)"]
    rows = []
    for law, c in card["laws"].items():
        for label, r in ((law, c["realistic"]), (f"{law} (as printed)", c.get("realistic_as_printed"))):
            if r is None:
                continue
            s0 = r["seed0"]
            gone = diverged(s0)  # no ess or ov shown
            final = r.get("final_margins")
            rows.append([label, fmt_ts(s0, unit=""),
                         "-" if gone else f"{s0['ess']:.2e}",
                         "-" if gone or s0["ov_pct"] is None else f"{s0['ov_pct']:.2f}",
                         f"{100 * r['settle_rate']:.0f} %", f"{100 * r['diverge_rate']:.0f} %",
                         "-" if r["u_rms_deg"] is None else f"{r['u_rms_deg']:.3f}",
                         "-" if r["rate_rms_deg_s"] is None else f"{r['rate_rms_deg_s']:.2f}",
                         "-" if final is None else ("unstable" if "unstable" in (final.get("note") or "")
                                                    else fmt_ms(final["delay_margin_s"]))])
    return render(head, rows, left=(0,), markdown=markdown)


def notes(card: Mapping[str, Any]) -> list[str]:
    """Why a law has no margins or no delay, one line each."""
    out = []
    for law, c in card["laws"].items():
        said: dict[str, list[str]] = {}
        for where, m in (("continuous", c["margins"]["continuous"]), ("discrete", c["margins"]["discrete"]),
                         (card["realistic_scenario"], c["realistic_margins"])):
            if m.get("note"):
                said.setdefault(m["note"], []).append(where)
        out += [f"{law} ({', '.join(where)}): {note}" for note, where in said.items()]
        if c.get("delay_note"):
            out.append(f"{law} (delay): {c['delay_note']}")
    return out


def tables(card: Mapping[str, Any], *, markdown: bool = False) -> str:
    """The scorecard as two tables (margins; the realistic flight) and the notes."""
    out = [f"Margins around {card['design_scenario']} (loop broken at the elevator, adaptation frozen;"
           f" k: gain range, PM: phase margin at the crossover, DM: delay margin; 'settles to': the largest"
           f" transport delay up to which the nonlinear {card['design_scenario']} flight settles):",
           margins_table(card, markdown=markdown), "",
           f"{card['realistic_scenario']} flown (seed 0; 'settled' and 'diverged' over seeds"
           f" 0..{card['runs'] - 1}; elevator activity: mean over those flights; the adaptive laws' delay margin"
           f" of the loop frozen at the Theta seed 0 ends with; 'as printed': the adaptive laws without hedging,"
           f" leakage or the scenario's projection box):",
           realistic_table(card, markdown=markdown)]
    said = notes(card)
    if said:
        out += ["", *said]
    return "\n".join(out)
