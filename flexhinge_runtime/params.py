"""Declaration and validation of controller parameters.

One small mechanism shared by every controller core: each parameter is
declared once as a :class:`ParamSpec` (name, type, default, allowed range,
unit, description), and requests are checked with :func:`validate_against`
(complete sets) or :func:`merge_against` (partial updates, validated as a
whole).  Cross-parameter rules (e.g. a lower limit below an upper limit, a
frequency below Nyquist) are left to the module that owns the parameters;
it raises :class:`ParameterError` as well, so callers handle one exception
type.

Type rules follow what ROS 2 parameter clients send:

* a ``float`` parameter accepts any real number *except* ``bool`` (``True``
  is not a number here), so ``ros2 param set /node gain 1`` (an integer)
  is accepted and stored as ``1.0``; NaN is always rejected;
* an ``int`` parameter accepts integers (not ``bool``, not ``2.0``);
* a ``str`` parameter accepts ``str``; a ``bool`` parameter ``bool``.

Values as people type them are converted once, here, for every entry point
(``-p``, ``--params-file``, ``ros2 param set/load``, ``flexhinge-param``), by
:meth:`ParamSpec.convert`:

* YAML 1.1, which the ROS tools use, reads ``off``/``no``/``false`` as
  ``False`` and ``on``/``yes``/``true`` as ``True``; a ``str`` parameter whose
  choices contain one of those words takes the boolean as that word
  (``law:=off`` is the law ``'off'``);
* YAML 1.1 reads ``1e3`` (no dot) as a string; a ``float`` parameter takes a
  string that is a decimal number (``'1e3'`` -> ``1000.0``) and an ``int``
  parameter one that is a decimal integer (``'42'`` -> ``42``).

Nothing here imports rclpy; the node modules turn a :class:`ParamSpec` into
a ``ParameterDescriptor`` themselves (:attr:`ParamSpec.ros_type`,
:meth:`ParamSpec.describe`).
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

__all__ = [
    "ParamSpec",
    "ParameterError",
    "check_sample_rate",
    "check_value",
    "convert_value",
    "merge_against",
    "spec_table",
    "validate_against",
]


class ParameterError(ValueError):
    """A parameter request was rejected.

    Parameters
    ----------
    name : str
        Name of the offending parameter (or of the first one of an
        inconsistent combination).
    reason : str
        Human-readable reason, already naming the parameter and the allowed
        range or rule; it is also the exception message.

    Attributes
    ----------
    name : str
        See above.
    reason : str
        See above.
    """

    def __init__(self, name: str, reason: str) -> None:
        super().__init__(reason)
        self.name = name
        self.reason = reason


_TYPE_WORDS = {float: "a number", int: "an integer", str: "a string", bool: "a boolean"}
_ROS_TYPES = {float: "double", int: "integer", str: "string", bool: "bool"}


def _fmt(value: float, integer: bool = False) -> str:
    """Format a range bound compactly (``1``, ``0.5``, ``inf``); an integer bound exactly."""
    if math.isinf(value):
        return "inf" if value > 0 else "-inf"
    if integer:
        return str(int(value))
    return f"{value:g}"


@dataclass(frozen=True)
class ParamSpec:
    """Declaration of one parameter.

    Parameters
    ----------
    name : str
        Parameter name as seen by users (ROS parameter name).
    type : type
        One of ``float``, ``int``, ``str``, ``bool``.
    default : Any
        Default value; must itself pass :meth:`check`.
    unit : str
        Unit of the value (``""`` if dimensionless or not numeric).
    description : str
        One-line description for users.
    low, high : float, optional
        Bounds of the allowed range for numeric parameters (``-inf``/``inf``
        for unbounded).
    low_open, high_open : bool, optional
        Whether the bound itself is excluded.  Default: both included.
    choices : tuple of str, optional
        Allowed values of a string parameter.
    note : str, optional
        Extra explanation appended to range errors (e.g. *why* the bound).
    finite : bool, optional
        Reject infinite values of a ``float`` parameter (default ``True``;
        NaN is always rejected).
    """

    name: str
    type: type
    default: Any
    unit: str
    description: str
    low: float = -math.inf
    high: float = math.inf
    low_open: bool = False
    high_open: bool = False
    choices: tuple[str, ...] | None = None
    note: str = ""
    finite: bool = True

    def __post_init__(self) -> None:
        """Reject a malformed declaration early (programming error)."""
        if self.type not in _TYPE_WORDS:
            raise TypeError(f"unsupported parameter type {self.type!r} for {self.name}")
        if self.choices is not None and self.type is not str:
            raise TypeError(f"choices only apply to str parameters ({self.name})")
        self.check(self.default)

    @property
    def ros_type(self) -> str:
        """ROS 2 parameter type name: ``double``, ``integer``, ``string``, ``bool``."""
        return _ROS_TYPES[self.type]

    def range_text(self) -> str:
        """Return the allowed values as text, e.g. ``(0, 1]`` or ``one of 'a', 'b'``."""
        if self.choices is not None:
            return "one of " + ", ".join(repr(c) for c in self.choices)
        if self.type in (float, int):
            left = "(" if self.low_open or math.isinf(self.low) else "["
            right = ")" if self.high_open or math.isinf(self.high) else "]"
            integer = self.type is int
            return f"{left}{_fmt(self.low, integer)}, {_fmt(self.high, integer)}{right}"
        return _TYPE_WORDS[self.type]

    def describe(self) -> str:
        """Return a one-line description with unit and range (for descriptors, help)."""
        unit = f" [{self.unit}]" if self.unit else ""
        return f"{self.description}{unit}; allowed: {self.range_text()}; default: {self.default!r}"

    def check(self, value: Any) -> Any:
        """Check one value against this declaration.

        Parameters
        ----------
        value : Any
            Requested value.

        Returns
        -------
        Any
            The value converted to the declared type (an integer given for
            a ``float`` parameter becomes a ``float``).

        Raises
        ------
        ParameterError
            Wrong type, not finite where required, outside the range, or not
            one of the choices.  The message names the parameter and the
            allowed values.
        """
        return check_value(self, value)

    def convert(self, value: Any) -> Any:
        """Convert a value as typed by a person to the declared type, without range checks.

        Parameters
        ----------
        value : Any
            Requested value (as a YAML 1.1 reader hands it over).

        Returns
        -------
        Any
            The converted value, or ``value`` unchanged if it has no reading of the declared
            type (:meth:`check` then rejects it with the reason).
        """
        return convert_value(self, value)


# Booleans as YAML 1.1 spells them: a string parameter with one of these words among its choices
# takes the boolean as that word.
_BOOL_WORDS = {False: ("off", "false", "no"), True: ("on", "true", "yes")}


def _is_bool(value: Any) -> bool:
    return isinstance(value, (bool, np.bool_))


def convert_value(spec: ParamSpec, value: Any) -> Any:
    """Convert ``value`` to the type of ``spec`` where a person meant it so.

    See :meth:`ParamSpec.convert` and the module docstring for the rules.

    Parameters
    ----------
    spec : ParamSpec
        The declaration.
    value : Any
        Requested value.

    Returns
    -------
    Any
        The converted value, or ``value`` itself if no conversion applies.
    """
    if spec.type is str and _is_bool(value) and spec.choices is not None:
        word = next((w for w in _BOOL_WORDS[bool(value)] if w in spec.choices), None)
        return value if word is None else word
    if isinstance(value, str) and spec.type in (float, int):
        try:
            return spec.type(value.strip())
        except (ValueError, OverflowError):
            return value
    return value


def _type_error(spec: ParamSpec, value: Any) -> ParameterError:
    """Build the error for a value of the wrong type."""
    return ParameterError(
        spec.name,
        f"{spec.name} must be {_TYPE_WORDS[spec.type]} ({spec.range_text()}), "
        f"got {type(value).__name__} {value!r:.60}",
    )


def check_value(spec: ParamSpec, value: Any) -> Any:
    """Check and convert ``value`` for ``spec`` (see :meth:`ParamSpec.check`).

    Parameters
    ----------
    spec : ParamSpec
        The declaration.
    value : Any
        Requested value.

    Returns
    -------
    Any
        The converted value.

    Raises
    ------
    ParameterError
        If the value is not acceptable.
    """
    value = convert_value(spec, value)
    is_bool = _is_bool(value)
    if spec.type is bool:
        if not is_bool:
            raise _type_error(spec, value)
        return bool(value)
    if spec.type is str:
        if not isinstance(value, str):
            raise _type_error(spec, value)
        if spec.choices is not None and value not in spec.choices:
            raise ParameterError(
                spec.name, f"{spec.name} must be {spec.range_text()}, got {value!r:.60}"
            )
        return str(value)
    if is_bool:
        raise _type_error(spec, value)
    if spec.type is int:
        if not isinstance(value, numbers.Integral):
            raise _type_error(spec, value)
        converted: float | int = int(value)
    else:
        if not isinstance(value, numbers.Real):
            raise _type_error(spec, value)
        try:
            converted = float(value)
        except (OverflowError, ValueError, TypeError):
            raise _type_error(spec, value) from None
        if math.isnan(converted) or (spec.finite and math.isinf(converted)):
            raise ParameterError(
                spec.name,
                f"{spec.name} must be a finite number in {spec.range_text()}, got {converted}",
            )
    too_low = converted < spec.low or (spec.low_open and converted == spec.low)
    too_high = converted > spec.high or (spec.high_open and converted == spec.high)
    if too_low or too_high:
        note = f" ({spec.note})" if spec.note else ""
        raise ParameterError(
            spec.name,
            f"{spec.name} must be in {spec.range_text()}, got {converted:g}{note}",
        )
    return converted


def spec_table(specs: Iterable[ParamSpec]) -> dict[str, ParamSpec]:
    """Index declarations by name, rejecting duplicates.

    Parameters
    ----------
    specs : iterable of ParamSpec
        The declarations of one controller.

    Returns
    -------
    dict of str to ParamSpec
        Declarations in declaration order.
    """
    table: dict[str, ParamSpec] = {}
    for spec in specs:
        if spec.name in table:
            raise ValueError(f"parameter {spec.name} declared twice")
        table[spec.name] = spec
    return table


def validate_against(specs: Mapping[str, ParamSpec], values: Mapping[str, Any]) -> dict[str, Any]:
    """Validate a request against declarations, filling in defaults.

    Parameters
    ----------
    specs : mapping of str to ParamSpec
        Declarations (see :func:`spec_table`).
    values : mapping of str to Any
        Requested values; missing names take their defaults.

    Returns
    -------
    dict of str to Any
        Every declared parameter, in declaration order, converted to its
        declared type.

    Raises
    ------
    ParameterError
        For the first unknown name (checked first), then the first bad value
        in declaration order.
    """
    if not isinstance(values, Mapping):
        raise ParameterError(
            "<request>",
            f"parameters must be a mapping of names to values, got {type(values).__name__}",
        )
    for name in values:
        if not isinstance(name, str) or name not in specs:
            known = ", ".join(specs)
            raise ParameterError(
                str(name), f"unknown parameter {name!r:.60}; known parameters: {known}"
            )
    out: dict[str, Any] = {}
    for name, spec in specs.items():
        out[name] = spec.check(values[name]) if name in values else spec.default
    return out


def merge_against(
    specs: Mapping[str, ParamSpec],
    current: Mapping[str, Any],
    changes: Mapping[str, Any],
) -> dict[str, Any]:
    """Apply a partial update to a complete parameter set, validated as a whole.

    Parameters
    ----------
    specs : mapping of str to ParamSpec
        Declarations.
    current : mapping of str to Any
        Current complete, valid parameter set (not modified).
    changes : mapping of str to Any
        Requested changes.

    Returns
    -------
    dict of str to Any
        The new complete set.  ``current`` is never modified, so on error
        nothing has changed (all-or-nothing).

    Raises
    ------
    ParameterError
        As :func:`validate_against`.
    """
    if not isinstance(changes, Mapping):
        raise ParameterError(
            "<request>",
            f"changes must be a mapping of names to values, got {type(changes).__name__}",
        )
    return validate_against(specs, {**current, **changes})


def check_sample_rate(sample_rate_hz: Any) -> float:
    """Check a sample rate given to a validator.

    Parameters
    ----------
    sample_rate_hz : Any
        Sample rate in Hz.

    Returns
    -------
    float
        The rate as a float.

    Raises
    ------
    ValueError
        If it is not a positive finite number (a programming error, not a
        user request, hence not :class:`ParameterError`).
    """
    if (
        isinstance(sample_rate_hz, bool)
        or not isinstance(sample_rate_hz, numbers.Real)
        or not math.isfinite(sample_rate_hz)
        or sample_rate_hz <= 0
    ):
        raise ValueError(f"sample_rate_hz must be a positive number, got {sample_rate_hz!r}")
    return float(sample_rate_hz)
