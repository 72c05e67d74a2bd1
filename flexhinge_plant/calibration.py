"""Load and validate a hinge calibration file (TOML) into frozen dataclasses.

A calibration file describes the deflection-dependent modal model of the flexure hinge: a
``[meta]`` table, optional ``[actuator.<input>]`` tables (actuator-channel dynamics: amplifier /
current-loop low-pass and a Pade-approximated delay), optional ``[[common_mode]]`` entries (modes
that do not depend on the deflection) and a list of ``[[deflection]]`` tables, each with the same
named modes (``[[deflection.mode]]``) and the direct feed-through ``[deflection.feedthrough]``.
The files shipped with the package (``flexhinge_plant/calibrations/model.toml`` and ``rig.toml``)
document every field.

Every problem is reported as one :class:`ModelFileError` naming the file, the field and the problem,
e.g. ``model.toml: deflection[2].mode[3].frequency_hz: must be > 0, got -3``.
"""

from __future__ import annotations

import math
import re
import tomllib
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any

from flexhinge_plant.interpolation import FREQUENCY_LAWS

INPUT_NAMES: tuple[str, ...] = ("M", "F", "V1a", "V2a")
"""Plant inputs: torque on the nominal stage (N*m), shaker force (N), piezo actuator voltages."""

OUTPUT_NAMES: tuple[str, ...] = ("theta", "z1", "z2", "V1b", "V2b")
"""Plant outputs: angle (rad), end-effector z (m), shaker-mass z (m), piezo sensor voltages (V)."""

DEFAULT_MODAL_DAMPING = 0.005
MAX_DELAY_S = 0.01
MAX_PADE_ORDER = 6

_TOP_KEYS = {"meta", "actuator", "common_mode", "deflection"}
_META_KEYS = {
    "name",
    "description",
    "source",
    "modal_damping",
    "symmetric",
    "parasitic_mode",
    "frequency_law",
}
_ACTUATOR_KEYS = {"lowpass_hz", "lowpass_order", "lowpass_damping", "delay_s", "pade_order", "note"}
_MODE_KEYS = {"name", "frequency_hz", "damping", "b", "c", "note"}
_DEFLECTION_KEYS = {"deflection_deg", "note", "mode", "feedthrough"}


class ModelFileError(ValueError):
    """A model or calibration file that cannot be used.

    Parameters
    ----------
    file : str
        The file (path or name) the problem is in.
    field : str
        The field, e.g. ``deflection[2].mode[3].frequency_hz``, or ``line 7`` for a syntax error.
    problem : str
        What is wrong, e.g. ``must be > 0, got -3``.
    """

    def __init__(self, file: str, field: str, problem: str) -> None:
        self.file = str(file)
        self.field = field
        self.problem = problem
        super().__init__(f"{self.file}: {field}: {problem}")


@dataclass(frozen=True)
class Meta:
    """Descriptive data and model-wide settings of a calibration.

    Attributes
    ----------
    name : str
        Short name, e.g. ``"model"`` or ``"rig"``.
    description, source : str
        Free text: what the calibration represents and where its figures come from.
    modal_damping : float
        Default modal damping ratio of every mode (0.005 = 0.5 %).
    symmetric : bool
        ``True``: the model at ``-theta`` equals the model at ``+theta``; only deflections >= 0
        are tabulated and the table is mirrored.
    parasitic_mode : str
        Name of the mode of interest (the parasitic out-of-plane z mode).
    frequency_law : str
        How the modal frequencies are interpolated between tabulated deflections: ``"pchip"``
        (like every other parameter) or ``"support_compliance"`` (``1/f**2`` against
        ``sin(theta)**2``, :class:`flexhinge_plant.interpolation.SupportComplianceTable`; needs
        ``symmetric``).
    """

    name: str
    description: str
    source: str
    modal_damping: float
    symmetric: bool
    parasitic_mode: str
    frequency_law: str = "pchip"


@dataclass(frozen=True)
class ActuatorChannel:
    """Dynamics between a commanded input and the force/voltage that reaches the structure.

    ``H(s) = lowpass(s) * pade(s)``: an optional 1st or 2nd order low-pass (amplifier, current
    loop) and an optional Pade approximation of a pure delay.

    Attributes
    ----------
    input : str
        Input name (one of :data:`INPUT_NAMES`).
    lowpass_hz : float
        Low-pass corner frequency in Hz; 0 means no low-pass.
    lowpass_order : int
        1 or 2.
    lowpass_damping : float
        Damping ratio of the 2nd-order low-pass.
    delay_s : float
        Pure delay in seconds; 0 means none.
    pade_order : int
        Order of the Pade approximation of the delay.
    """

    input: str
    lowpass_hz: float = 0.0
    lowpass_order: int = 1
    lowpass_damping: float = math.sqrt(0.5)
    delay_s: float = 0.0
    pade_order: int = 2

    @property
    def n_states(self) -> int:
        """Number of states of this channel's realisation."""
        n = self.lowpass_order if self.lowpass_hz > 0 else 0
        return n + (self.pade_order if self.delay_s > 0 else 0)


@dataclass(frozen=True)
class Mode:
    """One mode at one deflection.

    The mode contributes ``c b^T / (s^2 + 2 zeta w s + w^2)`` to the transfer matrix, with
    ``w = 2 pi frequency_hz``. ``b`` and ``c`` are mass-normalised modal participations.

    Attributes
    ----------
    name : str
        Mode name (the same set, in the same order, at every deflection).
    frequency_hz : float
        Undamped natural frequency.
    damping : float
        Modal damping ratio.
    b : tuple of float
        Input gains, ordered as :data:`INPUT_NAMES`.
    c : tuple of float
        Output gains, ordered as :data:`OUTPUT_NAMES`.
    """

    name: str
    frequency_hz: float
    damping: float
    b: tuple[float, ...]
    c: tuple[float, ...]


@dataclass(frozen=True)
class Deflection:
    """The tabulated model at one deflection.

    Attributes
    ----------
    deflection_deg : float
        Nominal deflection in degrees.
    note : str
        Free text (e.g. ``"extrapolated"``).
    modes : tuple of Mode
        Per-deflection modes followed by the calibration's common modes.
    feedthrough : tuple of tuple of float
        Direct feed-through ``D`` (5 x 4), rows :data:`OUTPUT_NAMES`, columns :data:`INPUT_NAMES`.
    """

    deflection_deg: float
    note: str
    modes: tuple[Mode, ...]
    feedthrough: tuple[tuple[float, ...], ...]


@dataclass(frozen=True)
class Calibration:
    """A validated calibration.

    Attributes
    ----------
    file : str
        Where it was loaded from.
    meta : Meta
        Descriptive data and model-wide settings.
    actuators : tuple of ActuatorChannel
        One per input, ordered as :data:`INPUT_NAMES`.
    deflections : tuple of Deflection
        Tabulated deflections, strictly increasing.
    """

    file: str
    meta: Meta
    actuators: tuple[ActuatorChannel, ...]
    deflections: tuple[Deflection, ...]

    @property
    def mode_names(self) -> tuple[str, ...]:
        """Mode names, identical at every deflection."""
        return tuple(m.name for m in self.deflections[0].modes)

    @property
    def deflection_deg(self) -> tuple[float, ...]:
        """Tabulated deflections in degrees."""
        return tuple(d.deflection_deg for d in self.deflections)


def calibration_path(name: str) -> Path:
    """Return the path of a calibration shipped with the package.

    Parameters
    ----------
    name : str
        ``"model"`` (the thesis' simulation) or ``"rig"`` (the thesis' measurements).

    Returns
    -------
    pathlib.Path
        Path of ``flexhinge_plant/calibrations/<name>.toml``.

    Raises
    ------
    ValueError
        If no calibration of that name ships with the package.
    """
    available = available_calibrations()
    if name not in available:
        raise ValueError(f"no shipped calibration {name!r}; available: {', '.join(available)}")
    return Path(str(resources.files("flexhinge_plant.calibrations").joinpath(f"{name}.toml")))


def available_calibrations() -> list[str]:
    """Return the names of the calibrations shipped with the package."""
    root = resources.files("flexhinge_plant.calibrations")
    return sorted(p.name[:-5] for p in root.iterdir() if p.name.endswith(".toml"))


def load_calibration(source: str | Path) -> Calibration:
    """Load and validate a calibration file.

    Parameters
    ----------
    source : str or pathlib.Path
        A path to a ``.toml`` file, or the name of a shipped calibration (``"model"``, ``"rig"``).

    Returns
    -------
    Calibration
        The validated calibration.

    Raises
    ------
    ModelFileError
        If the file is missing, is not valid TOML, or any field is missing or out of range.
    """
    path = Path(source)
    if not path.suffix and not path.exists() and str(source) in available_calibrations():
        path = calibration_path(str(source))
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise ModelFileError(str(path), "file", f"cannot be read ({exc.strerror})") from None
    try:
        data = tomllib.loads(raw.decode("utf-8"))
    except UnicodeDecodeError as exc:
        raise ModelFileError(str(path), "file", f"is not UTF-8 text ({exc.reason})") from None
    except tomllib.TOMLDecodeError as exc:
        msg = str(exc)
        match = re.search(r"\(at line (\d+), column (\d+)\)", msg)
        where = f"line {match.group(1)}" if match else "syntax"
        problem = re.sub(r"\s*\(at line \d+, column \d+\)", "", msg)
        if match:
            problem += f" (column {match.group(2)})"
        raise ModelFileError(str(path), where, f"invalid TOML: {problem}") from None
    return parse_calibration(data, str(path))


def parse_calibration(data: dict[str, Any], file: str = "<calibration>") -> Calibration:
    """Validate an already parsed calibration document.

    Parameters
    ----------
    data : dict
        The TOML document as returned by :func:`tomllib.loads`.
    file : str
        Name used in error messages.

    Returns
    -------
    Calibration
        The validated calibration.

    Raises
    ------
    ModelFileError
        If any field is missing or out of range.
    """
    return _Parser(file).calibration(data)


def _fmt(value: Any) -> str:
    """A value as it would be written in the file."""
    if isinstance(value, bool):
        return "true" if value else "false"
    return repr(value) if isinstance(value, int | float | str) else str(value)


class _Parser:
    """Field-by-field validation with error messages that name the field."""

    def __init__(self, file: str) -> None:
        self.file = file

    def fail(self, field: str, problem: str) -> ModelFileError:
        return ModelFileError(self.file, field, problem)

    def table(self, value: Any, field: str) -> dict[str, Any]:
        if not isinstance(value, dict):
            raise self.fail(field, f"must be a table, got {type(value).__name__}")
        return value

    def keys(self, table: dict[str, Any], allowed: set[str] | tuple[str, ...], field: str) -> None:
        for key in table:
            if key not in allowed:
                listed = ", ".join(sorted(allowed) if isinstance(allowed, set) else allowed)
                raise self.fail(
                    f"{field}.{key}" if field else key, f"unknown key (allowed: {listed})"
                )

    def text(self, table: dict[str, Any], key: str, field: str, default: str | None = None) -> str:
        if key not in table:
            if default is None:
                raise self.fail(field, "missing")
            return default
        value = table[key]
        if not isinstance(value, str):
            raise self.fail(field, f"must be a string, got {_fmt(value)}")
        return value

    def boolean(self, table: dict[str, Any], key: str, field: str, default: bool) -> bool:
        value = table.get(key, default)
        if not isinstance(value, bool):
            raise self.fail(field, f"must be true or false, got {_fmt(value)}")
        return value

    def number(
        self,
        table: dict[str, Any],
        key: str,
        field: str,
        *,
        default: float | None = None,
        gt: float | None = None,
        ge: float | None = None,
        lt: float | None = None,
        le: float | None = None,
    ) -> float:
        if key not in table:
            if default is None:
                raise self.fail(field, "missing")
            return float(default)
        value = table[key]
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise self.fail(field, f"must be a number, got {_fmt(value)}")
        value = float(value)
        if not math.isfinite(value):
            raise self.fail(field, f"must be finite, got {_fmt(value)}")
        checks = (
            (gt, ">", lambda v, b: v > b),
            (ge, ">=", lambda v, b: v >= b),
            (lt, "<", lambda v, b: v < b),
            (le, "<=", lambda v, b: v <= b),
        )
        for bound, sym, ok in checks:
            if bound is not None and not ok(value, bound):
                raise self.fail(field, f"must be {sym} {float(bound):g}, got {_fmt(table[key])}")
        return value

    def integer(
        self, table: dict[str, Any], key: str, field: str, *, default: int, lo: int, hi: int
    ) -> int:
        value = table.get(key, default)
        if isinstance(value, bool) or not isinstance(value, int):
            raise self.fail(field, f"must be an integer, got {_fmt(value)}")
        if not lo <= value <= hi:
            raise self.fail(field, f"must be in [{lo}, {hi}], got {value}")
        return value

    def gains(
        self, table: dict[str, Any], key: str, names: tuple[str, ...], field: str
    ) -> tuple[float, ...]:
        raw = self.table(table.get(key, {}), field)
        self.keys(raw, names, field)
        return tuple(self.number(raw, n, f"{field}.{n}", default=0.0) for n in names)

    # -- sections ------------------------------------------------------------------------------

    def calibration(self, data: dict[str, Any]) -> Calibration:
        self.keys(data, _TOP_KEYS, "")
        if "meta" not in data:
            raise self.fail("meta", "missing")
        meta = self.meta(self.table(data["meta"], "meta"))
        actuators = self.actuators(self.table(data.get("actuator", {}), "actuator"))
        common_raw = data.get("common_mode", [])
        if not isinstance(common_raw, list):
            raise self.fail("common_mode", "must be an array of tables ([[common_mode]])")
        common = tuple(self.mode(m, f"common_mode[{i}]", meta) for i, m in enumerate(common_raw))
        if "deflection" not in data:
            raise self.fail("deflection", "missing")
        defl_raw = data["deflection"]
        if not isinstance(defl_raw, list) or not defl_raw:
            raise self.fail("deflection", "must be a non-empty array of tables ([[deflection]])")
        deflections = tuple(
            self.deflection(d, f"deflection[{i}]", meta, common) for i, d in enumerate(defl_raw)
        )
        self.consistency(meta, deflections, common)
        return Calibration(self.file, meta, actuators, deflections)

    def meta(self, raw: dict[str, Any]) -> Meta:
        self.keys(raw, _META_KEYS, "meta")
        symmetric = self.boolean(raw, "symmetric", "meta.symmetric", default=True)
        return Meta(
            name=self.text(raw, "name", "meta.name"),
            description=self.text(raw, "description", "meta.description", default=""),
            source=self.text(raw, "source", "meta.source", default=""),
            modal_damping=self.number(
                raw,
                "modal_damping",
                "meta.modal_damping",
                default=DEFAULT_MODAL_DAMPING,
                gt=0.0,
                lt=1.0,
            ),
            symmetric=symmetric,
            parasitic_mode=self.text(raw, "parasitic_mode", "meta.parasitic_mode"),
            frequency_law=self.frequency_law(raw, symmetric),
        )

    def frequency_law(self, raw: dict[str, Any], symmetric: bool) -> str:
        law = self.text(raw, "frequency_law", "meta.frequency_law", default="pchip")
        if law not in FREQUENCY_LAWS:
            raise self.fail(
                "meta.frequency_law", f"must be one of {', '.join(FREQUENCY_LAWS)}, got {law!r}"
            )
        if law == "support_compliance" and not symmetric:
            raise self.fail(
                "meta.frequency_law", "'support_compliance' needs meta.symmetric = true"
            )
        return law

    def actuators(self, raw: dict[str, Any]) -> tuple[ActuatorChannel, ...]:
        self.keys(raw, INPUT_NAMES, "actuator")
        out = []
        for name in INPUT_NAMES:
            field = f"actuator.{name}"
            tab = self.table(raw.get(name, {}), field)
            self.keys(tab, _ACTUATOR_KEYS, field)
            out.append(
                ActuatorChannel(
                    input=name,
                    lowpass_hz=self.number(
                        tab, "lowpass_hz", f"{field}.lowpass_hz", default=0.0, ge=0.0
                    ),
                    lowpass_order=self.integer(
                        tab, "lowpass_order", f"{field}.lowpass_order", default=1, lo=1, hi=2
                    ),
                    lowpass_damping=self.number(
                        tab,
                        "lowpass_damping",
                        f"{field}.lowpass_damping",
                        default=math.sqrt(0.5),
                        gt=0.0,
                        le=2.0,
                    ),
                    delay_s=self.number(
                        tab, "delay_s", f"{field}.delay_s", default=0.0, ge=0.0, le=MAX_DELAY_S
                    ),
                    pade_order=self.integer(
                        tab, "pade_order", f"{field}.pade_order", default=2, lo=1, hi=MAX_PADE_ORDER
                    ),
                )
            )
        return tuple(out)

    def mode(self, raw: Any, field: str, meta: Meta) -> Mode:
        raw = self.table(raw, field)
        self.keys(raw, _MODE_KEYS, field)
        name = self.text(raw, "name", f"{field}.name")
        if not name.strip():
            raise self.fail(f"{field}.name", "must not be empty")
        return Mode(
            name=name,
            frequency_hz=self.number(raw, "frequency_hz", f"{field}.frequency_hz", gt=0.0, le=1e6),
            damping=self.number(
                raw, "damping", f"{field}.damping", default=meta.modal_damping, gt=0.0, lt=1.0
            ),
            b=self.gains(raw, "b", INPUT_NAMES, f"{field}.b"),
            c=self.gains(raw, "c", OUTPUT_NAMES, f"{field}.c"),
        )

    def deflection(self, raw: Any, field: str, meta: Meta, common: tuple[Mode, ...]) -> Deflection:
        raw = self.table(raw, field)
        self.keys(raw, _DEFLECTION_KEYS, field)
        deg = self.number(raw, "deflection_deg", f"{field}.deflection_deg", ge=-90.0, le=90.0)
        if meta.symmetric and deg < 0:
            raise self.fail(
                f"{field}.deflection_deg",
                f"must be >= 0 when meta.symmetric = true, got {_fmt(raw['deflection_deg'])}",
            )
        modes_raw = raw.get("mode", [])
        if not isinstance(modes_raw, list):
            raise self.fail(f"{field}.mode", "must be an array of tables ([[deflection.mode]])")
        modes = tuple(self.mode(m, f"{field}.mode[{j}]", meta) for j, m in enumerate(modes_raw))
        modes = modes + common
        if not modes:
            raise self.fail(f"{field}.mode", "missing (no modes at this deflection)")
        ft = self.table(raw.get("feedthrough", {}), f"{field}.feedthrough")
        self.keys(ft, OUTPUT_NAMES, f"{field}.feedthrough")
        rows = tuple(
            self.gains(ft, out, INPUT_NAMES, f"{field}.feedthrough.{out}") for out in OUTPUT_NAMES
        )
        return Deflection(deg, self.text(raw, "note", f"{field}.note", default=""), modes, rows)

    def consistency(
        self, meta: Meta, deflections: tuple[Deflection, ...], common: tuple[Mode, ...]
    ) -> None:
        names = [m.name for m in deflections[0].modes]
        seen: set[str] = set()
        for j, name in enumerate(names):
            if name in seen:
                where = (
                    f"common_mode[{j - len(names) + len(common)}].name"
                    if j >= len(names) - len(common)
                    else f"deflection[0].mode[{j}].name"
                )
                raise self.fail(where, f"duplicate mode name {name!r}")
            seen.add(name)
        for i, d in enumerate(deflections[1:], start=1):
            other = [m.name for m in d.modes]
            if other != names:
                raise self.fail(
                    f"deflection[{i}].mode",
                    f"mode names differ from deflection[0]: {other} vs {names}",
                )
        degs = [d.deflection_deg for d in deflections]
        for i in range(1, len(degs)):
            if degs[i] <= degs[i - 1]:
                raise self.fail(
                    f"deflection[{i}].deflection_deg",
                    "deflection_deg values must be strictly increasing, got "
                    f"{_fmt(degs[i])} after {_fmt(degs[i - 1])}",
                )
        if meta.parasitic_mode not in names:
            raise self.fail(
                "meta.parasitic_mode",
                f"{meta.parasitic_mode!r} is not a mode name (modes: {', '.join(names)})",
            )
