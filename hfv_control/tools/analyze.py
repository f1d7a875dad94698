"""``hfv-analyze``: linear stability margins of the laws, loop broken at the elevator.

The maths is :mod:`hfv_control.sim.analysis`; this only parses the command line,
prints a table (or JSON) and draws the Bode and Nyquist sheet.
"""
from __future__ import annotations

import math
import sys
from typing import Any, Sequence

import numpy as np

from hfv_plant.schema import ParameterError, did_you_mean

from hfv_control.core.adaptive import LawError
from hfv_control.core.base import LAWS
from hfv_control.core.laws import box_check, make_controller
from hfv_plant.model import nominal_model
from hfv_control.io.report import fmt_num, write_json
from hfv_control.sim import analysis
from hfv_control.tools.common import ToolParser, add_scenario_arguments, console, parameters_from


def build_parser() -> ToolParser:
    ap = ToolParser(
        prog="hfv-analyze",
        description="Linear stability margins of the control laws (loop broken at the elevator; adaptation "
                    "frozen at Theta1 = 0, Theta2 = 1; observer in its boundary layer).")
    add_scenario_arguments(ap, default_scenario="paper_ideal", law=None)
    ap.add_argument("--law", default="all", help=f"one of {', '.join(LAWS)}, or all (default)")
    ap.add_argument("--domain", choices=(*analysis.DOMAINS, "both"), default="both",
                    help="continuous (design view), discrete (what flies at the control rate) or both (default)")
    ap.add_argument("--adaptation", choices=("initial", "final"), default="initial",
                    help="the adaptive laws' Theta: initial (Theta1 = 0, Theta2 = 1; default) or final (the"
                         " values the scenario's offline flight ends with: what the adaptation made of the loop)")
    ap.add_argument("--plot", metavar="FILE.png", help="draw Bode and Nyquist plots per law, margins marked")
    ap.add_argument("--scorecard", action="store_true",
                    help="every law side by side: margins (paper_ideal, continuous and discrete; paper_realistic),"
                         " the largest delay up to which it settles, paper_realistic flown (about 20 s);"
                         " --json writes it, the scenario options do not apply")
    return ap


def final_adaptation(p) -> tuple[tuple | None, str | None]:
    """``((Theta1, Theta2), note)`` at the end of ``p``'s offline flight (``(None, None)`` for a law
    that does not adapt). A flight that diverged gets a note (its Theta is where the projection
    held the adaptation while the flight departed, not what it converged to); one whose Theta is
    not finite is refused (RuntimeError): there is no loop to analyse."""
    if not LAWS[p["law"]].adaptive:
        return None, None
    from hfv_control.io.report import diverged
    from hfv_control.sim.offline import simulate
    run = simulate(p)
    theta = [float(v) for v in run.theta1[-1].reshape(-1)[:3]], float(run.theta2[-1])
    theta_m = run.score()["channels"]["theta"]
    ess = theta_m["ess"]
    how = "not finite" if ess is None else f"{ess:.3g} rad"
    if not all(math.isfinite(v) for v in (*theta[0], theta[1])):
        raise RuntimeError(f"law {p['law']}: the offline flight diverged (theta's ess {how}) and its final Theta is"
                           f" not finite: no loop to analyse; use --adaptation initial")
    note = (f"{p['law']}: the offline flight diverged (theta's ess {how}): its final Theta is where the"
            f" projection held the adaptation as it departed") if diverged(theta_m) else None
    return theta, note


def projection_box(p) -> dict[str, Any] | None:
    """An adaptive law's projection box at its worst corner (the frozen loop with the scenario's
    actuator and rate: :mod:`hfv_control.core.projection`), or None for a law that does not adapt."""
    if not LAWS[p["law"]].adaptive:
        return None
    a0, b0 = nominal_model(p)
    box = box_check(p, a0, b0, make_controller(p, a0, b0))
    theta1, theta2, radius = box.worst
    return {"stable": box.stable, "worst_theta1": list(theta1), "worst_theta2": theta2, "worst_radius": radius,
            "theta1_max": list(p["adaptive.theta1_max"]),
            "theta2_bounds": [p["adaptive.theta2_min"], p["adaptive.theta2_max"]]}


def box_line(law: str, box: dict[str, Any]) -> str:
    """The projection box's verdict and its worst corner, in one line."""
    t1 = ", ".join(f"{v:+.4g}" for v in box["worst_theta1"])
    lo, hi = box["theta2_bounds"]
    verdict = "frozen-stable at every corner" if box["stable"] else "NOT frozen-stable"
    return (f"projection box of {law} (|Theta1_i| <= [{', '.join(f'{v:g}' for v in box['theta1_max'])}],"
            f" Theta2 in [{lo:g}, {hi:g}]): {verdict}; worst corner Theta1 = [{t1}],"
            f" Theta2 = {box['worst_theta2']:g}: |z| = {box['worst_radius']:.6g}")


def table(results: dict[str, dict[str, dict[str, Any]]]) -> str:
    """One row per law and domain; a law without margins shows its note instead."""
    lines = [f"{'law':<14} {'domain':<11} {'gain range k':>20} {'PM deg':>8} {'at rad/s':>9} "
             f"{'delay ms':>9} {'disk':>6}"]
    for law, by_domain in results.items():
        for domain, m in by_domain.items():
            if "note" in m:
                lines.append(f"{law:<14} {domain:<11} {m['note']}")
                continue
            low, high = m["gain_margin_low"], m["gain_margin_high"]
            k = f"{0 if low is None else format(low, '.4g')} .. {'inf' if high is None else format(high, '.4g')}"
            delay = None if m["delay_margin_s"] is None else 1e3 * m["delay_margin_s"]
            lines.append(f"{law:<14} {domain:<11} {k:>20} "
                         f"{fmt_num(m['phase_margin_deg'], '8.2f')} {fmt_num(m['crossover_rad_s'], '9.4g')} "
                         f"{fmt_num(delay, '9.3f')} {fmt_num(m['disk_margin'], '6.3f')}")
    return "\n".join(lines)


#: One colour per domain, the same in the Bode and the Nyquist panels; the continuous curves
#: and markers are drawn wide and the discrete ones narrow over them, so neither hides the
#: other where they agree.
DOMAIN_STYLE: dict[str, dict[str, Any]] = {
    "continuous": {"color": "tab:blue", "lw": 2.6, "ms": 12.0, "mew": 2.6, "zorder": 2},
    "discrete": {"color": "tab:orange", "lw": 1.2, "ms": 7.0, "mew": 1.3, "zorder": 3}}
#: The Nyquist view reaches a -1/k marker only up to this distance from the origin: further out,
#: -1 and the unit circle shrink until the phase margin cannot be read; the rest are named in a note.
NYQUIST_VIEW = 4.0
#: Phase tick steps (deg), the finest that gives at most 8 ticks: a delay turns the discrete
#: phase through several turns before the Nyquist frequency.
PHASE_STEPS = (45.0, 90.0, 180.0, 360.0, 720.0)


def _phase_deg(response, crossover: float | None) -> np.ndarray:
    """The unwrapped phase of ``response`` (deg), shifted by whole turns so that it reads
    -180 + PM at the gain crossover (else lies in (-360, 0] at the lowest frequency)."""
    phase = np.degrees(np.unwrap(np.angle(response.complex)))
    omega = response.omega
    at = np.interp(np.log(crossover), np.log(omega), phase) if crossover else phase[0]
    return phase - 360.0 * np.ceil(at / 360.0)


def _nyquist_view(markers: list[tuple[str, float, float]]) -> tuple[tuple[float, float], float, list]:
    """``((x_min, x_max), half height, markers left out)`` of a square view holding -1, the
    origin and the ``(domain, k, -1/k)`` markers within :data:`NYQUIST_VIEW`."""
    inside = [m for _, _, m in markers if abs(m) <= NYQUIST_VIEW]
    x_min = min(-2.0, min(inside, default=0.0) - 0.5)
    x_max = 1.0
    return (x_min, x_max), (x_max - x_min) / 2.0, [mk for mk in markers if abs(mk[2]) > NYQUIST_VIEW]


def figure(loops: dict[str, dict[str, Any]], results: dict[str, dict[str, dict[str, Any]]], title: str):
    """The Bode (|L| in dB, phase in deg) and Nyquist panels of every law's ``L``, one row a law,
    both domains overlaid in their colours (:data:`DOMAIN_STYLE`): the gain crossover (dotted,
    its phase margin in the legend), the discrete loop's Nyquist frequency (dashed), -1, the
    unit circle and the gain bounds (``-1/k``; those outside the view named below it).
    Returns the matplotlib Figure (built without pyplot: nothing is shown or left open)."""
    from matplotlib.figure import Figure
    from matplotlib.ticker import MultipleLocator

    fig = Figure(figsize=(19, 4.6 * len(loops)), layout="constrained")
    axes = fig.subplots(len(loops), 3, squeeze=False, width_ratios=(1.0, 1.0, 1.15))
    for row, (law, by_domain) in zip(axes, loops.items()):
        mag, ph, nyq = row
        markers = []
        for domain, loop in by_domain.items():
            m, style = results[law][domain], DOMAIN_STYLE[domain]
            wc = m["crossover_rad_s"]
            fr = loop.frequency_response(analysis.frequency_grid(loop))
            mag.semilogx(fr.omega, 20.0 * np.log10(np.abs(fr.complex)), label=domain, **style)
            ph.semilogx(fr.omega, _phase_deg(fr, wc), label=domain, **style)
            nyq.plot(fr.complex.real, fr.complex.imag, label=domain, **style)
            nyq.plot(fr.complex.real, -fr.complex.imag, ls="--", **{**style, "lw": 0.8, "alpha": 0.6})
            if wc is not None:  # a loop with no gain crossover has no PM to mark
                dm = m["delay_margin_s"]
                for ax in (mag, ph):
                    ax.axvline(wc, ls=":", lw=0.7 * style["lw"], color=style["color"], zorder=style["zorder"],
                               label=f"{domain} crossover: {wc:.4g} rad/s, PM {m['phase_margin_deg']:.1f} deg"
                                     + ("" if dm is None else f", DM {1e3 * dm:.3g} ms"))
                at = complex(loop(np.exp(1j * wc * loop.dt) if loop.isdtime() else 1j * wc))
                nyq.plot(at.real, at.imag, "o", mfc="none", label=f"{domain}: L at the crossover",
                         **{**style, "ms": 0.7 * style["ms"]})
            if loop.isdtime():
                wn = np.pi / loop.dt
                for ax in (mag, ph):
                    ax.axvline(wn, ls="--", lw=style["lw"], color=style["color"],
                               label=f"Nyquist frequency pi/h, {wn:.4g} rad/s")
            for k in (m["gain_margin_low"], m["gain_margin_high"]):
                if k is not None:
                    markers.append((domain, k, -1.0 / k))
        mag.axhline(0.0, lw=0.7, color="k", label="0 dB, -180 deg")
        ph.axhline(-180.0, lw=0.7, color="k", label="0 dB, -180 deg")
        span = np.ptp(ph.get_ylim())
        ph.yaxis.set_major_locator(MultipleLocator(next((step for step in PHASE_STEPS if span / step <= 8.0),
                                                        PHASE_STEPS[-1])))
        for ax in (mag, ph):
            ax.set_xlabel("frequency (rad/s)")
            ax.grid(True, which="major", lw=0.4, alpha=0.6)
        mag.set_ylabel("|L| (dB)")
        ph.set_ylabel("phase of L (deg)")
        mag.set_title(f"{law}: magnitude of L = -K P")
        ph.set_title(f"{law}: phase of L, margins")
        (x_min, x_max), half, out = _nyquist_view(markers)
        for domain, k, point in markers:
            if abs(point) <= NYQUIST_VIEW:
                nyq.plot(point, 0.0, "x", label=f"{domain}: -1/k = {point:.3g} (k = {k:.4g})", **DOMAIN_STYLE[domain])
        circle = np.exp(1j * np.linspace(0.0, 2.0 * np.pi, 361))
        nyq.plot(circle.real, circle.imag, color="0.5", lw=0.7, ls=":", label="|L| = 1")
        nyq.plot(-1.0, 0.0, "P", ms=8, color="k", label="-1")
        nyq.plot([], [], color="0.5", lw=0.8, ls="--", label="omega < 0 (mirror)")
        nyq.set_xlim(x_min, x_max)
        nyq.set_ylim(-half, half)
        nyq.set_aspect("equal", adjustable="box")
        nyq.set_xlabel("Re L")
        nyq.set_ylabel("Im L")
        nyq.set_title(f"{law}: Nyquist of L near -1")
        nyq.grid(True, lw=0.4, alpha=0.6)
        legend: dict[str, Any] = {}  # one legend a row, beside it: inside a panel it would cover the curves
        for ax in row:
            for handle, label in zip(*ax.get_legend_handles_labels()):
                legend.setdefault(label, handle)
        nyq.legend(legend.values(), legend.keys(), fontsize=8.5, loc="upper left", bbox_to_anchor=(1.03, 1.0),
                   borderaxespad=0.0)
        if out:
            nyq.annotate("outside the view: " + "; ".join(f"{d} -1/k = {m:.3g} (k = {k:.4g})" for d, k, m in out),
                         xy=(0.0, 0.0), xycoords="axes fraction", xytext=(0.0, -34.0), textcoords="offset points",
                         va="top", fontsize=9)
    fig.suptitle(title, fontsize=13)
    return fig


def plot(loops: dict[str, dict[str, Any]], results: dict[str, dict[str, dict[str, Any]]], path: str,
         title: str) -> None:
    """Write :func:`figure` to ``path`` (PNG)."""
    figure(loops, results, title).savefig(path, dpi=90)


def bode_sheet(path: str, scenario: str = "paper_ideal") -> None:
    """Every law's Bode and Nyquist plots in ``scenario``, both domains (the scorecard's sheet)."""
    from hfv_control.sim.scenarios import run_parameters
    results, loops = {}, {}
    for law in LAWS:
        p = run_parameters(scenario, law=law)
        results[law] = {d: analysis.analyze(p, d) for d in analysis.DOMAINS}
        by_domain = {d: analysis.build_loop(p, d).open_loop for d in analysis.DOMAINS if "note" not in results[law][d]}
        if by_domain:
            loops[law] = by_domain
    plot(loops, results, path, f"hfv-analyze: {scenario}, every law with margins")


def print_scorecard(out=None, *, json_path: str | None = None, markdown: bool = False) -> dict:
    """Compute the scorecard, print it (and write it as JSON)."""
    from hfv_control.io.scorecard import tables
    from hfv_control.sim.scorecard import scorecard
    card = scorecard()
    if json_path:
        write_json(card, json_path)
    if json_path != "-":
        print(tables(card, markdown=markdown), file=out or sys.stdout)
    return card


@console("hfv-analyze")
def main(argv: Sequence[str] | None = None) -> int:
    try:
        return _main(argv)
    except KeyboardInterrupt:
        print("\nhfv-analyze: interrupted", file=sys.stderr)
        return 130


def _main(argv: Sequence[str] | None = None) -> int:
    ap = build_parser()
    args = ap.parse_args(argv)
    if args.scorecard:
        if (args.scenario != "paper_ideal" or args.params_file or args.sets or args.law != "all" or args.plot
                or args.domain != "both" or args.adaptation != "initial"):
            ap.error("--scorecard takes only --json (its scenarios, laws and domains are fixed)")
        try:
            print_scorecard(json_path=args.json)
        except OSError as e:
            print(f"hfv-analyze: error: cannot write {e.filename}: {e.strerror}", file=sys.stderr)
            return 2
        return 0
    domains = analysis.DOMAINS if args.domain == "both" else (args.domain,)
    laws = tuple(LAWS) if args.law == "all" else (args.law,)
    results: dict[str, dict[str, dict[str, Any]]] = {}
    loops: dict[str, dict[str, Any]] = {}
    notes: list[str] = []
    boxes: list[str] = []
    try:
        if args.law != "all" and args.law not in LAWS:
            raise ParameterError(f"--law {args.law}: allowed one of {', '.join(LAWS)}, or all"
                                 + did_you_mean(args.law, (*LAWS, "all")))
        for law in laws:
            p = parameters_from(args, law=law)
            theta, note = final_adaptation(p) if args.adaptation == "final" else (None, None)
            results[law] = {d: analysis.analyze(p, d, theta=theta) for d in domains}
            if note:  # printed under the table, and in the JSON beside each domain's margins
                notes.append(note)
                for d in domains:
                    results[law][d]["adaptation_note"] = note
            box = projection_box(p)
            if box is not None:  # likewise
                boxes.append(box_line(law, box))
                for d in domains:
                    results[law][d]["projection_box"] = box
            if args.plot:
                loops[law] = {d: analysis.build_loop(p, d, theta=theta).open_loop for d in domains
                              if "note" not in results[law][d]}
        loops = {law: by_domain for law, by_domain in loops.items() if by_domain}
        if args.plot and not loops:
            raise ParameterError("--plot: no law here has margins to plot")
    except (ParameterError, LawError) as e:
        print(f"hfv-analyze: error: {e}", file=sys.stderr)
        return 2
    except RuntimeError as e:  # margins that disagree with the poles: refused, never printed
        print(f"hfv-analyze: error: {e}", file=sys.stderr)
        return 1
    try:
        if args.json:
            write_json(results, args.json)
        if args.plot:
            plot(loops, results, args.plot, f"hfv-analyze: {args.scenario}")
    except OSError as e:
        print(f"hfv-analyze: error: cannot write {e.filename}: {e.strerror}", file=sys.stderr)
        return 2
    if args.json != "-":
        frozen = "Theta1 = 0, Theta2 = 1" if args.adaptation == "initial" else "Theta as the offline flight ends"
        print(f"scenario {args.scenario}: loop broken at the elevator, {frozen}")
        print(table(results))
        for line in boxes:
            print(line)
        for note in notes:
            print(f"note: {note}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
