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

This module is the search and the evaluation of a point; the sources (:class:`ModelSource`,
:class:`FrdSource`) live in :mod:`.sources`, the results (:class:`TuningResult`,
:class:`DeflectionSearch`, :class:`PointEvaluation`) in :mod:`.results` and the window
(:class:`Grid`) in :mod:`.grid`; all are importable from here as well.

Public entry points: :func:`tune`, :func:`evaluate`, :func:`closed_loop_response`,
:class:`ModelSource`, :class:`FrdSource`, :class:`Grid`.
"""

from __future__ import annotations

import math
import sys
import time
from collections.abc import Callable, Sequence
from typing import Any, TextIO

import numpy as np
from scipy.optimize import minimize_scalar

from flexhinge_control.resonant import (
    DEFAULT_LP_RATIO,
    ROLLED_OFF_LAWS,
    TUNABLE_LAWS,
    check_law,
    to_absolute,
)
from flexhinge_tuning.closed_loop import (
    LOOPS,
    closed_loop_batch,
    closed_loop_f_z1,
    h2_batch,
    h2_lyapunov,
    inv_ms_batch,
    inv_ms_from_response,
    inv_ms_grid,
    nyquist_encirclements,
)
from flexhinge_tuning.errors import TuningInputError
from flexhinge_tuning.grid import Grid
from flexhinge_tuning.plant_props import peak_in_band
from flexhinge_tuning.results import DeflectionSearch, PointEvaluation, TuningResult
from flexhinge_tuning.sources import FrdSource, ModelSource, as_source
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

LAWS = TUNABLE_LAWS
"""The laws :func:`tune` takes (:data:`flexhinge_control.resonant.TUNABLE_LAWS`)."""


def _check_law(law: str) -> str:
    """The law check of :mod:`flexhinge_control.resonant`, raising :class:`TuningInputError`."""
    return check_law(law, TUNABLE_LAWS, TuningInputError)


def _lp_ratio(law: str, lp_ratio: float | None) -> float | None:
    """The roll-off corner ``omega_lp / omega_par`` a law uses (``None``: no roll-off)."""
    if law not in ROLLED_OFF_LAWS:
        return None
    value = DEFAULT_LP_RATIO if lp_ratio is None else float(lp_ratio)
    if not (math.isfinite(value) and value > 0):
        raise TuningInputError(f"lp_ratio must be > 0, got {lp_ratio!r}")
    return value


def _omega_lp(lp: float | None, omega_par_hz: float) -> float | None:
    """Roll-off corner in rad/s (thesis-style normalisation, like ``omega_c``)."""
    if lp is None:
        return None
    return (
        2 * math.pi * to_absolute(1.0, 0.0, 1.0, gm=1.0, omega_par_hz=omega_par_hz, lp_ratio=lp)[3]
    )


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
    omega_lp: float | None = None,
) -> tuple[float, float]:
    """Largest |F -> z1| (dB) in [0.5, 2] omega_par: dense grid then a bounded optimiser."""

    sp = src.sub_plant(deg)  # equal to the model's own response to ~1e-9 (tested), faster

    def mag(f: np.ndarray) -> np.ndarray:
        g = sp.response(f)
        if law is None or point is None:
            return np.abs(g[0, 0])
        k, z, wc = point
        h = closed_loop_f_z1(
            g, f, law, np.array([k]), np.array([z]), np.array([wc]), omega_lp=omega_lp
        )
        return np.abs(h[0])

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


def _inv_ms_all(
    src, deg, law, k, z, wc, omega_lp=None
) -> tuple[dict[str, float], dict[str, float]]:
    vals, freqs = {}, {}
    for loop in LOOPS:
        if src.kind == "model":
            v, fa = inv_ms_batch(
                src.sub_plant(deg),
                law,
                np.array([k]),
                np.array([z]),
                np.array([wc]),
                loop,
                omega_lp=omega_lp,
            )
        else:
            f, g_loop = src.loop_block(deg)
            v, fa = inv_ms_from_response(
                g_loop,
                f,
                law,
                np.array([k]),
                np.array([z]),
                np.array([wc]),
                loop,
                omega_lp=omega_lp,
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
    lp_ratio: float | None = None,
) -> PointEvaluation:
    """Evaluate one normalised parameter point at one deflection.

    Parameters
    ----------
    source : ModelSource, FrdSource or anything :func:`as_source` accepts
        The plant.
    law : {'ppf', 'rfc', 'rfc_lp'}
        Law.
    params : sequence of 3 float
        ``(K/gm, zeta_c, omega_c/omega_par)``.
    deflection_deg : float
        Deflection.
    ms_loop, ms_min : str, float
        Which loop's 1/Ms decides feasibility, and the bound.
    lp_ratio : float, optional
        Roll-off corner of ``rfc_lp``, ``omega_lp / omega_par`` (default
        :data:`~flexhinge_control.resonant.DEFAULT_LP_RATIO`); ignored by the other laws.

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
    lp = _lp_ratio(law, lp_ratio)
    props = src.properties(deflection_deg, law, lp_ratio=lp)
    deg = props.deflection_deg
    fpar, gm = props.omega_par_hz, props.gm.value
    k, _, fc = to_absolute(r, z, q, gm=gm, omega_par_hz=fpar)
    wc = 2 * math.pi * fc
    wl = _omega_lp(lp, fpar)
    inv_ms, inv_ms_hz = _inv_ms_all(src, deg, law, k, z, wc, wl)
    common: dict[str, Any] = dict(
        deflection_deg=deg,
        law=law,
        gain_ratio=r,
        zeta=z,
        freq_ratio=q,
        gain=k,
        omega_c_hz=fc,
        omega_par_hz=fpar,
        gm=gm,
        inv_ms=inv_ms,
        inv_ms_hz=inv_ms_hz,
        ms_loop=ms_loop,
        ms_min=ms_min,
        lp_ratio=lp,
    )
    if src.kind == "model":
        sp = src.sub_plant(deg)
        a, b, c, d, ok = closed_loop_batch(
            sp, law, np.array([k]), np.array([z]), np.array([wc]), omega_lp=wl
        )
        h2, max_re, _ = h2_batch(a, b, c, d)
        stable = bool(ok[0] and max_re[0] < 0)
        h2_cl = float(h2[0])
        h2_chk = h2_lyapunov(a[0], b[0], c[0]) if stable else math.inf
        h2_open = h2_lyapunov(sp.a, sp.b[:, 0], sp.c[0])
        pk_o, f_o = _peak_model(src, deg, fpar)
        if stable:
            pk_c, f_c = _peak_model(src, deg, fpar, law, (k, z, wc), wl)
        else:
            pk_c, f_c = math.inf, math.nan
        return PointEvaluation(
            **common,
            stable=stable,
            max_pole_real=float(max_re[0]),
            h2=h2_cl,
            h2_open=h2_open,
            h2_check=h2_chk,
            h2_check_route="scipy solve_continuous_lyapunov (balanced closed loop)",
            peak_open_db=pk_o,
            peak_open_hz=f_o,
            peak_closed_db=pk_c,
            peak_closed_hz=f_c,
        )
    f, g = src.block(deg)
    wts = src.h2_weights(deg)
    h = closed_loop_f_z1(g, f, law, np.array([k]), np.array([z]), np.array([wc]), omega_lp=wl)[0]
    h2_cl = float(_h2_frd(h, wts))
    h2_open = float(_h2_frd(g[0, 0], wts))
    band = (0.5 * fpar, 2.0 * fpar)
    f_o, pk_o = peak_in_band(f, g[0, 0], band)
    f_c, pk_c = peak_in_band(f, h, band)
    stable = None
    if src.checks_stability:
        f_loop, g_loop = src.loop_block(deg)
        turns = nyquist_encirclements(g_loop, f_loop, law, [k], [z], [wc], omega_lp=wl)
        stable = bool(turns[0] == 0)
    return PointEvaluation(
        **common,
        stable=stable,
        max_pole_real=math.nan,
        h2=h2_cl,
        h2_open=h2_open,
        h2_check=math.nan,
        h2_check_route="",
        peak_open_db=pk_o,
        peak_open_hz=f_o,
        peak_closed_db=pk_c,
        peak_closed_hz=f_c,
    )


def closed_loop_response(
    source: Any,
    law: str | None,
    params: Sequence[float] | None,
    deflection_deg: float,
    freq_hz: np.ndarray | None = None,
    *,
    lp_ratio: float | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """F -> z1 with both dampers closed (``law=None``: open loop): ``(freq_hz, H)``.

    For an FRF source ``freq_hz`` is ignored (the data frequencies are used); ``lp_ratio`` is
    the roll-off corner of ``rfc_lp``.
    """
    src = as_source(source)
    if src.kind == "model":
        f = np.asarray(freq_hz, dtype=float) if freq_hz is not None else np.geomspace(1, 500, 4000)
        g = src.response(deflection_deg, f)
    else:
        f, g = src.block(deflection_deg)
    if law is None or params is None:
        return f, g[0, 0].copy()
    lp = _lp_ratio(_check_law(law), lp_ratio)
    props = src.properties(deflection_deg, law, lp_ratio=lp)
    r, z, q = (float(v) for v in params)
    k, _, fc = to_absolute(r, z, q, gm=props.gm.value, omega_par_hz=props.omega_par_hz)
    wc = 2 * math.pi * fc
    wl = _omega_lp(lp, props.omega_par_hz)
    h = closed_loop_f_z1(g, f, law, np.array([k]), np.array([z]), np.array([wc]), omega_lp=wl)
    return f, h[0]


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
    lp: float | None = None,
) -> DeflectionSearch:
    props = src.properties(deg, law, corners=grid.window_corners(), lp_ratio=lp)
    deg = props.deflection_deg
    fpar, gm = props.omega_par_hz, props.gm.value
    wl = _omega_lp(lp, fpar)
    kr, zz, wr = grid.points()
    k, _, fc = to_absolute(kr, zz, wr, gm=gm, omega_par_hz=fpar)
    wc = 2 * math.pi * fc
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
            a, b, c, d, ok = closed_loop_batch(sp, law, k[lo:hi], zz[lo:hi], wc[lo:hi], omega_lp=wl)
            h, max_re, nf = h2_batch(a, b, c, d)
            n_fallback += nf
            st = ok & (max_re < 0)
            stable[lo:hi] = st
            h2[lo:hi] = np.where(st, h, math.inf)
            if progress:
                progress(done0 + int(0.75 * hi), total, f"{label}: H2")
        ns = grid.shape[1] * grid.shape[2]
        inv_ms, _ = inv_ms_grid(
            sp,
            law,
            k[::ns],
            zz[:ns],
            wc[:ns],
            ms_loop,
            refine_below=1.25 * ms_min + 0.05,
            omega_lp=wl,
        )
        inv_ms = inv_ms.ravel()
    else:
        f, g = src.block(deg)
        wts = src.h2_weights(deg)
        h2_open = float(_h2_frd(g[0, 0], wts))
        for lo in range(0, p, chunk):
            hi = min(lo + chunk, p)
            hcl = closed_loop_f_z1(g, f, law, k[lo:hi], zz[lo:hi], wc[lo:hi], omega_lp=wl)
            h2[lo:hi] = _h2_frd(hcl, wts)
            if progress:
                progress(done0 + int(0.75 * hi), total, f"{label}: H2 (FRF)")
        f_loop, g_loop = src.loop_block(deg)
        inv_ms, _ = inv_ms_from_response(g_loop, f_loop, law, k, zz, wc, ms_loop, omega_lp=wl)
        if src.checks_stability:
            stable = nyquist_encirclements(g_loop, f_loop, law, k, zz, wc, omega_lp=wl) == 0
            realisation = "FRF data, stability by the Nyquist criterion on the loop data"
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
        deflection_deg=deg,
        omega_par_hz=fpar,
        gm=props.gm,
        h2_open=float(h2_open),
        h2=h2.reshape(shape),
        inv_ms=inv_ms.reshape(shape),
        stable=stable.reshape(shape),
        feasible=feasible.reshape(shape),
        minimiser=(float(kr[i]), float(zz[i]), float(wr[i])),
        minimiser_index=idx,
        h2_min=h2_min,
        region=region.reshape(shape),
        n_fallback=n_fallback,
        stability_checked=src.kind == "model" or src.checks_stability,
        realisation=realisation,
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
    lp_ratio: float | None = None,
) -> TuningResult:
    """Tune a damping law by the thesis' grid search.

    Parameters
    ----------
    source : ModelSource, FrdSource, str, pathlib.Path, PlantModel or mapping
        The plant: a model (calibration name / file / object) or FRF data per deflection
        (mapping deflection -> 5x4 ``FrequencyResponseData``).
    law : {'ppf', 'rfc', 'rfc_lp'}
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
    lp_ratio : float, optional
        For ``rfc_lp``: its roll-off corner ``omega_lp / omega_par``, held fixed during the
        search (default :data:`~flexhinge_control.resonant.DEFAULT_LP_RATIO`); ``gm`` is taken
        with the roll-off in the loop.  Ignored by the other laws.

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
    lp = _lp_ratio(law, lp_ratio)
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
                lp,
            )
        )
    optimum = tuple(float(np.mean([s.minimiser[i] for s in searches])) for i in range(3))
    evaluations = tuple(
        evaluate(src, law, optimum, s.deflection_deg, ms_loop=ms_loop, ms_min=ms_min, lp_ratio=lp)
        for s in searches
    )
    notes: list[str] = []
    if src.kind == "frd":
        f, _ = src.block(searches[0].deflection_deg)
        f_loop, _ = src.loop_block(searches[0].deflection_deg)
        if src.checks_stability:
            spacing = float(np.median(np.diff(f_loop)))
            notes.append(
                f"FRF source: stability by the Nyquist criterion and 1/Ms on the loop data "
                f"({f_loop[0]:.3g}-{f_loop[-1]:.4g} Hz, lines {spacing:.3g} Hz apart; the "
                f"criterion needs lines that resolve the lightest mode: 0.25 Hz for the rig's "
                f"0.5 %-damped ones), H2 and peaks on the data ({f[0]:.3g}-{f[-1]:.4g} Hz)"
            )
        else:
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
        law=law,
        source_name=src.name,
        source_kind=src.kind,
        grid=grid,
        ms_min=ms_min,
        ms_loop=ms_loop,
        region_tol=region_tol,
        searches=tuple(searches),
        optimum=optimum,  # type: ignore[arg-type]
        evaluations=evaluations,
        elapsed_s=time.perf_counter() - t0,
        source=src,
        notes=tuple(notes),
        lp_ratio=lp,
    )
