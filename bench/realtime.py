"""Realtime flights at the machine's limit: what the loop keeps, and whether a flight says so.

From one run of this script, paper_harsh with the hybrid law (the plant's thresholds are the
defaults: 99 % of the rate, 0.1 % of the steps with a late input, a tick at most 5 ms late):

* one process (the four nodes and the runner's collector), 1 kHz, ``--rounds`` flights: the
  achieved rate, the share of steps flown with a late input, the tick lateness (p50, p99, max),
  the input latency, against the goals (>= 999 Hz, <= 0.1 % late, p99 <= 200 us, max <= 5 ms);
* four node processes at 200, 500 and 1000 Hz: the same figures, and the highest rate that meets
  them;
* under load (a busy loop on each core beside the flight): a 1 kHz flight in one process, and
  the same at ``realtime.speed`` 0.25; the goal: no flight ends ``completed`` unless it met its
  thresholds (it may end ``realtime_missed``; never ``completed`` with figures that miss).

Usage: python bench/realtime.py [--flight-s 10] [--rounds 3] [--mp-flight-s 6] [--load-flight-s 5]
"""
from __future__ import annotations

import argparse
import multiprocessing as mp
import os
import statistics
import sys
from pathlib import Path

os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
sys.path.insert(0, str(Path(__file__).resolve().parent.parent))


def flight(rate: float, duration: float, *, multiprocess: bool = False, speed: float = 1.0) -> dict:
    from hfv_control.ros import runner
    from hfv_control.sim.scenarios import run_parameters
    p = run_parameters("paper_harsh", law="hybrid", sets={"mode": "realtime", "control_rate_hz": rate,
                                                           "duration_s": duration, "realtime.speed": speed})
    go = runner.run_multiprocess if multiprocess else runner.run_in_process
    try:
        run = go(p, timeout_s=300 + 4 * duration / speed, **({} if multiprocess else {"quiet": True}))
    except runner.RunError as e:  # e.g. a departure: the plant's report, where it ended the flight
        report = e.report or {}
        return {"status": report.get("status", "failed"), "error": str(e), **report.get("realtime", {})}
    return {"status": run.report["status"], **run.report["realtime"]}


def line(r: dict) -> str:
    if "error" in r:
        return f"{r['status']}: {r['error']}"
    lat, inl = r["tick_lateness_us"], r["input_latency_us"]
    return (f"{r['status']:>15}: {r['achieved_rate_hz']:.1f} Hz of {r['target_rate_hz']:g}; late steps"
            f" {r['late_steps']} ({r['late_steps_pct']:.2f} %); tick lateness p50 {lat['p50']:.0f} p99 {lat['p99']:.0f}"
            f" max {lat['max']:.0f} us; overruns {r['overruns']}; input latency p50/p99 command"
            f" {inl['elevator_cmd']['p50']:.0f}/{inl['elevator_cmd']['p99']:.0f} us, disturbance"
            f" {inl['disturbance']['p50']:.0f}/{inl['disturbance']['p99']:.0f} us")


def goals(r: dict) -> list[tuple[str, bool]]:
    if "error" in r:
        return [("the flight ended", False)]
    lat = r["tick_lateness_us"]
    return [(f"achieved >= 999 Hz ({r['achieved_rate_hz']:.1f})", r["achieved_rate_hz"] >= 999.0),
            (f"late inputs <= 0.1 % of steps ({r['late_steps_pct']:.2f} %)", r["late_steps_pct"] <= 0.1),
            (f"tick lateness p99 <= 200 us ({lat['p99']:.0f})", lat["p99"] <= 200.0),
            (f"worst overrun <= 5 ms ({lat['max'] / 1e3:.2f} ms)", lat["max"] <= 5000.0)]


def _burn(stop) -> None:
    x = 0
    while not stop.is_set():
        x += 1


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--flight-s", type=float, default=10.0)
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--mp-flight-s", type=float, default=6.0)
    ap.add_argument("--load-flight-s", type=float, default=5.0)
    args = ap.parse_args(argv)
    os.environ.setdefault("ROS_DOMAIN_ID", "71")

    print(f"one process, 1000 Hz, {args.rounds} flights of {args.flight_s:g} s:")
    rounds = [flight(1000.0, args.flight_s) for _ in range(args.rounds)]
    for r in rounds:
        print("  " + line(r))
    ok = [r for r in rounds if "error" not in r]
    if ok:
        med = {"achieved_rate_hz": statistics.median(r["achieved_rate_hz"] for r in ok),
               "late_steps_pct": statistics.median(r["late_steps_pct"] for r in ok),
               "tick_lateness_us": {"p99": statistics.median(r["tick_lateness_us"]["p99"] for r in ok),
                                    "max": max(r["tick_lateness_us"]["max"] for r in ok)}}
        for what, met in goals(med):
            print(f"goal (median of the flights; the worst tick of all): {what}: {'met' if met else 'not met'}")
    else:
        print("goal: one process at 1 kHz: not met (no flight ended)")

    print(f"\nfour node processes, {args.mp_flight_s:g} s flights:")
    best = None
    for rate in (200.0, 500.0, 1000.0):
        r = flight(rate, args.mp_flight_s, multiprocess=True)
        print(f"  {rate:>6.0f} Hz " + line(r))
        if r.get("status") == "completed":
            best = rate
    print(f"goal: the highest rate across four processes that meets the thresholds: "
          f"{'none of 200, 500, 1000 Hz' if best is None else f'{best:.0f} Hz'}")

    print(f"\nunder load (a busy loop on each of {os.cpu_count()} cores beside the flight), one process, 1000 Hz:")
    stop = mp.Event()
    burners = [mp.Process(target=_burn, args=(stop,), daemon=True) for _ in range(os.cpu_count() or 2)]
    for b in burners:
        b.start()
    honest = True
    try:
        for speed in (1.0, 0.25):
            r = flight(1000.0, args.load_flight_s, speed=speed)
            print(f"  speed {speed:g}: " + line(r))
            if r.get("status") == "completed":  # its figures, judged here again against the default thresholds
                kept = (r["achieved_rate_hz"] >= 0.99 * r["target_rate_hz"] and r["late_steps_pct"] <= 0.1
                        and r["tick_lateness_us"]["max"] <= 5000.0)
                honest = honest and kept
    finally:
        stop.set()
        for b in burners:
            b.join(timeout=5)
    print(f"goal: under load, no flight 'completed' that missed its thresholds: {'met' if honest else 'not met'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
