"""What the tuner returns: the search at each deflection, point evaluations, the result."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from flexhinge_tuning.closed_loop import LOOPS
from flexhinge_tuning.errors import TuningInputError
from flexhinge_tuning.grid import Grid
from flexhinge_tuning.plant_props import GainMargin

__all__ = ["DeflectionSearch", "PointEvaluation", "TuningResult"]


@dataclass(kw_only=True)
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


@dataclass(kw_only=True)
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
    lp_ratio: float | None = None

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
        out = {k: v for k, v in self.__dict__.items() if k != "lp_ratio" or v is not None}
        out["h2_reduction_pct"] = 100.0 * self.h2_reduction
        out["peak_reduction_db"] = self.peak_reduction_db
        out["feasible"] = self.feasible
        return out


@dataclass(kw_only=True)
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
    lp_ratio : float or None
        Roll-off corner ``omega_lp / omega_par`` of ``rfc_lp`` (``None`` for the other laws).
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
    lp_ratio: float | None = None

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
            **({} if self.lp_ratio is None else {"lp_ratio": self.lp_ratio}),
        }
