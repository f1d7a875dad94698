"""``hfv-demo`` (``make demo``): the paper comparison, Tables 3 and 4 side by side with ours."""
from __future__ import annotations

import argparse
import sys
import time
from typing import Sequence

from .cli import result_dict
from .config import run_parameters
from .report import channel_table, comparison_table

SCENARIOS = ("paper_ideal", "paper_harsh")
LAWS = ("nominal", "adaptive", "hybrid", "paper_literal")


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="hfv-demo", description=__doc__)
    ap.add_argument("--ros", action="store_true", help="fly every run through the ROS nodes (lockstep)")
    ap.add_argument("--markdown", action="store_true", help="print the table as markdown")
    args = ap.parse_args(argv)
    results = []
    t0 = time.monotonic()
    for scenario in SCENARIOS:
        for law in LAWS:
            p = run_parameters(scenario, law=law)
            print(f"[{len(results) + 1}/{len(SCENARIOS) * len(LAWS)}] {scenario:<12} {law:<14}", end="", flush=True)
            t1 = time.monotonic()
            if args.ros:
                from .runner import run_in_process
                run = run_in_process(p)
            else:
                from .simulator import simulate
                run = simulate(p)
            res = result_dict(run, scenario)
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
    print(f"\n{len(results)} runs in {time.monotonic() - t0:.1f} s"
          f" ({'through the ROS nodes' if args.ros else 'offline core'}).")
    return 0


if __name__ == "__main__":
    sys.exit(main())
