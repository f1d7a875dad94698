"""``hfv-sim``: fly one scenario offline (the compiled core) or through the ROS nodes."""
from __future__ import annotations

import argparse
import csv
import sys
from pathlib import Path
from typing import TYPE_CHECKING, Any, Sequence

import numpy as np

from hfv_plant.schema import ParameterError

from hfv_control.core.adaptive import LawError
from hfv_control.core.base import LAWS
from hfv_control.tools.common import (Interrupted, ToolError, ToolParser, add_scenario_arguments, console,
                                      parameters_from, require_positive, writes)
from hfv_control.io.report import channel_table, comparison_table, paper_row, write_json
from hfv_control.sim.scenarios import changed_from_scenario

if TYPE_CHECKING:  # not at run time: the offline core is imported when a flight needs it
    from hfv_control.sim.offline import Run

CSV_HEADER = ("t", "alpha", "q", "theta", "u", "dhat1", "dhat2", "dhat3", "theta2", "u_applied")


def build_parser() -> ToolParser:
    ap = ToolParser(
        prog="hfv-sim",
        description="Fly one scenario of the hypersonic-vehicle model with one control law.",
        epilog="Parameter names for --set: docs/parameters.md (e.g. cascade.w_theta=3, observer.eps=0.02).")
    mode = ap.add_mutually_exclusive_group()
    mode.add_argument("--offline", action="store_true", help="the compiled core, no ROS (default)")
    mode.add_argument("--ros", action="store_true", help="through the four ROS 2 nodes (lockstep by default)")
    ap.add_argument("--multiprocess", action="store_true",
                    help="with --ros: each node in its own process (its installed executable)")
    ap.add_argument("--bag", metavar="DIR", help="with --ros: record the run to this rosbag2 directory")
    ap.add_argument("--storage", choices=("mcap", "sqlite3"), default="mcap", help="bag storage (default mcap)")
    ap.add_argument("--timeout", type=float, default=900.0, metavar="S",
                    help="with --ros: give up after S wall seconds (default 900)")
    add_scenario_arguments(ap)
    ap.add_argument("--seed", default=None, help="seed of the run's draws (default 0)")
    ap.add_argument("--duration", default=None, metavar="S", help="simulated seconds (default 20)")
    ap.add_argument("--csv", metavar="FILE", help="write the time series, one row per control step")
    ap.add_argument("--plot", metavar="FILE.png", help="a Figure-7-style sheet of the flight (as hfv-score --plot)")
    return ap


def parameters_from_args(args: argparse.Namespace) -> dict[str, Any]:
    """Validated run parameters from the command line (raises ParameterError)."""
    return parameters_from(args, seed=args.seed, duration_s=args.duration)


def _flight(p, retunes: Sequence[dict]) -> dict:
    """What every JSON of a flight starts with: its scenario, law(s) flown (a switch mid-flight
    too), seed, duration, rate and what it changed from its scenario."""
    from hfv_control.io.bag import law_label
    return {"scenario": p["scenario"], "law": law_label(retunes, p["law"]), "seed": p["seed"],
            "duration_s": p["duration_s"], "rate_hz": p["control_rate_hz"],
            "changed_from_scenario": changed_from_scenario(p)}


def _realtime(report: dict) -> dict:
    return {"realtime": report["realtime"]} if "realtime" in report else {}


def result_dict(run) -> dict:
    p = run.params
    report = getattr(run, "report", None) or {}
    retunes = list(getattr(run, "retunes", None) or ())
    return {**_flight(p, retunes), "iy_ratio": run.iy_ratio, "ess_window_s": p["metrics.ess_window_s"],
            "status": report.get("status", "completed"), "retunes": retunes, **_realtime(report), **run.score()}


def ended_dict(p, report: dict, retunes: Sequence[dict] = ()) -> dict:
    """The JSON of a ROS flight the plant ended before its end (``diverged``, ``conflict``,
    ``failed``): its parameters, the law(s) it flew and its retunes, status and reason, where it
    ended (``steps``, ``ends_at_s``: the last state published, the step before a departure; the
    reason gives the departure's time) and its realtime figures; no metrics (the record stops short
    of the flight asked for)."""
    return {**_flight(p, retunes), "status": report.get("status"), "reason": report.get("reason", ""),
            "complete": False, "retunes": list(retunes), "steps": report.get("steps"),
            "planned_steps": report.get("planned_steps"), "ends_at_s": report.get("t_s"), **_realtime(report)}


def withhold(res: dict, status: str, reason: str) -> None:
    """A result that cannot be trusted keeps its label and loses its numbers (as hfv-score does
    for an incomplete bag): no settling time, verdict or error."""
    from hfv_plant.metrics import withhold as withhold_numbers
    res.update(status=status, reason=reason, complete=False)
    withhold_numbers(res)


def laws_flown(run) -> list[str]:
    """The run's start law, then each one the controller was switched to in flight."""
    from hfv_control.io.bag import laws_flown as flown
    return [str(law) for law in flown(getattr(run, "retunes", None) or (), run.params["law"])]


def run_series(run) -> dict:
    """The sheet's series (:func:`hfv_control.io.plot.figure`) of a run: the observer's estimate
    only if a law it flew has an observer, the adaptation only if one adapts."""
    specs = [LAWS[law] for law in laws_flown(run) if law in LAWS]
    series = {"t": run.t, "x": run.x, "u": run.u, "d": run.d, "y": run.y}
    if any(s.observer for s in specs):
        series["dhat"] = run.dhat
    if any(s.adaptive for s in specs):
        series["theta1"], series["theta2"] = run.theta1, run.theta2
    return series


def write_plot(path: str, run):
    """The flight sheet of ``run``, titled by every law it flew and its retunes marked, as
    ``hfv-score --plot`` draws a bag's; returns the Figure."""
    from hfv_control.io.plot import figure
    from hfv_control.tools.score import retune_marks
    p = run.params
    held: dict[tuple[str, str], Any] = {}  # each node's value of each parameter, for the old one
    changes = []
    for r in getattr(run, "retunes", None) or ():
        key = (r["node"], r["parameter"])
        changes.append({**r, "old": held.get(key, p.get(r["parameter"]))})
        held[key] = r["new"]
    laws = " -> ".join(laws_flown(run))
    return figure(run_series(run), run.r, f"{p['scenario']} / {laws} / seed {p['seed']}", path,
                  marks=retune_marks(changes))


def write_csv(path: str, run) -> None:
    cols = np.column_stack([run.t, run.x, run.u, run.dhat, run.theta2, run.u_applied])
    with open(path, "w", newline="", encoding="utf-8") as f:
        w = csv.writer(f)
        w.writerow(CSV_HEADER)
        w.writerows([repr(float(v)) for v in row] for row in cols)


def print_report(res: dict, out=None) -> None:
    out = sys.stdout if out is None else out
    print(f"scenario {res['scenario']}, law {res['law']}, seed {res['seed']}, "
          f"Iy/Iy0 = {res['iy_ratio']:.4f}, {res['duration_s']:g} s at {res['rate_hz']:g} Hz", file=out)
    print(channel_table(res), file=out)
    print(file=out)
    print(comparison_table([res]), file=out)
    if paper_row(res["scenario"], res["law"]) is None:
        print("(the paper has no row for this scenario and law)", file=out)


@console("hfv-sim")
def main(argv: Sequence[str] | None = None) -> int:
    ap = build_parser()
    args = ap.parse_args(argv)
    if (args.multiprocess or args.bag) and not args.ros:
        ap.error("--multiprocess and --bag need --ros")
    require_positive(ap, "--timeout", args.timeout)
    run: Run
    try:
        params = parameters_from_args(args)
        if args.ros:
            from hfv_control.io.bag import BagError
            from hfv_control.ros import runner
            from hfv_control.ros.children import ChildError
            from hfv_ros import signals
            if args.bag and Path(args.bag).exists():
                raise ParameterError(f"--bag {args.bag}: already exists (a bag is never overwritten)")
            go = runner.run_multiprocess if args.multiprocess else runner.run_in_process
            saved = signals.install()
            try:
                ros_run = go(params, timeout_s=args.timeout, progress=True, bag=args.bag, storage=args.storage)
            except runner.RunInterrupted as e:
                raise Interrupted(str(e).removeprefix("interrupted ") + (
                    f"; the bag {args.bag} is closed and readable up to there (scored as incomplete)"
                    if args.bag else "")) from None
            except runner.RunError as e:
                if e.report is not None:  # the plant ended the flight: what it says of it, as a result would be
                    if "realtime" in e.report:
                        print(f"hfv-sim: {runner.realtime_summary(e.report)}", file=sys.stderr)
                    if args.json:
                        try:
                            with writes():
                                write_json(ended_dict(params, e.report, e.retunes), args.json)
                        except ToolError as w:  # the flight's end first, then what could not be written
                            raise ToolError(f"{e}; {w}", status=1) from None
                raise ToolError(str(e), status=1) from None
            except (BagError, ChildError) as e:
                raise ToolError(str(e), status=1) from None
            finally:
                signals.restore(saved)
            if ros_run.report and "realtime" in ros_run.report:
                print(f"hfv-sim: {runner.realtime_summary(ros_run.report)}", file=sys.stderr)
            run = ros_run
        else:
            from hfv_control.sim.offline import simulate
            from hfv_ros import signals
            signals.interrupt_on_sigterm()
            run = simulate(params)
    except (ParameterError, LawError) as e:
        raise ToolError(str(e)) from None
    res = result_dict(run)
    report = getattr(run, "report", None) or {}
    status = report.get("status", "completed")
    if status != "completed":  # flown to its end, but not a result (a realtime flight that missed its rate)
        withhold(res, status, report.get("reason", ""))
    with writes():
        if args.csv:
            write_csv(args.csv, run)
        if args.plot:
            write_plot(args.plot, run)
        if args.json:
            write_json(res, args.json)
    if status != "completed":
        raise ToolError(f"{res['status']}: {res['reason']} (no metrics: they would describe another flight than the"
                        " one asked for)", status=1)
    if args.json != "-":
        print_report(res)
    return 0


if __name__ == "__main__":
    sys.exit(main())
