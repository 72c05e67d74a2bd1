"""Periodic chirps for frequency-response identification (pure numpy, no rclpy).

A chirp here is *periodic*: one sweep from ``f0`` to ``f1`` of ``period_samples`` samples, repeated
``n_periods`` times without a gap.  The first ``drop_periods`` period(s) are the transient of the
plant and are not meant for estimation; every later period is a steady-state record of exactly one
period of the excitation, so an FRF estimate with segment length = period has no leakage.  At
2 kHz, periodic chirps with one period dropped gave ~1.5-2 % FRF error and coherence >= 0.998 on
this rig, where one long log sweep with plain Welch gave ~10 % and coherence down to 0.73
(docs/architecture.md, "Identification").

So that the periodic signal is also *continuous* (no step at a period boundary), the phase at the
end of a period is a whole number of cycles: ``f1`` is raised by less than one cycle per period
(`ChirpSpec.f1_effective_hz`).  Each period starts and ends at zero.

A ``sweep_margin`` m sweeps beyond the claimed band ``[f0_hz, f1_hz]``: from ``f0_hz / (1 + m)``
to ``f1_hz (1 + m)``.  A log chirp's response near its end frequency has not built up when the
sweep turns back (the lightly damped modes lag the sweep), so the bins at the top of the band were
the ones that missed the coherence target on this rig; with ``m = 0.1`` the claimed band lies
well inside the sweep.  The claimed band is what the definition's ``band_hz`` says.

Amplitude is in the physical unit of the input (N m for M, N for F, V for V1a / V2a).  The thesis
excited the shaker with a 100 mA chirp on its AVM30-15 voice coil; `coil_force_n` turns a coil
current into force through the force constant.  The thesis only quotes the coil's 4.63 N
continuous force (appendix A), not its force constant; taking that force at 1 A gives the default
``4.63 N/A`` (`AVM30_15_FORCE_CONSTANT_N_PER_A`), i.e. 0.463 N for 100 mA.  Replace it with the
datasheet's k_f when you know it.

`ChirpSpec.definition` gives the excitation's own description (a JSON-able dict) that the
identification node stores in its bag, and `ChirpSpec.from_definition` / `kept_periods` let an
offline estimator find the periods again.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

__all__ = [
    "AVM30_15_FORCE_CONSTANT_N_PER_A",
    "DEFINITION_FORMAT",
    "EXCITATION_FIELDS",
    "INPUTS",
    "INPUT_UNITS",
    "SWEEPS",
    "THESIS_COIL_CURRENT_A",
    "ChirpError",
    "ChirpSpec",
    "coil_force_n",
    "kept_periods",
]

INPUTS = ("M", "F", "V1a", "V2a")
#: Unit of each input's amplitude.
INPUT_UNITS = {"M": "N m", "F": "N", "V1a": "V", "V2a": "V"}
#: Field of ``flexhinge_msgs/msg/Excitation`` that carries each input.
EXCITATION_FIELDS = {"M": "torque_nm", "F": "force_n", "V1a": "v1a_v", "V2a": "v2a_v"}
SWEEPS = ("linear", "log")
DEFINITION_FORMAT = "flexhinge.chirp/1"

#: The thesis' identification chirp: 100 mA on the voice coil, 10-200 Hz.
THESIS_COIL_CURRENT_A = 0.1
#: AVM30-15: the thesis gives 4.63 N continuous force; taken at 1 A (an assumption, see above).
AVM30_15_FORCE_CONSTANT_N_PER_A = 4.63


class ChirpError(ValueError):
    """An invalid chirp specification (the message names the field and the rule)."""


def coil_force_n(
    current_a: float, force_constant_n_per_a: float = AVM30_15_FORCE_CONSTANT_N_PER_A
) -> float:
    """Force of a voice coil driven with ``current_a`` (F = k_f * i).

    Parameters
    ----------
    current_a : float
        Coil current amplitude, A.
    force_constant_n_per_a : float
        Force constant k_f, N/A.

    Returns
    -------
    float
        Force amplitude, N.
    """
    if not (math.isfinite(current_a) and current_a >= 0):
        raise ChirpError(f"coil current must be a finite number >= 0 A, got {current_a!r}")
    if not (math.isfinite(force_constant_n_per_a) and force_constant_n_per_a > 0):
        raise ChirpError(
            f"force constant must be a finite number > 0 N/A, got {force_constant_n_per_a!r}"
        )
    return float(current_a) * float(force_constant_n_per_a)


def _cycles(sweep: str, f0_hz: float, f1_hz: float, period_s: float) -> float:
    """Cycles of one sweep period."""
    if sweep == "linear":
        return period_s * (f0_hz + f1_hz) / 2.0
    return period_s * (f1_hz - f0_hz) / math.log(f1_hz / f0_hz)


def _f1_for_cycles(sweep: str, f0_hz: float, cycles: float, period_s: float) -> float:
    """The end frequency that makes one period exactly ``cycles`` cycles long."""
    if sweep == "linear":
        return 2.0 * cycles / period_s - f0_hz
    # period * (f1 - f0) / ln(f1 / f0) is increasing in f1: bisect.
    lo, hi = f0_hz * (1 + 1e-12), f0_hz * 2.0
    while _cycles(sweep, f0_hz, hi, period_s) < cycles:
        hi *= 2.0
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        if _cycles(sweep, f0_hz, mid, period_s) < cycles:
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)


@dataclass(frozen=True)
class ChirpSpec:
    """A periodic chirp on one plant input.

    Parameters
    ----------
    amplitude : float
        Peak amplitude in the input's unit (`INPUT_UNITS`).
    input : {"M", "F", "V1a", "V2a"}
        The plant input it is added to.
    sweep : {"log", "linear"}
        Logarithmic (exponential) or linear frequency sweep.
    f0_hz, f1_hz : float
        The claimed band: start and (requested) end frequency of each period without margin.
    period_s : float
        Length of one sweep period (rounded to whole samples).
    n_periods : int
        Periods in total, the dropped transient ones included.
    drop_periods : int
        Leading periods that are the plant's transient (not for estimation).
    sample_rate_hz : float
        Sample rate of the rig.
    sweep_margin : float
        Relative margin swept beyond the claimed band on either side (0 = sweep exactly
        ``[f0_hz, f1_hz]``).
    """

    amplitude: float
    input: str = "F"
    sweep: str = "log"
    f0_hz: float = 10.0
    f1_hz: float = 200.0
    period_s: float = 1.0
    n_periods: int = 4
    drop_periods: int = 1
    sample_rate_hz: float = 2000.0
    sweep_margin: float = 0.0

    def __post_init__(self) -> None:
        """Validate (raise `ChirpError` naming the field)."""
        if self.input not in INPUTS:
            raise ChirpError(f"input must be one of {', '.join(INPUTS)}, got {self.input!r}")
        if self.sweep not in SWEEPS:
            raise ChirpError(f"sweep must be one of {', '.join(SWEEPS)}, got {self.sweep!r}")
        for name in ("amplitude", "f0_hz", "f1_hz", "period_s", "sample_rate_hz", "sweep_margin"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise ChirpError(f"{name} must be a number, got {value!r}")
            if not math.isfinite(value):
                raise ChirpError(f"{name} must be finite, got {value!r}")
        if self.amplitude < 0:
            raise ChirpError(f"amplitude must be >= 0, got {self.amplitude:g}")
        if not 0 <= self.sweep_margin <= 1:
            raise ChirpError(f"sweep_margin must be in [0, 1], got {self.sweep_margin:g}")
        if self.sample_rate_hz <= 0:
            raise ChirpError(f"sample_rate_hz must be > 0, got {self.sample_rate_hz:g}")
        if not 0 < self.f0_hz < self.f1_hz:
            raise ChirpError(
                f"frequencies must satisfy 0 < f0_hz < f1_hz, got {self.f0_hz:g}, {self.f1_hz:g}"
            )
        if self.period_samples < 4:
            raise ChirpError(f"period_s={self.period_s:g} is shorter than 4 samples")
        nyquist = self.sample_rate_hz / 2
        if self.f1_effective_hz >= nyquist:
            raise ChirpError(
                f"f1_hz={self.f1_hz:g} (effective {self.f1_effective_hz:.4g}) must be below "
                f"the Nyquist frequency {nyquist:g} Hz"
            )
        if self.sweep_f0_hz * self.period_s < 1.0:
            raise ChirpError(
                f"period_s={self.period_s:g} is too short for f0_hz={self.f0_hz:g} (swept from "
                f"{self.sweep_f0_hz:.4g} Hz): one period must hold at least one cycle of the "
                "lowest frequency"
            )
        for name in ("n_periods", "drop_periods"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int):
                raise ChirpError(f"{name} must be an integer, got {value!r}")
        if self.drop_periods < 0 or self.n_periods <= self.drop_periods:
            raise ChirpError(
                f"need n_periods > drop_periods >= 0 (at least one period to estimate from), "
                f"got n_periods={self.n_periods}, drop_periods={self.drop_periods}"
            )

    # -- derived -----------------------------------------------------------------------------

    @property
    def period_samples(self) -> int:
        """Samples per period."""
        return max(1, round(self.period_s * self.sample_rate_hz))

    @property
    def period_exact_s(self) -> float:
        """The period after rounding to whole samples."""
        return self.period_samples / self.sample_rate_hz

    @property
    def total_samples(self) -> int:
        """Samples of the whole excitation (all periods)."""
        return self.period_samples * self.n_periods

    @property
    def duration_s(self) -> float:
        """Duration of the whole excitation."""
        return self.total_samples / self.sample_rate_hz

    @property
    def sweep_f0_hz(self) -> float:
        """Start frequency actually swept: ``f0_hz / (1 + sweep_margin)``."""
        return self.f0_hz / (1.0 + self.sweep_margin)

    @property
    def band_hz(self) -> tuple[float, float]:
        """The claimed band: ``(f0_hz, f1_hz)`` without margin, or the swept one without it."""
        if self.sweep_margin > 0:
            return (self.f0_hz, self.f1_hz)
        return (self.f0_hz, self.f1_effective_hz)

    @property
    def cycles_per_period(self) -> int:
        """Whole cycles in one period (the requested sweep rounded up)."""
        f1 = self.f1_hz * (1.0 + self.sweep_margin)
        return math.ceil(_cycles(self.sweep, self.sweep_f0_hz, f1, self.period_exact_s) - 1e-9)

    @property
    def f1_effective_hz(self) -> float:
        """End frequency actually swept: ``f1_hz (1 + sweep_margin)`` raised to a whole number
        of cycles."""
        return _f1_for_cycles(
            self.sweep, self.sweep_f0_hz, self.cycles_per_period, self.period_exact_s
        )

    @property
    def unit(self) -> str:
        """Unit of the amplitude."""
        return INPUT_UNITS[self.input]

    # -- the signal --------------------------------------------------------------------------

    def _phase_cycles(self, t_s: np.ndarray) -> np.ndarray:
        f0, f1, period = self.sweep_f0_hz, self.f1_effective_hz, self.period_exact_s
        if self.sweep == "linear":
            return f0 * t_s + (f1 - f0) * t_s**2 / (2.0 * period)
        ratio = math.log(f1 / f0)
        return f0 * period / ratio * np.expm1(ratio * t_s / period)

    def signal(self) -> np.ndarray:
        """The whole excitation, ``total_samples`` values in the input's unit."""
        one = self.period()
        return np.tile(one, self.n_periods)

    def period(self) -> np.ndarray:
        """One period (``period_samples`` values); it starts at 0 and wraps continuously."""
        t = np.arange(self.period_samples) / self.sample_rate_hz
        cycles = self._phase_cycles(t)
        return self.amplitude * np.sin(2.0 * np.pi * (cycles - np.floor(cycles)))

    def value(self, index: int) -> float:
        """Excitation at sample ``index`` from its start (0 outside ``[0, total_samples)``)."""
        if index < 0 or index >= self.total_samples:
            return 0.0
        t = (index % self.period_samples) / self.sample_rate_hz
        cycles = float(self._phase_cycles(np.array([t]))[0])
        return self.amplitude * math.sin(2.0 * math.pi * (cycles - math.floor(cycles)))

    def instantaneous_frequency_hz(self, index: int) -> float:
        """Sweep frequency at sample ``index`` (within its period)."""
        t = (index % self.period_samples) / self.sample_rate_hz
        f0, f1, period = self.sweep_f0_hz, self.f1_effective_hz, self.period_exact_s
        if self.sweep == "linear":
            return f0 + (f1 - f0) * t / period
        return f0 * (f1 / f0) ** (t / period)

    # -- description -------------------------------------------------------------------------

    def definition(self, start_step: int | None = None, **extra: Any) -> dict[str, Any]:
        """The excitation's own definition, for the bag (JSON-able).

        Parameters
        ----------
        start_step : int, optional
            Plant step at which sample 0 of the excitation is applied.
        **extra
            More keys (e.g. ``deflection_deg``, ``coil_current_a``).

        Returns
        -------
        dict
            ``format``, the fields of the spec, and the derived ``period_samples``,
            ``total_samples``, ``f1_effective_hz``, ``sweep_f0_hz``, ``band_hz`` (the claimed
            band), ``cycles_per_period``, ``amplitude_unit``, ``excitation_field``, plus
            ``start_step`` and ``extra``.
        """
        out: dict[str, Any] = {"format": DEFINITION_FORMAT, **asdict(self)}
        out.update(
            period_samples=self.period_samples,
            total_samples=self.total_samples,
            f1_effective_hz=self.f1_effective_hz,
            sweep_f0_hz=self.sweep_f0_hz,
            band_hz=list(self.band_hz),
            cycles_per_period=self.cycles_per_period,
            amplitude_unit=self.unit,
            excitation_field=EXCITATION_FIELDS[self.input],
            start_step=start_step,
        )
        out.update(extra)
        return out

    @classmethod
    def from_definition(cls, definition: dict[str, Any]) -> ChirpSpec:
        """Rebuild the spec from `definition` output (extra keys are ignored)."""
        if definition.get("format") != DEFINITION_FORMAT:
            raise ChirpError(
                f"not a chirp definition of format {DEFINITION_FORMAT!r}: "
                f"format={definition.get('format')!r}"
            )
        names = (
            "amplitude",
            "input",
            "sweep",
            "f0_hz",
            "f1_hz",
            "period_s",
            "n_periods",
            "drop_periods",
            "sample_rate_hz",
        )
        try:
            values = {name: definition[name] for name in names}
            return cls(**values, sweep_margin=definition.get("sweep_margin", 0.0))
        except KeyError as err:
            raise ChirpError(f"chirp definition lacks {err}") from None


def kept_periods(definition: dict[str, Any]) -> list[tuple[int, int]]:
    """Plant-step ranges ``[first, stop)`` of the periods meant for estimation.

    Parameters
    ----------
    definition : dict
        A `ChirpSpec.definition` with ``start_step`` set.

    Returns
    -------
    list of tuple of int
        One ``(first_step, stop_step)`` per period after the dropped ones.
    """
    start = definition.get("start_step")
    if start is None:
        raise ChirpError("the chirp definition has no start_step")
    n = int(definition["period_samples"])
    return [
        (start + i * n, start + (i + 1) * n)
        for i in range(int(definition["drop_periods"]), int(definition["n_periods"]))
    ]
