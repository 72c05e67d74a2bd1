#!/usr/bin/env python3
"""Grid-search throughput: the batch tuner against a straightforward python-control loop.

Same run, same points (a random sample of the default 21^3 grid at 8.5 deg, both laws, on the
'model' calibration):

* python-control, one point at a time: ``control.feedback`` of the 5x4 model with the two
  dampers, ``control.norm(F->z1, 2)`` (it returns inf for most of these stable, lightly damped
  loops; then scipy's Lyapunov solver on the balanced closed loop supplies the number, timed
  too), ``control.stability_margins(frd(L_A), returnall=True)`` on the frequency grid the batch
  tuner uses.  Also timed: ``stability_margins`` on the state-space loop directly (polynomial
  route: faster, but it misses the DC minimum of a PPF loop near K/gm = 1).
* batch: :func:`flexhinge_tuning.closed_loop.closed_loop_batch` + ``h2_batch`` +
  ``inv_ms_batch`` on the same points; and the grid-structured search of
  :func:`flexhinge_tuning.tune` on the full grid (evaluations per second of the whole call).

Then the whole default tuning (both laws, 2.8 / 5.7 / 8.5 deg, 21^3) is timed.  The last line
is ``key=value`` figures.

Usage: ``.venv/bin/python benchmarks/tuning_speed.py [--points 40] [--grid 21]``
"""

from __future__ import annotations

import argparse
import math
import sys
import time
import warnings
from pathlib import Path

import control as ct
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from flexhinge_tuning.closed_loop import (  # noqa: E402
    closed_loop_batch,
    h2_batch,
    h2_lyapunov,
    inv_ms_batch,
    ms_frequency_grid,
)
from flexhinge_tuning.per_leafspring import tune_per_leafspring  # noqa: E402
from flexhinge_tuning.tuning import Grid, ModelSource, tune  # noqa: E402
from flexhinge_tuning.verification.crosscheck import law_tf, python_control_closed_loop  # noqa: E402

SIGN = {"ppf": 1.0, "rfc": -1.0}


def python_control_points(src, deg, law, k, z, wc, f_hz):
    """One straightforward python-control evaluation per point.

    Returns ``h2``, ``sm`` (FRD stability margin, min with the direct min |1+L|), ``sm_poly``,
    how often ``norm`` returned inf for a stable loop, and the times of the three parts:
    feedback + poles + norm (+ Lyapunov), FRD stability margins, polynomial stability margins.
    """
    plant = src.model.state_space(deg)
    g_a = plant[3, 2]
    w = 2 * np.pi * f_hz
    h2 = np.empty(k.size)
    sm = np.empty(k.size)
    sm_poly = np.empty(k.size)
    n_inf = 0
    t_core = t_frd = t_poly = 0.0
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for i in range(k.size):
            t0 = time.perf_counter()
            sys_cl = python_control_closed_loop(plant, law, k[i], z[i], wc[i])
            stable = bool(np.max(ct.poles(sys_cl).real) < 0)
            val = float(ct.norm(sys_cl, 2))
            if stable and math.isinf(val):
                n_inf += 1
                val = h2_lyapunov(sys_cl.A, sys_cl.B[:, 0], sys_cl.C[0])
            h2[i] = val if stable else math.inf
            loop = -SIGN[law] * law_tf(law, k[i], z[i], wc[i]) * g_a
            t1 = time.perf_counter()
            data = ct.frequency_response(loop, w).complex.ravel()
            s = np.atleast_1d(ct.stability_margins(ct.frd(data, w), returnall=True)[2])
            sm[i] = min(float(s.min()) if s.size else math.inf, float(np.abs(1 + data).min()))
            t2 = time.perf_counter()
            sp_ = np.atleast_1d(ct.stability_margins(loop, returnall=True)[2])
            sm_poly[i] = float(sp_.min()) if sp_.size else math.inf
            t3 = time.perf_counter()
            t_core += t1 - t0
            t_frd += t2 - t1
            t_poly += t3 - t2
    return h2, sm, sm_poly, n_inf, (t_core, t_frd, t_poly)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--points", type=int, default=40, help="points per law for python-control")
    ap.add_argument("--grid", type=int, default=21)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)

    src = ModelSource("model")
    deg = 8.5
    grid = Grid(n=args.grid)
    kr, zz, wr = grid.points()
    rng = np.random.default_rng(args.seed)
    f_hz = ms_frequency_grid(src.sub_plant(deg))
    t_pc = t_poly = t_batch = 0.0
    n_pc = 0
    h2_diff = ms_diff = 0.0
    poly_misses = n_inf_total = 0
    for law in ("ppf", "rfc"):
        props = src.properties(deg, law)
        idx = rng.choice(kr.size, size=args.points, replace=False)
        k = kr[idx] * props.gm.value
        z = zz[idx]
        wc = wr[idx] * 2 * math.pi * props.omega_par_hz
        h2_pc, sm_pc, sm_poly, n_inf, (tc, tf, tp) = python_control_points(
            src, deg, law, k, z, wc, f_hz
        )
        dt, dtp = tc + tf, tc + tp
        t_pc += dt
        t_poly += dtp
        n_pc += k.size
        n_inf_total += n_inf
        t0 = time.perf_counter()
        a, b, c, d, ok = closed_loop_batch(src.sub_plant(deg), law, k, z, wc)
        h2_b, max_re, _ = h2_batch(a, b, c, d)
        h2_b = np.where(ok & (max_re < 0), h2_b, math.inf)
        sm_b, _ = inv_ms_batch(src.sub_plant(deg), law, k, z, wc, "a")
        t_batch += time.perf_counter() - t0
        fin = np.isfinite(h2_pc) & np.isfinite(h2_b)
        assert np.array_equal(np.isfinite(h2_pc), np.isfinite(h2_b)), "stability differs"
        h2_diff = max(h2_diff, float(np.max(np.abs(h2_b[fin] / h2_pc[fin] - 1))))
        ms_diff = max(ms_diff, float(np.max(np.abs(sm_b - sm_pc))))
        poly_misses += int(np.sum(np.abs(sm_poly - sm_pc) > 1e-3))
        print(
            f"{law.upper()}: {k.size} points, python-control {dt / k.size * 1e3:.1f} ms/point "
            f"(with poly stability_margins {dtp / k.size * 1e3:.1f} ms), norm() returned inf for "
            f"{n_inf} of {int(np.isfinite(h2_pc).sum())} stable loops"
        )
    rate_pc = n_pc / t_pc
    rate_poly = n_pc / t_poly
    rate_batch_same = n_pc / t_batch

    # the grid-structured search, full default grid, both laws, three deflections
    t0 = time.perf_counter()
    results = [tune(src, law, (2.8, 5.7, 8.5), grid) for law in ("ppf", "rfc")]
    default_s = time.perf_counter() - t0
    n_grid = sum(r.n_evaluations for r in results)
    rate_grid = n_grid / default_s
    for r in results:
        opt = ", ".join(f"{v:.3f}" for v in r.optimum)
        print(f"{r.law.upper()} optimum ({opt}) in {r.elapsed_s:.2f} s")
    # the six-parameter (per-leafspring) search, both laws, three deflections
    t0 = time.perf_counter()
    six = [tune_per_leafspring(src, law, (2.8, 5.7, 8.5)) for law in ("ppf", "rfc")]
    six_s = time.perf_counter() - t0
    for r in six:
        print(
            f"{r.law.upper()} per leafspring: {r.n_evaluations} points in {r.elapsed_s:.2f} s "
            f"(goal: both laws < 60 s)"
        )
    print(
        f"python-control: {rate_pc:.1f} evaluations/s (feedback + norm [+ Lyapunov] + "
        f"stability_margins on FRD); batch on the same points {rate_batch_same:.0f}/s; "
        f"grid search {rate_grid:.0f}/s over {n_grid} points"
    )
    print(
        f"agreement on the sample: H2 max rel diff {h2_diff:.1e}, 1/Ms max abs diff "
        f"{ms_diff:.1e}; poly stability_margins off by > 1e-3 on {poly_misses} of {n_pc}"
    )
    figures = {
        "evals_per_s_python_control": f"{rate_pc:.2f}",
        "evals_per_s_batch_same_points": f"{rate_batch_same:.0f}",
        "evals_per_s_grid_search": f"{rate_grid:.0f}",
        "speedup_vs_python_control": f"{rate_grid / rate_pc:.0f}",
        "speedup_same_points": f"{rate_batch_same / rate_pc:.0f}",
        "speedup_vs_python_control_poly": f"{rate_grid / rate_poly:.0f}",
        "default_tuning_s": f"{default_s:.2f}",
        "six_parameter_points": str(sum(r.n_evaluations for r in six)),
        "six_parameter_tuning_s": f"{six_s:.2f}",
        "grid_points": str(n_grid),
        "h2_max_rel_diff": f"{h2_diff:.1e}",
        "inv_ms_max_abs_diff": f"{ms_diff:.1e}",
        "norm_inf_count": str(n_inf_total),
        "poly_sm_misses": str(poly_misses),
    }
    print(" ".join(f"{k}={v}" for k, v in figures.items()))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
