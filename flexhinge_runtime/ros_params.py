"""ROS side of the parameter mechanism: declare `ParamSpec` lists on a node, validate live changes.

Each node declares its parameters from the one declaration list of its core (`ParamSpec`), so the
descriptions, units and ranges users see in ``flexhinge-param`` / ``ros2 param describe`` are the
same the validator enforces.  A change request, one parameter or several in one
``set_parameters_atomically`` call, is validated as a whole by the core's own function; if it is
rejected the reason goes back to the caller and nothing changes.  Accepted changes are handed to
the node in rclpy's post-set callback, i.e. in the executor thread between two sample callbacks:
they apply atomically between two samples.
"""

from __future__ import annotations

import math
import sys
from collections.abc import Callable, Iterable, Mapping
from typing import Any

from rcl_interfaces.msg import (
    FloatingPointRange,
    IntegerRange,
    ParameterDescriptor,
    ParameterType,
    SetParametersResult,
)
from rclpy.node import Node
from rclpy.parameter import Parameter

from flexhinge_runtime.params import ParameterError, ParamSpec

_ROS_TYPE = {
    "double": ParameterType.PARAMETER_DOUBLE,
    "integer": ParameterType.PARAMETER_INTEGER,
    "string": ParameterType.PARAMETER_STRING,
    "bool": ParameterType.PARAMETER_BOOL,
}
USE_SIM_TIME = "use_sim_time"
# Declared by rclpy itself on every node; passed through untouched.
_RCLPY_OWN = frozenset({USE_SIM_TIME, "start_type_description_service"})


# The largest magnitudes a ROS range can carry: an unbounded end of a declaration is declared
# as one of these (ROS ranges have no infinite end) and said so in the description.
_FLOAT_MAX = sys.float_info.max
_INT64_MIN, _INT64_MAX = -(2**63), 2**63 - 1


def _range_note(spec: ParamSpec) -> str:
    """What the declared ROS range cannot say and the node checks itself ("" if nothing)."""
    notes = []
    if spec.low_open and math.isfinite(spec.low):
        notes.append(f"{_fmt_bound(spec.low)} itself is excluded")
    if spec.high_open and math.isfinite(spec.high):
        notes.append(f"{_fmt_bound(spec.high)} itself is excluded")
    if math.isinf(spec.low) or math.isinf(spec.high):
        notes.append("the range is open-ended (declared up to the largest representable value)")
    if not notes:
        return ""
    return "; checked by the node, not by the declared range: " + ", ".join(notes)


def _fmt_bound(value: float) -> str:
    return f"{value:g}"


def _ros_range(spec: ParamSpec) -> dict[str, list]:
    """``floating_point_range`` / ``integer_range`` of a numeric declaration (empty otherwise)."""
    if spec.type is float:
        low = max(spec.low, -_FLOAT_MAX)
        high = min(spec.high, _FLOAT_MAX)
        return {"floating_point_range": [FloatingPointRange(from_value=low, to_value=high)]}
    if spec.type is int:
        low = _INT64_MIN if math.isinf(spec.low) else max(math.ceil(spec.low), _INT64_MIN)
        high = _INT64_MAX if math.isinf(spec.high) else min(math.floor(spec.high), _INT64_MAX)
        return {"integer_range": [IntegerRange(from_value=low, to_value=high, step=1)]}
    return {}


def descriptor_for(spec: ParamSpec, read_only: bool = False) -> ParameterDescriptor:
    """ROS descriptor of one declaration: type, range, read-only flag, description with unit.

    Numeric declarations carry their bounds as ``floating_point_range`` / ``integer_range`` (so
    ``ros2 param describe``, rqt_reconfigure and Foxglove show them; ROS enforces them, inclusive).
    What a ROS range cannot express, an excluded end or an unbounded one, the node's validator
    checks, and the description says so.  Types are dynamic on the ROS side so that every request
    reaches the validator (after `ParamSpec.convert`), which gives one clear message naming the
    parameter and its allowed values for any wrong type or value.
    """
    return ParameterDescriptor(
        name=spec.name,
        type=_ROS_TYPE[spec.ros_type],
        description=spec.describe() + _range_note(spec),
        additional_constraints=f"allowed: {spec.range_text()}",
        read_only=read_only,
        dynamic_typing=True,
        **_ros_range(spec),
    )


def use_sim_time_descriptor(lockstep: bool) -> ParameterDescriptor:
    """Descriptor of rclpy's ``use_sim_time`` on a node with a ``time_mode`` parameter."""
    return ParameterDescriptor(
        name=USE_SIM_TIME,
        type=ParameterType.PARAMETER_BOOL,
        description=(
            "follow /clock instead of the wall clock; default: true when time_mode is lockstep "
            f"(the plant publishes /clock), false in realtime; here {str(lockstep).lower()} "
            "unless given with -p / --params-file"
        ),
    )


class ParameterBinding:
    """Parameters of one node, bound to the validator and the apply function of its core.

    Parameters
    ----------
    node : rclpy.node.Node
        The node that owns the parameters.  Create it with
        ``allow_undeclared_parameters=True``: a request naming an unknown parameter then reaches
        the binding, which rejects it with the list of known names (rclpy's own rejection of an
        undeclared name says neither which name nor which ones exist).
    specs : iterable of ParamSpec
        The one declaration list of the node.
    validate : callable
        ``validate(values: dict) -> settings``: validates a COMPLETE set of values (every declared
        name) and returns whatever the core applies; raises `ParameterError`.
    apply : callable
        ``apply(settings)``: called once at start-up and after every accepted change.
    read_only : iterable of str
        Names that may only be set at start-up (``-p`` / ``--params-file``).

    Raises
    ------
    ParameterError
        At construction, if the start-up values (overrides) are not valid.
    """

    def __init__(
        self,
        node: Node,
        specs: Iterable[ParamSpec],
        validate: Callable[[dict[str, Any]], Any],
        apply: Callable[[Any], None],
        read_only: Iterable[str] = (),
    ) -> None:
        self._node = node
        self._specs = {s.name: s for s in specs}
        self._validate = validate
        self._apply = apply
        self._read_only = frozenset(read_only)
        self._pending: Any = None
        unknown = sorted(set(node._parameter_overrides) - set(self._specs) - _RCLPY_OWN)
        if unknown:
            raise ParameterError(
                unknown[0],
                f"node {node.get_name()}: unknown parameter(s) {', '.join(unknown)} given at "
                f"start-up (-p / --params-file); known parameters: {', '.join(self._specs)}",
            )
        self.values = {name: self._declare(spec) for name, spec in self._specs.items()}
        self.settings = validate(dict(self.values))
        self._declare_use_sim_time()
        apply(self.settings)
        node.add_pre_set_parameters_callback(self._convert_requests)
        node.add_on_set_parameters_callback(self._check)
        node.add_post_set_parameters_callback(self._commit)

    def _convert(self, name: str, value: Any) -> Any:
        """A value as typed (``law:=off``, ``gm:=1e3``, ``gain:=1``) in the declared type."""
        spec = self._specs.get(name)
        if spec is None:
            return value
        value = spec.convert(value)
        if spec.type is float and isinstance(value, int) and not isinstance(value, bool):
            return float(value)
        return value

    def _declare(self, spec: ParamSpec) -> Any:
        """Declare one parameter with its start-up value converted to the declared type.

        The start-up value (``-p`` / ``--params-file``, read by rcl's YAML parser) is taken by a
        first, unconstrained declaration; the parameter is then declared again with its full
        descriptor (range, read-only) and the converted value, so that the stored value has the
        declared type (``law:=off`` is stored as the string ``'off'``, not as YAML's ``False``)
        and an invalid value is refused by the validator's message, not by an rclpy exception.
        """
        node = self._node
        loose = ParameterDescriptor(name=spec.name, dynamic_typing=True)
        raw = node.declare_parameter(spec.name, spec.default, loose).value
        node.undeclare_parameter(spec.name)
        value = spec.check(self._convert(spec.name, raw))
        node.declare_parameter(
            spec.name,
            value,
            descriptor_for(spec, spec.name in self._read_only),
            ignore_override=True,
        )
        return value

    def _declare_use_sim_time(self) -> None:
        """In lockstep a node follows ``/clock`` by default: ``use_sim_time`` defaults to true.

        rclpy declares ``use_sim_time`` (default false) when it creates the node; it is declared
        again here with the default of the node's ``time_mode``, so an explicit ``-p`` /
        ``--params-file`` value still wins.  Nodes without ``time_mode`` are left alone.
        """
        if "time_mode" not in self.values:
            return
        lockstep = self.values["time_mode"] == "lockstep"
        node = self._node
        node.undeclare_parameter(USE_SIM_TIME)
        node.declare_parameter(USE_SIM_TIME, lockstep, use_sim_time_descriptor(lockstep))

    def _convert_requests(self, parameters: list[Parameter]) -> list[Parameter]:
        # Runs before rclpy checks types and ranges: `ros2 param set /damper_a law off` (YAML:
        # False), `gm 1e3` (YAML: a string) and `gain 1` (an integer) arrive in the declared type.
        out = []
        for p in parameters:
            value = self._convert(p.name, p.value)
            if type(value) is not type(p.value):
                p = Parameter(p.name, value=value)
            out.append(p)
        return out

    def _check(self, parameters: list[Parameter]) -> SetParametersResult:
        changes: dict[str, Any] = {}
        for p in parameters:
            if p.name in _RCLPY_OWN:
                continue
            if p.name not in self._specs:
                known = ", ".join(self._specs)
                return _rejected(f"unknown parameter {p.name!r}; known parameters: {known}")
            if p.name in self._read_only:
                return _rejected(f"{p.name} can only be set at start-up (-p / --params-file)")
            if p.type_ == Parameter.Type.NOT_SET:
                return _rejected(f"{p.name} cannot be deleted")
            changes[p.name] = p.value
        if not changes:
            self._pending = None
            return SetParametersResult(successful=True)
        try:
            settings = self._validate({**self.values, **changes})
        except ParameterError as err:
            return _rejected(err.reason)
        self._pending = (changes, settings)
        return SetParametersResult(successful=True)

    def _commit(self, parameters: list[Parameter]) -> None:
        if self._pending is None:
            return
        changes, settings = self._pending
        self._pending = None
        self.values.update(changes)
        self.settings = settings
        self._apply(settings)

    def current(self) -> Mapping[str, Any]:
        """The accepted values, by name."""
        return dict(self.values)


def _rejected(reason: str) -> SetParametersResult:
    return SetParametersResult(successful=False, reason=reason)
