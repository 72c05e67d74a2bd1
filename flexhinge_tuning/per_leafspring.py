"""Per-leafspring tuning: the parameters of dampers A and B searched independently.

The thesis tunes one parameter set for both leafsprings, although leafspring B registers the
parasitic mode about half as much as A, and proposes "different parameter settings for each of
the leafsprings" (Discussion).  Here the six normalised parameters
``(K_A/gm_A, zeta_A, omega_A/omega_par, K_B/gm_B, zeta_B, omega_B/omega_par)`` are searched
together, with each gain normalised by its own loop's gain margin (``gm_A`` of V1a -> V1b with
damper B open, ``gm_B`` of V2a -> V2b with damper A open, by the tuner's definition,
:mod:`.plant_props`):

* **Criterion.** H2 of F -> z1 with both dampers closed, as :mod:`.tuning` (model: exact, from the
  closed-loop eigen-decomposition with :func:`.closed_loop.h2_batch`; FRF: band-limited).
* **Constraints.** Model: every closed-loop pole in the left half plane.  Both: ``1/Ms >= ms_min``
  (0.3) on the leafspring-A loop alone, on the leafspring-B loop alone and on the 2x2 loop
  (smallest singular value of ``I - diag(C_A, C_B) G_yu``), on the frequency grid of
  :func:`.closed_loop.ms_frequency_grid` (model) or the data frequencies (FRF).
* **Search.** A coarse grid over the thesis window on all six axes (``n`` points each, default
  5: 15,625 points), then a local pattern search: the ``3^6`` neighbours of the best feasible
  point at the current step, evaluated in one batch; move to the best, halve the step when the
  centre stays best.  Every evaluation is vectorised over points.
* **Optimum.** As the thesis: the mean of the per-deflection minimisers, then evaluated at every
  deflection.

The law's realisation and response are its one definition
(:func:`flexhinge_control.resonant.unit_realisation` and ``unit_response``);
:func:`pair_closed_loop_batch` is the two-damper
generalisation of :func:`.closed_loop.closed_loop_batch` (identical to it when A and B are equal,
tested).
"""

from __future__ import annotations

import itertools
import math
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from flexhinge_control.resonant import (
    FEEDBACK_SIGN,
    TUNABLE_LAWS,
    check_law,
    unit_realisation,
    unit_response,
)
from flexhinge_tuning import closed_loop as cl
from flexhinge_tuning.errors import TuningInputError
from flexhinge_tuning.grid import Grid
from flexhinge_tuning.plant_props import (
    frd_gain_margin,
    model_gain_margin,
    peak_in_band,
)
from flexhinge_tuning.sources import as_source

#: laws the six-parameter search tunes; the roll-off corner of ``rfc_lp`` is not threaded
#: through the per-leafspring loops yet, so it is refused by name rather than mis-tuned
PER_LEAFSPRING_LAWS: tuple[str, ...] = tuple(law for law in TUNABLE_LAWS if law != "rfc_lp")

__all__ = [
    "PARAMETER_NAMES",
    "PairEvaluation",
    "PairSearch",
    "PerLeafspringResult",
    "evaluate_pair",
    "identical_point",
    "pair_closed_loop_batch",
    "pair_closed_loop_f_z1",
    "pair_inv_ms",
    "tune_per_leafspring",
]

PARAMETER_NAMES = (
    "gain_ratio_a",
    "zeta_c_a",
    "freq_ratio_a",
    "gain_ratio_b",
    "zeta_c_b",
    "freq_ratio_b",
)
MS_LOOPS = ("a", "b", "mimo")


# -- closed loop with two different dampers -----------------------------------------------------


def pair_closed_loop_batch(sp: cl.SubPlant, law: str, gain, zeta, wc):
    """Closed-loop F -> z1 realisations with dampers A and B closed, each with its own law
    parameters, for every point.

    Parameters
    ----------
    sp : SubPlant
        The 3x3 sub-plant.
    law : str
        Law of both dampers.
    gain, zeta, wc : numpy.ndarray
        (P, 2) absolute gain, damping, controller frequency (rad/s) of damper A (column 0) and
        B (column 1).

    Returns
    -------
    a, b, c, d, well_posed
        As :func:`.closed_loop.closed_loop_batch`.
    """
    gain, zeta, wc = (np.asarray(v, dtype=float).reshape(-1, 2) for v in (gain, zeta, wc))
    p, n = gain.shape[0], sp.n_states
    sign = FEEDBACK_SIGN[law]
    parts = [unit_realisation(law, zeta[:, i], wc[:, i]) for i in range(2)]
    nc = parts[0][0].shape[1]
    ac = np.zeros((p, 2 * nc, 2 * nc))
    bc = np.zeros((p, 2 * nc, 2))
    cc = np.zeros((p, 2, 2 * nc))
    dc = np.zeros((p, 2, 2))
    for i, (a_i, b_i, c_i, d_i) in enumerate(parts):
        blk = slice(i * nc, (i + 1) * nc)
        ac[:, blk, blk] = a_i
        bc[:, blk, i] = b_i
        cc[:, i, blk] = (sign * gain[:, i])[:, None] * c_i
        dc[:, i, i] = sign * gain[:, i] * d_i
    b_f, b_u = sp.b[:, 0], sp.b[:, 1:]
    c_z, c_y = sp.c[0], sp.c[1:]
    d_zf, d_zu = sp.d[0, 0], sp.d[0, 1:]
    d_yf, d_yu = sp.d[1:, 0], sp.d[1:, 1:]
    ret = np.eye(2)[None] - dc @ d_yu[None]
    well_posed = np.abs(np.linalg.det(ret)) > 1e-9
    ret[~well_posed] = np.eye(2)
    e = np.linalg.inv(ret)
    # u = mx x + mc xc + mf F;  y = C_y x + D_yF F + D_yu u
    mx = np.einsum("pij,pjk,kn->pin", e, dc, c_y)
    mc = e @ cc
    mf = np.einsum("pij,pjk,k->pi", e, dc, d_yf)
    m = n + 2 * nc
    a = np.empty((p, m, m))
    a[:, :n, :n] = sp.a[None] + np.einsum("ni,pik->pnk", b_u, mx)
    a[:, :n, n:] = np.einsum("ni,pik->pnk", b_u, mc)
    y_x = c_y[None] + np.einsum("ij,pjn->pin", d_yu, mx)
    y_c = np.einsum("ij,pjk->pik", d_yu, mc)
    a[:, n:, :n] = bc @ y_x
    a[:, n:, n:] = ac + bc @ y_c
    b = np.empty((p, m))
    b[:, :n] = b_f[None] + np.einsum("ni,pi->pn", b_u, mf)
    b[:, n:] = np.einsum("pki,pi->pk", bc, d_yf[None] + np.einsum("ij,pj->pi", d_yu, mf))
    c = np.empty((p, m))
    c[:, :n] = c_z[None] + np.einsum("i,pin->pn", d_zu, mx)
    c[:, n:] = np.einsum("i,pik->pk", d_zu, mc)
    d = d_zf + np.einsum("i,pi->p", d_zu, mf)
    return a, b, c, d, well_posed


def _law_pair(law: str, gain, zeta, wc, w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Signed law responses (P, nf) of dampers A and B."""
    return tuple(
        gain[:, i, None] * unit_response(law, zeta[:, i, None], wc[:, i, None], w[None])
        for i in range(2)
    )


def pair_closed_loop_f_z1(g: np.ndarray, freq_hz: np.ndarray, law: str, gain, zeta, wc):
    """Closed-loop F -> z1 (P, nf) from 3x3 response data with dampers ``C = diag(C_A, C_B)``:
    ``H = G_zF + G_zu C (I - G_yu C)^-1 G_yF`` (the 2x2 inverse written out)."""
    gain, zeta, wc = (np.asarray(v, dtype=float).reshape(-1, 2) for v in (gain, zeta, wc))
    ca, cb = _law_pair(law, gain, zeta, wc, 2 * math.pi * np.asarray(freq_hz, dtype=float))
    g11, g12, g21, g22 = g[1, 1], g[1, 2], g[2, 1], g[2, 2]
    # v = (I - G_yu C)^-1 G_yF, u = C v
    det = (1 - g11 * ca) * (1 - g22 * cb) - (g12 * cb) * (g21 * ca)
    v1 = ((1 - g22 * cb) * g[1, 0] + g12 * cb * g[2, 0]) / det
    v2 = (g21 * ca * g[1, 0] + (1 - g11 * ca) * g[2, 0]) / det
    return g[0, 0] + g[0, 1] * ca * v1 + g[0, 2] * cb * v2


def single_loop_inv_ms(
    g_ii: np.ndarray, freq_hz: np.ndarray, law: str, gain, zeta, wc, *, chunk: int = 400
) -> np.ndarray:
    """``1/Ms = min_w |1 - C(jw) G_ii(jw)|`` of one leafspring's loop alone, (P,) for (P,)
    absolute parameters."""
    w = 2 * math.pi * np.asarray(freq_hz, dtype=float)
    out = np.empty(np.size(gain))
    for lo in range(0, out.size, chunk):
        hi = min(lo + chunk, out.size)
        c = gain[lo:hi, None] * unit_response(law, zeta[lo:hi, None], wc[lo:hi, None], w[None])
        out[lo:hi] = np.abs(1.0 - c * g_ii[None]).min(axis=1)
    return out


def mimo_inv_ms(
    g_yu: np.ndarray, freq_hz: np.ndarray, law: str, gain, zeta, wc, *, chunk: int = 200
) -> np.ndarray:
    """``1/Ms`` of the 2x2 loop: min over ``freq_hz`` of the smallest singular value of
    ``I - diag(C_A, C_B) G_yu`` (as :func:`.closed_loop.loop_distance` ``'mimo'``), (P,)."""
    gain, zeta, wc = (np.asarray(v, dtype=float).reshape(-1, 2) for v in (gain, zeta, wc))
    w = 2 * math.pi * np.asarray(freq_hz, dtype=float)
    g11, g12, g21, g22 = (x[None] for x in (g_yu[0, 0], g_yu[0, 1], g_yu[1, 0], g_yu[1, 1]))
    out = np.empty(gain.shape[0])
    for lo in range(0, gain.shape[0], chunk):
        hi = min(lo + chunk, gain.shape[0])
        ca, cb = _law_pair(law, gain[lo:hi], zeta[lo:hi], wc[lo:hi], w)
        m11, m12, m21, m22 = 1.0 - ca * g11, -ca * g12, -cb * g21, 1.0 - cb * g22
        fro2 = np.abs(m11) ** 2 + np.abs(m12) ** 2 + np.abs(m21) ** 2 + np.abs(m22) ** 2
        det = np.abs(m11 * m22 - m12 * m21)
        smax = np.sqrt(0.5 * (fro2 + np.sqrt(np.maximum(fro2 * fro2 - 4 * det * det, 0.0))))
        out[lo:hi] = (det / smax).min(axis=1)
    return out


def pair_inv_ms(g_yu: np.ndarray, freq_hz: np.ndarray, law: str, gain, zeta, wc) -> np.ndarray:
    """``1/Ms`` of loop A alone, loop B alone and the 2x2 loop, (P, 3)."""
    gain, zeta, wc = (np.asarray(v, dtype=float).reshape(-1, 2) for v in (gain, zeta, wc))
    return np.column_stack(
        [
            single_loop_inv_ms(g_yu[0, 0], freq_hz, law, gain[:, 0], zeta[:, 0], wc[:, 0]),
            single_loop_inv_ms(g_yu[1, 1], freq_hz, law, gain[:, 1], zeta[:, 1], wc[:, 1]),
            mimo_inv_ms(g_yu, freq_hz, law, gain, zeta, wc),
        ]
    )


# -- one deflection ------------------------------------------------------------------------------


@dataclass
class _Deflection:
    """What the search needs at one deflection (sub-plant or data, normalisation)."""

    deg: float
    omega_par_hz: float
    gm: tuple[float, float]
    kind: str
    sp: cl.SubPlant | None
    freq_hz: np.ndarray
    g: np.ndarray  # (3, 3, nf) on freq_hz: the Ms grid (model) or the data (FRF)
    h2_weights: np.ndarray | None
    h2_open: float

    def absolute(self, pts: np.ndarray):
        """(P, 6) normalised points -> gain, zeta, wc (P, 2) each."""
        gain = pts[:, [0, 3]] * np.asarray(self.gm)[None]
        zeta = pts[:, [1, 4]]
        wc = pts[:, [2, 5]] * 2 * math.pi * self.omega_par_hz
        return gain, zeta, wc

    def h2(self, pts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """H2 of F -> z1 and stability for every point (inf where unstable)."""
        gain, zeta, wc = self.absolute(pts)
        if self.kind == "model":
            a, b, c, d, ok = pair_closed_loop_batch(self.sp, self.law, gain, zeta, wc)
            h2, max_re, _ = cl.h2_batch(a, b, c, d)
            stable = ok & (max_re < 0)
            return np.where(stable, h2, math.inf), stable
        h = pair_closed_loop_f_z1(self.g, self.freq_hz, self.law, gain, zeta, wc)
        h2 = np.sqrt(np.sum(np.abs(h) ** 2 * self.h2_weights, axis=-1) / math.pi)
        finite = np.isfinite(h2)
        return np.where(finite, h2, math.inf), finite

    def inv_ms(self, pts: np.ndarray) -> np.ndarray:
        """(P, 3) 1/Ms on loops A, B and the 2x2 loop."""
        return pair_inv_ms(self.g[1:, 1:], self.freq_hz, self.law, *self.absolute(pts))

    def cost(self, pts: np.ndarray, ms_min: float) -> np.ndarray:
        """H2 where feasible, inf elsewhere.  The single-loop bounds are checked first, once
        per distinct (K, zeta, omega) of each damper; the 2x2 bound and H2 only where they
        hold (on the thesis window about a sixth of the points)."""
        gain, zeta, wc = self.absolute(pts)
        ok = np.ones(pts.shape[0], dtype=bool)
        for i, g_ii in ((0, self.g[1, 1]), (1, self.g[2, 2])):
            triples = np.column_stack([gain[:, i], zeta[:, i], wc[:, i]])
            uniq, inverse = np.unique(triples, axis=0, return_inverse=True)
            ms = single_loop_inv_ms(g_ii, self.freq_hz, self.law, *uniq.T)
            ok &= ms[inverse.ravel()] >= ms_min
        idx = np.nonzero(ok)[0]
        idx = idx[
            mimo_inv_ms(self.g[1:, 1:], self.freq_hz, self.law, gain[idx], zeta[idx], wc[idx])
            >= ms_min
        ]
        cost = np.full(pts.shape[0], math.inf)
        if idx.size:
            cost[idx] = self.h2(pts[idx])[0]
        return cost

    law: str = "ppf"


def _gm_b(src, deg: float, law: str, fpar: float, given: Any) -> float:
    """Gain margin of the leafspring-B loop alone (damper A open), the tuner's definition."""
    if given is not None:
        return float(given[deg] if isinstance(given, Mapping) else given)
    if src.kind == "model":
        sp = src.sub_plant(deg)
        f_max = max(20_000.0, 20.0 * float(np.abs(sp.poles).max()) / (2 * math.pi))
        gm = model_gain_margin(
            lambda f: sp.entry_response(2, 2, f),
            law,
            fpar,
            reference=src.gm_reference,
            f_max_hz=f_max,
        ).value
    else:
        f, g = src.block(deg)
        gm = frd_gain_margin(f, g[2, 2], law, fpar).value
    if not (math.isfinite(gm) and gm > 0):
        raise TuningInputError(
            f"the leafspring-B gain margin for {law.upper()} at {deg:g} deg is {gm}: pass gm_b"
        )
    return float(gm)


def _prepare(src, law: str, deg: float, gm_b: Any) -> _Deflection:
    props = src.properties(deg, law)
    deg = props.deflection_deg
    fpar = props.omega_par_hz
    gms = (props.gm.value, _gm_b(src, deg, law, fpar, gm_b))
    if src.kind == "model":
        sp = src.sub_plant(deg)
        f = cl.ms_frequency_grid(sp)
        h2_open = cl.h2_lyapunov(sp.a, sp.b[:, 0], sp.c[0])
        return _Deflection(deg, fpar, gms, "model", sp, f, sp.response(f), None, h2_open, law)
    f, g = src.block(deg)
    wts = src.h2_weights(deg)
    h2_open = float(np.sqrt(np.sum(np.abs(g[0, 0]) ** 2 * wts) / math.pi))
    return _Deflection(deg, fpar, gms, "frd", None, f, g, wts, h2_open, law)


# -- results -------------------------------------------------------------------------------------


@dataclass(frozen=True)
class PairSearch:
    """The six-parameter search at one deflection."""

    deflection_deg: float
    omega_par_hz: float
    gm: tuple[float, float]
    h2_open: float
    coarse_minimiser: tuple[float, ...]
    minimiser: tuple[float, ...]
    h2_min: float
    identical_minimiser: tuple[float, float, float]
    identical_h2_min: float
    n_evaluations: int


@dataclass(frozen=True)
class PairEvaluation:
    """One six-parameter point at one deflection."""

    deflection_deg: float
    params: tuple[float, ...]
    omega_par_hz: float
    gm: tuple[float, float]
    stable: bool | None
    h2_closed: float
    h2_open: float
    peak_open_db: float
    peak_closed_db: float
    inv_ms: dict[str, float]

    @property
    def h2_reduction(self) -> float:
        """``1 - H2_closed / H2_open``."""
        return 1.0 - self.h2_closed / self.h2_open

    @property
    def peak_reduction_db(self) -> float:
        """Open minus closed F -> z1 peak near omega_par, dB."""
        return self.peak_open_db - self.peak_closed_db

    def to_dict(self) -> dict[str, Any]:
        """JSON-able content."""
        return {
            "deflection_deg": self.deflection_deg,
            "params": dict(zip(PARAMETER_NAMES, self.params, strict=True)),
            "omega_par_hz": self.omega_par_hz,
            "gm_a": self.gm[0],
            "gm_b": self.gm[1],
            "stable": self.stable,
            "h2_reduction": self.h2_reduction,
            "peak_reduction_db": self.peak_reduction_db,
            "inv_ms": self.inv_ms,
        }


@dataclass(frozen=True)
class PerLeafspringResult:
    """Searches, the mean optimum and its evaluation at every deflection."""

    law: str
    source_name: str
    source_kind: str
    ms_min: float
    searches: tuple[PairSearch, ...]
    optimum: tuple[float, ...]
    evaluations: tuple[PairEvaluation, ...]
    identical_optimum: tuple[float, float, float]
    identical_evaluations: tuple[PairEvaluation, ...]
    elapsed_s: float
    notes: tuple[str, ...] = field(default_factory=tuple)

    @property
    def n_evaluations(self) -> int:
        """Points evaluated over all deflections."""
        return sum(s.n_evaluations for s in self.searches)

    def damper_parameters(self, leafspring: str) -> dict[str, float]:
        """The normalised parameters of one damper (``gain_ratio``, ``zeta_c``, ``freq_ratio``)."""
        i = {"a": 0, "b": 3}[leafspring]
        r, z, q = self.optimum[i : i + 3]
        return {"gain_ratio": r, "zeta_c": z, "freq_ratio": q}

    def to_dict(self) -> dict[str, Any]:
        """JSON-able content."""
        return {
            "law": self.law,
            "source": self.source_name,
            "source_kind": self.source_kind,
            "ms_min": self.ms_min,
            "ms_loops": list(MS_LOOPS),
            "optimum": dict(zip(PARAMETER_NAMES, self.optimum, strict=True)),
            "searches": [
                {
                    "deflection_deg": s.deflection_deg,
                    "minimiser": dict(zip(PARAMETER_NAMES, s.minimiser, strict=True)),
                    "h2_min": s.h2_min,
                    "n_evaluations": s.n_evaluations,
                }
                for s in self.searches
            ],
            "evaluations": [e.to_dict() for e in self.evaluations],
            "identical_optimum": dict(
                zip(("gain_ratio", "zeta_c", "freq_ratio"), self.identical_optimum, strict=True)
            ),
            "identical_evaluations": [e.to_dict() for e in self.identical_evaluations],
            "elapsed_s": self.elapsed_s,
            "notes": list(self.notes),
        }


# -- the search ----------------------------------------------------------------------------------


def _window(grid: Grid) -> np.ndarray:
    """(6, 2) lower / upper bounds of the six parameters."""
    one = np.array([grid.gain_ratio, grid.zeta, grid.freq_ratio], dtype=float)
    return np.vstack([one, one])


def _coarse_points(window: np.ndarray, n: int) -> np.ndarray:
    axes = [np.linspace(lo, hi, n) for lo, hi in window]
    return np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 6)


_MOVES = np.array(list(itertools.product((-1.0, 0.0, 1.0), repeat=6)))


def _refine(d: _Deflection, start: np.ndarray, h2_start: float, window, step, ms_min, rounds):
    """Pattern search from a feasible point; returns (point, h2, evaluations)."""
    best, h2_best, n_eval = start.copy(), h2_start, 0
    for _ in range(rounds):
        pts = np.clip(best[None] + _MOVES * step[None], window[:, 0], window[:, 1])
        cost = d.cost(pts, ms_min)
        n_eval += pts.shape[0]
        i = int(np.argmin(cost))
        if cost[i] < h2_best * (1 - 1e-9):
            best, h2_best = pts[i], float(cost[i])
        else:
            step = step / 2
    return best, h2_best, n_eval


def identical_point(d_gm: tuple[float, float], params3: Sequence[float]) -> np.ndarray:
    """The six parameters of identical dampers (the thesis' loop): the same ``K``, ``zeta_c``
    and ``omega_c`` on both, ``K = gain_ratio gm_A``, so ``K_B/gm_B = gain_ratio gm_A/gm_B``."""
    r, z, q = (float(v) for v in params3)
    return np.array([r, z, q, r * d_gm[0] / d_gm[1], z, q])


def _search(
    d: _Deflection, grid_n: int, identical: Grid, window, ms_min: float, rounds: int
) -> PairSearch:
    pts = _coarse_points(window, grid_n)
    cost = d.cost(pts, ms_min)
    # the identical-damper optimum under the same three bounds, as a baseline and a start
    r, z, q = identical.points()
    same = np.column_stack([r, z, q, r * d.gm[0] / d.gm[1], z, q])
    same_cost = d.cost(same, ms_min)
    i, j = int(np.argmin(cost)), int(np.argmin(same_cost))
    if not math.isfinite(min(cost[i], same_cost[j])):
        raise TuningInputError(
            f"no point of the {grid_n}^6 grid satisfies the constraints for {d.law.upper()} at "
            f"{d.deg:g} deg (stability, 1/Ms >= {ms_min:g} on loops A, B and the 2x2 loop)"
        )
    start, h2_start = (pts[i], cost[i]) if cost[i] <= same_cost[j] else (same[j], same_cost[j])
    step = (window[:, 1] - window[:, 0]) / max(grid_n - 1, 1) / 2
    best, h2_best, n_ref = _refine(d, start, float(h2_start), window, step, ms_min, rounds)
    return PairSearch(
        d.deg,
        d.omega_par_hz,
        d.gm,
        d.h2_open,
        tuple(float(v) for v in pts[i]),
        tuple(float(v) for v in best),
        h2_best,
        (float(r[j]), float(z[j]), float(q[j])),
        float(same_cost[j]),
        pts.shape[0] + same.shape[0] + n_ref,
    )


def evaluate_pair(
    source: Any,
    law: str,
    params: Sequence[float],
    deflection_deg: float,
    *,
    gm_b: Any = None,
) -> PairEvaluation:
    """Evaluate one six-parameter point at one deflection.

    Parameters
    ----------
    source : ModelSource, FrdSource or anything :func:`.tuning.as_source` accepts
        The plant.
    law : str
        Law of both dampers.
    params : sequence of 6 float
        ``(K_A/gm_A, zeta_A, omega_A/omega_par, K_B/gm_B, zeta_B, omega_B/omega_par)``.
    deflection_deg : float
        Deflection.
    gm_b : float or mapping, optional
        Leafspring-B gain margin (default: from the source).

    Returns
    -------
    PairEvaluation
        Model: stability from the poles, H2 exact, peaks on a dense grid in [0.5, 2]
        omega_par; FRF: band-limited H2 and peaks on the data (``stable`` None).
    """
    src = as_source(source)
    d = _prepare(src, law, deflection_deg, gm_b)
    pts = np.asarray(params, dtype=float).reshape(1, 6)
    h2, stable = d.h2(pts)
    if d.kind == "model":
        f = np.concatenate([d.freq_hz, np.geomspace(0.5, 2.0, 4000) * d.omega_par_hz])
        f = np.unique(f)
        g = d.sp.response(f)
        inv_ms = pair_inv_ms(g[1:, 1:], f, law, *d.absolute(pts))[0]
    else:
        f, g = d.freq_hz, d.g
        inv_ms = d.inv_ms(pts)[0]
    h = pair_closed_loop_f_z1(g, f, law, *d.absolute(pts))[0]
    band = (0.5 * d.omega_par_hz, 2.0 * d.omega_par_hz)
    _, pk_open = peak_in_band(f, g[0, 0], band)
    _, pk_closed = peak_in_band(f, h, band)
    return PairEvaluation(
        d.deg,
        tuple(float(v) for v in pts[0]),
        d.omega_par_hz,
        d.gm,
        bool(stable[0]) if d.kind == "model" else None,
        float(h2[0]),
        d.h2_open,
        float(pk_open),
        float(pk_closed) if stable[0] else math.inf,
        dict(zip(MS_LOOPS, (float(v) for v in inv_ms), strict=True)),
    )


def tune_per_leafspring(
    source: Any,
    law: str,
    deflections: Sequence[float] = (2.8, 5.7, 8.5),
    *,
    grid: Grid | None = None,
    grid_n: int = 5,
    refine_rounds: int = 10,
    ms_min: float = 0.3,
    gm_b: Any = None,
) -> PerLeafspringResult:
    """Tune dampers A and B independently (six parameters).

    Parameters
    ----------
    source : ModelSource, FrdSource, str, pathlib.Path, PlantModel or mapping
        The plant, as for :func:`.tuning.tune`.
    law : str
        Law of both dampers.
    deflections : sequence of float
        Deflections searched; the optimum is the mean of their minimisers.
    grid : Grid, optional
        Window of all six axes (default: the thesis window); its resolution is that of the
        identical-damper baseline searched under the same bounds (default 15 per axis).
    grid_n : int
        Coarse points per axis (``grid_n^6`` points per deflection).
    refine_rounds : int
        Pattern-search rounds (``3^6`` points each).
    ms_min : float
        Lower bound on ``1/Ms`` on loops A, B and the 2x2 loop.
    gm_b : float or mapping, optional
        Leafspring-B gain margin (needed for RFC on FRF data, as ``gm`` is for A).

    Returns
    -------
    PerLeafspringResult
    """
    t0 = time.perf_counter()
    check_law(law, PER_LEAFSPRING_LAWS, TuningInputError)
    if grid_n < 2:
        raise TuningInputError(f"grid_n must be >= 2, got {grid_n}")
    if not 0 <= ms_min < 1:
        raise TuningInputError(f"ms_min must be in [0, 1), got {ms_min}")
    src = as_source(source)
    grid = grid or Grid(n=15)
    window = _window(grid)
    searches = tuple(
        _search(_prepare(src, law, deg, gm_b), grid_n, grid, window, ms_min, refine_rounds)
        for deg in deflections
    )
    optimum = tuple(float(v) for v in np.mean([s.minimiser for s in searches], axis=0))
    evaluations = tuple(
        evaluate_pair(src, law, optimum, s.deflection_deg, gm_b=gm_b) for s in searches
    )
    same = tuple(float(v) for v in np.mean([s.identical_minimiser for s in searches], axis=0))
    same_evaluations = tuple(
        evaluate_pair(src, law, identical_point(s.gm, same), s.deflection_deg, gm_b=gm_b)
        for s in searches
    )
    notes = [
        f"the mean optimum violates 1/Ms >= {ms_min:g} on loop {loop} at "
        f"{e.deflection_deg:g} deg ({v:.3f})"
        for e in evaluations
        for loop, v in e.inv_ms.items()
        if v < ms_min
    ]
    notes += [
        f"the mean optimum is UNSTABLE at {e.deflection_deg:g} deg"
        for e in evaluations
        if e.stable is False
    ]
    return PerLeafspringResult(
        law,
        src.name,
        src.kind,
        ms_min,
        searches,
        optimum,
        evaluations,
        same,
        same_evaluations,
        time.perf_counter() - t0,
        tuple(notes),
    )


def run_per_leafspring(
    source: Any,
    laws: Sequence[str],
    deflections: Sequence[float],
    grid: Grid,
    ms_min: float,
    out: str,
    gm_b: float | None = None,
) -> list[PerLeafspringResult]:
    """``flexhinge-tune --per-leafspring``: tune, print a summary, write ``per_leafspring.json``."""
    import json
    from pathlib import Path

    results = []
    for law in laws:
        r = tune_per_leafspring(source, law, deflections, grid=grid, ms_min=ms_min, gm_b=gm_b)
        results.append(r)
        a, b = (r.damper_parameters(x) for x in "ab")
        print(
            f"{law.upper()} on '{r.source_name}' per leafspring ({r.n_evaluations} points, "
            f"{r.elapsed_s:.1f} s): A K/gm, zeta_c, omega_c/omega_par = "
            f"({a['gain_ratio']:.3f}, {a['zeta_c']:.3f}, {a['freq_ratio']:.3f}), "
            f"B ({b['gain_ratio']:.3f}, {b['zeta_c']:.3f}, {b['freq_ratio']:.3f}); identical "
            f"({', '.join(f'{v:.3f}' for v in r.identical_optimum)})"
        )
        for e, s in zip(r.evaluations, r.identical_evaluations, strict=True):
            print(
                f"  {e.deflection_deg:4.1f} deg: H2 -{100 * e.h2_reduction:4.1f} % (identical "
                f"-{100 * s.h2_reduction:4.1f} %), peak -{e.peak_reduction_db:4.1f} dB "
                f"(identical -{s.peak_reduction_db:4.1f} dB), 1/Ms A {e.inv_ms['a']:.3f} "
                f"B {e.inv_ms['b']:.3f} 2x2 {e.inv_ms['mimo']:.3f}"
                + (" UNSTABLE" if e.stable is False else "")
            )
        for note in r.notes:
            print(f"  note: {note}")
    folder = Path(out)
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / "per_leafspring.json"
    path.write_text(json.dumps([r.to_dict() for r in results], indent=2) + "\n")
    print(f"per-leafspring results: {path}")
    return results
