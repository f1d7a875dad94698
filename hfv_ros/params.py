"""A node whose parameters are declared from the schema and changed through rclpy's own callbacks.

- Every :class:`~hfv_plant.schema.ParamSpec` becomes a declared parameter whose descriptor
  carries the description (with unit), ``floating_point_range`` / ``integer_range`` (so
  ``ros2 param describe``, rqt_reconfigure and every descriptor-reading tool show the limits),
  ``additional_constraints`` (the allowed values in words) and ``read_only`` for what cannot
  change mid-flight.
- A value given at start (``-p``, a parameter file) gets the same coercion before it is
  declared, since rclpy runs no pre-set callback then.
- A set request goes through rclpy's three stages: the pre-set callback only *coerces*
  (an integer for a double, as ``ros2 param set /controller cascade.w_theta 4`` sends, or a
  scalar for a 3-vector); rclpy applies the descriptor (type, range, read-only); the on-set
  callback only *validates* (the schema's rules, then the node's whole-set check, e.g. that
  the gains still give a law), without side effects; the post-set callback *applies* the
  accepted values. A refused set leaves every value as it was; the reason names the
  parameter, the value and what is allowed.
"""
from __future__ import annotations

from typing import Any, Iterable, Mapping, Sequence

import numpy as np
from rcl_interfaces.msg import (FloatingPointRange, IntegerRange, ParameterDescriptor, ParameterEvent, ParameterType,
                                SetParametersResult)
from rclpy.exceptions import InvalidParameterTypeException, InvalidParameterValueException
from rclpy.node import Node
from rclpy.parameter import Parameter

from hfv_plant import ros_arguments as arguments
from hfv_ros.diagnostics import Diagnostics
from hfv_ros.messages import publisher, set_stamp
from hfv_plant.topics import APPLIED
from hfv_plant.schema import ParameterError, ParamSpec, Schema, did_you_mean

_ROS_TYPE = {
    "double": ParameterType.PARAMETER_DOUBLE, "integer": ParameterType.PARAMETER_INTEGER,
    "string": ParameterType.PARAMETER_STRING, "bool": ParameterType.PARAMETER_BOOL,
    "double_array": ParameterType.PARAMETER_DOUBLE_ARRAY, "string_array": ParameterType.PARAMETER_STRING_ARRAY,
}

#: What a whole-set check may raise to refuse a set (a law that cannot be built, a model that
#: is not finite).
REFUSALS = (ValueError, ArithmeticError, np.linalg.LinAlgError)


def descriptor(spec: ParamSpec) -> ParameterDescriptor:
    """What ``ros2 param describe`` shows. The ranges are closed intervals (the message has no
    other kind); an exclusive bound is said in the description and enforced on set."""
    exclusive = " and ".join(b for b in (f"> {spec.low:g}" if spec.low_open else "",
                                          f"< {spec.high:g}" if spec.high_open else "") if b)
    d = ParameterDescriptor(
        name=spec.name, type=_ROS_TYPE[spec.type], read_only=spec.read_only,
        description=spec.description + (f" [{spec.unit}]" if spec.unit else "")
        + (f" (bound exclusive: {exclusive})" if exclusive else "")
        + (" (read-only: set it at start)" if spec.read_only else ""),
        additional_constraints="allowed: " + spec.allowed())
    if spec.low is not None and spec.high is not None:
        if spec.type == "double":
            d.floating_point_range = [FloatingPointRange(from_value=float(spec.low), to_value=float(spec.high))]
        elif spec.type == "integer":
            d.integer_range = [IntegerRange(from_value=int(spec.low), to_value=int(spec.high), step=1)]
    return d


def to_ros_value(spec: ParamSpec, value: Any) -> Any:
    return list(value) if spec.type.endswith("_array") else value


class ParamNode(Node):
    """A node whose parameters are declared from schema specs and validated live.

    ``self.p`` holds the current, valid values (schema types: tuples for arrays). Subclasses
    override :meth:`check_params` (whole-set validation: raise one of :data:`REFUSALS`) and
    :meth:`on_params_changed` (apply an accepted change; it takes effect at the next step).
    """

    #: what each node class sets: its default name and the parameters it declares
    NODE_NAME: str
    SPECS: tuple[ParamSpec, ...]

    def __init__(self, name: str, specs: Iterable[ParamSpec], *, parameter_overrides: Sequence[Parameter] = (),
                 known: Schema | None = None, **kwargs):
        """``parameter_overrides``: the values given at start (rclpy's own argument; a node
        executable passes what its command line says, :func:`hfv_ros.spin.run_node`), each
        given its declared type first, as a live set is (rclpy runs no pre-set callback when it
        declares, and refuses an integer for a double there); the values of node-local
        ``cli_args`` likewise, under them, as rclpy ranks the two. ``known``: every parameter a
        node of the graph declares; a value for any other name, or a bad value for one of them,
        is a ParameterError (a typo rclpy would ignore), rclpy's own parameters aside."""
        self.schema = Schema.of(tuple(specs))
        try:
            local = arguments.node_overrides(kwargs.get("cli_args") or (), name, kwargs.get("namespace") or "/")
        except arguments.ArgumentError as e:
            raise ParameterError(str(e)) from None
        explicit = {prm.name: prm for prm in parameter_overrides}
        given = [prm for k, v in local.items() if k not in explicit for prm in (Parameter(k, value=v),)]
        given += explicit.values()
        super().__init__(name, parameter_overrides=self._coerce(given), **kwargs)
        if known is not None:
            self._check_foreign(given, known)
        self.p: dict[str, Any] = {}
        for spec in self.schema:
            try:
                value = self.declare_parameter(spec.name, to_ros_value(spec, spec.default), descriptor(spec)).value
                self.p[spec.name] = spec.validate(value)
            except (InvalidParameterTypeException, InvalidParameterValueException, ParameterError) as e:
                allowed = "" if isinstance(e, ParameterError) else f"; allowed {spec.allowed()}"
                raise ParameterError(f"node {self.get_name()}: {e}" + allowed) from None
        try:
            self.check_params(self.p)
        except REFUSALS as e:
            raise ParameterError(f"node {self.get_name()}: {e}") from None
        self.add_pre_set_parameters_callback(self._coerce)
        self.add_on_set_parameters_callback(self._validate)
        self.add_post_set_parameters_callback(self._apply)
        self.diag = Diagnostics(self)
        #: accepted changes not yet in force (:meth:`take_effect` announces them on hfv/applied)
        self.unapplied: dict[str, Parameter] = {}
        self._pub_applied = publisher(self, APPLIED)  # made now: a recorder matches it before any retune

    def _check_foreign(self, given: Sequence[Parameter], known: Schema) -> None:
        """Refuse a start value whose name no node of the graph declares (rclpy's own, which
        rclpy has declared by now, aside) or whose value another node would refuse."""
        own = set(self.list_parameters([], 0).names)
        for prm in given:
            if prm.name in self.schema or prm.name in own or prm.name.startswith("qos_overrides."):
                continue
            if prm.name not in known:
                raise ParameterError(f"node {self.get_name()}: unknown parameter '{prm.name}'"
                                     + did_you_mean(prm.name, [s.name for s in known]))
            known[prm.name].validate(prm.value)

    # -- to override -----------------------------------------------------------------------
    def check_params(self, p: Mapping[str, Any]) -> None:
        """Whole-set validation of the values ``p`` would become; raise to refuse. No side effects."""

    def on_params_changed(self, old: Mapping[str, Any], changed: Mapping[str, Any]) -> None:
        """An accepted change (``self.p`` already holds it)."""

    # -- rclpy's three stages ---------------------------------------------------------------
    def _coerce(self, params: Sequence[Parameter]) -> list[Parameter]:
        """Pre-set: give a value the declared type when the schema reads it so."""
        out = []
        for prm in params:
            spec = self.schema.specs.get(prm.name)
            if spec is not None and prm.type_ != Parameter.Type.NOT_SET and prm.type_.value != _ROS_TYPE[spec.type]:
                value = _coerced(spec, prm.value)
                if value is not None:
                    prm = Parameter(prm.name, Parameter.Type(_ROS_TYPE[spec.type]), value)
            out.append(prm)
        return out

    def _merged(self, params: Sequence[Parameter]) -> tuple[dict[str, Any], dict[str, Any]]:
        """``(the values self.p would become, the changed ones)``; raises ParameterError."""
        changed = {prm.name: self.schema[prm.name].validate(prm.value) for prm in params if prm.name in self.schema}
        return {**self.p, **changed}, changed

    def _validate(self, params: Sequence[Parameter]) -> SetParametersResult:
        """On-set: validate only."""
        try:
            new, changed = self._merged(params)
            self.check_params(new)
        except ParameterError as e:
            return SetParametersResult(successful=False, reason=str(e))
        except REFUSALS as e:
            reason = str(e)
            names = [prm.name for prm in params]
            if not any(n in reason for n in names):
                values = ", ".join(repr(prm.value) for prm in params)
                reason = f"rejected {', '.join(names)} = {values}: {reason}"
            return SetParametersResult(successful=False, reason=reason)
        return SetParametersResult(successful=True)

    def _apply(self, params: Sequence[Parameter]) -> None:
        """Post-set: the values are accepted; make them this node's."""
        new, changed = self._merged(params)
        if not changed:
            return
        old, self.p = self.p, new
        self.unapplied.update({prm.name: prm for prm in params if prm.name in changed})
        self.on_params_changed(old, changed)

    def take_effect(self, ns: int) -> None:
        """The accepted changes act from the step stamped ``ns``: say so on ``hfv/applied``, the
        values with that stamp (what a bag's retunes give as their time). Called by the node at
        the step it applies them."""
        if not self.unapplied:
            return
        ev = ParameterEvent(node=self.get_fully_qualified_name(),
                            changed_parameters=[prm.to_parameter_msg() for prm in self.unapplied.values()])
        set_stamp(ev.stamp, ns)
        self.unapplied = {}
        self._pub_applied.publish(ev)


def _coerced(spec: ParamSpec, value: Any) -> Any:
    """``value`` in the declared type when it only differs in form (None otherwise): an integer
    for a double, an integral double for an integer, numbers for a double array (a scalar fills
    every element). Ranges are not checked here: rclpy and the on-set callback do that."""
    number = (int, float)
    if isinstance(value, bool):
        return None
    if spec.type == "double" and isinstance(value, int):
        return float(value)
    if spec.type == "integer" and isinstance(value, float) and value.is_integer():
        return int(value)
    if spec.type == "double_array":
        if isinstance(value, number) and spec.length:
            return [float(value)] * spec.length
        if isinstance(value, (list, tuple)) and all(isinstance(v, number) and not isinstance(v, bool) for v in value):
            return [float(v) for v in value]
    return None
