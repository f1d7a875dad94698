"""``hfv-score BAG|DIR [...]``: the metrics of recorded flights, Table-3 style, from the bags alone.

A folder of bags (what ``make demo`` writes) scores each bag in it. A bag whose flight did not
reach its planned end, or has missing steps, is *incomplete*: its row says so and gives no
settling time, verdict or steady-state error. So is a bag whose MCAP was cut short (a crash,
a full disk, a copy cut off): it is read up to its last whole record, and its row says how
many bytes came after it. ``hfv-score --salvage BAG OUT`` writes OUT, a new, whole bag of what
BAG holds, with its run description. A bag whose parameters are not all known (a
node's were not recorded, or the nodes differ on one) is scored, and its row and a note say
so. The Table-3 comparison with the paper takes only the whole flights whose parameters are
known. Retunes made while it flew are listed.

Exit status: 0; 1 when a bag of the call is incomplete or its parameters are not all known;
2 when one cannot be read. --salvage: 0 when OUT is written; 1 when it is written without a run
description (BAG had no metadata.yaml: OUT cannot be scored either); 2 when nothing is written.
"""
from __future__ import annotations

import argparse
import csv
import io
import json
import sys
from pathlib import Path
from typing import Mapping, Sequence

from hfv_control.core.laws import LAWS
from hfv_control.io.bag import (BagError, Flight, bags_in, describe_incomplete, laws_flown, read_bag, salvage,
                                score_bag)
from hfv_control.io.report import comparison_table, fmt_num, fmt_ts, render, write_json
from hfv_control.tools.common import ToolError, ToolParser, console, writes


def bag_series(f: Flight) -> dict:
    """The sheet's series (:func:`hfv_control.io.plot.figure`) of a flight: the observer's
    estimate only if a law it flew has an observer, the adaptation only if one adapts."""
    from hfv_control import topics as T
    specs = [LAWS[law] for law in laws_flown(f.retunes, f.info.get("law")) if law in LAWS]
    series = {"t": f.t, "x": f.x, "u": f.u, "d": f.d, "y": f.y[:, :T.OUTPUTS.index("elevator_applied")]}
    if any(s.observer for s in specs):
        series["dhat"] = f.dhat
    if any(s.adaptive for s in specs):
        series["theta1"] = f.adaptation[:, [T.ADAPTATION.index(f"theta1_{n}") for n in ("alpha", "q", "theta")]]
        series["theta2"] = f.adaptation[:, T.ADAPTATION.index("theta2")]
    return series


def retune_marks(retunes: Sequence[Mapping]) -> list:
    """One :class:`hfv_control.io.plot.Mark` per time the flight was retuned, naming every change
    made then (a change several nodes announced, as ``law`` is, once, with its nodes); a law
    switch when ``law`` is among them."""
    from hfv_control.io.plot import Mark
    by_time: dict[float, dict[tuple, list[str]]] = {}
    for ch in retunes:
        change = (ch["parameter"], str(ch["old"]), str(ch["new"]))
        by_time.setdefault(ch["t_s"], {}).setdefault(change, []).append(ch["node"].lstrip("/"))
    return [Mark(t, "; ".join(f"{name} {old} -> {new} ({', '.join(nodes)})"
                             for (name, old, new), nodes in changes.items()),
                 any(name == "law" for name, _, _ in changes))
            for t, changes in sorted(by_time.items())]


def plot_bag(path: str | Path, out: str | Path):
    """Write the flight sheet of the bag at ``path`` to ``out``, its retunes marked and the laws
    it flew in its title; returns the Figure."""
    from hfv_control.io.plot import figure
    f = read_bag(path)
    info = f.info
    # a switched flight is not its start law's (None: the run description names none)
    laws = " -> ".join(str(law) for law in laws_flown(f.retunes, info.get("law")))
    title = f"{info.get('scenario')} / {laws} / seed {info.get('seed')}"
    return figure(bag_series(f), f.reference(), title, str(out), marks=retune_marks(f.retunes))


def parameters_known(r) -> bool:
    """Every node's parameters recorded, and the nodes agree on the ones they share."""
    return not r["missing_nodes"] and not r.get("disagreements")


def rows_table(results) -> str:
    head = ["bag", "scenario", "law", "theta ts", "ess (rad)", "ov %"]
    rows = []
    for r in results:
        th = r["channels"]["theta"]
        bag = r["bag"] if len(r["bag"]) <= 40 else "..." + r["bag"][-37:]  # its end names it
        row = [bag, str(r["scenario"]), str(r["law"]) + ("" if parameters_known(r) else " (parameters?)")]
        if r["complete"]:
            row += [fmt_ts(th), fmt_num(th["ess"], ".2e"), fmt_num(th["ov_pct"], ".2f")]
        else:
            row += [describe_incomplete(r), "", ""]
        rows.append(row)
    return render(head, rows, left=3)


def retunes_text(results) -> str:
    lines = []
    for r in results:
        for ch in r["retunes"]:
            lines.append(f"{r['bag']}: retuned at t = {ch['t_s']:.3f} s: {ch['node']} {ch['parameter']}"
                         f" {ch['old']!r} -> {ch['new']!r}")
        for name, values in r.get("disagreements", {}).items():
            lines.append(f"{r['bag']}: the nodes differ on {name}: "
                         + ", ".join(f"{node} {v!r}" for node, v in values.items()))
        if r["missing_nodes"]:
            lines.append(f"{r['bag']}: no parameters from {', '.join(r['missing_nodes'])} (not running when the"
                         " flight started)")
    return "\n".join(lines)


def as_csv(results) -> str:
    """One row a bag and channel, with the labels the table and the notes give (a row is never
    plainer than the table's): ``parameters_known``, the ``missing_nodes`` (``;``-separated),
    and the ``disagreements`` and ``retunes`` as the JSON carries them (empty when none)."""
    def cell(v) -> str:
        return json.dumps(v, sort_keys=True) if v else ""
    buf = io.StringIO()
    w = csv.writer(buf)
    w.writerow(["bag", "scenario", "law", "seed", "complete", "channel", "settled", "ts_s", "ess", "ov_pct",
                # the labels last, so the columns before them keep their places
                "parameters_known", "missing_nodes", "disagreements", "retunes"])
    for r in results:
        labels = [parameters_known(r), ";".join(r["missing_nodes"]), cell(r.get("disagreements")),
                  cell(r["retunes"])]
        for ch, m in r["channels"].items():
            w.writerow([r["bag"], r["scenario"], r["law"], r["seed"], r["complete"], ch, m["settled"], m["ts_s"],
                        m["ess"], m["ov_pct"], *labels])
    return buf.getvalue()


def salvage_bag(path: str, out: str) -> int:
    """``--salvage``: one line of what was written (stdout), or why nothing was (a ToolError)."""
    try:
        res = salvage(path, out)
    except BagError as e:
        raise ToolError(str(e)) from None
    print(f"hfv-score: wrote {out}: {res['messages']} messages of {path}, t = {res['first_s']:.3f} to"
          f" {res['last_s']:.3f} s ({res['damage'] or 'the bag was whole'})")
    if not res["run"]:
        print(f"hfv-score: warning: {path} had no metadata.yaml, so {out} has no run description either: the"
              " flight's parameters are unknown and it cannot be scored (ros2 bag, Foxglove and PlotJuggler read"
              " it)", file=sys.stderr)
        return 1
    return 0


@console("hfv-score")
def main(argv: Sequence[str] | None = None) -> int:
    ap = ToolParser(prog="hfv-score", description=__doc__,
                    formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("bags", nargs="*", metavar="BAG", help="a bag, or a folder of bags")
    ap.add_argument("--json", metavar="FILE", help="write every bag's metrics as JSON ('-' for stdout)")
    ap.add_argument("--format", choices=("table", "markdown", "csv"), default="table")
    ap.add_argument("--plot", metavar="FILE.png", help="a Figure-7-style sheet (one bag: FILE; several: FILE-<n>.png)")
    ap.add_argument("--salvage", nargs=2, metavar=("BAG", "OUT"),
                    help="write OUT, a new, whole bag of what the damaged BAG holds up to its last whole record")
    args = ap.parse_args(argv)
    if args.salvage:
        if args.bags or args.json or args.plot:
            ap.error("--salvage BAG OUT takes no other bag, --json or --plot")
        return salvage_bag(*args.salvage)
    if not args.bags:
        ap.error("the following arguments are required: BAG")
    paths = [b for a in args.bags for b in bags_in(a)]
    results, failed = [], 0
    for i, path in enumerate(paths):
        try:
            res = score_bag(path)
            results.append(res)
            if args.plot:
                stem = args.plot[:-4] if args.plot.endswith(".png") else args.plot
                with writes():
                    plot_bag(path, args.plot if len(paths) == 1 else f"{stem}-{i}.png")
        except BagError as e:  # the others are still scored
            print(f"hfv-score: error: {e}", file=sys.stderr)
            failed += 1
    if args.json:
        with writes():
            write_json(results, args.json)
    if args.json != "-" and results:
        if args.format == "csv":
            sys.stdout.write(as_csv(results))
        else:
            print(rows_table(results))
            notes = retunes_text(results)
            if notes:
                print()
                print(notes)
            whole = [r for r in results if r["complete"] and parameters_known(r)]  # what can be set beside the paper
            if whole:
                print()
                print(comparison_table(whole, markdown=args.format == "markdown"))
    if failed:
        return 2
    return 1 if any(not r["complete"] or not parameters_known(r) for r in results) else 0


if __name__ == "__main__":
    sys.exit(main())
