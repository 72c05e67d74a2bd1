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

from collections.abc import Callable, Iterable, Mapping
from typing import Any

from rcl_interfaces.msg import ParameterDescriptor, ParameterType, SetParametersResult
from rclpy.node import Node
from rclpy.parameter import Parameter

from flexhinge_runtime.params import ParameterError, ParamSpec

_ROS_TYPE = {
    "double": ParameterType.PARAMETER_DOUBLE,
    "integer": ParameterType.PARAMETER_INTEGER,
    "string": ParameterType.PARAMETER_STRING,
    "bool": ParameterType.PARAMETER_BOOL,
}
# Declared by rclpy itself on every node; passed through untouched.
_RCLPY_OWN = frozenset({"use_sim_time", "start_type_description_service"})


def descriptor_for(spec: ParamSpec, read_only: bool = False) -> ParameterDescriptor:
    """ROS descriptor of one declaration: type, description with unit and range.

    Types are dynamic on the ROS side so that every request reaches the validator, which gives
    one clear message naming the parameter and its allowed values for any wrong type or value.
    """
    return ParameterDescriptor(
        name=spec.name,
        type=_ROS_TYPE[spec.ros_type],
        description=spec.describe(),
        additional_constraints=f"allowed: {spec.range_text()}",
        read_only=read_only,
        dynamic_typing=True,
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
        for spec in self._specs.values():
            node.declare_parameter(
                spec.name, spec.default, descriptor_for(spec, spec.name in self._read_only)
            )
        self.values = {name: node.get_parameter(name).value for name in self._specs}
        self.values = {n: self._coerce(n, v) for n, v in self.values.items()}
        self.settings = validate(dict(self.values))
        apply(self.settings)
        node.add_pre_set_parameters_callback(self._coerce_integers)
        node.add_on_set_parameters_callback(self._check)
        node.add_post_set_parameters_callback(self._commit)

    def _coerce(self, name: str, value: Any) -> Any:
        spec = self._specs.get(name)
        if (
            spec is not None
            and spec.type is float
            and isinstance(value, int)
            and not isinstance(value, bool)
        ):
            return float(value)
        return value

    def _coerce_integers(self, parameters: list[Parameter]) -> list[Parameter]:
        # `ros2 param set /node gain 1` sends an integer: store it as the declared double.
        out = []
        for p in parameters:
            spec = self._specs.get(p.name)
            if spec is not None and spec.type is float and p.type_ == Parameter.Type.INTEGER:
                p = Parameter(p.name, Parameter.Type.DOUBLE, float(p.value))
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
