"""``hfv-replay BAG``: publish a recorded run's topics (and ``/clock``) so nodes can fly against it.

Messages go out as the recorded bytes, in log-time (simulation-stamp) order:
``--rate R`` paces them at R x the recorded time, ``--as-fast-as-possible`` does
not wait. ``--topics`` selects topics (default: every recorded one but ``hfv/done`` and
``/parameter_events``, which describe the recorded flight).
"""
from __future__ import annotations

import argparse
import sys
from typing import Sequence

from rclpy.utilities import remove_ros_args

from hfv_control.io.bag import BagError
from hfv_control.ros.player import replay
from hfv_control.tools.common import Interrupted, ToolError, ToolParser, console, require_positive
from hfv_ros import signals


@console("hfv-replay")
def main(argv: Sequence[str] | None = None) -> int:
    ap = ToolParser(prog="hfv-replay", description=__doc__,
                    formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("bag")
    g = ap.add_mutually_exclusive_group()
    g.add_argument("--rate", type=float, default=1.0, help="playback speed factor (default 1)")
    g.add_argument("--as-fast-as-possible", action="store_true")
    ap.add_argument("--topics", nargs="+", metavar="TOPIC", help="only these topics")
    # what `ros2 run ... --ros-args ...` appends is rcl's, not an option to refuse (the player
    # takes none); anything else unknown is refused, not ignored (`--rates 2` would replay at 1x)
    args = ap.parse_args(remove_ros_args(list(sys.argv[1:] if argv is None else argv)))
    require_positive(ap, "--rate", args.rate)
    saved = signals.install()
    timing: dict = {}
    try:
        n = replay(args.bag, rate=None if args.as_fast_as_possible else args.rate, topics=args.topics,
                   timing=timing)
    except BagError as e:
        raise ToolError(str(e)) from None
    finally:
        signals.restore(saved)
    if signals.stop_requested():
        raise Interrupted(f"after {n} messages")
    print(f"hfv-replay: published {n} messages from {args.bag}")
    rec, wall = timing.get("recorded_s", 0.0), timing.get("wall_s", 0.0)
    if not args.as_fast_as_possible and wall > 0 and rec > 0 and rec / wall < 0.9 * args.rate:
        print(f"hfv-replay: warning: {rec:.1f} s of the bag took {wall:.1f} s, {rec / wall:.2f}x instead of the"
              f" --rate {args.rate:g} asked: this machine published {n / wall:.0f} messages a second (and a"
              f" /clock with each)",
              file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
