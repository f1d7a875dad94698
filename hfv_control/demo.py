"""``hfv-demo`` (``make demo``): the paper comparison, Tables 3 and 4 side by side with ours.

By default every run flies through the four ROS nodes in lockstep, is recorded to
``bags/<date-time>/<scenario>-<law>/``, and is scored from its bag; ``--offline``
runs the same comparison with the numpy core only (a few seconds).
"""
from __future__ import annotations

import argparse
import datetime
import sys
import time
from pathlib import Path
from typing import Sequence

from .cli import result_dict
from .config import run_parameters
from .report import channel_table, comparison_table

SCENARIOS = ("paper_ideal", "paper_harsh")
LAWS = ("nominal", "adaptive", "hybrid", "paper_literal")


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="hfv-demo", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--offline", action="store_true", help="numpy core only: no nodes, no bags")
    ap.add_argument("--bags", default="bags", metavar="DIR", help="where the run's folder goes (default bags/)")
    ap.add_argument("--storage", default="mcap", choices=("mcap", "sqlite3"))
    ap.add_argument("--markdown", action="store_true", help="print the table as markdown")
    args = ap.parse_args(argv)
    out_dir = None
    if not args.offline:
        out_dir = Path(args.bags) / datetime.datetime.now().strftime("%Y%m%d-%H%M%S")
        out_dir.mkdir(parents=True, exist_ok=False)
        print(f"recording to {out_dir}/")
    results = []
    t0 = time.monotonic()
    total = len(SCENARIOS) * len(LAWS)
    for scenario in SCENARIOS:
        for law in LAWS:
            p = run_parameters(scenario, law=law)
            print(f"[{len(results) + 1}/{total}] {scenario:<12} {law:<14}", end="", flush=True)
            t1 = time.monotonic()
            if args.offline:
                from .simulator import simulate
                res = result_dict(simulate(p), scenario)
            else:
                from .bag import score_bag
                from .runner import run_in_process
                from .scorer import plot_bag
                bag = out_dir / f"{scenario}-{law}"
                run_in_process(p, bag=str(bag), storage=args.storage, scenario=scenario, quiet=True)
                res = score_bag(bag)  # scored from the bag alone, with the live run's functions
                plot_bag(str(bag), str(out_dir / f"{scenario}-{law}.png"))
            results.append(res)
            th = res["channels"]["theta"]
            ts = f"{th['ts_s']:.2f} s" if th["settled"] else "not settled"
            print(f" theta: ts {ts:<12} ess {th['ess']:.2e} rad  ov {th['ov_pct']:.2f} %"
                  f"   ({time.monotonic() - t1:.1f} s)")
    print()
    print("Table 3 (paper_harsh) and Table 4 (paper_ideal, hybrid): ours beside the paper's.")
    print("Scored channel: theta (control.md section 6); 'not settled' = outside the 2 % band at the end.")
    print()
    print(comparison_table(results, markdown=args.markdown))
    print()
    harsh = {r["law"]: r for r in results if r["scenario"] == "paper_harsh"}
    print("Hybrid, paper_harsh, all channels:")
    print(channel_table(harsh["hybrid"]))
    where = "offline core" if args.offline else "through the ROS nodes in lockstep"
    print(f"\n{len(results)} runs in {time.monotonic() - t0:.1f} s ({where}).")
    if out_dir is not None:
        print(f"Bags: {out_dir}/<scenario>-<law>/ (MCAP + run.yaml); figures: {out_dir}/<scenario>-<law>.png")
        print(f"Rescore any time: .venv/bin/hfv-score {out_dir}/*/")
    return 0


if __name__ == "__main__":
    sys.exit(main())
