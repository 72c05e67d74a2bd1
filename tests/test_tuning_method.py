"""The thesis' tuning method on the 'model' calibration: results next to Tables 1 and 2, and the
optimum checked by independent routes (python-control brute force, Lyapunov, integration)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from flexhinge_tuning.closed_loop import ms_frequency_grid
from flexhinge_tuning.report import crosscheck_result
from flexhinge_tuning.thesis import TABLE_1, TABLE_2
from flexhinge_tuning.tuning import Grid, ModelSource, evaluate, tune
from flexhinge_tuning.verification.crosscheck import brute_force_search


@pytest.fixture(scope="module")
def src() -> ModelSource:
    return ModelSource("model")


@pytest.fixture(scope="module")
def results(src: ModelSource):
    """The default tuning (21^3 grid, three deflections) for both laws."""
    calls: dict[str, list[tuple[int, int, str]]] = {"ppf": [], "rfc": []}
    out = {
        law: tune(src, law, progress=lambda d, t, m, law=law: calls[law].append((d, t, m)))
        for law in ("ppf", "rfc")
    }
    out["progress"] = calls
    return out


def test_search_invariants(results) -> None:
    for law in ("ppf", "rfc"):
        r = results[law]
        assert r.grid.shape == (21, 21, 21)
        assert r.deflections == (2.8, 5.7, 8.5)
        for s in r.searches:
            assert s.feasible.any()
            # feasible = stable and 1/Ms >= 0.3; the minimiser is feasible and minimal
            assert np.all(s.inv_ms[s.feasible] >= 0.3)
            assert np.all(s.stable[s.feasible])
            assert s.feasible[s.minimiser_index]
            assert s.h2[s.minimiser_index] == s.h2_min == np.min(s.h2[s.feasible])
            assert np.all(s.h2[s.region] <= 1.02 * s.h2_min) and s.region[s.minimiser_index]
            assert s.h2_min < s.h2_open
        # the optimum is the mean of the per-deflection minimisers
        mins = np.array([s.minimiser for s in r.searches])
        assert np.allclose(r.optimum, mins.mean(axis=0))
        for e in r.evaluations:
            assert e.stable and e.h2 < e.h2_open
            assert e.h2_check == pytest.approx(e.h2, rel=1e-9)


def test_progress_reported(results) -> None:
    for law, calls in results["progress"].items():
        done = [c[0] for c in calls]
        assert len(calls) >= 6 and done == sorted(done)
        assert calls[-1][0] == calls[-1][1] == 3 * 21**3
        assert all(law.upper() in c[2] for c in calls)


def test_rfc_lands_on_table_1(results) -> None:
    """RFC: the 1/Ms bound (set by the high-frequency loop gain K G(inf) of the piezo
    feed-through) caps K/gm near 0.7; the optimum lands within one grid step of Table 1."""
    opt = results["rfc"].optimum
    th = TABLE_1["rfc"]  # (0.67, 0.09, 1.25)
    assert abs(opt[0] - th[0]) <= 0.04
    assert abs(opt[1] - th[1]) <= 0.025
    assert abs(opt[2] - th[2]) <= 0.1


def test_ppf_on_the_thesis_ridge(results, src: ModelSource) -> None:
    """PPF: the optimal region is the thesis' ridge (omega_c up with gain and damping); on
    'model' the Table 1 point has 1/Ms ~0.28 < 0.3, so the constrained optimum moves along the
    ridge to a higher gain. The Table 1 point's H2 is within 1.5 % of the constrained minimum."""
    r = results["ppf"]
    k, z, w = r.optimum
    assert 0.5 <= k <= 0.7 and 0.1 <= z <= 0.3 and 1.2 <= w <= 2.0
    for s in r.searches:
        e = evaluate(src, "ppf", TABLE_1["ppf"], s.deflection_deg)
        assert e.inv_ms["a"] < 0.3  # infeasible on 'model' by the thesis' own constraint
        assert e.h2 <= 1.015 * s.h2_min
        # the optimal region reaches from near the Table 1 point to the minimiser
        kk, zz, ww = np.meshgrid(*r.grid.axes(), indexing="ij")
        near = (np.abs(kk - 0.51) < 0.08) & (np.abs(zz - 0.12) < 0.05) & (np.abs(ww - 1.3) < 0.2)
        assert np.any(s.region & near)


@pytest.mark.parametrize("law", ["ppf", "rfc"])
def test_table_2_reductions_near_thesis(results, law: str) -> None:
    """omega_par and the open-loop peak are calibrated (exact); at the tuned parameters the H2
    reductions are within 3 percentage points of Table 2 and the peak reductions within 3.5 dB
    (the tuned points damp the peak more than Table 1 does: H2 is flat along the optimal
    region, the peak is not; at the Table 1 point itself 'model' gives Table 2's peaks within
    0.3 dB by calibration)."""
    for e in results[law].evaluations:
        th = TABLE_2[law][e.deflection_deg]
        assert e.omega_par_hz == pytest.approx(th["omega_par_hz"], abs=0.05)
        assert e.peak_open_db == pytest.approx(th["open_loop_db"], abs=0.05)
        assert abs(100 * e.h2_reduction - th["h2_reduction_pct"]) <= 3.0
        assert abs(e.peak_reduction_db - th["peak_reduction_db"]) <= 3.5
        assert e.peak_reduction_db > 12.0


def test_optimum_crosschecked(results) -> None:
    """At the optimum, every deflection: H2 by python-control feedback + scipy Lyapunov
    (balanced) and by frequency integration; 1/Ms by stability_margins(returnall) and direct."""
    for law in ("ppf", "rfc"):
        for c in crosscheck_result(results[law], n_freq=3000):
            assert c["stable_python_control"] and c["stable_batch"]
            assert abs(c["h2_rel_diff_lyap"]) < 1e-8
            assert abs(c["h2_rel_diff_integral"]) < 1e-4
            assert c["inv_ms_direct"] == pytest.approx(c["inv_ms_batch"], abs=1e-4)
            assert min(c["inv_ms_stability_margins"], c["inv_ms_direct"]) == pytest.approx(
                c["inv_ms_batch"], abs=1e-4
            )


@pytest.mark.parametrize("law", ["ppf", "rfc"])
def test_grid_argmin_equals_python_control_brute_force(src: ModelSource, law: str) -> None:
    """A 4^3 grid at 8.5 deg: the batch search and one straightforward python-control
    evaluation per point agree point by point, and on the argmin."""
    grid = Grid(n=4)
    deg = 8.5
    r = tune(src, law, (deg,), grid)
    s = r.searches[0]
    bf = brute_force_search(
        src.model.state_space(deg),
        law,
        grid,
        s.gm.value,
        s.omega_par_hz,
        freq_hz=ms_frequency_grid(src.sub_plant(deg)),
    )
    assert np.array_equal(bf["stable"], s.stable)
    fin = np.isfinite(s.h2)
    assert np.allclose(bf["h2"][fin], s.h2[fin], rtol=1e-8)
    assert np.max(np.abs(bf["inv_ms"] - s.inv_ms)) < 2e-3
    assert np.array_equal(bf["feasible"], s.feasible)
    assert bf["minimiser_index"] == s.minimiser_index
    assert bf["minimiser"] == pytest.approx(s.minimiser)


def test_other_loops_and_rig(src: ModelSource) -> None:
    """The constraint on the 2x2 loop (smallest singular value) is tighter than on leafspring A
    alone here; the rig calibration tunes too (its PPF loop is stable at the optimum)."""
    grid = Grid(n=9)
    a = tune(src, "ppf", (8.5,), grid, ms_loop="a").searches[0]
    m = tune(src, "ppf", (8.5,), grid, ms_loop="mimo").searches[0]
    assert m.feasible.sum() < a.feasible.sum()
    assert m.h2_min >= a.h2_min
    rig = tune("rig", "ppf", (2.8, 8.5), grid)
    assert all(e.stable and e.peak_reduction_db > 10 for e in rig.evaluations)
    assert rig.searches[0].omega_par_hz == pytest.approx(45.6)
    assert math.isfinite(rig.searches[1].gm.value)


def test_user_matrices_in_an_unbalanced_realisation(src: ModelSource, tmp_path) -> None:
    """A user's .npz of the same plant in a badly scaled, non-modal realisation (a random
    similarity transform: condition number ~1e4 times state scales over 3 decades) tunes to the
    same minimiser, H2 within 5e-4 and 1/Ms within 1e-4: the sub-plant is re-realised in modal
    form first.  (What remains is the rounding of the transformed matrices themselves; with a
    transform of condition ~1e8 the user's matrices no longer hold the plant to that accuracy.)"""
    from flexhinge_plant.user_matrices import save_user_matrices

    degs = (5.7, 8.5)
    rng = np.random.default_rng(7)
    n = src.model.n_states
    q, _ = np.linalg.qr(rng.standard_normal((n, n)))
    t = q @ np.diag(np.geomspace(1e-2, 1e2, n)) @ q.T @ np.diag(np.geomspace(1, 1e3, n))
    ti = np.linalg.inv(t)
    mats = [src.model.matrices(d) for d in degs]
    a = np.array([ti @ m[0] @ t for m in mats])
    b = np.array([ti @ m[1] for m in mats])
    c = np.array([m[2] @ t for m in mats])
    d = np.array([m[3] for m in mats])
    path = save_user_matrices(
        tmp_path / "user.npz",
        degs,
        a,
        b,
        c,
        d,
        parasitic_frequency_hz=[41.0 if x == 8.5 else 54.0 for x in degs],
    )
    grid = Grid(n=7)
    ru = tune(str(path), "ppf", degs, grid)
    rm = tune(src, "ppf", degs, grid)
    for su, sm in zip(ru.searches, rm.searches, strict=True):
        assert su.minimiser == sm.minimiser
        assert np.array_equal(su.stable, sm.stable)
        assert su.h2_open == pytest.approx(sm.h2_open, rel=1e-4)
        fin = np.isfinite(sm.h2)
        assert np.allclose(su.h2[fin], sm.h2[fin], rtol=5e-4)
        assert np.max(np.abs(su.inv_ms - sm.inv_ms)) < 1e-4
