"""Typed, validated parameter schema shared by the CLI and the ROS nodes.

A :class:`ParamSpec` says everything a user needs about one parameter: its
name (the same on the command line, in YAML files and as a ROS parameter), its
type, default, unit, allowed range and a description.  Validation lives here,
once, and raises :class:`ParameterError` with a message that names the
parameter, the offending value and what is allowed.
"""
from __future__ import annotations

import math
import re
from dataclasses import dataclass, field
from typing import Any, Iterable, Mapping

import yaml

_NUMBER = re.compile(r"[-+]?(\d+\.?\d*|\.\d+)([eE][-+]?\d+)?")

#: Types a parameter can have (the ROS parameter types they map to).
TYPES = ("double", "integer", "string", "bool", "double_array", "string_array")


class ParameterError(ValueError):
    """An invalid parameter name, type or value."""


def did_you_mean(word: str, choices: Iterable[str]) -> str:
    """``" (did you mean 'x'?)"`` for the nearest of ``choices`` to a mistyped ``word``, else ``""``."""
    import difflib
    near = difflib.get_close_matches(word, list(choices), n=1, cutoff=0.75)
    return f" (did you mean '{near[0]}'?)" if near else ""


@dataclass(frozen=True)
class ParamSpec:
    """One declared parameter.

    Args:
        name: dotted name, e.g. ``cascade.w_theta``.
        type: one of :data:`TYPES`.
        default: default value (already of the right type).
        unit: unit shown to users ("" when dimensionless).
        description: one line for ``ros2 param describe`` and the README.
        low, high: inclusive bounds for numbers (each element for arrays).
        low_open, high_open: make the matching bound exclusive.
        choices: allowed values for strings.
        length: required length for arrays (None: any).
        read_only: fixed once the node has started (``ros2 param set`` refuses it).
    """

    name: str
    type: str
    default: Any
    unit: str = ""
    description: str = ""
    low: float | None = None
    high: float | None = None
    low_open: bool = False
    high_open: bool = False
    choices: tuple[str, ...] = ()
    length: int | None = None
    read_only: bool = False

    def allowed(self) -> str:
        """Human-readable allowed range."""
        if self.choices:
            return ("each one of " if self.type == "string_array" else "one of ") + ", ".join(self.choices)
        if self.type == "string_array":
            return "a list of strings"
        if self.type == "bool":
            return "true or false"
        if self.type == "string":
            return "a string"
        parts = []
        if self.low is not None:
            parts.append((">" if self.low_open else ">=") + f" {self.low:g}")
        if self.high is not None:
            parts.append(("<" if self.high_open else "<=") + f" {self.high:g}")
        rng = " and ".join(parts) if parts else "any finite value"
        if self.type.endswith("_array"):
            n = f"{self.length} " if self.length else ""
            return f"{n}values, each {rng}" if parts else f"{n}finite values"
        kind = "an integer" if self.type == "integer" else "a number"
        return f"{kind} {rng}" if parts else f"{kind}"

    def _fail(self, value: Any, why: str = "", *, unknown: str | None = None) -> ParameterError:
        """``unknown``: the text not among :attr:`choices`, which gets the nearest choice."""
        why = f" ({why})" if why else ""
        return ParameterError(
            f"parameter '{self.name}' = {value!r} is invalid{why}: allowed {self.allowed()}"
            + (f" [{self.unit}]" if self.unit else "")
            + ("" if unknown is None else did_you_mean(unknown, self.choices)))

    def _number(self, value: Any, integer: bool) -> float | int:
        if isinstance(value, str) and _NUMBER.fullmatch(value.strip()):
            value = float(value.strip())  # '1e-3': YAML 1.1 reads it as text, ROS (strtod) as a number
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise self._fail(value, "wrong type")
        if isinstance(value, int) and not integer and abs(value) > 1e308:
            raise self._fail(value, "too large")
        if integer and not isinstance(value, int):
            if not float(value).is_integer():
                raise self._fail(value, "wrong type")
            value = int(value)
        if not integer:
            value = float(value)
        if not math.isfinite(value):
            raise self._fail(value, "not finite")
        if self.low is not None and (value < self.low or (self.low_open and value == self.low)):
            raise self._fail(value, "out of range")
        if self.high is not None and (value > self.high or (self.high_open and value == self.high)):
            raise self._fail(value, "out of range")
        return value

    def validate(self, value: Any) -> Any:
        """Return ``value`` converted to this parameter's type, or raise."""
        t = self.type
        if t == "double":
            return self._number(value, integer=False)
        if t == "integer":
            return self._number(value, integer=True)
        if t == "bool":
            if not isinstance(value, bool):
                raise self._fail(value, "wrong type")
            return value
        if t == "string":
            if not isinstance(value, str):
                raise self._fail(value, "wrong type")
            if self.choices and value not in self.choices:
                raise self._fail(value, "unknown value", unknown=value)
            return value
        if t in ("double_array", "string_array"):
            if isinstance(value, (str, bytes)) or not isinstance(value, Iterable):
                if t == "double_array" and self.length and isinstance(value, (int, float)) \
                        and not isinstance(value, bool):
                    value = [value] * self.length  # a scalar fills every channel
                else:
                    raise self._fail(value, "wrong type")
            items = list(value)
            if self.length is not None and len(items) != self.length:
                raise self._fail(value, f"needs {self.length} values")
            if t == "string_array":
                if not all(isinstance(v, str) for v in items):
                    raise self._fail(value, "wrong type")
                outside = [v for v in items if self.choices and v not in self.choices]
                if outside:
                    raise self._fail(value, "unknown value", unknown=outside[0])
                return tuple(items)
            try:
                return tuple(self._number(v, integer=False) for v in items)
            except ParameterError:
                raise self._fail(value, "element out of range or not a number") from None
        raise AssertionError(f"unknown type {t}")


@dataclass
class Schema:
    """An ordered collection of :class:`ParamSpec`."""

    specs: dict[str, ParamSpec] = field(default_factory=dict)

    @classmethod
    def of(cls, *groups: Iterable[ParamSpec]) -> "Schema":
        s = cls()
        for g in groups:
            for spec in g:
                if spec.name in s.specs:
                    raise AssertionError(f"parameter {spec.name} declared twice")
                s.validate_default(spec)
                s.specs[spec.name] = spec
        return s

    @staticmethod
    def validate_default(spec: ParamSpec) -> None:
        spec.validate(spec.default)

    def __contains__(self, name: str) -> bool:
        return name in self.specs

    def __getitem__(self, name: str) -> ParamSpec:
        try:
            return self.specs[name]
        except KeyError:
            raise ParameterError(f"unknown parameter '{name}'" + did_you_mean(name, self.specs)) from None

    def __iter__(self):
        return iter(self.specs.values())

    def defaults(self) -> dict[str, Any]:
        return {s.name: s.validate(s.default) for s in self}

    def resolve(self, overrides: Mapping[str, Any], *, base: Mapping[str, Any] | None = None,
                ignore_unknown: bool = False) -> dict[str, Any]:
        """Defaults (or ``base``) updated with validated ``overrides``."""
        values = dict(base) if base is not None else self.defaults()
        for name, value in overrides.items():
            if name not in self.specs:
                if ignore_unknown:
                    continue
                raise ParameterError(f"unknown parameter '{name}'" + did_you_mean(name, self.specs))
            values[name] = self.specs[name].validate(value)
        return values


def parse_value(text: str) -> Any:
    """Parse a ``--set`` value with YAML rules (``2``, ``0.5``, ``true``, ``[1, 2, 3]``)."""
    try:
        value = yaml.safe_load(text)
    except yaml.YAMLError:
        return text
    return _yaml12_number(value)


def _yaml12_number(value: Any) -> Any:
    """YAML 1.1 reads ``1e-3`` (no dot) as text; ROS and YAML 1.2 read a number."""
    if isinstance(value, str) and _NUMBER.fullmatch(value.strip()):
        return float(value.strip())
    if isinstance(value, list):
        return [_yaml12_number(v) for v in value]
    return value


def parse_assignment(text: str) -> tuple[str, Any]:
    """Split ``NAME=VALUE``."""
    name, sep, value = text.partition("=")
    if not sep or not name:
        raise ParameterError(f"--set expects NAME=VALUE, got {text!r}")
    return name.strip(), parse_value(value.strip())


def flatten(tree: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    """``{"cascade": {"w_theta": 2}}`` -> ``{"cascade.w_theta": 2}``."""
    out: dict[str, Any] = {}
    for k, v in tree.items():
        key = f"{prefix}{k}"
        if isinstance(v, Mapping):
            out.update(flatten(v, key + "."))
        else:
            out[key] = _yaml12_number(v)
    return out


def load_params_file(path: str, *, node_names: Iterable[str] = ()) -> dict[str, Any]:
    """A ROS 2 parameter file as a flat ``name -> value`` dict, read as rcl reads it
    (:mod:`hfv_plant.ros_arguments`: the same typing, launch_ros's ``!!python/tuple`` a list).

    Every section applies (the offline tools fly every node), in file order, unless
    ``node_names`` are given: then only the sections whose pattern matches one of those nodes in
    the root namespace (``/**``, ``/*``, the node's name). Nested mappings are flattened with
    dots, as ROS does.

    Raises:
        ParameterError: the file is missing, not YAML, or not in that layout.
    """
    from hfv_plant import ros_arguments as arguments
    try:
        sections = arguments.parameter_file(path)
    except arguments.ArgumentError as e:
        raise ParameterError(str(e)) from None
    table = arguments.RosArguments()
    for node, params in sections:
        table.add(node, params)
    if not node_names:
        return {k: v for params in table.table.values() for k, v in params.items()}
    out: dict[str, Any] = {}
    for name in node_names:
        out.update(table.overrides("/" + name.lstrip("/")))
    return out
