"""The roll-off corner of ``rfc_lp`` as a tuning parameter.

The thesis' search (:func:`~flexhinge_tuning.tuning.tune`) holds a law's three normalised
parameters on a grid; ``rfc_lp`` has a fourth, its roll-off corner ``lp_ratio = omega_lp /
omega_par``.  The corner trades the two ends of the loop against each other: low, it lags the
damper's phase at the mode (less damping); high, it leaves the loop gain up where the sampled
actuator channel turns its phase (less margin, down to instability, the thesis' RFC on the
hardware).  :func:`tune_rolloff` runs the thesis' search at every corner of a set, at one
deflection, and keeps the corner whose feasible optimum has the lowest H2; a corner with no
feasible point (``1/Ms`` below the bound everywhere, or, on FRF data, no gain-margin crossing
inside the data) is recorded as such.

Tuning each deflection on its own (rather than the thesis' mean over deflections) is what a
damper that is set per deflection uses; the mean of minimisers of very different corners is
not a point any search found feasible.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from flexhinge_tuning.errors import TuningInputError
from flexhinge_tuning.grid import Grid
from flexhinge_tuning.results import TuningResult
from flexhinge_tuning.tuning import tune

__all__ = ["DEFAULT_LP_RATIOS", "RolloffTuning", "tune_rolloff"]

DEFAULT_LP_RATIOS: tuple[float, ...] = (1.5, 2.0, 2.5, 3.0, 4.0, 6.0)
"""Corners ``omega_lp / omega_par`` searched by default: from where the roll-off's lag at the
mode (36 deg at 1.5) costs most of the damping to where it leaves the loop gain as high
as plain RFC's up to the actuator channel's phase turn."""


@dataclass(frozen=True)
class RolloffTuning:
    """Result of :func:`tune_rolloff` at one deflection.

    Attributes
    ----------
    deflection_deg : float
        The deflection searched.
    lp_ratio : float
        The corner chosen (lowest H2 among the feasible optima).
    result : TuningResult
        The thesis' search at that corner (``result.optimum``: ``K/gm, zeta_c,
        omega_c/omega_par``; ``result.evaluations[0]``: the optimum evaluated).
    candidates : tuple of (float, float)
        ``(lp_ratio, H2 of its optimum)`` for every corner tried; ``inf`` where no grid point
        met the ``1/Ms`` bound.
    """

    deflection_deg: float
    lp_ratio: float
    result: TuningResult
    candidates: tuple[tuple[float, float], ...]

    @property
    def optimum(self) -> tuple[float, float, float]:
        """``(K/gm, zeta_c, omega_c/omega_par)`` at the chosen corner."""
        return self.result.optimum

    def damper_parameters(self) -> dict[str, float]:
        """The normalised damper parameters (``gain_ratio``, ``zeta_c``, ``freq_ratio``,
        ``lp_ratio``) as a running damper takes them."""
        r, z, q = self.optimum
        return {"gain_ratio": r, "zeta_c": z, "freq_ratio": q, "lp_ratio": self.lp_ratio}

    def to_dict(self) -> dict[str, Any]:
        """JSON-able summary."""
        e = self.result.evaluations[0]
        return {
            "deflection_deg": self.deflection_deg,
            "lp_ratio": self.lp_ratio,
            **self.damper_parameters(),
            "gm": e.gm,
            "omega_par_hz": e.omega_par_hz,
            "inv_ms": e.inv_ms,
            "predicted_peak_reduction_db": e.peak_open_db - e.peak_closed_db,
            "candidates": [
                {"lp_ratio": lp, "h2": h2 if math.isfinite(h2) else None}
                for lp, h2 in self.candidates
            ],
            "source": self.result.source_name,
        }


def tune_rolloff(
    source: Any,
    deflection_deg: float,
    lp_ratios: Sequence[float] = DEFAULT_LP_RATIOS,
    grid: Grid | int | None = None,
    *,
    ms_min: float = 0.3,
    ms_loop: str = "a",
) -> RolloffTuning:
    """Tune ``rfc_lp`` at one deflection with its roll-off corner as a fourth parameter.

    Parameters
    ----------
    source : ModelSource, FrdSource or anything :func:`~flexhinge_tuning.tuning.tune` takes
        The plant.  For measured data, give the damper loops up to near Nyquist
        (``FrdSource(..., loop_data=...)``): the corner's cost is the margin up there.
    deflection_deg : float
        The deflection.
    lp_ratios : sequence of float
        Corners ``omega_lp / omega_par`` to try (each > 0).
    grid : Grid or int, optional
        The thesis' window and resolution (as :func:`~flexhinge_tuning.tuning.tune`).
    ms_min, ms_loop : float, str
        The sensitivity bound and the loop it applies to.

    Returns
    -------
    RolloffTuning
        The chosen corner, its search and every corner's H2.

    Raises
    ------
    TuningInputError
        No corner given, or no corner with a feasible point.
    """
    corners = [float(v) for v in lp_ratios]
    if not corners:
        raise TuningInputError("lp_ratios must name at least one roll-off corner")
    results: dict[float, TuningResult] = {}
    candidates = []
    reasons = []
    for lp in corners:
        try:
            r = tune(
                source,
                "rfc_lp",
                [deflection_deg],
                grid,
                ms_min=ms_min,
                ms_loop=ms_loop,
                lp_ratio=lp,
            )
        except TuningInputError as exc:  # no feasible point, or no gm crossing in the data
            candidates.append((lp, math.inf))
            reasons.append(f"lp_ratio {lp:g}: {exc}")
            continue
        results[lp] = r
        candidates.append((lp, r.searches[0].h2_min))
    if not results:
        distinct = list(dict.fromkeys(r.split(": ", 1)[1] for r in reasons))
        raise TuningInputError(
            f"no roll-off corner gives a feasible RFC_LP at {deflection_deg:g} deg: "
            + ("; ".join(reasons) if len(distinct) > 1 else f"{distinct[0]} (every corner)")
        )
    best = min(results, key=lambda lp: results[lp].searches[0].h2_min)
    return RolloffTuning(float(deflection_deg), best, results[best], tuple(candidates))
