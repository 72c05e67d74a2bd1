"""The thesis' tuning method for the PPF / RFC dampers, made precise (pure numerics, no rclpy).

Method (thesis section "Optimal parameter tuning", docs/architecture.md, "Tuning"):

* **Loop.** Identical laws on leafsprings A and B (``V1a = C_s V1b``, ``V2a = C_s V2b``, signs as
  in :mod:`flexhinge_control.resonant`); performance channel F -> z1 with both dampers closed.
* **Normalisation.** ``K/gm``, ``zeta_c``, ``omega_c/omega_par`` with ``gm`` the gain margin of the
  leafspring-A loop alone and ``omega_par`` the parasitic frequency (:mod:`.plant_props`).
* **Grid.** ``0.3 <= K/gm <= 1``, ``0.01 <= zeta_c <= 0.5``, ``1 <= omega_c/omega_par <= 3``,
  linearly spaced, resolution a parameter (:class:`Grid`).
* **Criterion.** The H2 norm of F -> z1.  Model source: exact (closed-loop eigen-decomposition in
  batch, Lyapunov fallback; :mod:`.closed_loop`).  FRF source: ``sqrt(1/pi int |H(jw)|^2 dw)``
  over the measured band (trapezoid on the data points) -- a band-limited H2.
* **Constraints.** Model: every closed-loop pole strictly in the left half plane.  Both:
  ``1/Ms >= 0.3`` on the loop ``ms_loop``.  Default ``'a'``: the leafspring-A loop alone (the loop
  ``gm`` is defined on, so ``K/gm -> 1`` and ``1/Ms -> 0`` describe the same loop, and the one whose
  Nyquist plot the thesis' sensitivity argument refers to); ``'a_closed_b'`` (A's loop with damper
  B closed) and ``'mimo'`` (smallest singular value of ``I - C_s G_yu``) are available and always
  reported at the optimum.
* **Optimum.** Per deflection the feasible grid minimiser; optimal region ``H2 <= 1.02 H2min``;
  the tuned parameters are the mean of the per-deflection minimisers (deflections 2.8 / 5.7 /
  8.5 deg by default), then evaluated at every deflection (stability, 1/Ms, H2 and peak
  reductions).

Public entry points: :func:`tune`, :func:`evaluate`, :func:`closed_loop_response`,
:class:`ModelSource`, :class:`FrdSource`, :class:`Grid`.
"""

from __future__ import annotations

import math
import sys
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TextIO

import control
import numpy as np
from scipy.optimize import minimize_scalar

from flexhinge_tuning.closed_loop import (
    LOOPS,
    SUB_INPUTS,
    SUB_OUTPUTS,
    SubPlant,
    closed_loop_batch,
    closed_loop_f_z1,
    h2_batch,
    h2_lyapunov,
    inv_ms_batch,
    inv_ms_from_response,
    inv_ms_grid,
    sub_plant,
)
from flexhinge_tuning.errors import TuningInputError
from flexhinge_tuning.plant_props import (
    DEFAULT_PEAK_BAND_HZ,
    GM_REFERENCE_SHAPE,
    GainMargin,
    PlantProperties,
    frd_gain_margin,
    model_gain_margin,
    omega_par_from_response,
    peak_in_band,
)
from flexhinge_tuning.thesis import DEFLECTIONS_DEG

__all__ = [
    "DeflectionSearch",
    "FrdSource",
    "Grid",
    "ModelSource",
    "PointEvaluation",
    "ProgressCallback",
    "TuningResult",
    "as_source",
    "closed_loop_response",
    "evaluate",
    "text_progress",
    "tune",
]

ProgressCallback = Callable[[int, int, str], None]
"""``progress(done, total, message)``: grid points evaluated so far out of ``total``."""

LAWS = ("ppf", "rfc")


def _check_law(law: str) -> str:
    if law not in LAWS:
        raise TuningInputError(f"law must be 'ppf' or 'rfc', got {law!r}")
    return law


# -- grid --------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Grid:
    """The search window and its resolution (linear spacing on every axis).

    Parameters
    ----------
    n : int or tuple of 3 int
        Points per axis ``(K/gm, zeta_c, omega_c/omega_par)``; an int means the same on all.
    gain_ratio, zeta, freq_ratio : tuple of 2 float
        ``(lo, hi)`` of each axis (thesis eqs. 4-6 by default).
    """

    n: int | tuple[int, int, int] = 21
    gain_ratio: tuple[float, float] = (0.3, 1.0)
    zeta: tuple[float, float] = (0.01, 0.5)
    freq_ratio: tuple[float, float] = (1.0, 3.0)

    def __post_init__(self) -> None:
        n = self.n
        if isinstance(n, (int, np.integer)):
            n = (int(n),) * 3
        n = tuple(int(v) for v in n)
        if len(n) != 3:
            raise TuningInputError(f"grid n must be an int or 3 ints, got {self.n!r}")
        object.__setattr__(self, "n", n)
        for name, (lo, hi), k in zip(
            ("gain_ratio", "zeta", "freq_ratio"),
            (self.gain_ratio, self.zeta, self.freq_ratio),
            n,
            strict=True,
        ):
            if k < 1:
                raise TuningInputError(f"empty grid window: {name} has {k} points (needs >= 1)")
            if not (math.isfinite(lo) and math.isfinite(hi)) or lo > hi:
                raise TuningInputError(
                    f"empty grid window: {name} = ({lo:g}, {hi:g}) needs finite lo <= hi"
                )
            if lo <= 0:
                raise TuningInputError(f"grid window {name} = ({lo:g}, {hi:g}) must be > 0")
            if k == 1 and lo != hi:
                raise TuningInputError(
                    f"grid {name} has 1 point but a window ({lo:g}, {hi:g}): "
                    "give lo == hi or more points"
                )

    @property
    def shape(self) -> tuple[int, int, int]:
        """``(nK, nzeta, nomega)``."""
        return self.n  # type: ignore[return-value]

    @property
    def size(self) -> int:
        """Number of grid points."""
        a, b, c = self.shape
        return a * b * c

    def axes(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The three axes (normalised values)."""
        nk, nz, nw = self.shape
        return (
            np.linspace(*self.gain_ratio, nk),
            np.linspace(*self.zeta, nz),
            np.linspace(*self.freq_ratio, nw),
        )

    def points(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Flattened ``(K/gm, zeta, ratio)`` of all points, C order over :attr:`shape`."""
        kk, zz, ww = np.meshgrid(*self.axes(), indexing="ij")
        return kk.ravel(), zz.ravel(), ww.ravel()

    def window_corners(self) -> tuple[tuple[float, float], ...]:
        """The four ``(zeta, ratio)`` corners of the shape window."""
        return tuple((z, w) for z in self.zeta for w in self.freq_ratio)

    def to_dict(self) -> dict[str, Any]:
        """JSON-able description."""
        return {
            "n": list(self.shape),
            "gain_ratio": list(self.gain_ratio),
            "zeta": list(self.zeta),
            "freq_ratio": list(self.freq_ratio),
        }


# -- sources -----------------------------------------------------------------------------------


class ModelSource:
    """A plant model as tuning source (a calibration name, file, or PlantModel object).

    Parameters
    ----------
    model : str, pathlib.Path or PlantModel
        ``"model"`` / ``"rig"``, a ``.toml`` / ``.npz`` / ``.mat`` file, or a loaded model.
    name : str, optional
        Name in reports (default: the model's).
    gm_reference : tuple of float
        Reference shape of a shape-dependent gain margin (see :mod:`.plant_props`).
    gm : float or mapping, optional
        Override gm (one value, or per deflection).
    """

    kind = "model"

    def __init__(
        self,
        model: Any,
        *,
        name: str | None = None,
        gm_reference: tuple[float, float] = GM_REFERENCE_SHAPE,
        gm: float | Mapping[float, float] | None = None,
    ) -> None:
        if isinstance(model, (str, Path)):
            from flexhinge_plant.plant_model import load_model

            model = load_model(model)
        for attr in ("matrices", "frequency_response", "parasitic_frequency_hz"):
            if not hasattr(model, attr):
                raise TuningInputError(f"model source needs a PlantModel (missing .{attr})")
        self.model = model
        self.name = name or str(getattr(model, "name", "model"))
        self.gm_reference = gm_reference
        self._gm_override = gm
        self._plants: dict[float, SubPlant] = {}
        self._props: dict[tuple[float, str], PlantProperties] = {}

    def _check_deflection(self, deg: float) -> float:
        lo, hi = self.model.deflection_range_deg
        deg = float(deg)
        if not lo - 1e-9 <= deg <= hi + 1e-9:
            raise TuningInputError(
                f"deflection {deg:g} deg is outside the model's range [{lo:g}, {hi:g}] deg"
            )
        return deg

    def sub_plant(self, deg: float) -> SubPlant:
        """The well-conditioned 3x3 sub-plant at a deflection (cached)."""
        deg = self._check_deflection(deg)
        if deg not in self._plants:
            self._plants[deg] = sub_plant(*self.model.matrices(deg))
        return self._plants[deg]

    def response(self, deg: float, freq_hz: np.ndarray) -> np.ndarray:
        """Exact 3x3 response ``[z1, V1b, V2b] x [F, V1a, V2a]`` (the model's own evaluation)."""
        deg = self._check_deflection(deg)
        full = self.model.frequency_response(deg, np.asarray(freq_hz, dtype=float))
        return full[np.ix_([1, 3, 4], [1, 2, 3])]

    def properties(self, deg: float, law: str, corners=()) -> PlantProperties:
        """``omega_par`` and ``gm`` at a deflection for a law (cached)."""
        deg = self._check_deflection(deg)
        key = (deg, law)
        if key not in self._props:
            fpar = float(self.model.parasitic_frequency_hz(deg))
            sp = self.sub_plant(deg)
            f_max = max(20_000.0, 20.0 * float(np.abs(sp.poles).max()) / (2 * math.pi))
            override = self._gm_override
            if override is not None:
                val = override[deg] if isinstance(override, Mapping) else float(override)
                gm = GainMargin(float(val), math.nan, law, *self.gm_reference, math.nan, "given")
            else:
                gm = model_gain_margin(
                    lambda f: sp.entry_response(1, 1, f),
                    law,
                    fpar,
                    reference=self.gm_reference,
                    corners=tuple(corners),
                    f_max_hz=f_max,
                )
            if not (math.isfinite(gm.value) and gm.value > 0):
                raise TuningInputError(
                    f"the leafspring-A gain margin for {law.upper()} at {deg:g} deg is "
                    f"{gm.value}: K/gm is undefined (an RFC loop needs actuator-channel lag in "
                    "the model, docs/architecture.md, Tuning); pass gm explicitly"
                )
            self._props[key] = PlantProperties(deg, fpar, gm)
        return self._props[key]


def _frd_block(frd: Any, deg: float) -> tuple[np.ndarray, np.ndarray]:
    """(freq_hz, G (3,3,nf)) of the sub-plant channels from a named FRD (or FrfEstimate)."""
    if hasattr(frd, "frd") and not isinstance(frd, control.FrequencyResponseData):
        frd = frd.frd
    if not isinstance(frd, control.FrequencyResponseData):
        raise TuningInputError(
            f"FRF data at {deg:g} deg must be a control."
            f"FrequencyResponseData, got {type(frd).__name__}"
        )
    ins, outs = list(frd.input_labels), list(frd.output_labels)
    missing = [
        f"{i}->{o}" for o in SUB_OUTPUTS for i in SUB_INPUTS if i not in ins or o not in outs
    ]
    if missing:
        raise TuningInputError(
            f"FRF-based tuning at {deg:g} deg needs the responses from F, V1a and V2a to z1, "
            f"V1b and V2b (one identification per input); missing: {', '.join(missing)}"
        )
    data = np.asarray(frd.frdata)
    g = data[np.ix_([outs.index(o) for o in SUB_OUTPUTS], [ins.index(i) for i in SUB_INPUTS])]
    bad = [
        f"{SUB_INPUTS[i]}->{SUB_OUTPUTS[o]}"
        for o in range(3)
        for i in range(3)
        if not np.all(np.isfinite(g[o, i]))
    ]
    if bad:
        raise TuningInputError(
            f"FRF data at {deg:g} deg has NaN/inf entries in "
            f"{', '.join(bad)} (an input was not identified?)"
        )
    f = np.asarray(frd.omega, dtype=float) / (2 * math.pi)
    if f.size < 8:
        raise TuningInputError(f"FRF data at {deg:g} deg has only {f.size} frequencies")
    return f, g


class FrdSource:
    """Measured (or simulated) FRF data as tuning source: no model involved.

    Parameters
    ----------
    data : mapping
        Deflection (deg) -> ``control.FrequencyResponseData`` (or an
        :class:`~flexhinge_tuning.frf.FrfEstimate`) with inputs including ``F, V1a, V2a`` and
        outputs including ``z1, V1b, V2b`` (e.g. the 5x4 of :func:`~.frf.assemble_frd`).
    name : str
        Name in reports.
    band_hz : tuple of float
        Band searched for the parasitic peak.
    gm : float or mapping, optional
        Gain margin (one value or per deflection); required for RFC.
    dc_gain : float or mapping, optional
        V1a -> V1b DC gain for the PPF margin (default: extrapolated from the data).
    omega_par_hz : mapping, optional
        Override the parasitic frequency per deflection.
    h2_band_hz : tuple of float, optional
        Restrict the H2 integration to a band (default: all data).
    """

    kind = "frd"

    def __init__(
        self,
        data: Mapping[float, Any],
        *,
        name: str = "measured",
        band_hz: tuple[float, float] = DEFAULT_PEAK_BAND_HZ,
        gm: float | Mapping[float, float] | None = None,
        dc_gain: float | Mapping[float, float] | None = None,
        omega_par_hz: Mapping[float, float] | None = None,
        h2_band_hz: tuple[float, float] | None = None,
    ) -> None:
        if not data:
            raise TuningInputError("FRF source needs data for at least one deflection")
        self.name = name
        self.band_hz = band_hz
        self.h2_band_hz = h2_band_hz
        self._gm = gm
        self._dc = dc_gain
        self._fpar = dict(omega_par_hz or {})
        self._data = {float(k): v for k, v in data.items()}
        self._blocks: dict[float, tuple[np.ndarray, np.ndarray]] = {}
        self._props: dict[tuple[float, str], PlantProperties] = {}

    def _key(self, deg: float) -> float:
        for k in self._data:
            if abs(k - float(deg)) < 1e-6:
                return k
        have = ", ".join(f"{k:g}" for k in sorted(self._data))
        raise TuningInputError(f"no FRF data for {float(deg):g} deg (have: {have} deg)")

    @staticmethod
    def _pick(value: Any, deg: float) -> Any:
        if value is None or not isinstance(value, Mapping):
            return value
        for k, v in value.items():
            if abs(float(k) - deg) < 1e-6:
                return v
        return None

    def block(self, deg: float) -> tuple[np.ndarray, np.ndarray]:
        """``(freq_hz, G)`` with ``G`` (3, 3, nf) ``[z1, V1b, V2b] x [F, V1a, V2a]``."""
        k = self._key(deg)
        if k not in self._blocks:
            self._blocks[k] = _frd_block(self._data[k], k)
        return self._blocks[k]

    def h2_weights(self, deg: float) -> np.ndarray:
        """Trapezoid weights (rad/s) of the H2 integral on the data frequencies."""
        f, _ = self.block(deg)
        w = 2 * math.pi * f
        sel = np.ones(f.size, dtype=bool)
        if self.h2_band_hz is not None:
            sel = (f >= self.h2_band_hz[0]) & (f <= self.h2_band_hz[1])
            if sel.sum() < 2:
                raise TuningInputError(f"no FRF data inside h2_band_hz {self.h2_band_hz}")
        wt = np.zeros(f.size)
        idx = np.nonzero(sel)[0]
        dw = np.diff(w[idx])
        wt[idx[:-1]] += 0.5 * dw
        wt[idx[1:]] += 0.5 * dw
        return wt

    def properties(self, deg: float, law: str, corners=()) -> PlantProperties:
        """``omega_par`` and ``gm`` from the data (gm for RFC must be given)."""
        k = self._key(deg)
        key = (k, law)
        if key not in self._props:
            f, g = self.block(k)
            fpar = self._pick(self._fpar, k)
            if fpar is None:
                fpar = omega_par_from_response(f, g[0, 0], g[1, 1], self.band_hz)
            given = self._pick(self._gm, k)
            if given is not None:
                gm = GainMargin(float(given), math.nan, law, *GM_REFERENCE_SHAPE, math.nan, "given")
            else:
                gm = frd_gain_margin(f, g[1, 1], law, float(fpar), dc_gain=self._pick(self._dc, k))
            if not (math.isfinite(gm.value) and gm.value > 0):
                raise TuningInputError(
                    f"gain margin from the FRF data at {k:g} deg is {gm.value}; pass gm explicitly"
                )
            self._props[key] = PlantProperties(k, float(fpar), gm)
        return self._props[key]


def as_source(source: Any) -> ModelSource | FrdSource:
    """Wrap a model name / file / PlantModel or a mapping of FRDs into a tuning source."""
    if isinstance(source, (ModelSource, FrdSource)):
        return source
    if isinstance(source, Mapping):
        return FrdSource(source)
    return ModelSource(source)


# -- results -----------------------------------------------------------------------------------


@dataclass
class DeflectionSearch:
    """The grid search at one deflection.

    Arrays are shaped like :attr:`Grid.shape` ``(nK, nzeta, nomega)``; ``h2`` is ``inf`` where the
    closed loop is unstable or ill-posed.
    """

    deflection_deg: float
    omega_par_hz: float
    gm: GainMargin
    h2_open: float
    h2: np.ndarray
    inv_ms: np.ndarray
    stable: np.ndarray
    feasible: np.ndarray
    minimiser: tuple[float, float, float]
    minimiser_index: tuple[int, int, int]
    h2_min: float
    region: np.ndarray
    n_fallback: int = 0
    stability_checked: bool = True
    realisation: str = ""

    @property
    def h2_ratio(self) -> np.ndarray:
        """``h2 / h2_open``."""
        return self.h2 / self.h2_open

    def summary(self) -> dict[str, Any]:
        """JSON-able summary (no arrays)."""
        return {
            "deflection_deg": self.deflection_deg,
            "omega_par_hz": self.omega_par_hz,
            "gm": self.gm.value,
            "gm_frequency_hz": self.gm.frequency_hz,
            "gm_spread": self.gm.spread,
            "gm_source": self.gm.source,
            "h2_open": self.h2_open,
            "h2_min": self.h2_min,
            "h2_min_reduction_pct": 100.0 * (1.0 - self.h2_min / self.h2_open),
            "minimiser": list(self.minimiser),
            "n_points": int(self.h2.size),
            "n_stable": int(self.stable.sum()),
            "n_feasible": int(self.feasible.sum()),
            "n_region": int(self.region.sum()),
            "n_lyapunov_fallback": self.n_fallback,
            "stability_checked": self.stability_checked,
            "realisation": self.realisation,
        }


@dataclass
class PointEvaluation:
    """Closed-loop figures at one parameter point and deflection."""

    deflection_deg: float
    law: str
    gain_ratio: float
    zeta: float
    freq_ratio: float
    gain: float
    omega_c_hz: float
    omega_par_hz: float
    gm: float
    stable: bool | None
    max_pole_real: float
    h2: float
    h2_open: float
    h2_check: float
    h2_check_route: str
    peak_open_db: float
    peak_open_hz: float
    peak_closed_db: float
    peak_closed_hz: float
    inv_ms: dict[str, float]
    inv_ms_hz: dict[str, float]
    ms_loop: str
    ms_min: float

    @property
    def h2_reduction(self) -> float:
        """``1 - h2 / h2_open``."""
        return 1.0 - self.h2 / self.h2_open

    @property
    def peak_reduction_db(self) -> float:
        """Open-loop minus closed-loop F -> z1 peak (dB)."""
        return self.peak_open_db - self.peak_closed_db

    @property
    def feasible(self) -> bool:
        """Stable (or unchecked) and ``1/Ms >= ms_min`` on the chosen loop."""
        return (self.stable is not False) and self.inv_ms[self.ms_loop] >= self.ms_min

    def to_dict(self) -> dict[str, Any]:
        """JSON-able form."""
        out = {k: v for k, v in self.__dict__.items()}
        out["h2_reduction_pct"] = 100.0 * self.h2_reduction
        out["peak_reduction_db"] = self.peak_reduction_db
        out["feasible"] = self.feasible
        return out


@dataclass
class TuningResult:
    """Result of :func:`tune`.

    Attributes
    ----------
    law : str
        ``'ppf'`` or ``'rfc'``.
    source_name, source_kind : str
        Where the plant came from (``'model'`` or ``'frd'``).
    grid : Grid
        The grid.
    ms_min, ms_loop, region_tol : float, str, float
        Constraint and optimal-region settings.
    searches : tuple of DeflectionSearch
        One per deflection.
    optimum : tuple of float
        Mean of the per-deflection minimisers ``(K/gm, zeta_c, omega_c/omega_par)``.
    evaluations : tuple of PointEvaluation
        The optimum evaluated at every deflection.
    elapsed_s : float
        Wall time of the search.
    """

    law: str
    source_name: str
    source_kind: str
    grid: Grid
    ms_min: float
    ms_loop: str
    region_tol: float
    searches: tuple[DeflectionSearch, ...]
    optimum: tuple[float, float, float]
    evaluations: tuple[PointEvaluation, ...]
    elapsed_s: float
    source: Any = field(default=None, repr=False)
    notes: tuple[str, ...] = ()

    @property
    def deflections(self) -> tuple[float, ...]:
        """The deflections searched."""
        return tuple(s.deflection_deg for s in self.searches)

    @property
    def n_evaluations(self) -> int:
        """Closed-loop evaluations done."""
        return sum(s.h2.size for s in self.searches)

    def absolute_parameters(self, deflection_deg: float) -> tuple[float, float, float]:
        """``(K, zeta_c, omega_c_hz)`` of the optimum at a searched deflection."""
        for e in self.evaluations:
            if abs(e.deflection_deg - deflection_deg) < 1e-9:
                return e.gain, e.zeta, e.omega_c_hz
        raise TuningInputError(f"{deflection_deg:g} deg was not searched")

    def to_dict(self) -> dict[str, Any]:
        """JSON-able summary (grid arrays excluded)."""
        return {
            "law": self.law,
            "source": self.source_name,
            "source_kind": self.source_kind,
            "grid": self.grid.to_dict(),
            "ms_min": self.ms_min,
            "ms_loop": self.ms_loop,
            "ms_loop_description": LOOPS[self.ms_loop],
            "region_tol": self.region_tol,
            "optimum": list(self.optimum),
            "searches": [s.summary() for s in self.searches],
            "evaluations": [e.to_dict() for e in self.evaluations],
            "elapsed_s": self.elapsed_s,
            "n_evaluations": self.n_evaluations,
            "notes": list(self.notes),
        }


# -- progress ----------------------------------------------------------------------------------


def text_progress(stream: TextIO | None = None, width: int = 30) -> ProgressCallback:
    """A progress callback drawing a one-line bar (``\\r``-updated) on ``stream`` (stderr)."""
    out = stream if stream is not None else sys.stderr
    state = {"last": -1}

    def bar(done: int, total: int, message: str) -> None:
        frac = done / total if total else 1.0
        pct = int(100 * frac)
        if pct == state["last"] and done < total:
            return
        state["last"] = pct
        filled = int(width * frac)
        out.write(f"\r[{'#' * filled}{'.' * (width - filled)}] {pct:3d}% {message:<40.40}")
        if done >= total:
            out.write("\n")
        out.flush()

    return bar


# -- evaluation helpers ------------------------------------------------------------------------


def _peak_model(
    src: ModelSource,
    deg: float,
    fpar: float,
    law: str | None = None,
    point: tuple[float, float, float] | None = None,
) -> tuple[float, float]:
    """Largest |F -> z1| (dB) in [0.5, 2] omega_par: dense grid then a bounded optimiser."""

    sp = src.sub_plant(deg)  # equal to the model's own response to ~1e-9 (tested), faster

    def mag(f: np.ndarray) -> np.ndarray:
        g = sp.response(f)
        if law is None or point is None:
            return np.abs(g[0, 0])
        k, z, wc = point
        return np.abs(closed_loop_f_z1(g, f, law, np.array([k]), np.array([z]), np.array([wc]))[0])

    f = np.geomspace(0.5 * fpar, 2.0 * fpar, 3000)
    m = mag(f)
    i = int(np.argmax(m))
    lo, hi = f[max(i - 1, 0)], f[min(i + 1, f.size - 1)]
    res = minimize_scalar(
        lambda x: -float(mag(np.array([x]))[0]),
        bounds=(lo, hi),
        method="bounded",
        options={"xatol": 1e-7 * fpar},
    )
    best = max(-res.fun, m[i])
    f_best = float(res.x) if -res.fun >= m[i] else float(f[i])
    return 20 * math.log10(best), f_best


def _h2_frd(h: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """Band-limited H2 ``sqrt(1/pi sum w |H|^2)`` along the last axis."""
    return np.sqrt(np.sum(np.abs(h) ** 2 * weights, axis=-1) / math.pi)


def _inv_ms_all(src, deg, law, k, z, wc) -> tuple[dict[str, float], dict[str, float]]:
    vals, freqs = {}, {}
    for loop in LOOPS:
        if src.kind == "model":
            v, fa = inv_ms_batch(
                src.sub_plant(deg), law, np.array([k]), np.array([z]), np.array([wc]), loop
            )
        else:
            f, g = src.block(deg)
            v, fa = inv_ms_from_response(
                g[1:, 1:], f, law, np.array([k]), np.array([z]), np.array([wc]), loop
            )
        vals[loop], freqs[loop] = float(v[0]), float(fa[0])
    return vals, freqs


def evaluate(
    source: Any,
    law: str,
    params: Sequence[float],
    deflection_deg: float,
    *,
    ms_loop: str = "a",
    ms_min: float = 0.3,
) -> PointEvaluation:
    """Evaluate one normalised parameter point at one deflection.

    Parameters
    ----------
    source : ModelSource, FrdSource or anything :func:`as_source` accepts
        The plant.
    law : {'ppf', 'rfc'}
        Law.
    params : sequence of 3 float
        ``(K/gm, zeta_c, omega_c/omega_par)``.
    deflection_deg : float
        Deflection.
    ms_loop, ms_min : str, float
        Which loop's 1/Ms decides feasibility, and the bound.

    Returns
    -------
    PointEvaluation
        Model: stability from the closed-loop poles, H2 by the batch route and checked by
        scipy's Lyapunov solver on the balanced closed loop, peaks on the model's own frequency
        response.  FRF: band-limited H2 and peaks on the data, stability not checked
        (``stable=None``).
    """
    src = as_source(source)
    _check_law(law)
    if ms_loop not in LOOPS:
        raise TuningInputError(f"ms_loop must be one of {tuple(LOOPS)}, got {ms_loop!r}")
    if len(params) != 3:
        raise TuningInputError(f"params must be (K/gm, zeta_c, omega_c/omega_par), got {params}")
    r, z, q = (float(v) for v in params)
    props = src.properties(deflection_deg, law)
    deg = props.deflection_deg
    fpar, gm = props.omega_par_hz, props.gm.value
    k, wc = r * gm, q * 2 * math.pi * fpar
    inv_ms, inv_ms_hz = _inv_ms_all(src, deg, law, k, z, wc)
    if src.kind == "model":
        sp = src.sub_plant(deg)
        a, b, c, d, ok = closed_loop_batch(sp, law, np.array([k]), np.array([z]), np.array([wc]))
        h2, max_re, _ = h2_batch(a, b, c, d)
        stable = bool(ok[0] and max_re[0] < 0)
        h2_cl = float(h2[0])
        h2_chk = h2_lyapunov(a[0], b[0], c[0]) if stable else math.inf
        h2_open = h2_lyapunov(sp.a, sp.b[:, 0], sp.c[0])
        pk_o, f_o = _peak_model(src, deg, fpar)
        if stable:
            pk_c, f_c = _peak_model(src, deg, fpar, law, (k, z, wc))
        else:
            pk_c, f_c = math.inf, math.nan
        return PointEvaluation(
            deg,
            law,
            r,
            z,
            q,
            k,
            q * fpar,
            fpar,
            gm,
            stable,
            float(max_re[0]),
            h2_cl,
            h2_open,
            h2_chk,
            "scipy solve_continuous_lyapunov (balanced closed loop)",
            pk_o,
            f_o,
            pk_c,
            f_c,
            inv_ms,
            inv_ms_hz,
            ms_loop,
            ms_min,
        )
    f, g = src.block(deg)
    wts = src.h2_weights(deg)
    h = closed_loop_f_z1(g, f, law, np.array([k]), np.array([z]), np.array([wc]))[0]
    h2_cl = float(_h2_frd(h, wts))
    h2_open = float(_h2_frd(g[0, 0], wts))
    band = (0.5 * fpar, 2.0 * fpar)
    f_o, pk_o = peak_in_band(f, g[0, 0], band)
    f_c, pk_c = peak_in_band(f, h, band)
    return PointEvaluation(
        deg,
        law,
        r,
        z,
        q,
        k,
        q * fpar,
        fpar,
        gm,
        None,
        math.nan,
        h2_cl,
        h2_open,
        math.nan,
        "",
        pk_o,
        f_o,
        pk_c,
        f_c,
        inv_ms,
        inv_ms_hz,
        ms_loop,
        ms_min,
    )


def closed_loop_response(
    source: Any,
    law: str | None,
    params: Sequence[float] | None,
    deflection_deg: float,
    freq_hz: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """F -> z1 with both dampers closed (``law=None``: open loop): ``(freq_hz, H)``.

    For an FRF source ``freq_hz`` is ignored (the data frequencies are used).
    """
    src = as_source(source)
    if src.kind == "model":
        f = np.asarray(freq_hz, dtype=float) if freq_hz is not None else np.geomspace(1, 500, 4000)
        g = src.response(deflection_deg, f)
    else:
        f, g = src.block(deflection_deg)
    if law is None or params is None:
        return f, g[0, 0].copy()
    props = src.properties(deflection_deg, _check_law(law))
    r, z, q = (float(v) for v in params)
    k, wc = r * props.gm.value, q * 2 * math.pi * props.omega_par_hz
    return f, closed_loop_f_z1(g, f, law, np.array([k]), np.array([z]), np.array([wc]))[0]


# -- the search --------------------------------------------------------------------------------


def _search(
    src,
    law: str,
    deg: float,
    grid: Grid,
    ms_min: float,
    ms_loop: str,
    region_tol: float,
    progress: ProgressCallback | None,
    done0: int,
    total: int,
    chunk: int,
) -> DeflectionSearch:
    props = src.properties(deg, law, corners=grid.window_corners())
    deg = props.deflection_deg
    fpar, gm = props.omega_par_hz, props.gm.value
    kr, zz, wr = grid.points()
    k = kr * gm
    wc = wr * 2 * math.pi * fpar
    p = kr.size
    h2 = np.empty(p)
    stable = np.ones(p, dtype=bool)
    n_fallback = 0
    label = f"{law.upper()} {deg:g} deg"
    realisation = "FRF data"
    if src.kind == "model":
        sp = src.sub_plant(deg)
        realisation = (
            f"{'modal' if sp.modal else 'balanced (eigenvectors ill-conditioned)'}, "
            f"{sp.n_states} states, eigenvector condition {sp.eigvec_cond:.1e}"
        )
        h2_open = h2_lyapunov(sp.a, sp.b[:, 0], sp.c[0])
        for lo in range(0, p, chunk):
            hi = min(lo + chunk, p)
            a, b, c, d, ok = closed_loop_batch(sp, law, k[lo:hi], zz[lo:hi], wc[lo:hi])
            h, max_re, nf = h2_batch(a, b, c, d)
            n_fallback += nf
            st = ok & (max_re < 0)
            stable[lo:hi] = st
            h2[lo:hi] = np.where(st, h, math.inf)
            if progress:
                progress(done0 + int(0.75 * hi), total, f"{label}: H2")
        ns = grid.shape[1] * grid.shape[2]
        inv_ms, _ = inv_ms_grid(
            sp, law, k[::ns], zz[:ns], wc[:ns], ms_loop, refine_below=1.25 * ms_min + 0.05
        )
        inv_ms = inv_ms.ravel()
    else:
        f, g = src.block(deg)
        wts = src.h2_weights(deg)
        h2_open = float(_h2_frd(g[0, 0], wts))
        for lo in range(0, p, chunk):
            hi = min(lo + chunk, p)
            hcl = closed_loop_f_z1(g, f, law, k[lo:hi], zz[lo:hi], wc[lo:hi])
            h2[lo:hi] = _h2_frd(hcl, wts)
            if progress:
                progress(done0 + int(0.75 * hi), total, f"{label}: H2 (FRF)")
        inv_ms, _ = inv_ms_from_response(g[1:, 1:], f, law, k, zz, wc, ms_loop)
        bad = ~np.isfinite(h2)
        stable[bad] = False
        h2[bad] = math.inf
    if progress:
        progress(done0 + p, total, f"{label}: done")
    feasible = stable & np.isfinite(h2) & (inv_ms >= ms_min)
    if not feasible.any():
        raise TuningInputError(
            f"no grid point satisfies the constraints for {law.upper()} at {deg:g} deg: "
            f"{int(stable.sum())} of {p} closed loops stable, "
            f"{int((stable & (inv_ms >= ms_min)).sum())} of them with 1/Ms >= {ms_min:g} on "
            f"loop '{ms_loop}'; widen the grid window or lower ms_min"
        )
    masked = np.where(feasible, h2, math.inf)
    i = int(np.argmin(masked))
    h2_min = float(masked[i])
    region = feasible & (h2 <= (1.0 + region_tol) * h2_min)
    shape = grid.shape
    idx = tuple(int(v) for v in np.unravel_index(i, shape))
    return DeflectionSearch(
        deg,
        fpar,
        props.gm,
        float(h2_open),
        h2.reshape(shape),
        inv_ms.reshape(shape),
        stable.reshape(shape),
        feasible.reshape(shape),
        (float(kr[i]), float(zz[i]), float(wr[i])),
        idx,
        h2_min,
        region.reshape(shape),
        n_fallback,
        src.kind == "model",
        realisation,
    )


def tune(
    source: Any,
    law: str,
    deflections: Sequence[float] = DEFLECTIONS_DEG,
    grid: Grid | int | None = None,
    *,
    ms_min: float = 0.3,
    ms_loop: str = "a",
    region_tol: float = 0.02,
    progress: ProgressCallback | None = None,
    chunk: int = 1500,
) -> TuningResult:
    """Tune a damping law by the thesis' grid search.

    Parameters
    ----------
    source : ModelSource, FrdSource, str, pathlib.Path, PlantModel or mapping
        The plant: a model (calibration name / file / object) or FRF data per deflection
        (mapping deflection -> 5x4 ``FrequencyResponseData``).
    law : {'ppf', 'rfc'}
        Law to tune.
    deflections : sequence of float
        Deflections (deg) searched; the optimum is the mean of their minimisers.
    grid : Grid or int, optional
        Window and resolution (an int: that many points per axis on the thesis window;
        default ``Grid()``, 21 per axis).
    ms_min : float
        Lower bound on ``1/Ms`` (thesis: 0.3).
    ms_loop : {'a', 'a_closed_b', 'mimo'}
        Loop the bound applies to (see :data:`flexhinge_tuning.closed_loop.LOOPS`).
    region_tol : float
        Optimal region ``H2 <= (1 + region_tol) H2min``.
    progress : callable, optional
        ``progress(done, total, message)`` (e.g. :func:`text_progress`).
    chunk : int
        Grid points per batch.

    Returns
    -------
    TuningResult
        Searches, optimum and its evaluation at every deflection.

    Raises
    ------
    TuningInputError
        Unknown law/loop, empty grid window, deflections missing from the source, or no
        feasible point.
    """
    t0 = time.perf_counter()
    _check_law(law)
    if ms_loop not in LOOPS:
        raise TuningInputError(f"ms_loop must be one of {tuple(LOOPS)}, got {ms_loop!r}")
    if not 0 <= ms_min < 1:
        raise TuningInputError(f"ms_min must be in [0, 1), got {ms_min}")
    if grid is None:
        grid = Grid()
    elif not isinstance(grid, Grid):
        grid = Grid(n=grid)
    degs = [float(d) for d in deflections]
    if not degs:
        raise TuningInputError("tune needs at least one deflection")
    src = as_source(source)
    total = grid.size * len(degs)
    searches = []
    for j, deg in enumerate(degs):
        searches.append(
            _search(
                src,
                law,
                deg,
                grid,
                ms_min,
                ms_loop,
                region_tol,
                progress,
                j * grid.size,
                total,
                chunk,
            )
        )
    optimum = tuple(float(np.mean([s.minimiser[i] for s in searches])) for i in range(3))
    evaluations = tuple(
        evaluate(src, law, optimum, s.deflection_deg, ms_loop=ms_loop, ms_min=ms_min)
        for s in searches
    )
    notes: list[str] = []
    if src.kind == "frd":
        f, _ = src.block(searches[0].deflection_deg)
        notes.append(
            f"FRF source: closed-loop stability is not checked, 1/Ms and the H2 "
            f"integral only cover the data ({f[0]:.3g}-{f[-1]:.4g} Hz)"
        )
        if law == "rfc":
            notes.append(
                "RFC has no roll-off: its loop gain K G(jw) stays up to far above the "
                "band (where the model's 1/Ms bound caps K/gm near 0.7); check the "
                "optimum on a model or on FRF data up to the Nyquist frequency"
            )
    for e in evaluations:
        if e.stable is False:
            notes.append(f"the mean optimum is UNSTABLE at {e.deflection_deg:g} deg")
        elif e.inv_ms[ms_loop] < ms_min:
            notes.append(
                f"the mean optimum violates 1/Ms >= {ms_min:g} at "
                f"{e.deflection_deg:g} deg ({e.inv_ms[ms_loop]:.3f})"
            )
    return TuningResult(
        law,
        src.name,
        src.kind,
        grid,
        ms_min,
        ms_loop,
        region_tol,
        tuple(searches),
        optimum,
        evaluations,  # type: ignore[arg-type]
        time.perf_counter() - t0,
        src,
        tuple(notes),
    )
