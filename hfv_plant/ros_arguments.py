"""A process's ROS arguments read as rcl reads them: which parameter values a node gets at start.

rclpy gives a node the values of ``-p`` rules and ``--params-file`` files that match its fully
qualified name, but offers no public call that returns them before the node exists (the node
keeps them in a private attribute). A node of this package needs them first, to give each
value the declared type (``-p theta_c_deg:=5`` is an integer, the parameter a double) and to
refuse a name no node declares; it then hands the values to rclpy through ``Node``'s public
``parameter_overrides=``. So this module reads the arguments with rcl's rules:

- ROS arguments are those after ``--ros-args`` (up to ``--``; several such sections may come);
- ``-p [node:]name:=value`` and every ``--params-file`` go, in command-line order, into one
  table of node patterns; a pattern keeps the place of its first appearance and a later value
  of one of its parameters replaces the earlier one (rcl_yaml_param_parser);
- a node takes, pattern after pattern in that order, the values of every pattern that matches
  its fully qualified name, ``/*`` standing for one name token and ``/**`` for any number
  (rclpy's ``_populate_node_parameters_from_rcl_params``); a ``-p`` rule without a node is
  ``/**``, one with a node name matches that name in the root namespace only;
- a parameter file's keys down to ``ros__parameters`` are the node's namespace and name,
  joined by ``/``; below it, the parameter names joined by ``.``;
- values are typed as rcl types a YAML scalar: quoted or ``!!str`` is a string, then bool
  (``true``, ``yes``, ``on`` ... in three cases), integer (``strtoll``, base prefixes
  included), double (``strtod``, ``.inf``, ``.nan``), else a string; other tags are ignored, so
  launch_ros's ``!!python/tuple`` is a plain sequence (``yaml.safe_load`` refuses it);
- ``-r __node:=`` (``__name``), ``-r __ns:=``, optionally ``<node>:``-prefixed, rename the
  node: the first rule that applies wins.

Pure (PyYAML only): the tests hold it against rcl itself.
"""
from __future__ import annotations

import math
import re
from dataclasses import dataclass, field
from typing import Any, Sequence

import yaml

ROS_ARGS, END = "--ros-args", "--"
PARAM_FLAGS, REMAP_FLAGS, PARAMS_FILE = ("-p", "--param"), ("-r", "--remap"), "--params-file"
#: rcl's flags that take a value (skipped here).
VALUE_FLAGS = ("-e", "--enclave", "--log-level", "--log-config-file", "--log-file-name")
PARAMS_KEY = "ros__parameters"

_TRUE = {"Y", "y", "yes", "Yes", "YES", "true", "True", "TRUE", "on", "On", "ON"}
_FALSE = {"N", "n", "no", "No", "NO", "false", "False", "FALSE", "off", "Off", "OFF"}
_SPECIAL = {".nan": math.nan, ".NaN": math.nan, ".NAN": math.nan, ".inf": math.inf, ".Inf": math.inf,
            ".INF": math.inf, "+.inf": math.inf, "+.Inf": math.inf, "+.INF": math.inf, "-.inf": -math.inf,
            "-.Inf": -math.inf, "-.INF": -math.inf}
_STRTOLL = re.compile(r"\s*[-+]?(0[xX][0-9a-fA-F]+|0[0-7]*|[1-9][0-9]*)")
_STRTOD = re.compile(r"\s*[-+]?((\d+\.?\d*|\.\d+)([eE][-+]?\d+)?|0[xX]([0-9a-fA-F]+\.?[0-9a-fA-F]*|\.[0-9a-fA-F]+)"
                     r"([pP][-+]?\d+)?|inf(inity)?|nan(\([0-9A-Za-z_]*\))?)", re.IGNORECASE)


class ArgumentError(ValueError):
    """ROS arguments or a parameter file that cannot be read."""


def scalar(text: str, *, quoted: bool = False, tag: str | None = None) -> Any:
    """A YAML scalar as rcl types it (``get_value`` of rcl_yaml_param_parser)."""
    if quoted or tag == "tag:yaml.org,2002:str":
        return text
    if text in _TRUE:
        return True
    if text in _FALSE:
        return False
    if _STRTOLL.fullmatch(text):
        value = int(text.strip(), 0) if not re.fullmatch(r"\s*[-+]?0[0-7]+", text) else int(text.strip(), 8)
        if -2 ** 63 <= value < 2 ** 63:  # strtoll's range (errno ERANGE beyond: not an integer)
            return value
    if text in _SPECIAL:
        return _SPECIAL[text]
    if _STRTOD.fullmatch(text):
        t = text.strip()
        real = float.fromhex(t) if "x" in t.lower() else float(t.split("(")[0])
        if not math.isinf(real) or "inf" in t.lower():  # strtod's ERANGE: a string
            return real
    return text


def _events(text: str, where: str):
    try:
        return list(yaml.parse(text, Loader=yaml.SafeLoader))
    except yaml.YAMLError as e:
        mark = getattr(e, "problem_mark", None)
        lines = text.count("\n") + (0 if text.endswith("\n") or not text else 1)
        at = ("" if mark is None else f" at the end, after line {lines}" if mark.line >= lines
              else f" at line {mark.line + 1}, column {mark.column + 1}")
        problem = getattr(e, "problem", None)
        raise ArgumentError(f"{where}: not valid YAML{at}" + (f" ({problem})" if problem else "")) from None


def _build(events: list, i: int, where: str) -> tuple[Any, int]:
    """The value starting at ``events[i]`` (mappings as dicts, sequences as lists, scalars typed
    as rcl types them), and the index after it."""
    ev = events[i]
    if isinstance(ev, yaml.ScalarEvent):
        return scalar(ev.value, quoted=ev.style in ("'", '"'), tag=ev.tag), i + 1
    if isinstance(ev, yaml.SequenceStartEvent):
        items, i = [], i + 1
        while not isinstance(events[i], yaml.SequenceEndEvent):
            item, i = _build(events, i, where)
            items.append(item)
        return items, i + 1
    if isinstance(ev, yaml.MappingStartEvent):
        out, i = {}, i + 1
        while not isinstance(events[i], yaml.MappingEndEvent):
            key, i = _build(events, i, where)
            value, i = _build(events, i, where)
            out[str(key) if not isinstance(key, str) else key] = value
        return out, i + 1
    line = ev.start_mark.line + 1 if ev.start_mark is not None else "?"
    raise ArgumentError(f"{where}: line {line}: {type(ev).__name__[:-5].lower()} not allowed in a ROS parameter file")


def load_yaml(text: str, where: str) -> Any:
    """One YAML document with rcl's typing (None when empty)."""
    events = _events(text, where)
    starts = [i for i, ev in enumerate(events) if isinstance(ev, yaml.DocumentStartEvent)]
    if not starts or isinstance(events[starts[0] + 1], yaml.DocumentEndEvent):
        return None
    value, _ = _build(events, starts[0] + 1, where)
    return value


def _flatten(tree: dict, prefix: str, out: dict, where: str) -> None:
    for key, value in tree.items():
        name = f"{prefix}{key}"
        if isinstance(value, dict):
            _flatten(value, name + ".", out, where)
        else:
            out[name] = value


def parameter_file(path: str) -> list[tuple[str, dict[str, Any]]]:
    """``[(node pattern, {parameter: value})]`` of a ROS parameter file, in file order.

    Raises:
        ArgumentError: the file cannot be read, is not YAML, or not in the ROS layout.
    """
    try:
        with open(path, encoding="utf-8") as f:
            text = f.read()
    except OSError as e:
        raise ArgumentError(f"params file {path}: cannot read ({e.strerror})") from None
    except UnicodeDecodeError:
        raise ArgumentError(f"params file {path}: not text (UTF-8)") from None
    doc = load_yaml(text, f"params file {path}")
    if doc is None:
        return []
    if not isinstance(doc, dict):
        raise ArgumentError(f"params file {path}: the top level must be a mapping of node names")
    out: list[tuple[str, dict[str, Any]]] = []

    def walk(tree: dict, ns: str) -> None:
        for key, body in tree.items():
            node = f"{ns}/{key}" if ns else key
            if key == PARAMS_KEY:
                if not ns:
                    raise ArgumentError(f"params file {path}: '{PARAMS_KEY}' has no node name above it")
                if not isinstance(body, dict):
                    raise ArgumentError(f"params file {path}: '{ns}.{PARAMS_KEY}' must be a mapping")
                params: dict[str, Any] = {}
                _flatten(body, "", params, path)
                out.append((ns, params))
            elif isinstance(body, dict):
                walk(body, node)
            else:
                raise ArgumentError(f"params file {path}: section '{node}' has no '{PARAMS_KEY}' mapping")
    walk(doc, "")
    return out


def _pattern(node: str) -> re.Pattern:
    """rclpy's match of a node pattern: a leading ``/`` added, ``/*`` one token, ``/**`` any."""
    if not node.startswith("/"):
        node = "/" + node
    return re.compile(node.replace("/*", r"(/\w+)"))


@dataclass
class RosArguments:
    """The parameter table and the renames of a command line's ROS arguments."""

    #: node pattern -> {parameter: value}, in rcl's order (each pattern where it first appeared)
    table: dict[str, dict[str, Any]] = field(default_factory=dict)
    #: (node the rule is for, or None; "__node" or "__ns"; the replacement), in order
    renames: list[tuple[str | None, str, str]] = field(default_factory=list)

    def add(self, node: str, params: dict[str, Any]) -> None:
        self.table.setdefault(node, {}).update(params)

    def name(self, name: str, namespace: str = "/") -> str:
        """The fully qualified name of a node created as ``name`` in ``namespace``, after the
        renames (the first that applies wins, for the name and for the namespace apart)."""
        new_name = next((v for n, k, v in self.renames if k == "__node" and n in (None, name)), name)
        new_ns = next((v for n, k, v in self.renames if k == "__ns" and n in (None, name)), namespace)
        new_ns = "/" + new_ns.strip("/") if new_ns.strip("/") else ""
        return f"{new_ns}/{new_name}"

    def overrides(self, fqn: str) -> dict[str, Any]:
        """What the node ``fqn`` gets: every matching pattern's values, in table order."""
        out: dict[str, Any] = {}
        for node, params in self.table.items():
            if _pattern(node).fullmatch(fqn):
                out.update(params)
        return out


_RULE = re.compile(r"(?:(?P<node>[A-Za-z_~{][\w{}]*):(?!=))?(?P<name>[^:=][^:]*?):=(?P<value>.*)", re.DOTALL)


def parse(argv: Sequence[str]) -> RosArguments:
    """The ROS arguments among ``argv`` (without the program name). Assumes rcl has already
    accepted them (rclpy.init raises on a malformed rule); raises ArgumentError for a parameter
    file it cannot read."""
    out = RosArguments()
    it = iter(argv)
    ros = False
    for a in it:
        if a == ROS_ARGS:
            ros = True
        elif not ros:
            continue
        elif a == END:
            ros = False
        elif a in PARAM_FLAGS:
            rule = next(it, "")
            m = _RULE.fullmatch(rule)
            if m is None:
                raise ArgumentError(f"cannot read the parameter rule {rule!r} (expected [node:]name:=value)")
            value = load_yaml(m["value"], f"-p {rule}") if m["value"].strip() else m["value"]
            out.add(m["node"] or "/**", {m["name"]: value})
        elif a == PARAMS_FILE:
            for node, params in parameter_file(next(it, "")):
                out.add(node, params)
        elif a in REMAP_FLAGS:
            rule = next(it, "")
            lhs, sep, rhs = rule.partition(":=")
            node, _, what = lhs.rpartition(":")
            if sep and what in ("__node", "__name", "__ns"):
                out.renames.append((node or None, "__ns" if what == "__ns" else "__node", rhs))
        elif a in VALUE_FLAGS:
            next(it, None)
    return out


def node_overrides(argv: Sequence[str], name: str, namespace: str = "/") -> dict[str, Any]:
    """What the ROS arguments among ``argv`` give the node created as ``name`` in ``namespace``
    (after its renames). Raises ArgumentError."""
    ros = parse(argv)
    return ros.overrides(ros.name(name, namespace))
