"""The model uncertainty of a robustness study: a TOML file the user edits, validated per field.

The shipped default is ``flexhinge_robustness/uncertainty.toml``
(:func:`default_uncertainty_path`); it documents every field.  Five quantities are uncertain:
the parasitic mode's frequency, the modal damping, the piezo coupling, extra high-frequency modes
and an added actuator-channel delay.  Each is described by a :class:`Distribution` with a
bounded support, checked against the quantity's allowed range when the file is loaded, so that
every drawn plant is a valid one.

Every problem is one :class:`UncertaintyFileError` naming the file, the field and the allowed
range, e.g. ``my.toml: delay.added_s: support [0, 0.02] s is outside the allowed range [0, 0.005]
s``.
"""

from __future__ import annotations

import math
import re
import tomllib
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np
import scipy.stats

from flexhinge_plant.calibration import ModelFileError

__all__ = [
    "DISTRIBUTIONS",
    "Distribution",
    "ExtraModes",
    "Uncertainty",
    "UncertaintyFileError",
    "default_uncertainty_path",
    "load_uncertainty",
    "parse_uncertainty",
    "zero_uncertainty",
]

DISTRIBUTIONS: dict[str, tuple[str, ...]] = {
    "fixed": ("value",),
    "uniform": ("low", "high"),
    "loguniform": ("low", "high"),
    "normal": ("mean", "std"),
    "lognormal": ("median", "sigma"),
}
"""Distribution kinds and their parameters."""

TRUNCATION_STD = 3.0
"""Normal and lognormal distributions are truncated at this many standard deviations."""

MAX_ADDED_DELAY_S = 0.005
"""Largest delay the study adds to an actuator channel (the calibration allows 0.01 s in all)."""


class UncertaintyFileError(ModelFileError):
    """An uncertainty file that cannot be used (``file: field: problem``, one line)."""


@dataclass(frozen=True)
class Distribution:
    """A one-dimensional distribution with a bounded support.

    Attributes
    ----------
    kind : str
        One of :data:`DISTRIBUTIONS`.
    parameters : tuple of (str, float)
        Its parameters by name, in the order of :data:`DISTRIBUTIONS`.
    """

    kind: str
    parameters: tuple[tuple[str, float], ...]

    def parameter(self, name: str) -> float:
        """The value of one parameter."""
        return dict(self.parameters)[name]

    @property
    def support(self) -> tuple[float, float]:
        """Smallest and largest value a draw can take."""
        p = dict(self.parameters)
        if self.kind == "fixed":
            return p["value"], p["value"]
        if self.kind in ("uniform", "loguniform"):
            return p["low"], p["high"]
        if self.kind == "normal":
            half = TRUNCATION_STD * p["std"]
            return p["mean"] - half, p["mean"] + half
        factor = math.exp(TRUNCATION_STD * p["sigma"])
        return p["median"] / factor, p["median"] * factor

    @property
    def width(self) -> float:
        """Width of the support (0: every draw is the same value)."""
        lo, hi = self.support
        return hi - lo

    def draw(self, rng: np.random.Generator, size: int | tuple[int, ...]) -> np.ndarray:
        """Draw ``size`` values with ``rng`` (scipy.stats for the truncated and log laws).

        A zero-width distribution returns its single value exactly (no arithmetic on it).
        """
        p = dict(self.parameters)
        lo, hi = self.support
        if lo == hi:
            return np.full(size, lo, dtype=float)
        if self.kind == "uniform":
            return rng.uniform(lo, hi, size)
        if self.kind == "loguniform":
            return scipy.stats.loguniform(lo, hi).rvs(size=size, random_state=rng)
        unit = scipy.stats.truncnorm(-TRUNCATION_STD, TRUNCATION_STD)
        x = unit.rvs(size=size, random_state=rng)
        if self.kind == "normal":
            return p["mean"] + p["std"] * x
        return p["median"] * np.exp(p["sigma"] * x)

    def to_dict(self) -> dict[str, Any]:
        """The inline table as written in the file."""
        return {"distribution": self.kind, **dict(self.parameters)}


def _fixed(value: float) -> Distribution:
    return Distribution("fixed", (("value", float(value)),))


@dataclass(frozen=True)
class ExtraModes:
    """Extra high-frequency modes, seen only by the piezo pairs.

    Attributes
    ----------
    count_max : int
        Each sample has ``n`` extra modes, ``n`` uniform in ``0 .. count_max``.
    frequency_hz, damping, static_gain : Distribution
        Per mode: natural frequency (Hz), damping ratio and the magnitude of its static
        V1a -> V1b gain ``b[V1a] c[V1b] / w^2`` (V/V).
    collocated_probability : float
        Probability that a mode has ``b c > 0`` in the piezo pairs.
    leafspring_b_ratio : float
        Leafspring B's actuator and sensor gains relative to A's.
    """

    count_max: int
    frequency_hz: Distribution
    damping: Distribution
    static_gain: Distribution
    collocated_probability: float
    leafspring_b_ratio: float

    def to_dict(self) -> dict[str, Any]:
        """The table as written in the file."""
        return {
            "count_max": self.count_max,
            "frequency_hz": self.frequency_hz.to_dict(),
            "damping": self.damping.to_dict(),
            "static_gain": self.static_gain.to_dict(),
            "collocated_probability": self.collocated_probability,
            "leafspring_b_ratio": self.leafspring_b_ratio,
        }


@dataclass(frozen=True)
class Uncertainty:
    """A validated uncertainty description.

    Attributes
    ----------
    file : str
        Where it was loaded from.
    description : str
        Free text.
    parasitic_frequency : Distribution
        Factor on the parasitic mode's frequency.
    modal_damping : Distribution
        Factor on each mode's damping ratio (independent per mode).
    piezo_coupling : Distribution
        Factor on the piezo pairs' voltage-to-voltage coupling.
    extra_modes : ExtraModes
        Extra high-frequency modes.
    added_delay_s : Distribution
        Delay added to the V1a and V2a actuator channels (s).
    """

    file: str
    description: str
    parasitic_frequency: Distribution
    modal_damping: Distribution
    piezo_coupling: Distribution
    extra_modes: ExtraModes
    added_delay_s: Distribution

    @property
    def is_zero(self) -> bool:
        """Whether every sample is the nominal plant."""
        return (
            self.parasitic_frequency.support == (1.0, 1.0)
            and self.modal_damping.support == (1.0, 1.0)
            and self.piezo_coupling.support == (1.0, 1.0)
            and self.extra_modes.count_max == 0
            and self.added_delay_s.support == (0.0, 0.0)
        )

    def to_dict(self) -> dict[str, Any]:
        """The document as it would be written (a valid uncertainty file once dumped)."""
        return {
            "meta": {"description": self.description},
            "parasitic_frequency": {"factor": self.parasitic_frequency.to_dict()},
            "modal_damping": {"factor": self.modal_damping.to_dict()},
            "piezo_coupling": {"factor": self.piezo_coupling.to_dict()},
            "extra_modes": self.extra_modes.to_dict(),
            "delay": {"added_s": self.added_delay_s.to_dict()},
        }


def zero_uncertainty() -> Uncertainty:
    """No uncertainty: every sample is the nominal plant (a check of the study itself)."""
    return Uncertainty(
        "<zero>",
        "no uncertainty",
        _fixed(1.0),
        _fixed(1.0),
        _fixed(1.0),
        ExtraModes(0, _fixed(1000.0), _fixed(0.005), _fixed(1e-4), 0.5, 0.7),
        _fixed(0.0),
    )


def default_uncertainty_path() -> Path:
    """Path of the uncertainty file shipped with the package."""
    return Path(str(resources.files("flexhinge_robustness").joinpath("uncertainty.toml")))


def load_uncertainty(source: str | Path | None = None) -> Uncertainty:
    """Load and validate an uncertainty file (default: the shipped one).

    Parameters
    ----------
    source : str or pathlib.Path, optional
        Path of a ``.toml`` file.

    Returns
    -------
    Uncertainty
        The validated description.

    Raises
    ------
    UncertaintyFileError
        If the file is missing, not TOML, or a field is missing or out of its allowed range.
    """
    path = default_uncertainty_path() if source is None else Path(source)
    try:
        text = path.read_bytes().decode("utf-8")
    except OSError as exc:
        raise UncertaintyFileError(str(path), "file", f"cannot be read ({exc.strerror})") from None
    except UnicodeDecodeError as exc:
        raise UncertaintyFileError(str(path), "file", f"is not UTF-8 text ({exc.reason})") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        match = re.search(r"\(at line (\d+), column (\d+)\)", str(exc))
        where = f"line {match.group(1)}" if match else "syntax"
        problem = re.sub(r"\s*\(at line \d+, column \d+\)", "", str(exc))
        raise UncertaintyFileError(str(path), where, f"invalid TOML: {problem}") from None
    return parse_uncertainty(data, str(path))


def parse_uncertainty(data: dict[str, Any], file: str = "<uncertainty>") -> Uncertainty:
    """Validate an already parsed uncertainty document (see :func:`load_uncertainty`)."""
    return _Parser(file).uncertainty(data)


def _fmt(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return f"{value:g}"
    return repr(value) if isinstance(value, int | str) else type(value).__name__


@dataclass(frozen=True)
class _Range:
    """An allowed range, open or closed at each end, with a unit for the messages."""

    lo: float
    hi: float
    lo_open: bool = False
    hi_open: bool = False
    unit: str = ""

    def holds(self, lo: float, hi: float) -> bool:
        above = lo > self.lo if self.lo_open else lo >= self.lo
        below = hi < self.hi if self.hi_open else hi <= self.hi
        return above and below

    def __str__(self) -> str:
        left, right = "(" if self.lo_open else "[", ")" if self.hi_open else "]"
        return f"{left}{self.lo:g}, {self.hi:g}{right} {self.unit}".rstrip()


_FACTOR_3 = _Range(0.0, 3.0, lo_open=True)
_FACTOR_10 = _Range(0.0, 10.0, lo_open=True)
_DELAY = _Range(0.0, MAX_ADDED_DELAY_S, unit="s")
_FREQUENCY = _Range(1.0, 1e5, unit="Hz")
_DAMPING = _Range(0.0, 1.0, lo_open=True, hi_open=True)
_STATIC_GAIN = _Range(0.0, 1.0, lo_open=True, unit="V/V")
_PROBABILITY = _Range(0.0, 1.0)
_RATIO_B = _Range(0.0, 10.0)

_SECTIONS = {
    "meta": ("description",),
    "parasitic_frequency": ("factor",),
    "modal_damping": ("factor",),
    "piezo_coupling": ("factor",),
    "extra_modes": (
        "count_max",
        "frequency_hz",
        "damping",
        "static_gain",
        "collocated_probability",
        "leafspring_b_ratio",
    ),
    "delay": ("added_s",),
}


class _Parser:
    """Field-by-field validation with messages that name the field and its allowed range."""

    def __init__(self, file: str) -> None:
        self.file = file

    def fail(self, field: str, problem: str) -> UncertaintyFileError:
        return UncertaintyFileError(self.file, field, problem)

    def table(self, data: dict[str, Any], key: str, field: str) -> dict[str, Any]:
        if key not in data:
            raise self.fail(field, "missing")
        value = data[key]
        if not isinstance(value, dict):
            raise self.fail(field, f"must be a table, got {_fmt(value)}")
        return value

    def keys(self, table: dict[str, Any], allowed: tuple[str, ...], field: str) -> None:
        for key in table:
            if key not in allowed:
                where = f"{field}.{key}" if field else key
                raise self.fail(where, f"unknown key (allowed: {', '.join(allowed)})")

    def number(self, table: dict[str, Any], key: str, field: str, allowed: _Range) -> float:
        if key not in table:
            raise self.fail(field, f"missing (a number in {allowed})")
        value = table[key]
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise self.fail(field, f"must be a number in {allowed}, got {_fmt(value)}")
        value = float(value)
        if not (math.isfinite(value) and allowed.holds(value, value)):
            raise self.fail(field, f"must be in {allowed}, got {_fmt(value)}")
        return value

    def distribution(self, table: dict[str, Any], key: str, field: str, allowed: _Range):
        raw = self.table(table, key, field)
        kind = raw.get("distribution")
        if kind not in DISTRIBUTIONS:
            raise self.fail(
                f"{field}.distribution",
                f"must be one of {', '.join(DISTRIBUTIONS)}, got {_fmt(kind)}",
            )
        names = DISTRIBUTIONS[kind]
        self.keys(raw, ("distribution", *names), field)
        values = []
        for name in names:
            if name not in raw:
                raise self.fail(f"{field}.{name}", f"missing (a {kind} distribution needs it)")
            value = raw[name]
            if isinstance(value, bool) or not isinstance(value, int | float):
                raise self.fail(f"{field}.{name}", f"must be a number, got {_fmt(value)}")
            if not math.isfinite(value):
                raise self.fail(f"{field}.{name}", f"must be finite, got {_fmt(value)}")
            values.append((name, float(value)))
        dist = Distribution(kind, tuple(values))
        self.shape(dist, field)
        lo, hi = dist.support
        if not allowed.holds(lo, hi):
            raise self.fail(
                field,
                f"support [{lo:g}, {hi:g}] is outside the allowed range {allowed}",
            )
        return dist

    def shape(self, dist: Distribution, field: str) -> None:
        p = dict(dist.parameters)
        if dist.kind in ("uniform", "loguniform") and p["low"] > p["high"]:
            raise self.fail(f"{field}.high", f"must be >= low ({p['low']:g}), got {p['high']:g}")
        if dist.kind == "loguniform" and p["low"] <= 0:
            raise self.fail(f"{field}.low", f"must be > 0 for loguniform, got {p['low']:g}")
        if dist.kind == "normal" and p["std"] < 0:
            raise self.fail(f"{field}.std", f"must be >= 0, got {p['std']:g}")
        if dist.kind == "lognormal":
            if p["median"] <= 0:
                raise self.fail(f"{field}.median", f"must be > 0, got {p['median']:g}")
            if not 0 <= p["sigma"] <= 2:
                raise self.fail(f"{field}.sigma", f"must be in [0, 2], got {p['sigma']:g}")

    def uncertainty(self, data: dict[str, Any]) -> Uncertainty:
        self.keys(data, tuple(_SECTIONS), "")
        sections = {}
        for name, allowed_keys in _SECTIONS.items():
            sections[name] = self.table(data, name, name)
            self.keys(sections[name], allowed_keys, name)
        description = sections["meta"].get("description", "")
        if not isinstance(description, str):
            raise self.fail("meta.description", f"must be a string, got {_fmt(description)}")
        return Uncertainty(
            self.file,
            description,
            self.distribution(
                sections["parasitic_frequency"], "factor", "parasitic_frequency.factor", _FACTOR_3
            ),
            self.distribution(
                sections["modal_damping"], "factor", "modal_damping.factor", _FACTOR_10
            ),
            self.distribution(
                sections["piezo_coupling"], "factor", "piezo_coupling.factor", _FACTOR_10
            ),
            self.extra_modes(sections["extra_modes"]),
            self.distribution(sections["delay"], "added_s", "delay.added_s", _DELAY),
        )

    def extra_modes(self, raw: dict[str, Any]) -> ExtraModes:
        field = "extra_modes.count_max"
        count = raw.get("count_max")
        if isinstance(count, bool) or not isinstance(count, int) or not 0 <= count <= 10:
            raise self.fail(field, f"must be an integer in [0, 10], got {_fmt(count)}")
        return ExtraModes(
            count,
            self.distribution(raw, "frequency_hz", "extra_modes.frequency_hz", _FREQUENCY),
            self.distribution(raw, "damping", "extra_modes.damping", _DAMPING),
            self.distribution(raw, "static_gain", "extra_modes.static_gain", _STATIC_GAIN),
            self.number(
                raw,
                "collocated_probability",
                "extra_modes.collocated_probability",
                _PROBABILITY,
            ),
            self.number(raw, "leafspring_b_ratio", "extra_modes.leafspring_b_ratio", _RATIO_B),
        )
