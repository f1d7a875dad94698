"""What the compiled step costs before it runs: its build times, cold and warm, and a node's start-up.

1. the ahead-of-time build of the kernels (``hfv_kernels.aot.build`` into a new directory), and
   numba's JIT compiling every kernel into an empty cache (cold) and loading them from it (warm),
   in fresh processes (``warm()`` with ``HFV_KERNELS=jit`` and ``NUMBA_CACHE_DIR`` a new
   directory);
2. a controller node's start-up in a fresh process: from the first line until it has answered the
   first state (``hfv/state`` at t = 0, from a probe node in the same process) with its command:
   imports, ``rclpy.init``, the node with its parameters, discovery and the first law step,
   with the kernels loading in the background as a node does. This tree with the AOT build (what
   a node uses) and with the JIT (``HFV_KERNELS=jit``: no build), against the same with the
   pure-numpy core of a reference commit (``--ref``, default ``HEAD~``, checked out in a
   temporary worktree): goal, at most 1 s slower on a warm cache.
"""
from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

NODE_START = """
import time
t0 = time.perf_counter()
import rclpy
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile, ReliabilityPolicy, DurabilityPolicy
from geometry_msgs.msg import Vector3Stamped
from sensor_msgs.msg import JointState
from hfv_control.ros.controller_node import ControllerNode
rclpy.init(args=[])
node = ControllerNode(parameter_overrides=[Parameter("law", value="nominal")], enable_rosout=False)
probe = rclpy.create_node("startup_probe", enable_rosout=False)
qos = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)
pub = probe.create_publisher(Vector3Stamped, "hfv/state", qos)
got = []
probe.create_subscription(JointState, "hfv/elevator_cmd", lambda m: got.append(time.perf_counter()), qos)
ex = rclpy.executors.SingleThreadedExecutor()
ex.add_node(node)
ex.add_node(probe)
state = Vector3Stamped()
sent = False
while not got:
    if not sent and pub.get_subscription_count() > 0:
        pub.publish(state)  # x_0 = 0 at t = 0
        sent = True
    ex.spin_once(timeout_sec=0.01)
print(got[0] - t0)
node.destroy_node()
probe.destroy_node()
rclpy.shutdown()
"""


def run(code: str, env: dict, cwd: Path) -> float:
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-c", code], env=env, cwd=cwd, check=True, capture_output=True, timeout=600)
    return time.perf_counter() - t0


def reference(ref: str | None) -> tuple[str, Path] | None:
    """A worktree of ``ref`` (the commit before the compiled core, by default)."""
    if ref is None:
        for cand in ("HEAD~", ):
            r = subprocess.run(["git", "rev-parse", "--verify", cand], cwd=ROOT, capture_output=True, text=True)
            if r.returncode == 0:
                ref = r.stdout.strip()
                break
    if ref is None:
        return None
    path = Path(tempfile.mkdtemp(prefix="hfv-ref-"))
    subprocess.run(["git", "worktree", "add", "--detach", str(path), ref], cwd=ROOT, check=True,
                   capture_output=True)
    return ref, path


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="bench/startup.py")
    ap.add_argument("--ref", help="commit to compare the node's start-up with (default: HEAD~)")
    ap.add_argument("--rounds", type=int, default=3)
    args = ap.parse_args(argv)
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST", PYTHONPATH=str(ROOT))
    sys.path.insert(0, str(ROOT))
    from hfv_kernels.aot import EXPORTS
    with tempfile.TemporaryDirectory(prefix="hfv-aot-") as into:
        aot = run(f"from hfv_kernels import aot; aot.build(into={into!r})", env, ROOT)
    with tempfile.TemporaryDirectory(prefix="hfv-numba-") as cache:
        cenv = dict(env, NUMBA_CACHE_DIR=cache, HFV_KERNELS="jit")
        cold = run("from hfv_control.tools.warm import warm; warm()", cenv, ROOT)
        warm = statistics.median(run("from hfv_control.tools.warm import warm; warm()", cenv, ROOT)
                                 for _ in range(args.rounds))
    print(f"kernels, the AOT build (numba.pycc, {len(EXPORTS)} functions): {aot:6.1f} s (one fresh process)")
    print(f"kernels, JIT into an empty cache (cold):      {cold:6.1f} s (one fresh process, every law)")
    print(f"kernels, JIT from the cache (warm):           {warm:6.1f} s (median of {args.rounds}; the process's"
          " imports included)")
    ours = statistics.median(run(NODE_START, env, ROOT) for _ in range(args.rounds))
    jit = statistics.median(run(NODE_START, dict(env, HFV_KERNELS="jit"), ROOT) for _ in range(args.rounds))
    ref = reference(args.ref)
    if ref is None:
        print(f"controller node start-up: {ours:.2f} s with the AOT build, {jit:.2f} s with the JIT"
              " (no reference commit to compare with)")
        return 0
    sha, path = ref
    try:
        theirs = statistics.median(run(NODE_START, dict(env, PYTHONPATH=str(path)), path) for _ in range(args.rounds))
    finally:
        subprocess.run(["git", "worktree", "remove", "--force", str(path)], cwd=ROOT, capture_output=True)
    print(f"controller node start-up (fresh process until it answers the first state), median of"
          f" {args.rounds}:")
    print(f"  this tree, AOT build (what nodes use) {ours:6.2f} s")
    print(f"  this tree, JIT (warm numba cache)     {jit:6.2f} s")
    print(f"  {sha[:10]} (numpy core)             {theirs:6.2f} s")
    print(f"goal: a node starts at most 1 s slower on a warm cache: {ours - theirs:+.2f} s"
          f" ({'met' if ours - theirs <= 1.0 else 'not met'})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
