"""``hfv-analyze``: linear stability margins of the laws, loop broken at the elevator.

The maths is :mod:`hfv_control.sim.analysis`; this only parses the command line,
prints a table (or JSON) and draws the Bode and Nyquist sheet.
"""
from __future__ import annotations

import argparse
import math
import sys
from typing import Any, Sequence

from hfv_plant.schema import ParameterError

from hfv_control.core.adaptive import LawError
from hfv_control.core.base import LAWS
from hfv_control.io.report import fmt_num, write_json
from hfv_control.sim import analysis
from hfv_control.tools.common import add_scenario_arguments, console, parameters_from


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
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


def plot(loops: dict[str, dict[str, Any]], results: dict[str, dict[str, dict[str, Any]]], path: str,
         title: str) -> None:
    """Bode (magnitude, phase) and Nyquist of every law's ``L``, both domains overlaid; the
    gain crossover and the gain bounds (``-1/k`` on the Nyquist plot) marked."""
    import warnings

    import control
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(len(loops), 3, figsize=(16, 4.2 * len(loops)), squeeze=False)
    for row, (law, by_domain) in zip(axes, loops.items()):
        for domain, loop in by_domain.items():
            m = results[law][domain]
            control.bode_plot(loop.frequency_response(analysis.frequency_grid(loop)), ax=row[:2, None],
                              label=domain)
            with warnings.catch_warnings():  # the open contour's encirclement count; stability comes from the poles
                warnings.simplefilter("ignore", UserWarning)
                control.nyquist_plot(loop, ax=row[2:3, None], label=domain)
            if m["crossover_rad_s"] is not None:  # a loop with no gain crossover has no PM to mark
                row[0].axvline(m["crossover_rad_s"], ls=":", lw=0.8, color="k")
                row[1].axvline(m["crossover_rad_s"], ls=":", lw=0.8, color="k")
                row[1].annotate(f"{domain}: PM {m['phase_margin_deg']:.1f} deg at {m['crossover_rad_s']:.4g} rad/s",
                                xy=(0.02, 0.05 if domain == "continuous" else 0.15), xycoords="axes fraction",
                                fontsize=8)
            for k in (m["gain_margin_low"], m["gain_margin_high"]):
                if k is not None:
                    row[2].plot([-1.0 / k], [0.0], "x", ms=9, label=f"{domain}: -1/k at k = {k:.4g}")
        row[1].axhline(-180.0, lw=0.6, color="k")
        row[0].set_title(f"{law}: |L|, L = -K P")
        row[1].set_title(f"{law}: phase of L")
        row[2].set_title(f"{law}: Nyquist (near -1)")
        row[2].set_xlim(-3.0, 1.0)
        row[2].set_ylim(-2.0, 2.0)
        row[2].legend(fontsize=7, loc="lower left")
    fig.suptitle(title)
    fig.tight_layout(rect=(0.0, 0.0, 1.0, 1.0 - 0.3 / fig.get_figheight()))
    fig.savefig(path, dpi=90)
    plt.close(fig)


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
    from hfv_control.sim.scorecard import scorecard, tables
    card = scorecard()
    if json_path:
        write_json(card, json_path)
    if json_path != "-":
        print(tables(card, markdown=markdown), file=out or sys.stdout)
    return card


@console
def main(argv: Sequence[str] | None = None) -> int:
    try:
        return _main(argv)
    except KeyboardInterrupt:
        print("\nhfv-analyze: interrupted", file=sys.stderr)
        return 130


def _main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    if args.scorecard:
        if (args.scenario != "paper_ideal" or args.params_file or args.sets or args.law != "all" or args.plot
                or args.domain != "both" or args.adaptation != "initial"):
            print("hfv-analyze: error: --scorecard takes only --json (its scenarios, laws and domains are fixed)",
                  file=sys.stderr)
            return 2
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
    try:
        if args.law != "all" and args.law not in LAWS:
            raise ParameterError(f"--law {args.law}: allowed one of {', '.join(LAWS)}, or all")
        for law in laws:
            p = parameters_from(args, law=law)
            theta, note = final_adaptation(p) if args.adaptation == "final" else (None, None)
            results[law] = {d: analysis.analyze(p, d, theta=theta) for d in domains}
            if note:  # printed under the table, and in the JSON beside each domain's margins
                notes.append(note)
                for d in domains:
                    results[law][d]["adaptation_note"] = note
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
        for note in notes:
            print(f"note: {note}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
