"""Lockstep loop through the ROS nodes against a bare rclpy ring.

From one run of this script:

* the lockstep loop's steps/s (paper_harsh, hybrid law, 1 kHz) in one process
  (the four nodes and the runner's collector on one EventsExecutor) and across
  processes (each node its installed executable, the collector here);
* with the same executor, a bare rclpy ring that makes as many message
  deliveries per lap as one lockstep step makes: counted from the graph of the
  run (every loop publisher publishes once a step; each matched subscription is
  one delivery), collector included. One process, and across as many processes
  as the multiprocess run uses, every hop crossing a process boundary;
* the ratio loop steps/s over ring laps/s for both;
* the wall time of a 20 s flight at 1 kHz through the four nodes in one process
  (start-up included; the stepping alone is shown too);
* with ``--profile``: where the time of an in-process run goes (cProfile).

Steps/s are measured over the stepping only (first state to last message), so
start-up and discovery are not in them. Loop and ring are timed in alternating
rounds and their medians compared. These machines are shared and noisy:
compare figures of one run, not across runs.

Usage: python bench/ros_loop.py [--flight-s 20] [--rounds 3] [--round-flight-s 3] [--ring-s 2]
                                [--mp-rounds 2] [--mp-flight-s 3] [--no-multiprocess]
                                [--profile [--profile-s 3]]
"""
from __future__ import annotations

import argparse
import os
import statistics
import signal
import subprocess
import sys
import time
from pathlib import Path

# Discovery stays on this machine for every process this bench starts.
os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"

HERE = Path(__file__).resolve()
sys.path.insert(0, str(HERE.parent.parent))

#: Topics of the loop (published once per step by one node each).
LOOP_TOPICS = ("/hfv/state", "/hfv/outputs", "/clock", "/hfv/disturbance", "/hfv/disturbance_estimate",
               "/hfv/elevator_cmd", "/hfv/adaptation")


# --- the lockstep loop ---------------------------------------------------------------

def harsh(duration_s: float) -> dict:
    from hfv_control.sim.scenarios import run_parameters
    return run_parameters("paper_harsh", law="hybrid", sets={"duration_s": duration_s})


def deliveries_per_step(nodes: dict) -> tuple[int, dict]:
    """Matched subscriptions of every loop publisher of the run's nodes."""
    per_topic = {}
    for node in nodes.values():
        for pub in node.publishers:
            if pub.topic_name in LOOP_TOPICS:
                per_topic[pub.topic_name] = per_topic.get(pub.topic_name, 0) + pub.get_subscription_count()
    return sum(per_topic.values()), per_topic


def loop_in_process(duration_s: float, decode_with_rclpy: bool = False) -> dict:
    """``decode_with_rclpy``: every raw message through rclpy's deserializer instead of the
    contract's CDR reader (the comparison that justifies keeping the reader)."""
    from hfv_control.ros import runner
    from hfv_plant import topics
    from hfv_ros.messages import deserialize
    topics.decode.using = deserialize if decode_with_rclpy else None
    p = harsh(duration_s)
    seen = {}
    t0 = time.monotonic()
    run = runner.run_in_process(p, timeout_s=900,
                                inspect=lambda nodes: seen.update(deliveries=deliveries_per_step(nodes)))
    wall = time.monotonic() - t0
    steps = len(run.t) - 1
    return {"steps": steps, "wall_s": wall, "loop_s": run.loop_wall_s, "steps_per_s": steps / run.loop_wall_s,
            "deliveries": seen["deliveries"][0], "per_topic": seen["deliveries"][1]}


def loop_at(ref: Path, duration_s: float) -> dict:
    """The same in-process loop of another checkout (``ref``, a worktree), in a fresh process."""
    import json
    code = ("import json, sys; sys.path.insert(0, sys.argv[1]); import ros_loop; "
            "print(json.dumps(ros_loop.loop_in_process(float(sys.argv[2]))))")
    env = dict(os.environ, PYTHONPATH=str(ref))
    out = subprocess.run([sys.executable, "-c", code, str(ref / "bench"), str(duration_s)], env=env, cwd=ref,
                         capture_output=True, text=True, timeout=900, check=True).stdout
    return json.loads(out.strip().splitlines()[-1])


def worktree(ref: str) -> Path:
    import tempfile
    path = Path(tempfile.mkdtemp(prefix="hfv-ref-"))
    subprocess.run(["git", "worktree", "add", "--detach", str(path), ref], cwd=HERE.parent.parent, check=True,
                   capture_output=True)
    return path


def loop_multiprocess(duration_s: float) -> dict:
    from hfv_control.ros import runner
    from hfv_control.ros.children import NODE_EXECUTABLES
    p = harsh(duration_s)
    t0 = time.monotonic()
    run = runner.run_multiprocess(p, timeout_s=900)
    wall = time.monotonic() - t0
    steps = len(run.t) - 1
    return {"steps": steps, "wall_s": wall, "loop_s": run.loop_wall_s, "steps_per_s": steps / run.loop_wall_s,
            "processes": len(NODE_EXECUTABLES) + 1}


# --- the bare ring ----------------------------------------------------------------------

def _ring_nodes(context, indices, hops: int, raw: bool = False):
    """Ring node ``i`` forwards what arrives on ``ring/hop<i>`` to ``ring/hop<(i+1) % hops>`` (node 0 excepted).

    Bare: a message object in, the same object out. ``raw``: what the loop nodes
    do instead (raw bytes in, stamp and vector parsed, a preallocated message out).
    """
    from geometry_msgs.msg import Vector3Stamped
    from rclpy.node import Node

    from hfv_plant import topics as T
    from hfv_ros.messages import qos, set_stamp

    class Hop(Node):
        def __init__(self, i):
            super().__init__(f"ring_{i}", context=context, enable_rosout=False)
            self.i = i
            self.hook = None  # node 0: the lap counter
            self.out = Vector3Stamped()
            self.pub = self.create_publisher(Vector3Stamped, f"ring/hop{(i + 1) % hops}", qos(T.LOOP_PUB))
            self.sub = self.create_subscription(Vector3Stamped, f"ring/hop{i}", self.on_msg, qos(T.LOOP_SUB), raw=raw)

        def on_msg(self, msg):
            if raw:
                ns, v = T.decode_vector3_stamped(msg)
                msg = self.out
                set_stamp(msg.header.stamp, ns)
                msg.vector.x, msg.vector.y, msg.vector.z = v
            if self.hook is not None:
                self.hook(msg)
            elif self.context.ok():  # not while a child is being stopped with a token in flight
                try:
                    self.pub.publish(msg)
                except BaseException:  # noqa: BLE001 - stopped (SIGINT) between the check and the publish
                    if self.context.ok():
                        raise

        def matched(self) -> bool:
            return self.pub.get_subscription_count() >= 1 and self.sub.get_publisher_count() >= 1

    return [Hop(i) for i in indices]


class _Lap:
    """Node 0's side: kick a token off, count its laps, re-kick (new token) if it was lost."""

    def __init__(self, hop0):
        from geometry_msgs.msg import Vector3Stamped
        self.hop = hop0
        self.msg = Vector3Stamped()
        self.token = 0
        self.laps = 0
        self.first = None
        self.stop_at = None
        self.last_kick = 0.0
        self.end = None
        hop0.hook = self.on_msg

    def kick(self):
        self.token += 1
        self.msg.header.stamp.sec = self.token
        self.last_kick = time.monotonic()
        self.hop.pub.publish(self.msg)

    def on_msg(self, msg):
        if msg.header.stamp.sec != self.token:
            return  # a re-kicked token's predecessor: let it die
        now = time.monotonic()
        if self.first is None:
            self.first = now
        elif self.stop_at is None or now < self.stop_at:
            self.laps += 1
        if self.stop_at is not None and now >= self.stop_at:
            self.end = now
            return
        self.hop.pub.publish(msg)


def _drive(ex, until, timeout_s: float, on_idle=None) -> None:
    deadline = time.monotonic() + timeout_s
    while not until():
        ex.spin_once(timeout_sec=0.05)
        if on_idle is not None:
            on_idle()
        if time.monotonic() > deadline:
            raise RuntimeError("ring: timed out")


def ring_in_process(hops: int, seconds: float, raw: bool = False) -> dict:
    import rclpy
    from rclpy.context import Context

    from hfv_ros.spin import make_executor
    ctx = Context()
    rclpy.init(context=ctx, args=[])
    nodes = _ring_nodes(ctx, range(hops), hops, raw)
    try:
        ex = make_executor(ctx)
        for n in nodes:
            ex.add_node(n)
        _drive(ex, lambda: all(n.matched() for n in nodes), 30)
        return _measure(ex, nodes[0], seconds, hops)
    finally:
        for n in nodes:
            n.destroy_node()
        rclpy.try_shutdown(context=ctx)


def _measure(ex, hop0, seconds: float, hops: int, extra_check=None) -> dict:
    lap = _Lap(hop0)

    def rekick():
        if lap.first is None and time.monotonic() - lap.last_kick > 1.0:
            lap.kick()
    lap.kick()
    _drive(ex, lambda: lap.first is not None, 30, rekick)
    lap.stop_at = lap.first + seconds
    _drive(ex, lambda: lap.end is not None, seconds + 30, extra_check)
    elapsed = lap.end - lap.first
    return {"hops": hops, "laps": lap.laps, "seconds": elapsed, "laps_per_s": lap.laps / elapsed}


def ring_child(proc: int, procs: int, hops: int) -> int:
    """A child process of the multiprocess ring: hosts nodes i with i % procs == proc."""
    import rclpy
    from rclpy.executors import ExternalShutdownException
    from std_msgs.msg import String

    from hfv_plant import topics as T
    from hfv_ros.messages import qos
    from hfv_ros.spin import make_executor
    rclpy.init(args=[])
    ctx = rclpy.get_default_context()
    nodes = _ring_nodes(ctx, [i for i in range(hops) if i % procs == proc], hops)
    ready_pub = nodes[0].create_publisher(String, "ring/ready", qos(T.LATCHED_PUB))
    ex = make_executor(ctx)
    for n in nodes:
        ex.add_node(n)
    announced = False
    try:
        while ctx.ok():
            ex.spin_once(timeout_sec=0.05)
            if not announced and all(n.matched() for n in nodes):
                ready_pub.publish(String(data=str(proc)))
                announced = True
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        rclpy.try_shutdown()
    return 0


def ring_multiprocess(hops: int, procs: int, seconds: float) -> dict:
    import rclpy
    from rclpy.context import Context
    from std_msgs.msg import String

    from hfv_control.ros.children import die_with_parent
    from hfv_plant import topics as T
    from hfv_ros.messages import qos
    from hfv_ros.spin import make_executor
    children = [subprocess.Popen([sys.executable, str(HERE), "--ring-child", str(i), "--ring-procs", str(procs),
                                  "--ring-hops", str(hops)], stdin=subprocess.DEVNULL, preexec_fn=die_with_parent,
                                 env=dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST"))
                for i in range(1, procs)]
    ctx = Context()
    rclpy.init(context=ctx, args=[])
    nodes = _ring_nodes(ctx, [i for i in range(hops) if i % procs == 0], hops)
    ready: set[str] = set()
    nodes[0].create_subscription(String, "ring/ready", lambda m: ready.add(m.data), qos(T.LATCHED_SUB))
    try:
        ex = make_executor(ctx)
        for n in nodes:
            ex.add_node(n)

        def alive():
            for c in children:
                if c.poll() is not None:
                    raise RuntimeError(f"ring child exited with {c.returncode}")
        _drive(ex, lambda: len(ready) == procs - 1 and all(n.matched() for n in nodes), 60, alive)
        return {**_measure(ex, nodes[0], seconds, hops, alive), "processes": procs}
    finally:
        for c in children:
            if c.poll() is None:
                c.send_signal(signal.SIGINT)
        for c in children:
            try:
                c.wait(timeout=5)
            except subprocess.TimeoutExpired:
                c.kill()
                c.wait()
        for n in nodes:
            n.destroy_node()
        rclpy.try_shutdown(context=ctx)


# --- profile ------------------------------------------------------------------------------

def profile_in_process(duration_s: float, top: int = 25) -> None:
    import cProfile
    import pstats

    from hfv_control.ros import runner
    p = harsh(duration_s)
    prof = cProfile.Profile()
    prof.enable()
    run = runner.run_in_process(p, timeout_s=900)
    prof.disable()
    steps = len(run.t) - 1
    st = pstats.Stats(prof)
    total = sum(v[2] for v in st.stats.values())  # tottime of everything
    groups = {"rclpy C++ (executor, take, publish, serialise)": 0.0, "ROS message classes (construct, set fields)": 0.0,
              "rclpy Python": 0.0, "hfv nodes + runner": 0.0, "hfv core (laws, observer, plant, model)": 0.0,
              "numpy": 0.0, "other": 0.0}
    for (fname, _line, func), (_cc, _nc, tt, _ct, _callers) in st.stats.items():
        if "_rclpy_pybind11" in func or fname == "~" and "rclpy" in func:
            g = "rclpy C++ (executor, take, publish, serialise)"
        elif "/msg/_" in fname:
            g = "ROS message classes (construct, set fields)"
        elif "/rclpy/" in fname:
            g = "rclpy Python"
        elif "/ros/" in fname or fname.endswith("_node.py"):
            g = "hfv nodes + runner"
        elif "/hfv_control/" in fname or "/hfv_plant/" in fname:
            g = "hfv core (laws, observer, plant, model)"
        elif "numpy" in fname or "numpy" in func:
            g = "numpy"
        else:
            g = "other"
        groups[g] += tt
    print(f"\nprofile of an in-process run ({steps} steps, cProfile on; times inflated by the profiler):")
    for g, t in sorted(groups.items(), key=lambda kv: -kv[1]):
        print(f"  {g:48s} {t:6.2f} s  {100 * t / total:5.1f} %  {1e6 * t / steps:7.1f} us/step")
    print(f"\n  top {top} functions by own time:")
    st.sort_stats("tottime").print_stats(top)


# --- main ---------------------------------------------------------------------------------

def _fmt(values) -> str:
    return ", ".join(f"{v:.0f}" for v in values)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--flight-s", type=float, default=20.0, help="in-process flight (default 20 s)")
    ap.add_argument("--mp-flight-s", type=float, default=3.0, help="multiprocess flight of each round (default 3 s)")
    ap.add_argument("--ring-s", type=float, default=2.0, help="seconds of ring laps to time (default 2)")
    ap.add_argument("--rounds", type=int, default=3, help="alternating loop/ring rounds in one process (default 3)")
    ap.add_argument("--round-flight-s", type=float, default=3.0, help="flight of each round (default 3 s)")
    ap.add_argument("--mp-rounds", type=int, default=2, help="rounds across processes (default 2)")
    ap.add_argument("--no-multiprocess", action="store_true")
    ap.add_argument("--ref", help="also time the in-process loop of this commit (a worktree), e.g. the one before a"
                                  " change, in alternating rounds")
    ap.add_argument("--profile", action="store_true", help="also profile an in-process run")
    ap.add_argument("--profile-s", type=float, default=3.0)
    ap.add_argument("--ring-child", type=int, help=argparse.SUPPRESS)
    ap.add_argument("--ring-procs", type=int, help=argparse.SUPPRESS)
    ap.add_argument("--ring-hops", type=int, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.ring_child is not None:
        return ring_child(args.ring_child, args.ring_procs, args.ring_hops)
    os.environ.setdefault("ROS_DOMAIN_ID", "62")

    # The graph is counted on a short run. Loop and ring are then timed in
    # alternation, a few rounds, and the medians compared: the load of these shared
    # machines swings by tens of % within seconds.
    hops = loop_in_process(0.05)["deliveries"]
    ref = worktree(args.ref) if args.ref else None
    rounds = {"loop": [], "ring": [], "raw": [], "rclpy": [], "ref": []}
    ref_hops = None
    for _ in range(args.rounds):
        rounds["ring"].append(ring_in_process(hops, args.ring_s)["laps_per_s"])
        ip = loop_in_process(args.round_flight_s)
        assert ip["deliveries"] == hops
        rounds["loop"].append(ip["steps_per_s"])
        rounds["rclpy"].append(loop_in_process(args.round_flight_s, decode_with_rclpy=True)["steps_per_s"])
        rounds["raw"].append(ring_in_process(hops, args.ring_s, raw=True)["laps_per_s"])
        if ref is not None:
            at = loop_at(ref, args.round_flight_s)
            rounds["ref"].append(at["steps_per_s"])
            ref_hops = at.get("deliveries")  # a reference whose bench counts them
    if ref is not None:
        subprocess.run(["git", "worktree", "remove", "--force", str(ref)], cwd=HERE.parent.parent, capture_output=True)
    loop, ring, raw, rcl = (statistics.median(rounds[k]) for k in ("loop", "ring", "raw", "rclpy"))
    flight = loop_in_process(args.flight_s)
    print(f"lockstep graph: {hops} deliveries per step ("
          + ", ".join(f"{t} {n}" for t, n in sorted(ip["per_topic"].items())) + ")")
    print(f"\none process (EventsExecutor), medians of {args.rounds} alternating rounds:")
    print(f"  lockstep loop  {loop:8.0f} steps/s  (rounds: {_fmt(rounds['loop'])}; {args.round_flight_s:g} s flights)")
    print(f"  bare ring      {ring:8.0f} laps/s   (rounds: {_fmt(rounds['ring'])}; {hops} hops a lap)")
    print(f"  ratio          {loop / ring:8.2f}")
    print(f"  (raw ring      {raw:8.0f} laps/s: hops parsing raw bytes as the loop nodes do; ratio {loop / raw:.2f})")
    print(f"  decoding every message with rclpy instead of the contract's CDR reader: {rcl:.0f} steps/s"
          f" (the reader: {loop / rcl:.2f}x)")
    if rounds["ref"]:
        before = statistics.median(rounds["ref"])
        print(f"  {args.ref} (reference)  {before:8.0f} steps/s  (rounds: {_fmt(rounds['ref'])});"
              f" this tree {loop / before:.2f}x")
        print(f"goal: the lockstep loop in one process faster than before ({args.ref}): {loop / before:.2f}x"
              f" ({'met' if loop > before else 'not met'}; the ratio to the bare ring above)")
        if ref_hops:
            print(f"  per delivery: this tree {1e6 / (loop * hops):.0f} us ({hops} a step), {args.ref}"
                  f" {1e6 / (before * ref_hops):.0f} us ({ref_hops} a step)")
    print(f"  {args.flight_s:g} s flight at 1 kHz: {flight['wall_s']:.2f} s wall, start-up included (stepping"
          f" {flight['loop_s']:.2f} s = {flight['steps_per_s']:.0f} steps/s)")
    if not args.no_multiprocess:
        mrounds = {"loop": [], "ring": []}
        walls = []
        for _ in range(args.mp_rounds):
            mp = loop_multiprocess(args.mp_flight_s)
            mrounds["loop"].append(mp["steps_per_s"])
            walls.append(mp["wall_s"])
            mrounds["ring"].append(ring_multiprocess(hops, mp["processes"], args.ring_s)["laps_per_s"])
        mloop, mring = (statistics.median(mrounds[k]) for k in ("loop", "ring"))
        print(f"\nacross processes ({mp['processes']}: four node executables + the collector's),"
              f" medians of {args.mp_rounds} rounds:")
        print(f"  lockstep loop  {mloop:8.0f} steps/s  (rounds: {_fmt(mrounds['loop'])};"
              f" {args.mp_flight_s:g} s flights,"
              f" {statistics.median(walls):.1f} s wall with start-up)")
        print(f"  bare ring      {mring:8.0f} laps/s   (rounds: {_fmt(mrounds['ring'])}; {hops} hops a lap, every"
              f" hop crossing a process)")
        print(f"  ratio          {mloop / mring:8.2f}")
    if args.profile:
        profile_in_process(args.profile_s)
    return 0


if __name__ == "__main__":
    sys.exit(main())
