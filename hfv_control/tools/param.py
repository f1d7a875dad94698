"""``hfv-param``: ``ros2 param`` from the package's virtualenv, where no ROS 2 CLI is installed.

The same verbs (``list``, ``get``, ``set``, ``describe``, ``dump``, ``load``), arguments and,
where it can, output as ``ros2 param``, through rclpy's public parameter client
(``rclpy.parameter_client.AsyncParameterClient``), so that a flight's nodes can be tuned live
from ``.venv``:

    hfv-param list /controller
    hfv-param describe /controller cascade.w_theta
    hfv-param set /controller cascade.w_theta 3.0
    hfv-param dump /controller > controller.yaml
    hfv-param load /controller controller.yaml

Where it differs from ``ros2 param``: a value given to ``set`` is typed as rcl types a ``-p``
value (``1e-3`` is a double, as ``-p x:=1e-3`` gives it; ``ros2 param set`` sends the text
'1e-3'); ``load`` takes the sections of the file that match the node's name as rcl matches them
at start (``/**`` unless ``--no-use-wildcard``, ``/*``, the node's own), and reads launch_ros's
files; a set (or a load) the node refuses exits 1 with the node's reason (``ros2 param set``
prints it and exits 0). The node's ROS domain is ``ROS_DOMAIN_ID``, discovery stays on this
machine (docs/ros.md).
"""
from __future__ import annotations

import re
import sys
import time
from typing import Sequence

import yaml

from hfv_control.tools.common import ToolParser, console

VERBS = ("list", "get", "set", "describe", "dump", "load")
TYPE_NAMES = {1: "boolean", 2: "integer", 3: "double", 4: "string", 5: "byte array", 6: "boolean array",
              7: "integer array", 8: "double array", 9: "string array", 0: "not set"}
GET_LABELS = {1: "Boolean value is:", 2: "Integer value is:", 3: "Double value is:", 4: "String value is:",
              5: "Byte values are:", 6: "Boolean values are:", 7: "Integer values are:", 8: "Double values are:",
              9: "String values are:"}


class ParamError(RuntimeError):
    """What ``ros2 param`` would return as its message (printed to stderr, exit 1)."""


def absolute(name: str) -> str:
    return name if name.startswith("/") else "/" + name


def build_parser() -> ToolParser:
    ap = ToolParser(prog="hfv-param", description="Various param related sub-commands, as ros2 param.")
    # ros2 param's sentence as the help of the commands, not their name: an error names them COMMAND
    sub = ap.add_subparsers(dest="verb", metavar="COMMAND",
                            help="Call `hfv-param <command> -h` for more detailed usage.")
    sub.required = True

    def verb(name: str, help_: str, *, node_optional: bool = False) -> ToolParser:
        p = sub.add_parser(name, help=help_, description=help_)
        p.add_argument("node_name", nargs="?" if node_optional else None, help="Name of the ROS node")
        p.add_argument("--include-hidden-nodes", action="store_true", help="Consider hidden nodes as well")
        p.add_argument("--timeout", metavar="N", type=int, default=5,
                       help="Wait for N seconds until node becomes available (default %(default)s sec: with no"
                            " ros2 daemon to ask, discovery takes a second or two)")
        return p

    p = verb("list", "Output a list of available parameters", node_optional=True)
    p.add_argument("--filter", nargs=1, help="Only parameters matching the regex expression will be showed")
    p.add_argument("--param-prefixes", nargs="+", default=[], help="Only list parameters with the provided prefixes")
    p.add_argument("--param-type", action="store_true", help="Print parameter types with parameter names")
    p = verb("get", "Get parameter")
    p.add_argument("parameter_name", help="Name of the parameter")
    p.add_argument("--hide-type", action="store_true", help="Hide the type information")
    p = verb("set", "Set parameter")
    p.add_argument("parameter_name", help="Name of the parameter")
    p.add_argument("value", help="Value of the parameter")
    p = verb("describe", "Show descriptive information about declared parameters")
    p.add_argument("parameter_names", nargs="+", help="Names of the parameters")
    verb("dump", "Show all of the parameters of a node in a YAML file format")
    p = verb("load", "Load parameter file for a node")
    p.add_argument("parameter_file", help="Parameter file")
    p.add_argument("--no-use-wildcard", action="store_true",
                   help="Do not load parameters in the '/**' namespace into the node")
    return ap


#: How long the ROS teardown may take once the answer is out (s).
CLOSE_S = 10.0


class Client:
    """A hidden node of its own (its own context, no services of its own) asking other nodes."""

    def __init__(self):
        import rclpy
        from rclpy.context import Context
        from hfv_ros import environment, signals
        environment.configure()
        self.rclpy = rclpy
        self.context = Context()
        signals.rclpy_init([], context=self.context)
        self.node = rclpy.create_node(f"_hfv_param_{int(time.time() * 1e3) % 10 ** 9}", context=self.context,
                                      start_parameter_services=False, enable_rosout=False)
        from rclpy.executors import SingleThreadedExecutor
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)

    def close(self, within_s: float = CLOSE_S) -> None:
        """The node, executor and context destroyed, within ``within_s``: destroying them once hung
        for good after the answer was printed (an rclpy/Fast DDS teardown hang, in one of some ten
        full test runs). Past it, faulthandler's watchdog (a thread that needs no GIL) prints every
        thread's stack, where it hung, and ends the process, status 1."""
        from hfv_ros import signals
        sys.stdout.flush()
        signals.exit_if_stuck(within_s)  # the node executables' teardown bound, shared
        try:
            self.executor.shutdown()
            self.node.destroy_node()
            self.rclpy.try_shutdown(context=self.context)
        finally:
            signals.cancel_exit_if_stuck()

    def nodes(self, hidden: bool = False) -> list[str]:
        names = [(ns.rstrip("/") + "/" + n) for n, ns in self.node.get_node_names_and_namespaces()]
        return sorted(n for n in set(names) if hidden or not n.rsplit("/", 1)[-1].startswith("_"))

    def discover(self, timeout_s: float, hidden: bool = False) -> list[str]:
        """The graph's nodes heard within ``timeout_s``: a fresh process learns of them one by one,
        each with its process's discovery data (five nodes over 1.9 s here when idle, gaps of more
        than 2 s under load), so it listens the whole time rather than guess when discovery is
        over. ``ros2 param list`` asks its daemon, which has been listening all along."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            self.executor.spin_once(timeout_sec=0.05)
        return self.nodes(hidden)

    def wait_for_node(self, name: str, timeout_s: float, hidden: bool = False) -> None:
        """Discovery takes a moment: ``name`` among the graph's nodes within ``timeout_s``."""
        deadline = time.monotonic() + timeout_s
        while name not in self.nodes(hidden):
            if time.monotonic() > deadline:
                raise ParamError("Node not found")
            self.executor.spin_once(timeout_sec=0.05)

    def call(self, node: str, method: str, *args, timeout_s: float = 5.0):
        """One request to ``node``'s parameter services; its response."""
        from rclpy.parameter_client import AsyncParameterClient
        client = AsyncParameterClient(self.node, node)
        if not client.wait_for_services(timeout_sec=timeout_s):
            raise ParamError(f"Wait for service timed out waiting for parameter services for node {node}")
        future = getattr(client, method)(*args)
        self.executor.spin_until_future_complete(future, timeout_sec=timeout_s)
        if not future.done() or future.result() is None:
            raise ParamError(f"Exception while calling service of node '{node}': "
                             f"{future.exception() if future.done() else 'no answer'}")
        return future.result()


def typed_value(text: str):
    """A ``set`` value typed as rcl types ``-p NAME:=TEXT``."""
    from hfv_plant.ros_arguments import ArgumentError, load_yaml
    try:
        return load_yaml(text, "value") if text.strip() else text
    except ArgumentError:
        return text


def to_message(name: str, value):
    from rclpy.parameter import Parameter
    try:
        return Parameter(name, value=value).to_parameter_msg()
    except (TypeError, ValueError) as e:
        raise ParamError(f"cannot send {value!r} for '{name}': {e}") from None


def value_of(pv):
    from rclpy.parameter import parameter_value_to_python
    v = parameter_value_to_python(pv)
    return v.tolist() if hasattr(v, "tolist") else list(v) if isinstance(v, tuple) else v


def do_list(c: Client, args) -> int:
    hidden = args.include_hidden_nodes
    names = c.nodes(hidden) if args.node_name else c.discover(args.timeout, hidden)
    if args.node_name:
        wanted = absolute(args.node_name)
        if wanted not in names:
            c.wait_for_node(wanted, args.timeout, args.include_hidden_nodes)
        names = [wanted]
    rx = re.compile(args.filter[0]) if args.filter else None
    for node in names:
        try:
            listed = sorted(c.call(node, "list_parameters", args.param_prefixes).result.names)
        except ParamError as e:
            print(str(e), file=sys.stderr)
            continue
        if rx is not None:
            listed = [n for n in listed if rx.match(n)]
        if not args.node_name and listed:
            print(f"{node}:")
        types = {}
        if args.param_type and listed:
            types = {d.name: TYPE_NAMES[d.type] for d in c.call(node, "describe_parameters", listed).descriptors}
        for n in listed:
            print(f"  {n} (type: {types[n]})" if args.param_type else f"  {n}")
    return 0


def do_get(c: Client, args) -> int:
    node = absolute(args.node_name)
    c.wait_for_node(node, args.timeout, args.include_hidden_nodes)
    values = c.call(node, "get_parameters", [args.parameter_name]).values
    if not values or values[0].type == 0:
        raise ParamError("Parameter not set")
    pv = values[0]
    v = value_of(pv)
    print(v if args.hide_type else f"{GET_LABELS[pv.type]} {v}")
    return 0


def report(results, names: Sequence[str], *, one: bool) -> int:
    """``ros2 param set``'s lines for each result; 1 if the node refused any."""
    refused = 0
    for name, r in zip(names, results):
        head = ("Set parameter successful" if r.successful else "Setting parameter failed") if one else \
            f"Set parameter {name} {'successful' if r.successful else 'failed'}"
        print(head + (f": {r.reason}" if r.reason else ""), file=sys.stdout if r.successful else sys.stderr)
        refused += not r.successful
    return 1 if refused else 0


def do_set(c: Client, args) -> int:
    node = absolute(args.node_name)
    c.wait_for_node(node, args.timeout, args.include_hidden_nodes)
    msg = to_message(args.parameter_name, typed_value(args.value))
    from rclpy.parameter import Parameter
    results = c.call(node, "set_parameters", [Parameter.from_parameter_msg(msg)]).results
    return report(results, [args.parameter_name], one=True)


def do_describe(c: Client, args) -> int:
    node = absolute(args.node_name)
    c.wait_for_node(node, args.timeout, args.include_hidden_nodes)
    for d in c.call(node, "describe_parameters", args.parameter_names).descriptors:
        print("Parameter name:", d.name)
        print("  Type:", TYPE_NAMES[d.type])
        if d.description:
            print("  Description:", d.description)
        print("  Constraints:")
        if d.read_only:
            print("    Read only: true")
        ranges = list(d.floating_point_range) + list(d.integer_range)
        if ranges:
            print("    Min value:", ranges[0].from_value)
            print("    Max value:", ranges[0].to_value)
            if ranges[0].step:
                print("    Step:", ranges[0].step)
        if d.additional_constraints:
            print("    Additional constraints:", d.additional_constraints)
    return 0


def do_dump(c: Client, args) -> int:
    node = absolute(args.node_name)
    c.wait_for_node(node, args.timeout, args.include_hidden_nodes)
    names = sorted(c.call(node, "list_parameters", []).result.names)
    values = c.call(node, "get_parameters", names).values
    tree: dict = {}
    for name, pv in zip(names, values):
        *parents, leaf = name.split(".")
        at = tree
        for part in parents:
            at = at.setdefault(part, {})
        at[leaf] = value_of(pv)
    print(yaml.dump({node: {"ros__parameters": tree}}, default_flow_style=False))
    return 0


def do_load(c: Client, args) -> int:
    from rclpy.parameter import Parameter
    from hfv_plant.ros_arguments import ArgumentError, RosArguments, parameter_file
    node = absolute(args.node_name)
    c.wait_for_node(node, args.timeout, args.include_hidden_nodes)
    try:
        sections = parameter_file(args.parameter_file)
    except ArgumentError as e:
        raise ParamError(str(e)) from None
    table = RosArguments()
    for pattern, section in sections:
        if not (args.no_use_wildcard and pattern in ("/**", "**")):
            table.add(pattern, section)
    values = table.overrides(node)
    if not values:
        raise ParamError(f"{args.parameter_file} has no parameters for {node}")
    params = [Parameter.from_parameter_msg(to_message(k, v)) for k, v in values.items()]
    results = c.call(node, "set_parameters", params).results
    return report(results, list(values), one=False)


@console("hfv-param")
def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    c = Client()
    try:
        return {"list": do_list, "get": do_get, "set": do_set, "describe": do_describe, "dump": do_dump,
                "load": do_load}[args.verb](c, args)
    except ParamError as e:
        print(str(e), file=sys.stderr)  # as ros2 param says it (no "hfv-param: error:")
        return 1
    finally:
        c.close()


if __name__ == "__main__":
    sys.exit(main())
