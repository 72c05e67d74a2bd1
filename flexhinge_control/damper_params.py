"""The one declaration of the damper parameters, and their validation.

A damper node (one per leafspring) declares exactly :data:`DAMPER_SPECS`.
Requests are validated with :func:`validate` (a complete set, missing names
take defaults) or :func:`merge` (a partial update validated as a whole: all
changes apply or none), both returning an immutable :class:`DamperSettings`
or raising :class:`~flexhinge_runtime.params.ParameterError` whose message
names the parameter and the allowed range.

Ranges, and why:

``law``
    ``'off'`` (default: a node never starts damping by itself), ``'ppf'``,
    ``'rfc'``, ``'rfc_lp'`` (RFC with a second-order roll-off,
    :mod:`flexhinge_control.resonant`).
``parameterisation``
    ``'normalised'`` (thesis eqs. 7-9, needs ``gm`` and ``omega_par_hz``)
    or ``'absolute'`` (``gain``, ``zeta_c``, ``omega_c_hz``).  The
    parameters of the other form are kept but ignored.
``gain_ratio``
    ``K / gm`` in (0, 1).  The thesis tunes in [0.3, 1]; anything in (0, 1)
    is allowed.  ``gm`` is the gain margin of the loop the damper closes, so
    ``gain_ratio >= 1`` is at or beyond it: for PPF it makes the DC loop
    gain ``K P(0) >= 1``, unstable by the negative-imaginary result, and for
    RFC it is unstable by definition of ``gm``.
``zeta_c``
    (0, 1].  Zero is an undamped oscillator (it rings forever and is
    unbounded for an input at ``wc``); above 1 the poles are real and the
    law stops being resonant (no sharp +-90 deg point at ``wc``); the thesis
    window is [0.01, 0.5].
``freq_ratio``
    ``omega_c / omega_par`` in [0.1, 10]; the thesis window is [1, 3] and
    its variations 1.05-1.58.  Outside [0.1, 10] the controller resonance is
    so far from the mode that it only adds spillover.  ``freq_ratio *
    omega_par_hz`` must also be below Nyquist.
``gm``
    Linear (not dB) gain margin of the voltage-to-voltage loop, V/V, >= 0;
    0 means "not set" and is refused when a normalised law is engaged.
``omega_par_hz``
    Parasitic mode frequency, Hz, >= 0; 0 means "not set" (as ``gm``).
``gain``
    Absolute ``K``, V/V, > 0.  If ``gm`` is set, ``gain / gm`` must be below
    1 (same reason as ``gain_ratio``).
``omega_c_hz``
    Absolute controller frequency, Hz, > 0 and below Nyquist (the Tustin
    pre-warp ``tan(wc T / 2)`` is infinite at Nyquist).
``lp_ratio``
    Roll-off corner of ``rfc_lp``, normalised like ``freq_ratio``:
    ``omega_lp / omega_par`` in [1, 40] (default
    :data:`~flexhinge_control.resonant.DEFAULT_LP_RATIO`, two octaves above
    the mode); ``lp_ratio * omega_par_hz`` must be below Nyquist.
``omega_lp_hz``
    Absolute roll-off corner of ``rfc_lp``, Hz, > 0 and below Nyquist
    (default 200 Hz).
``output_min_v``, ``output_max_v``
    Piezo amplifier range, V, in [-10000, 10000], min < max; default
    -500..+1500 V.
``transition_s``
    Crossfade time of a bumpless change, s, in [0, 1]; default 0.02 s (40
    samples at 2 kHz).  0 switches hard.
``schedule``
    Path of a deflection schedule (a table of ``omega_par(theta)`` and
    ``gm(theta)``, see :mod:`flexhinge_control.schedule`); ``""`` (default)
    = not scheduled.  With a schedule, ``omega_par_hz`` and ``gm`` follow the
    measured stage angle (normalised parameterisation only).
``schedule_rate_per_s``
    Largest relative rate of change of the scheduled ``omega_par_hz`` and
    ``gm``, 1/s, in (0, 100]; default 2 (the full stroke, 56 -> 30 Hz, in
    0.3 s: faster than the nominal stage moves).
``schedule_period_s``
    Time between two scheduled updates, s, in [0.0005, 1]; default 0.02 s
    (one crossfade: at most two laws run at once).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import asdict, dataclass
from typing import Any

from flexhinge_control.resonant import (
    DEFAULT_LP_RATIO,
    LAWS,
    ROLLED_OFF_LAWS,
    to_absolute,
    to_normalised,
)
from flexhinge_runtime.params import (
    ParameterError,
    ParamSpec,
    check_sample_rate,
    merge_against,
    spec_table,
    validate_against,
)

__all__ = [
    "DAMPER_SPECS",
    "DamperSettings",
    "ParameterError",
    "convert",
    "default_settings",
    "merge",
    "validate",
]

PARAMETERISATIONS: tuple[str, ...] = ("normalised", "absolute")

_SPECS: tuple[ParamSpec, ...] = (
    ParamSpec(
        "law",
        str,
        "off",
        "",
        "damping law: off, positive position feedback or resonant feedback control",
        choices=LAWS,
    ),
    ParamSpec(
        "parameterisation",
        str,
        "normalised",
        "",
        "which parameter form is used: normalised (gain_ratio, zeta_c, freq_ratio with "
        "gm, omega_par_hz) or absolute (gain, zeta_c, omega_c_hz)",
        choices=PARAMETERISATIONS,
    ),
    ParamSpec(
        "gain_ratio",
        float,
        0.51,
        "",
        "normalised gain K/gm (thesis eq. 7)",
        low=0.0,
        high=1.0,
        low_open=True,
        high_open=True,
        note="K/gm >= 1 is at or beyond the loop's gain margin; for PPF the DC loop gain "
        "reaches 1, unstable by the negative-imaginary result",
    ),
    ParamSpec(
        "zeta_c",
        float,
        0.12,
        "",
        "controller damping ratio (thesis eqs. 1, 2, 8)",
        low=0.0,
        high=1.0,
        low_open=True,
        note="0 is an undamped oscillator, above 1 the law is no longer resonant",
    ),
    ParamSpec(
        "freq_ratio",
        float,
        1.30,
        "",
        "normalised frequency omega_c/omega_par (thesis eq. 9)",
        low=0.1,
        high=10.0,
    ),
    ParamSpec(
        "gm",
        float,
        0.0,
        "V/V",
        "linear gain margin of the leafspring's "
        "voltage-to-voltage loop that normalises the gain; 0 = not set",
        low=0.0,
    ),
    ParamSpec(
        "omega_par_hz",
        float,
        0.0,
        "Hz",
        "parasitic mode frequency that normalises the controller frequency; 0 = not set",
        low=0.0,
    ),
    ParamSpec("gain", float, 1.0, "V/V", "absolute controller gain K", low=0.0, low_open=True),
    ParamSpec(
        "omega_c_hz",
        float,
        50.0,
        "Hz",
        "absolute controller frequency (below Nyquist)",
        low=0.0,
        low_open=True,
    ),
    ParamSpec(
        "lp_ratio",
        float,
        DEFAULT_LP_RATIO,
        "",
        "roll-off corner of rfc_lp, normalised: omega_lp/omega_par",
        low=1.0,
        high=40.0,
    ),
    ParamSpec(
        "omega_lp_hz",
        float,
        200.0,
        "Hz",
        "absolute roll-off corner of rfc_lp (below Nyquist)",
        low=0.0,
        low_open=True,
    ),
    ParamSpec(
        "output_min_v",
        float,
        -500.0,
        "V",
        "lower limit of the actuator voltage (piezo amplifier range)",
        low=-10000.0,
        high=10000.0,
    ),
    ParamSpec(
        "output_max_v",
        float,
        1500.0,
        "V",
        "upper limit of the actuator voltage (piezo amplifier range)",
        low=-10000.0,
        high=10000.0,
    ),
    ParamSpec(
        "transition_s",
        float,
        0.02,
        "s",
        "crossfade time of a bumpless law or parameter change; 0 = hard switch",
        low=0.0,
        high=1.0,
    ),
    ParamSpec(
        "schedule",
        str,
        "",
        "",
        "deflection schedule file (omega_par_hz and gm follow the measured angle); '' = none",
    ),
    ParamSpec(
        "schedule_rate_per_s",
        float,
        2.0,
        "1/s",
        "largest relative rate of change of the scheduled omega_par_hz and gm",
        low=0.0,
        high=100.0,
        low_open=True,
    ),
    ParamSpec(
        "schedule_period_s",
        float,
        0.02,
        "s",
        "time between two scheduled parameter updates",
        low=0.0005,
        high=1.0,
    ),
)

DAMPER_SPECS: dict[str, ParamSpec] = spec_table(_SPECS)
"""Every damper parameter, by name, in declaration order."""


@dataclass(frozen=True)
class DamperSettings:
    """A complete, validated damper parameter set (immutable).

    Build it with :func:`validate` or :func:`merge`, not directly.  The
    declared parameters are the fields; ``sample_rate_hz`` is the rate it
    was validated for (Nyquist checks).  The law that actually runs is
    given by :attr:`effective_gain`, :attr:`zeta_c` and
    :attr:`effective_omega_c_hz`, whichever parameterisation is used.
    """

    law: str
    parameterisation: str
    gain_ratio: float
    zeta_c: float
    freq_ratio: float
    gm: float
    omega_par_hz: float
    gain: float
    omega_c_hz: float
    lp_ratio: float
    omega_lp_hz: float
    output_min_v: float
    output_max_v: float
    transition_s: float
    schedule: str
    schedule_rate_per_s: float
    schedule_period_s: float
    sample_rate_hz: float

    def effective_parameters(self) -> tuple[float, float, float]:
        """Absolute ``(K, zeta_c, omega_c_hz)`` the damper runs with (V/V, -, Hz).

        The normalised form is converted by
        :func:`flexhinge_control.resonant.to_absolute` (thesis eqs. 7-9).
        """
        if self.parameterisation == "normalised":
            return to_absolute(
                self.gain_ratio,
                self.zeta_c,
                self.freq_ratio,
                gm=self.gm,
                omega_par_hz=self.omega_par_hz,
            )
        return self.gain, self.zeta_c, self.omega_c_hz

    @property
    def effective_omega_lp_hz(self) -> float | None:
        """Roll-off corner the damper runs with (Hz); ``None`` for a law without roll-off."""
        if self.law not in ROLLED_OFF_LAWS:
            return None
        if self.parameterisation == "normalised":
            return to_absolute(
                self.gain_ratio,
                self.zeta_c,
                self.freq_ratio,
                gm=self.gm,
                omega_par_hz=self.omega_par_hz,
                lp_ratio=self.lp_ratio,
            )[3]
        return self.omega_lp_hz

    @property
    def effective_gain(self) -> float:
        """Absolute gain ``K`` the damper runs with (V/V)."""
        return self.effective_parameters()[0]

    @property
    def effective_omega_c_hz(self) -> float:
        """Absolute controller frequency the damper runs with (Hz)."""
        return self.effective_parameters()[2]

    def as_params(self) -> dict[str, Any]:
        """Return the declared parameters as a plain dict (no ``sample_rate_hz``)."""
        values = asdict(self)
        del values["sample_rate_hz"]
        return values


def _cross_check(values: dict[str, Any], sample_rate_hz: float) -> None:
    """Rules between parameters; raise ``ParameterError`` on the first broken one."""
    lo, hi = values["output_min_v"], values["output_max_v"]
    if not lo < hi:
        raise ParameterError(
            "output_min_v",
            f"output_min_v must be below output_max_v, got {lo:g} >= {hi:g}",
        )
    law = values["law"]
    if law == "off":
        return
    nyquist = sample_rate_hz / 2.0
    if values["parameterisation"] == "normalised":
        for name in ("gm", "omega_par_hz"):
            if values[name] <= 0.0:
                raise ParameterError(
                    name,
                    f"{name} must be set (> 0) to run law {law!r} with normalised parameters, "
                    f"got {values[name]:g}",
                )
        _, _, fc = to_absolute(
            1.0,
            values["zeta_c"],
            values["freq_ratio"],
            gm=values["gm"],
            omega_par_hz=values["omega_par_hz"],
        )
        if fc >= nyquist:
            raise ParameterError(
                "freq_ratio",
                f"freq_ratio * omega_par_hz must be below the Nyquist frequency {nyquist:g} Hz, "
                f"got {values['freq_ratio']:g} * {values['omega_par_hz']:g} = {fc:g} Hz",
            )
        if law in ROLLED_OFF_LAWS and values["lp_ratio"] * values["omega_par_hz"] >= nyquist:
            raise ParameterError(
                "lp_ratio",
                f"lp_ratio * omega_par_hz must be below the Nyquist frequency {nyquist:g} Hz, "
                f"got {values['lp_ratio']:g} * {values['omega_par_hz']:g} Hz",
            )
    else:
        if law in ROLLED_OFF_LAWS and values["omega_lp_hz"] >= nyquist:
            raise ParameterError(
                "omega_lp_hz",
                f"omega_lp_hz must be in (0, {nyquist:g}) (below Nyquist at {sample_rate_hz:g} "
                f"Hz sampling), got {values['omega_lp_hz']:g}",
            )
        if values["omega_c_hz"] >= nyquist:
            raise ParameterError(
                "omega_c_hz",
                f"omega_c_hz must be in (0, {nyquist:g}) (below Nyquist at {sample_rate_hz:g} "
                f"Hz sampling), got {values['omega_c_hz']:g}",
            )
        gm = values["gm"]
        if gm > 0.0 and values["gain"] / gm >= 1.0:
            raise ParameterError(
                "gain",
                f"gain must be below gm = {gm:g} (K/gm < 1: at or beyond the gain margin the "
                f"loop is unstable; for PPF the DC loop gain reaches 1), got {values['gain']:g}",
            )


def validate(params: Mapping[str, Any], sample_rate_hz: float) -> DamperSettings:
    """Validate a complete damper parameter request.

    Parameters
    ----------
    params : mapping of str to Any
        Requested values by name; missing names take their defaults.
    sample_rate_hz : float
        Sample rate of the damper (for the Nyquist checks).

    Returns
    -------
    DamperSettings
        The validated settings.

    Raises
    ------
    ParameterError
        Unknown name, wrong type, out of range or inconsistent combination;
        the message names the parameter and the allowed range or rule.
    """
    fs = check_sample_rate(sample_rate_hz)
    values = validate_against(DAMPER_SPECS, params)
    _cross_check(values, fs)
    return DamperSettings(**values, sample_rate_hz=fs)


def merge(
    current: DamperSettings,
    changes: Mapping[str, Any],
    sample_rate_hz: float | None = None,
) -> DamperSettings:
    """Apply a partial update, validated as a whole (all or nothing).

    Parameters
    ----------
    current : DamperSettings
        Current settings; never modified.
    changes : mapping of str to Any
        Requested changes, e.g. ``{"law": "ppf", "gain_ratio": 0.51}``.
    sample_rate_hz : float, optional
        Sample rate; defaults to ``current.sample_rate_hz``.

    Returns
    -------
    DamperSettings
        The new settings.

    Raises
    ------
    ParameterError
        As :func:`validate`; ``current`` then stays the running set.
    """
    fs = check_sample_rate(current.sample_rate_hz if sample_rate_hz is None else sample_rate_hz)
    values = merge_against(DAMPER_SPECS, current.as_params(), changes)
    _cross_check(values, fs)
    return DamperSettings(**values, sample_rate_hz=fs)


def default_settings(sample_rate_hz: float) -> DamperSettings:
    """Return the default settings (law ``off``) for a sample rate.

    Parameters
    ----------
    sample_rate_hz : float
        Sample rate in Hz.

    Returns
    -------
    DamperSettings
        All parameters at their declared defaults.
    """
    return validate({}, sample_rate_hz)


def convert(settings: DamperSettings, parameterisation: str) -> DamperSettings:
    """Express the same running law in the other parameterisation.

    Parameters
    ----------
    settings : DamperSettings
        Current settings.
    parameterisation : {'normalised', 'absolute'}
        Target form.  The target form's parameters are computed from the
        effective law (thesis eqs. 7-9); ``gm`` and ``omega_par_hz`` are
        kept.

    Returns
    -------
    DamperSettings
        Settings with the same :attr:`~DamperSettings.effective_gain`,
        ``zeta_c`` and :attr:`~DamperSettings.effective_omega_c_hz`.

    Raises
    ------
    ParameterError
        If the converted set is invalid (e.g. ``gm`` not set when converting
        to normalised, or the converted ratio out of range).
    """
    if parameterisation == settings.parameterisation:
        return settings
    if parameterisation == "absolute":
        changes: dict[str, Any] = {
            "parameterisation": "absolute",
            "gain": settings.effective_gain,
            "omega_c_hz": settings.effective_omega_c_hz,
        }
        if settings.effective_omega_lp_hz is not None:
            changes["omega_lp_hz"] = settings.effective_omega_lp_hz
    elif parameterisation == "normalised":
        for name in ("gm", "omega_par_hz"):
            if getattr(settings, name) <= 0.0:
                raise ParameterError(
                    name,
                    f"{name} must be set (> 0) to convert to normalised parameters",
                )
        kbar, _, wbar, lbar = to_normalised(
            settings.gain,
            settings.zeta_c,
            settings.omega_c_hz,
            gm=settings.gm,
            omega_par_hz=settings.omega_par_hz,
            omega_lp_hz=settings.omega_lp_hz,
        )
        changes = {
            "parameterisation": "normalised",
            "gain_ratio": kbar,
            "freq_ratio": wbar,
        }
        if settings.law in ROLLED_OFF_LAWS:
            changes["lp_ratio"] = lbar
    else:
        raise ParameterError(
            "parameterisation",
            f"parameterisation must be one of {', '.join(map(repr, PARAMETERISATIONS))}, "
            f"got {parameterisation!r}",
        )
    return merge(settings, changes)
