"""The one declaration of the PID stage-holder parameters, and their validation.

Same mechanism as :mod:`flexhinge_control.damper_params` (both use
:mod:`flexhinge_runtime.params`).  The parameters are those of the runtime
controller

``C(s) = kp (1 + wi / s) (1 + s / wz) / (1 + s / wp) wr^2 / (s^2 + 2 zr wr s + wr^2)``

(``wi = 2 pi integrator_hz``, ``wz, wp`` the lead zero and pole, ``wr`` and
``zr`` the roll-off), plus the setpoint conditioning and the output limits.
:func:`flexhinge_control.pid.design_pid` computes them from a plant model
(:meth:`~flexhinge_control.pid.PidDesign.to_params`); a node may also let users
set them directly.  Units of ``kp`` and of the limits are those of the stage
(N m/rad and N m for the nominal stage, N/m and N for the shaker).

Rules beyond the single ranges: every frequency below Nyquist,
``lead_zero_hz <= lead_pole_hz`` (a lead, or none when equal), and
``output_min < output_max``.  The integrator is mandatory (``integrator_hz >
0``): the holders must hold a setpoint without steady-state error, and the
bumpless parameter change re-initialises the integrator.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import asdict, dataclass
from typing import Any

from flexhinge_runtime.params import (
    ParameterError,
    ParamSpec,
    check_sample_rate,
    merge_against,
    spec_table,
    validate_against,
)

__all__ = [
    "PID_SPECS",
    "ParameterError",
    "PidSettings",
    "default_settings",
    "merge",
    "validate",
]

_SPECS: tuple[ParamSpec, ...] = (
    ParamSpec(
        "kp",
        float,
        1.0,
        "command/measurement",
        "proportional gain (loop gain at the crossover set by the design)",
        low=0.0,
        low_open=True,
    ),
    ParamSpec(
        "integrator_hz",
        float,
        0.5,
        "Hz",
        "integrator corner wi/(2 pi): C contains (1 + wi/s)",
        low=0.0,
        low_open=True,
    ),
    ParamSpec("lead_zero_hz", float, 1.7, "Hz", "lead zero frequency", low=0.0, low_open=True),
    ParamSpec(
        "lead_pole_hz",
        float,
        15.0,
        "Hz",
        "lead pole frequency (>= lead_zero_hz)",
        low=0.0,
        low_open=True,
    ),
    ParamSpec(
        "rolloff_hz",
        float,
        30.0,
        "Hz",
        "second-order roll-off frequency",
        low=0.0,
        low_open=True,
    ),
    ParamSpec(
        "rolloff_zeta",
        float,
        0.7,
        "",
        "second-order roll-off damping ratio",
        low=0.0,
        high=2.0,
        low_open=True,
    ),
    ParamSpec(
        "setpoint_filter_hz",
        float,
        2.0,
        "Hz",
        "corner of the critically damped "
        "second-order setpoint prefilter (no kick on setpoint steps); 0 = no prefilter",
        low=0.0,
    ),
    ParamSpec(
        "setpoint_rate_limit_per_s",
        float,
        0.0,
        "measurement/s",
        "maximum rate of the setpoint before the prefilter; 0 = unlimited",
        low=0.0,
    ),
    ParamSpec(
        "antiwindup_time_s",
        float,
        0.0,
        "s",
        "tracking time constant of the back-calculation anti-windup; 0 = automatic Ti = 1/wi",
        low=0.0,
        high=100.0,
    ),
    ParamSpec(
        "output_min",
        float,
        -1.0e6,
        "command",
        "lower limit of the command",
        low=-1.0e9,
        high=1.0e9,
    ),
    ParamSpec(
        "output_max",
        float,
        1.0e6,
        "command",
        "upper limit of the command",
        low=-1.0e9,
        high=1.0e9,
    ),
)

PID_SPECS: dict[str, ParamSpec] = spec_table(_SPECS)
"""Every PID parameter, by name, in declaration order."""

_FREQUENCIES = (
    "integrator_hz",
    "lead_zero_hz",
    "lead_pole_hz",
    "rolloff_hz",
    "setpoint_filter_hz",
)


@dataclass(frozen=True)
class PidSettings:
    """A complete, validated PID parameter set (immutable).

    Build it with :func:`validate` or :func:`merge`; ``sample_rate_hz`` is
    the rate it was validated for.
    """

    kp: float
    integrator_hz: float
    lead_zero_hz: float
    lead_pole_hz: float
    rolloff_hz: float
    rolloff_zeta: float
    setpoint_filter_hz: float
    setpoint_rate_limit_per_s: float
    antiwindup_time_s: float
    output_min: float
    output_max: float
    sample_rate_hz: float

    @property
    def prewarp_hz(self) -> float:
        """Tustin pre-warping frequency: the lead centre ``sqrt(fz fp)`` (the crossover)."""
        return math.sqrt(self.lead_zero_hz * self.lead_pole_hz)

    @property
    def effective_antiwindup_time_s(self) -> float:
        """Back-calculation time constant; automatic value ``Ti = 1 / wi`` if 0.

        ``Ti`` is the upper end of the usual range ``Td < Tt < Ti``: on the
        nominal-stage test plant with the command limited to 1.6 times the
        holding torque, ``Tt = Ti`` gives no overshoot and 0.85 s 2 %
        settling for a 5 Hz crossover, ``sqrt(Ti Td)`` 1.17 s (the integrator
        is dragged below the holding torque while saturated and then creeps
        back), no anti-windup 8 % overshoot.
        """
        if self.antiwindup_time_s > 0.0:
            return self.antiwindup_time_s
        return 1.0 / (2.0 * math.pi * self.integrator_hz)

    def as_params(self) -> dict[str, Any]:
        """Return the declared parameters as a plain dict (no ``sample_rate_hz``)."""
        values = asdict(self)
        del values["sample_rate_hz"]
        return values


def _cross_check(values: dict[str, Any], sample_rate_hz: float) -> None:
    """Rules between parameters; raise ``ParameterError`` on the first broken one."""
    nyquist = sample_rate_hz / 2.0
    for name in _FREQUENCIES:
        if values[name] >= nyquist:
            raise ParameterError(
                name,
                f"{name} must be below the Nyquist frequency {nyquist:g} Hz "
                f"({sample_rate_hz:g} Hz sampling), got {values[name]:g}",
            )
    if values["lead_zero_hz"] > values["lead_pole_hz"]:
        raise ParameterError(
            "lead_zero_hz",
            f"lead_zero_hz must not exceed lead_pole_hz = {values['lead_pole_hz']:g}, "
            f"got {values['lead_zero_hz']:g}",
        )
    if not values["output_min"] < values["output_max"]:
        raise ParameterError(
            "output_min",
            f"output_min must be below output_max, got {values['output_min']:g} >= "
            f"{values['output_max']:g}",
        )


def validate(params: Mapping[str, Any], sample_rate_hz: float) -> PidSettings:
    """Validate a complete PID parameter request.

    Parameters
    ----------
    params : mapping of str to Any
        Requested values; missing names take their defaults.
    sample_rate_hz : float
        Sample rate of the controller.

    Returns
    -------
    PidSettings
        The validated settings.

    Raises
    ------
    ParameterError
        Unknown name, wrong type, out of range or inconsistent combination.
    """
    fs = check_sample_rate(sample_rate_hz)
    values = validate_against(PID_SPECS, params)
    _cross_check(values, fs)
    return PidSettings(**values, sample_rate_hz=fs)


def merge(
    current: PidSettings,
    changes: Mapping[str, Any],
    sample_rate_hz: float | None = None,
) -> PidSettings:
    """Apply a partial update, validated as a whole (all or nothing).

    Parameters
    ----------
    current : PidSettings
        Current settings; never modified.
    changes : mapping of str to Any
        Requested changes.
    sample_rate_hz : float, optional
        Sample rate; defaults to ``current.sample_rate_hz``.

    Returns
    -------
    PidSettings
        The new settings.

    Raises
    ------
    ParameterError
        As :func:`validate`.
    """
    fs = check_sample_rate(current.sample_rate_hz if sample_rate_hz is None else sample_rate_hz)
    values = merge_against(PID_SPECS, current.as_params(), changes)
    _cross_check(values, fs)
    return PidSettings(**values, sample_rate_hz=fs)


def default_settings(sample_rate_hz: float) -> PidSettings:
    """Return the declared defaults for a sample rate.

    Parameters
    ----------
    sample_rate_hz : float
        Sample rate in Hz.

    Returns
    -------
    PidSettings
        All parameters at their defaults.
    """
    return validate({}, sample_rate_hz)
