"""``hfv-montecarlo``: robustness campaigns, N runs per law, vectorised over runs.

The campaign itself (draws, chunks, backends, statistics) is :mod:`hfv_control.sim.montecarlo`;
this module is its table, its plot and its command line.
"""
from __future__ import annotations

import argparse
import sys
import textwrap
from typing import Mapping, Sequence

import numpy as np

from hfv_plant.schema import ParameterError

from hfv_control.core.adaptive import LawError
from hfv_control.core.laws import LAWS
from hfv_control.io.report import DIVERGED_RAD, fmt_num, fmt_ts, render, write_json
from hfv_control.sim.montecarlo import (ACTIVITY, BACKENDS, DEFAULT_CHUNK, DEFAULT_LAWS, DEFAULT_VARY, METRIC_LABELS,
                                        METRICS,
                                        VARIATIONS, Campaign, run_campaign)
from hfv_control.sim.scenarios import SCENARIOS
from hfv_control.tools.common import Interrupted, ToolError, ToolParser, console, writes


# -- presentation --------------------------------------------------------------

def _cell(metric: str, v) -> str:
    return fmt_num(v, ".2e" if metric == "ess" else ".2f")


def table(res: Mapping, *, markdown: bool = False) -> str:
    """The per-law table: one row per law and metric (theta's), then the elevator's activity."""
    head = ["law", "settled", "diverged", "in spec", "metric", "mean", "p5", "p50", "p95", "worst", "worst seed"]
    rows = []
    for law, r in res["results"].items():
        div = r["diverged_rate"]
        for j, m in enumerate((*METRICS, *ACTIVITY)):
            if m not in r["stats"]:  # a result written before activity was reported
                continue
            st = r["stats"][m]
            worst = _cell(m, st["worst"])
            if div:  # the worst run diverged (the worst-run line says so too), whatever the metric
                worst = "diverged"
            elif m == "ts_s" and r["settle_rate"] < 1.0:
                worst = "not settled"
            first = j == 0
            rows.append([law if first else "", f"{100 * r['settle_rate']:.1f} %" if first else "",
                         f"{100 * div:.1f} %" if first else "",
                         f"{100 * r['in_margins_rate']:.1f} %" if first else "", METRIC_LABELS[m],
                         _cell(m, st["mean"]), _cell(m, st["p5"]), _cell(m, st["p50"]), _cell(m, st["p95"]),
                         worst, str(r["worst"][m]["seed"])])
    return render(head, rows, left=(0, 4), markdown=markdown)


def header(res: Mapping) -> str:
    a, b = res["draw_seeds"]
    vary = ", ".join(res["vary"]) or "nothing"
    el = f"; {res['elapsed_s']:.1f} s" if res.get("elapsed_s") is not None else ""
    where = res["backend"] + (f" {res['scheduler']}" if res.get("scheduler") else
                              f", {res['workers']} worker{'s' if res['workers'] != 1 else ''}")
    return (f"{res['scenario']}: {res['runs']} runs per law (draw seeds {a}..{b}), varying {vary}; "
            f"{res['duration_s']:g} s at {res['rate_hz']:g} Hz; chunks of {res['chunk_size']} ({where}{el})")


def print_report(res: Mapping, out=None, *, markdown: bool = False) -> None:
    out = sys.stdout if out is None else out
    print(header(res), file=out)
    print(file=out)
    print(table(res, markdown=markdown), file=out)
    print(file=out)
    m = res["margins"]
    print(f"theta's ts, ess, ov; ts statistics are over the settled runs, ess, ov and the activity over those"
          f" that did not diverge (an error past {DIVERGED_RAD:g} rad, or not finite);"
          f" 'in spec' = ts <= {m['ts_s']:g} s,"
          f" ess <= {m['ess']:g} rad and ov <= {m['ov_pct']:g} % (docs/design.md, metrics). u, u': RMS of the"
          f" elevator flown and of its rate over the flight.", file=out)
    if res.get("ranges"):
        print("ranges: " + ", ".join(f"{k} {lo:g}..{hi:g}" for k, (lo, hi) in res["ranges"].items()), file=out)
    if res.get("assumed_actuator"):
        print("the laws assume the scenario's nominal actuator (model.actuator: custom), the truth varies", file=out)
    print("worst run of each law (diverged first, then unsettled, else the largest of ts/3 s, ess/1.5e-3 rad,"
          " ov/3 %):", file=out)
    for law, r in res["results"].items():
        w = r["worst"]["overall"]
        ts = fmt_ts(w)
        ov = "-" if w["ov_pct"] is None else f"{fmt_num(w['ov_pct'], '.2f')} %"
        ess = fmt_num(w["ess"], ".2e")  # none: the ts cell says diverged
        print(f"  {law}: seed {w['seed']} (Iy/Iy0 {w['iy_ratio']:.4f}; ts {ts}, ess {ess}, ov {ov})",
              file=out)
        print(f"    {w['command']}", file=out)


def per_run_columns(res: Mapping, metrics: Sequence[str]) -> dict[str, dict[str, np.ndarray]]:
    """Per law, each of ``metrics`` over the runs that have it and did not diverge (as the
    table's statistics): from the result's per-run tables, or from the CSV file they were
    streamed to (``--per-run``), read once."""
    laws = list(res["results"])
    if all(res["results"][law].get("per_run") is not None for law in laws):
        out = {}
        for law in laws:
            pr = res["results"][law]["per_run"]
            stayed = [d is None for d in pr["departed_s"]]
            out[law] = {m: np.array([x for x, ok in zip(pr[m], stayed) if ok and x is not None], float)
                        for m in metrics}
        return out
    import csv
    got: dict[str, dict[str, list]] = {law: {m: [] for m in metrics} for law in laws}
    with open(res["per_run_file"], newline="") as f:
        for row in csv.DictReader(f):
            cols = got.get(row["law"])
            if cols is not None and not row["departed_s"]:
                for m in metrics:
                    if row[m]:
                        cols[m].append(float(row[m]))
    return {law: {m: np.array(v, float) for m, v in cols.items()} for law, cols in got.items()}


#: Why a law (then every law) has no value of a metric to box: ts is taken on the settled runs,
#: ess and ov on those that did not diverge.
EMPTY_WHY = {"ts_s": ("no run settled", "no run of any law settled: no ts to show\n(ts is taken on the settled"
                                          " runs only)"),
             "ess": ("every run diverged", "every run of every law diverged:\nno ess to show"),
             "ov_pct": ("every run diverged", "every run of every law diverged:\nno ov to show")}
#: The unit of each metric's specification limit.
SPEC_UNITS = {"ts_s": "s", "ess": "rad", "ov_pct": "%"}


def figure(res: Mapping):
    """Box plots side by side, one panel per metric (its unit on the y axis), one box per law
    (whiskers p5-p95), the specification's limit dashed; a law with nothing to box says why at
    its place, and a panel with nothing at all says so across it. Returns the matplotlib Figure."""
    from matplotlib.figure import Figure

    laws = list(res["results"])
    columns = per_run_columns(res, METRICS)
    fig = Figure(figsize=(3 * max(4.4, 1.5 + 0.9 * len(laws)), 4.8), layout="constrained")
    axes = fig.subplots(1, 3)
    for ax, m in zip(axes, METRICS):
        limit = res["margins"][m]
        data, labels, empty = [], [], []
        for i, law in enumerate(laws, 1):
            r = res["results"][law]
            v = columns[law][m]
            data.append(v if v.size else np.array([np.nan]))
            if not v.size:
                empty.append(i)
            lab = law
            if m == "ts_s":
                lab += f"\n{100 * r['settle_rate']:.0f} % settled"
            elif r.get("diverged_rate"):
                lab += f"\n{100 * r['diverged_rate']:.0f} % diverged"
            labels.append(lab)
        ax.boxplot(data, showfliers=True, whis=(5, 95))
        tilt = {"rotation": 30, "ha": "right", "rotation_mode": "anchor"} if len(laws) > 3 else {}
        ax.set_xticks(range(1, len(laws) + 1), labels, fontsize=8.5, **tilt)
        ax.set_title(f"theta {METRIC_LABELS[m]}")
        ax.set_ylabel(METRIC_LABELS[m])
        if m == "ess":
            ax.set_yscale("log")
        ax.axhline(limit, color="tab:red", lw=1.0, ls="--",
                   label=f"spec limit: {METRIC_LABELS[m].split()[0]} <= {limit:g} {SPEC_UNITS[m]}")
        what, across = EMPTY_WHY[m]
        if len(empty) == len(laws):  # nothing to scale the axis on: the limit in the middle
            ax.set_ylim(*((limit / 10.0, limit * 10.0) if m == "ess" else (0.0, 2.0 * limit)))
            ax.text(0.5, 0.25, across, transform=ax.transAxes, ha="center", va="center", fontsize=10)
        else:
            for i in empty:
                ax.text(i, 0.5, what, transform=ax.get_xaxis_transform(), rotation=90, ha="center", va="center",
                        fontsize=9, color="0.3")
        ax.grid(True, axis="y", alpha=0.3)
    # one key for the three panels, under them: inside a panel it could cover a box
    fig.legend(*zip(*(h for ax in axes for h in zip(*ax.get_legend_handles_labels()))), loc="outside lower center",
               ncol=3, fontsize=9, frameon=False, title_fontsize=9,
               title="the specification ('in spec' in the table; docs/design.md, section 4)")
    a, b = res["draw_seeds"]
    fig.suptitle(f"{res['scenario']}: {res['runs']} runs per law (seeds {a}..{b}), varying "
                 f"{', '.join(res['vary']) or 'nothing'}; whiskers p5-p95; diverged runs not boxed", fontsize=10)
    return fig


def plot(res: Mapping, path: str) -> None:
    """Write :func:`figure` to ``path`` (PNG)."""
    figure(res).savefig(path, dpi=110)


# -- command line ------------------------------------------------------------

def build_parser() -> ToolParser:
    ap = ToolParser(
        prog="hfv-montecarlo",
        description="Monte Carlo robustness campaign: N runs per law, vectorised over runs; theta ts, ess, ov "
                    "statistics and the worst seed of each law.",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="variations (--vary):\n" + "\n".join(textwrap.fill(f"{k}: {v}", 88, initial_indent="  ",
                                                                   subsequent_indent="      ")
                                                     for k, v in VARIATIONS.items())
               + "\n\nRun i has draw seed S + i. Results do not depend on --workers or --backend.")
    ap.add_argument("--scenario", default="paper_harsh", help=f"one of {', '.join(SCENARIOS)} (default paper_harsh)")
    ap.add_argument("--laws", default=",".join(DEFAULT_LAWS),
                    help=f"comma-separated laws among {', '.join(LAWS)} (default {','.join(DEFAULT_LAWS)})")
    ap.add_argument("--runs", type=int, default=100, metavar="N", help="runs per law (default 100)")
    ap.add_argument("--seed", type=int, default=0, metavar="S", help="run i has draw seed S + i (default 0)")
    ap.add_argument("--vary", default=",".join(DEFAULT_VARY),
                    help=f"comma-separated, among {', '.join(VARIATIONS)} (the last three take a range, NAME=LO:HI);"
                         " 'none' for nothing (default delta_iy)")
    ap.add_argument("--duration", default=None, metavar="S", help="simulated seconds per run (default 20)")
    ap.add_argument("--params-file", action="append", default=[], metavar="YAML",
                    help="ROS 2 parameter file (ros__parameters layout); repeatable")
    ap.add_argument("--set", action="append", default=[], metavar="NAME=VALUE", dest="sets",
                    help="override one parameter for every run; repeatable")
    ap.add_argument("--workers", type=int, default=1, metavar="W",
                    help="threads running the runs of a chunk (local) or LocalCluster workers (dask); default 1")
    ap.add_argument("--backend", choices=BACKENDS, default="local",
                    help="local: in this process, over numba's threads; dask: chunks on a Dask cluster")
    ap.add_argument("--scheduler", metavar="ADDR",
                    help="dask: address of an existing scheduler (default: a LocalCluster on 127.0.0.1)")
    ap.add_argument("--chunk-size", type=int, default=DEFAULT_CHUNK, metavar="C",
                    help=f"runs per vectorised batch (default {DEFAULT_CHUNK})")
    ap.add_argument("--json", metavar="FILE", help="write the full result as JSON ('-' for stdout)")
    ap.add_argument("--per-run", metavar="FILE.csv",
                    help="stream every run's draws and metrics to this CSV, a chunk at a time, instead of"
                         " keeping them in the result (the JSON then names the file): for large campaigns")
    ap.add_argument("--plot", metavar="FILE.png", help="box plots of theta ts, ess, ov per law")
    ap.add_argument("--markdown", action="store_true", help="print the table as markdown")
    ap.add_argument("--progress", choices=("auto", "on", "off"), default="auto",
                    help="progress on stderr: a bar on a terminal, a line every 10 s elsewhere (auto: only on a"
                         " terminal, for campaigns longer than 2 s; on: from the start, also into a file or pipe)")
    return ap


def _split(text: str) -> tuple[str, ...]:
    items = tuple(s.strip() for s in text.split(",") if s.strip())
    return () if items == ("none",) else items


def campaign_from_args(args: argparse.Namespace) -> Campaign:
    sets = list(args.sets)
    if args.duration is not None:
        sets.append(f"duration_s={args.duration}")
    return Campaign(scenario=args.scenario, laws=_split(args.laws), runs=args.runs, seed=args.seed,
                    vary=_split(args.vary), sets=tuple(sets), params_files=tuple(args.params_file),
                    chunk_size=args.chunk_size)


@console("hfv-montecarlo")
def main(argv: Sequence[str] | None = None) -> int:
    ap = build_parser()
    args = ap.parse_args(argv)
    if args.scheduler and args.backend != "dask":
        ap.error("--scheduler needs --backend dask")
    try:
        c = campaign_from_args(args)
        res = run_campaign(c, workers=args.workers, backend=args.backend, scheduler=args.scheduler,
                           progress=args.progress, per_run=args.per_run)
    except (ParameterError, LawError) as e:
        raise ToolError(str(e)) from None
    except KeyboardInterrupt:
        raise Interrupted("no result (a campaign is reported whole or not at all)") from None
    with writes():
        if args.json:
            write_json(res, args.json, indent=1)
        if args.plot:
            plot(res, args.plot)
    if args.json != "-":
        print_report(res, markdown=args.markdown)
    return 0


if __name__ == "__main__":
    sys.exit(main())
