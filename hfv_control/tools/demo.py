"""``hfv-demo`` (``make demo``): the paper comparison, Tables 3 and 4 side by side with ours.

By default every run flies through the four ROS nodes in lockstep, is recorded to
``bags/<date-time>/<scenario>-<law>/``, and is scored from its bag; ``--offline``
runs the same comparison with the compiled core only (a few seconds).
"""
from __future__ import annotations

import argparse
import datetime
import os
import signal
import sys
import time
from pathlib import Path
from typing import Sequence

from hfv_ros import environment, signals
from hfv_plant.schema import did_you_mean

from hfv_control.io.report import channel_table, comparison_table, fmt_num, fmt_ts
from hfv_control.sim.scenarios import run_parameters
from hfv_control.tools.common import Interrupted, ToolParser, console
from hfv_control.tools.sim import result_dict

SCENARIOS = ("paper_ideal", "paper_harsh")
LAWS = ("nominal", "adaptive", "hybrid", "paper_literal")


def _fly(task) -> tuple[int, dict, float]:
    """One demo run through the nodes: record, score from the bag, plot."""
    from hfv_control.io.bag import score_bag
    from hfv_control.ros.runner import run_in_process
    from hfv_control.tools.score import plot_bag
    i, scenario, law, out_dir, storage, sets = task
    t1 = time.monotonic()
    bag = Path(out_dir) / f"{scenario}-{law}"
    run_in_process(run_parameters(scenario, law=law, sets=sets), bag=str(bag), storage=storage, quiet=True)
    res = score_bag(bag)  # scored from the bag alone, with the live run's functions
    plot_bag(bag, Path(out_dir) / f"{scenario}-{law}.png")
    return i, res, time.monotonic() - t1


def _worker(domain: int, tasks, results) -> None:
    """A ``--jobs`` worker process: its own ROS domain, runs until the queue is empty or it is
    told to stop (SIGINT/SIGTERM: the current run ends, its bag closed, no next run taken)."""
    from hfv_control.ros.children import die_with_parent
    from hfv_control.ros.runner import RunInterrupted
    os.environ["ROS_DOMAIN_ID"] = str(domain)  # two runs' identical topics must not meet
    environment.configure()
    die_with_parent()
    signals.install()
    while not signals.stop_requested():
        task = tasks.get()
        if task is None:
            return
        try:
            results.put(("done", _fly(task)))
        except RunInterrupted:
            results.put(("interrupted", task[0]))
            return
        except Exception as e:  # noqa: BLE001 - reported by the main process
            results.put(("failed", f"run {task[1]}-{task[2]}: {type(e).__name__}: {e}"))
            return


def _through_nodes(tasks, jobs: int, by_index: dict) -> None:
    """Fly ``tasks`` through the nodes, ``jobs`` at a time, each worker on its own domain
    (``ROS_DOMAIN_ID`` + j). SIGINT and SIGTERM end the campaign (KeyboardInterrupt here); this
    process's signal handlers are borrowed for the duration and given back."""
    saved = signals.install()
    try:
        if jobs == 1:
            from hfv_control.ros.runner import RunInterrupted
            for task in tasks:
                try:
                    i, res, seconds = _fly(task)
                except RunInterrupted:
                    raise KeyboardInterrupt from None
                by_index[i] = res
                print(_line(i, len(tasks), task[1], task[2], res, seconds), flush=True)
        else:
            _in_workers(tasks, jobs, by_index)
    finally:
        signals.restore(saved)


def _in_workers(tasks, jobs: int, by_index: dict) -> None:
    import multiprocessing as mp
    import queue
    ctx = mp.get_context("spawn")  # fresh interpreters: no rclpy state forked
    todo, done = ctx.Queue(), ctx.Queue()
    for t in tasks:
        todo.put(t)
    for _ in range(jobs):
        todo.put(None)
    base = environment.domain_id()
    names = {t[0]: t for t in tasks}
    # 0..101: the IDs safe with Linux's ephemeral ports
    workers = [ctx.Process(target=_worker, args=((base + j) % 102, todo, done)) for j in range(jobs)]
    try:
        for w in workers:
            w.start()
        while len(by_index) < len(tasks):
            if signals.stop_requested():
                raise KeyboardInterrupt
            try:
                kind, payload = done.get(timeout=0.2)
            except queue.Empty:
                if not any(w.is_alive() for w in workers):
                    raise RuntimeError("every demo worker has exited with runs left") from None
                continue
            if kind == "done":
                i, res, seconds = payload
                by_index[i] = res
                print(_line(i, len(tasks), names[i][1], names[i][2], res, seconds), flush=True)
            elif kind == "interrupted":
                raise KeyboardInterrupt
            else:
                raise RuntimeError(payload)
    except BaseException:
        # A terminal's Ctrl-C reached the workers too (same process group); if only this process
        # was signalled, pass it on. Each ends its run with the bag closed; then none is left.
        for w in workers:
            if w.is_alive() and w.pid is not None:  # alive: started, so it has a pid
                try:
                    os.kill(w.pid, signal.SIGINT)
                except ProcessLookupError:
                    pass
        deadline = time.monotonic() + 15.0
        for w in workers:
            w.join(timeout=max(0.1, deadline - time.monotonic()))
            if w.is_alive():
                w.terminate()
                w.join(timeout=5)
        raise
    for w in workers:
        w.join(timeout=10)


def _line(i: int, total: int, scenario: str, law: str, res: dict, seconds: float) -> str:
    th = res["channels"]["theta"]
    ts = fmt_ts(th)
    return (f"[{i + 1}/{total}] {scenario:<12} {law:<14} theta: ts {ts:<12} ess {fmt_num(th['ess'], '.2e')} rad"
            f"  ov {fmt_num(th['ov_pct'], '.2f')} %   ({seconds:.1f} s)")


@console("hfv-demo")
def main(argv: Sequence[str] | None = None) -> int:
    return _main(argv)  # interrupted in offline flights or the scorecard: nothing recorded is left open


def _main(argv: Sequence[str] | None = None) -> int:
    ap = ToolParser(prog="hfv-demo", description=__doc__,
                    formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--offline", action="store_true", help="the compiled core only: no nodes, no bags")
    ap.add_argument("--bags", default="bags", metavar="DIR", help="where the run's folder goes (default bags/)")
    ap.add_argument("--storage", default="mcap", choices=("mcap", "sqlite3"))
    ap.add_argument("--jobs", type=int, default=min(2, os.cpu_count() or 1), metavar="N",
                    help="runs through the nodes at once, each in its own process and ROS domain"
                         " (ROS_DOMAIN_ID, ROS_DOMAIN_ID + 1, ...; default: 2, or 1 on one core)")
    ap.add_argument("--scenarios", default=",".join(SCENARIOS), metavar="A,B",
                    help=f"comma-separated (default {','.join(SCENARIOS)})")
    ap.add_argument("--laws", default=",".join(LAWS), metavar="A,B", help=f"comma-separated (default {','.join(LAWS)})")
    ap.add_argument("--duration", type=float, default=None, metavar="S",
                    help="flight time (default: the scenario's; the paper's tables assume it)")
    ap.add_argument("--markdown", action="store_true", help="print the table as markdown")
    ap.add_argument("--no-scorecard", action="store_true",
                    help="skip the scorecard of every law (margins, delay, paper_realistic; about 20 s)")
    args = ap.parse_args(argv)
    if args.jobs < 1:
        ap.error(f"--jobs {args.jobs}: need at least 1")
    from hfv_control.sim.scenarios import SCENARIOS as KNOWN
    from hfv_control.core.laws import LAWS as KNOWN_LAWS
    scenarios = [x for x in args.scenarios.split(",") if x]
    laws = [x for x in args.laws.split(",") if x]
    for what, names, known in (("scenario", scenarios, KNOWN), ("law", laws, KNOWN_LAWS)):
        bad = [x for x in names if x not in known]
        if bad or not names:
            ap.error(f"--{what}s: unknown {', '.join(bad) or '(none given)'}; expected some of {', '.join(known)}"
                     + (did_you_mean(bad[0], known) if bad else ""))
    sets = {} if args.duration is None else {"duration_s": args.duration}
    try:  # every run's parameters are valid before anything flies
        for scenario in scenarios:
            run_parameters(scenario, law=laws[0], sets=sets)
    except ValueError as e:
        ap.error(str(e))
    out_dir = None
    if not args.offline:
        out_dir = Path(args.bags) / datetime.datetime.now().strftime("%Y%m%d-%H%M%S")
        out_dir.mkdir(parents=True, exist_ok=False)
        print(f"recording to {out_dir}/")
    t0 = time.monotonic()
    tasks = [(i, scenario, law, str(out_dir), args.storage, sets)
             for i, (scenario, law) in enumerate((s, lw) for s in scenarios for lw in laws)]
    total = len(tasks)
    by_index: dict[int, dict] = {}
    if args.offline:
        from hfv_control.sim.offline import simulate
        for i, scenario, law, *_ in tasks:
            t1 = time.monotonic()
            by_index[i] = result_dict(simulate(run_parameters(scenario, law=law, sets=sets)))
            print(_line(i, total, scenario, law, by_index[i], time.monotonic() - t1), flush=True)
    else:
        try:
            _through_nodes(tasks, args.jobs, by_index)
        except KeyboardInterrupt:
            raise Interrupted(f"{len(by_index)} of {total} runs done; every bag so far is closed and readable in"
                              f" {out_dir}/") from None
    results = [by_index[i] for i in range(total)]
    print()
    print("Table 3 (paper_harsh) and Table 4 (paper_ideal, hybrid): ours beside the paper's.")
    print("Scored channel: theta (docs/design.md section 4); 'not settled' = outside the 2 % band somewhere in"
          " the last 2 s (metrics.ess_window_s).")
    print()
    print(comparison_table(results, markdown=args.markdown))
    print()
    harsh = {r["law"]: r for r in results if r["scenario"] == "paper_harsh"}
    if "hybrid" in harsh:
        print("Hybrid, paper_harsh, all channels:")
        print(channel_table(harsh["hybrid"]))
    where = "offline core" if args.offline else f"through the ROS nodes in lockstep, {args.jobs} at a time"
    print(f"\n{len(results)} runs in {time.monotonic() - t0:.1f} s ({where}).")
    if not args.no_scorecard:
        from hfv_control.tools.analyze import bode_sheet, print_scorecard
        print("\nScorecard (hfv-analyze --scorecard; docs/scorecard.md says what it means):\n")
        print_scorecard(markdown=args.markdown)
        if out_dir is not None:
            bode_sheet(str(out_dir / "bode.png"))
            print(f"Bode and Nyquist sheet: {out_dir}/bode.png")
    if out_dir is not None:
        print(f"Bags: {out_dir}/<scenario>-<law>/ (MCAP; the flight's parameters in metadata.yaml);"
              f" figures: {out_dir}/<scenario>-<law>.png")
        print(f"Rescore any time: .venv/bin/hfv-score {out_dir}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
