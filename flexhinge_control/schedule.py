"""Deflection scheduling of a damper: ``omega_par`` and ``gm`` follow the measured stage angle.

The parasitic mode moves from about 56 Hz (undeflected) to 30 Hz (8.5 deg) over the stroke of
the hinge, and the thesis' parameters are normalised by it (``omega_c = freq_ratio omega_par``,
``K = gain_ratio gm``).  A damper with one ``omega_par_hz`` is tuned for one deflection only.
A *schedule* is a table of ``omega_par(theta)`` and ``gm(theta)`` (per law: the gain margin of
RFC depends on the law, that of PPF is ``1/G(0)``), made from a model or from identification
bags (``flexhinge-schedule``).  The scheduled damper keeps the normalised parameters the user
set and replaces ``omega_par_hz`` and ``gm`` by the table's values at the measured angle:

* interpolation: PCHIP in ``|theta|`` (the hinge is symmetric, as the plant model), clamped to
  the table's range (no extrapolation of a mode frequency);
* rate limit: the running ``omega_par`` and ``gm`` move towards the table's values by at most
  ``schedule_rate_per_s * schedule_period_s`` in their logarithm per update (relative rate);
* updates every ``schedule_period_s``, each one a normal bumpless parameter change of the
  damper (warm start from the input history, raised-cosine crossfade over ``transition_s``,
  see :mod:`flexhinge_control.damper`), so scheduling adds no step to the output beyond what a
  parameter switch adds; a change smaller than :data:`DEADBAND` (relative) is not applied, so
  encoder noise causes no crossfades.

The table file is JSON (:func:`write_schedule`, :func:`load_schedule`); nothing here imports
rclpy.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import scipy.interpolate

from flexhinge_control import damper_params
from flexhinge_control.damper import Damper
from flexhinge_control.damper_params import DamperSettings
from flexhinge_runtime.params import ParameterError

__all__ = [
    "DEADBAND",
    "FORMAT",
    "ScheduleError",
    "ScheduleTable",
    "ScheduledDamper",
    "ScheduledSettings",
    "load_schedule",
    "validate_scheduled",
    "write_schedule",
]

FORMAT = "flexhinge-schedule"
"""Value of the ``format`` field of a schedule file."""
VERSION = 1
DEADBAND = 1e-3
"""Smallest relative change of ``omega_par`` or ``gm`` that is applied.  The encoder's
resolution (1e-5 rad, 6e-4 deg) moves ``omega_par`` by about 2e-3 Hz, i.e. 5e-5 relative:
ten times below the deadband, so a still stage causes no parameter changes."""


class ScheduleError(ValueError):
    """A schedule table or file is malformed; the message names the file and the field."""


@dataclass(frozen=True)
class ScheduleTable:
    """``omega_par(theta)`` and ``gm(theta)`` of one leafspring's damping loop.

    Parameters
    ----------
    deflection_deg : tuple of float
        Increasing, non-negative deflections (nominal stage angle magnitude), deg.
    omega_par_hz : tuple of float
        Parasitic mode frequency at each deflection, Hz, > 0.
    gm : mapping of str to tuple of float
        Linear gain margin of the loop at each deflection, per law name, V/V, > 0.
    leafspring : str
        ``'a'`` or ``'b'``: which loop the gain margins belong to.
    source : str
        Where the table was made from (``model:rig``, ``bags:...``), for the record.
    law_parameters : mapping of str to mapping
        Per law, the normalised parameters a parameter-dependent ``gm`` (RFC) was computed for.
    """

    deflection_deg: tuple[float, ...]
    omega_par_hz: tuple[float, ...]
    gm: Mapping[str, tuple[float, ...]]
    leafspring: str = "a"
    source: str = ""
    law_parameters: Mapping[str, Mapping[str, float]] = field(default_factory=dict)

    def __post_init__(self) -> None:
        problem = _table_problem(self)
        if problem:
            raise ScheduleError(f"schedule table: {problem}")

    def laws(self) -> tuple[str, ...]:
        """The laws the table has a gain margin for."""
        return tuple(self.gm)

    def at(self, deflection_deg: float, law: str) -> tuple[float, float]:
        """``(omega_par_hz, gm)`` at a deflection (PCHIP in ``|theta|``, clamped to the table).

        Parameters
        ----------
        deflection_deg : float
            Stage angle, deg (the sign is ignored).
        law : str
            Law whose gain margin is wanted.

        Returns
        -------
        omega_par_hz, gm : float
        """
        x = np.asarray(self.deflection_deg)
        d = float(np.clip(abs(deflection_deg), x[0], x[-1]))
        return (_interpolate(x, self.omega_par_hz, d), _interpolate(x, self.gm[law], d))

    def to_dict(self) -> dict[str, Any]:
        """The JSON content of the table's file."""
        return {
            "format": FORMAT,
            "version": VERSION,
            "leafspring": self.leafspring,
            "source": self.source,
            "deflection_deg": list(self.deflection_deg),
            "omega_par_hz": list(self.omega_par_hz),
            "gm": {law: list(v) for law, v in self.gm.items()},
            "law_parameters": {law: dict(p) for law, p in self.law_parameters.items()},
        }


def _interpolate(x: np.ndarray, y: Sequence[float], at: float) -> float:
    if x.size == 1:
        return float(y[0])
    return float(scipy.interpolate.PchipInterpolator(x, np.asarray(y, dtype=float))(at))


def _table_problem(table: ScheduleTable) -> str:
    """The first problem of a table, naming the field ("" if none)."""
    x = np.asarray(table.deflection_deg, dtype=float)
    if x.ndim != 1 or x.size == 0:
        return "deflection_deg must be a non-empty list of numbers"
    if not np.all(np.isfinite(x)) or np.any(x < 0) or np.any(np.diff(x) <= 0):
        return (
            "deflection_deg must be finite, >= 0 and strictly increasing, got "
            f"{list(table.deflection_deg)}"
        )
    if not table.gm:
        return "gm must hold at least one law's gain margins"
    columns = {"omega_par_hz": table.omega_par_hz}
    columns.update({f"gm.{law}": v for law, v in table.gm.items()})
    for name, values in columns.items():
        v = np.asarray(values, dtype=float)
        if v.shape != x.shape:
            return f"{name} must have one value per deflection ({x.size}), got {v.size}"
        if not np.all(np.isfinite(v)) or np.any(v <= 0):
            return f"{name} must be finite and > 0, got {list(values)}"
    if table.leafspring not in ("a", "b"):
        return f"leafspring must be 'a' or 'b', got {table.leafspring!r}"
    return ""


def write_schedule(path: str | Path, table: ScheduleTable) -> Path:
    """Write a schedule table as JSON (atomically: a temporary file, then a rename).

    Parameters
    ----------
    path : str or pathlib.Path
        Target file (``.json``).
    table : ScheduleTable
        The table.

    Returns
    -------
    pathlib.Path
        The file written.
    """
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(table.to_dict(), indent=2) + "\n")
    tmp.replace(path)
    return path


def load_schedule(path: str | Path) -> ScheduleTable:
    """Read and check a schedule file.

    Parameters
    ----------
    path : str or pathlib.Path
        A file written by :func:`write_schedule` (or by hand in the same form).

    Returns
    -------
    ScheduleTable

    Raises
    ------
    ScheduleError
        One line naming the file, the field and the problem.
    """
    path = Path(path)
    try:
        content = json.loads(path.read_text())
    except OSError as err:
        raise ScheduleError(f"{path}: cannot read the schedule file ({err.strerror})") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as err:
        raise ScheduleError(f"{path}: not a JSON schedule file ({err})") from None
    if not isinstance(content, dict) or content.get("format") != FORMAT:
        raise ScheduleError(f"{path}: format must be {FORMAT!r} (not a schedule file)")
    try:
        gm = content["gm"]
        if not isinstance(gm, dict):
            raise ScheduleError(f"{path}: gm must map law names to lists of numbers")
        return ScheduleTable(
            deflection_deg=tuple(float(v) for v in content["deflection_deg"]),
            omega_par_hz=tuple(float(v) for v in content["omega_par_hz"]),
            gm={str(k): tuple(float(v) for v in col) for k, col in gm.items()},
            leafspring=str(content.get("leafspring", "a")),
            source=str(content.get("source", "")),
            law_parameters=dict(content.get("law_parameters", {})),
        )
    except KeyError as err:
        raise ScheduleError(f"{path}: the field {err.args[0]!r} is missing") from None
    except ScheduleError as err:
        raise ScheduleError(f"{path}: {str(err).removeprefix('schedule table: ')}") from None
    except (TypeError, ValueError) as err:
        raise ScheduleError(f"{path}: a column holds a non-number ({err})") from None


@dataclass(frozen=True)
class ScheduledSettings:
    """Validated damper settings with the schedule they follow (``table`` None: unscheduled).

    ``settings`` holds the table's ``omega_par_hz`` and ``gm`` at the angle of validation.
    """

    settings: DamperSettings
    table: ScheduleTable | None


def validate_scheduled(
    values: Mapping[str, Any], sample_rate_hz: float, theta_rad: float = 0.0
) -> ScheduledSettings:
    """Validate a complete damper request, the schedule included.

    With ``schedule`` set (a file path) and a law engaged, ``omega_par_hz`` and ``gm`` are
    replaced by the table's values at ``theta_rad`` before the damper's own validation, so that
    every rule (Nyquist, ranges) is checked on the values that will run.

    Parameters
    ----------
    values : mapping of str to Any
        Requested damper parameters (see :mod:`flexhinge_control.damper_params`).
    sample_rate_hz : float
        Sample rate of the damper.
    theta_rad : float, optional
        The stage angle now (the last measured one).

    Returns
    -------
    ScheduledSettings

    Raises
    ------
    ParameterError
        As :func:`damper_params.validate`, and, naming ``schedule``, for an unreadable table,
        a table without the law's gain margin, or absolute parameterisation.
    """
    path = values.get("schedule", damper_params.DAMPER_SPECS["schedule"].default)
    if not isinstance(path, str) or not path:
        return ScheduledSettings(damper_params.validate(values, sample_rate_hz), None)
    try:
        table = load_schedule(path)
    except ScheduleError as err:
        raise ParameterError("schedule", f"schedule: {err}") from None
    law = values.get("law", damper_params.DAMPER_SPECS["law"].default)
    if law == "off":
        return ScheduledSettings(damper_params.validate(values, sample_rate_hz), table)
    form = values.get("parameterisation", damper_params.DAMPER_SPECS["parameterisation"].default)
    if form != "normalised":
        raise ParameterError(
            "schedule",
            f"schedule needs parameterisation 'normalised' (it schedules omega_par_hz and gm), "
            f"got {form!r}",
        )
    if law not in table.gm:
        raise ParameterError(
            "schedule",
            f"schedule: {path} has no gm for law {law!r} (it has: {', '.join(table.laws())}); "
            f"make it with flexhinge-schedule --law {law}",
        )
    omega_par_hz, gm = table.at(math.degrees(theta_rad), law)
    merged = {**values, "omega_par_hz": omega_par_hz, "gm": gm}
    return ScheduledSettings(damper_params.validate(merged, sample_rate_hz), table)


class ScheduledDamper:
    """A :class:`~flexhinge_control.damper.Damper` whose ``omega_par`` and ``gm`` follow theta.

    Parameters
    ----------
    scheduled : ScheduledSettings
        Validated settings and their table (:func:`validate_scheduled`).
    history_s : float, optional
        Input history of the damper (warm starts), s.

    Notes
    -----
    Call :meth:`step` once per sample with the sensor voltage and the measured stage angle.
    Without a table (or with law ``off``) it is exactly the plain damper.
    """

    def __init__(self, scheduled: ScheduledSettings, *, history_s: float = 2.0) -> None:
        self.damper = Damper(scheduled.settings, history_s=history_s)
        self.update_count = 0
        self.rejected_count = 0
        self._adopt(scheduled)

    def _adopt(self, scheduled: ScheduledSettings) -> None:
        s = scheduled.settings
        self._table = scheduled.table if s.law != "off" else None
        self._running = s
        self._period = max(1, round(s.schedule_period_s * s.sample_rate_hz))
        self._max_log_step = s.schedule_rate_per_s * self._period / s.sample_rate_hz
        self._countdown = self._period

    @property
    def table(self) -> ScheduleTable | None:
        """The schedule followed (None when unscheduled or off)."""
        return self._table

    @property
    def settings(self) -> DamperSettings:
        """The settings running now (with the scheduled ``omega_par_hz`` and ``gm``)."""
        return self._running

    def configure(self, scheduled: ScheduledSettings) -> None:
        """Apply a new validated parameter set (bumpless, as :meth:`Damper.configure`)."""
        self.damper.configure(scheduled.settings)
        self._adopt(scheduled)

    def step(self, v_sensor_v: float, theta_rad: float) -> float:
        """Process one sample: follow the angle every ``schedule_period_s``, then damp.

        Parameters
        ----------
        v_sensor_v : float
            Piezo sensor voltage, V.
        theta_rad : float
            Measured stage angle, rad.

        Returns
        -------
        float
            Actuator voltage, V.
        """
        if self._table is not None:
            self._countdown -= 1
            if self._countdown <= 0:
                self._countdown = self._period
                self._follow(theta_rad)
        return self.damper.step(v_sensor_v)

    def _follow(self, theta_rad: float) -> None:
        if not math.isfinite(theta_rad):
            return
        s = self._running
        target_w, target_g = self._table.at(math.degrees(theta_rad), s.law)
        w = _rate_limited(s.omega_par_hz, target_w, self._max_log_step)
        g = _rate_limited(s.gm, target_g, self._max_log_step)
        if abs(math.log(w / s.omega_par_hz)) < DEADBAND and abs(math.log(g / s.gm)) < DEADBAND:
            return
        try:
            new = damper_params.merge(s, {"omega_par_hz": w, "gm": g})
        except ParameterError:
            self.rejected_count += 1  # e.g. omega_c at Nyquist: keep the running law
            return
        self.damper.configure(new)
        self._running = new
        self.update_count += 1

    def reset(self) -> None:
        """Clear the damper's state (see :meth:`Damper.reset`); the schedule stays."""
        self.damper.reset()


def _rate_limited(current: float, target: float, max_log_step: float) -> float:
    """Move ``current`` towards ``target`` by at most ``max_log_step`` in log."""
    step = math.log(target / current)
    step = max(-max_log_step, min(max_log_step, step))
    return current * math.exp(step)
