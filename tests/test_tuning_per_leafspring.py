"""Per-leafspring tuning (flexhinge_tuning.per_leafspring): the two-damper closed loop against
python-control and scipy, the bounds on loops A, B and the 2x2 loop, and the six-parameter search
on a model and on FRF data."""

from __future__ import annotations

import math

import control
import numpy as np
import pytest
import scipy.linalg

from flexhinge_control.resonant import continuous_ss, unit_response
from flexhinge_tuning import closed_loop as cl
from flexhinge_tuning import per_leafspring as pl
from flexhinge_tuning.tuning import FrdSource, ModelSource
from flexhinge_tuning.verification.simulate import model_frd

DEG = 8.5


@pytest.fixture(scope="module")
def src() -> ModelSource:
    return ModelSource("model")


def _control_closed_loop(sp: cl.SubPlant, law: str, gains, zetas, fcs) -> control.StateSpace:
    """F -> z1 with dampers A and B closed, by python-control's feedback (positive: the law's
    sign is in the damper) of the 3x3 sub-plant with ``diag(0, C_A, C_B)``."""
    plant = control.ss(sp.a, sp.b, sp.c, sp.d)
    dampers = control.append(
        control.ss([], [], [], [[0.0]]),
        *(continuous_ss(law, k, z, f) for k, z, f in zip(gains, zetas, fcs, strict=True)),
    )
    return control.feedback(plant, dampers, sign=+1)[0, 0]


@pytest.mark.parametrize("law", ["ppf", "rfc"])
def test_two_damper_closed_loop_agrees_with_python_control_and_the_identical_one(src, law):
    sp = src.sub_plant(DEG)
    gains, zetas, fcs = (20.0, 35.0), (0.12, 0.3), (50.0, 70.0)
    a, b, c, d, ok = pl.pair_closed_loop_batch(
        sp, law, np.array([gains]), np.array([zetas]), 2 * math.pi * np.array([fcs])
    )
    ref = _control_closed_loop(sp, law, gains, zetas, fcs)
    poles = np.sort_complex(np.linalg.eigvals(a[0]))
    np.testing.assert_allclose(poles, np.sort_complex(ref.poles()), rtol=1e-7)
    f = np.geomspace(5, 500, 300)
    eye = np.eye(a.shape[1])
    x = np.linalg.solve(2j * np.pi * f[:, None, None] * eye[None] - a[0][None], b[0][None, :, None])
    h_ss = x[:, :, 0] @ c[0] + d[0]
    h_ref = ref(2j * np.pi * f)
    np.testing.assert_allclose(h_ss, h_ref, rtol=1e-7)
    # the frequency-domain closed loop on response data is the same transfer
    h_fd = pl.pair_closed_loop_f_z1(
        sp.response(f), f, law, np.array([gains]), np.array([zetas]), 2 * np.pi * np.array([fcs])
    )[0]
    np.testing.assert_allclose(h_fd, h_ref, rtol=1e-7)
    # H2 (PPF: strictly proper) against scipy's Lyapunov solver
    if law == "ppf":
        h2, max_re, _ = cl.h2_batch(a, b, c, d)
        gram = scipy.linalg.solve_continuous_lyapunov(a[0], -np.outer(b[0], b[0]))
        assert ok[0] and max_re[0] < 0
        assert h2[0] == pytest.approx(math.sqrt(c[0] @ gram @ c[0]), rel=1e-6)
    # equal dampers: exactly the tuner's identical-damper closed loop
    k, z, wc = np.array([25.0]), np.array([0.2]), np.array([2 * math.pi * 60.0])
    same = pl.pair_closed_loop_batch(sp, law, np.c_[k, k], np.c_[z, z], np.c_[wc, wc])
    ref_same = cl.closed_loop_batch(sp, law, k, z, wc)
    for x, y in zip(same[:4], ref_same[:4], strict=True):
        np.testing.assert_allclose(x, y, rtol=1e-10, atol=1e-12 * np.abs(y).max())


def test_sensitivity_bounds_of_loops_a_b_and_the_2x2_loop(src):
    sp = src.sub_plant(DEG)
    f = cl.ms_frequency_grid(sp)
    g = sp.response(f)[1:, 1:]
    gain, zeta, wc = np.array([[30.0, 20.0]]), np.array([[0.15, 0.25]]), np.array([[300.0, 350.0]])
    inv_ms = pl.pair_inv_ms(g, f, "ppf", gain, zeta, wc)[0]
    # loop A with equal dampers is the tuner's 'a' loop; the 2x2 loop the tuner's 'mimo'
    same = pl.pair_inv_ms(g, f, "ppf", gain[:, [0, 0]], zeta[:, [0, 0]], wc[:, [0, 0]])[0]
    ref_a, _ = cl.inv_ms_batch(
        sp, "ppf", gain[:, 0], zeta[:, 0], wc[:, 0], "a", f, refine_iterations=0
    )
    ref_mimo, _ = cl.inv_ms_batch(
        sp, "ppf", gain[:, 0], zeta[:, 0], wc[:, 0], "mimo", f, refine_iterations=0
    )
    assert same[0] == pytest.approx(ref_a[0], rel=1e-12)
    assert same[2] == pytest.approx(ref_mimo[0], rel=1e-12)
    # the 2x2 bound by numpy's SVD at every frequency
    ca = gain[0, 0] * unit_response("ppf", zeta[0, 0], wc[0, 0], 2 * np.pi * f)
    cb = gain[0, 1] * unit_response("ppf", zeta[0, 1], wc[0, 1], 2 * np.pi * f)
    ret = np.eye(2)[None] - np.stack([ca, cb], axis=1)[:, :, None] * np.moveaxis(g, -1, 0)
    sv = np.linalg.svd(ret, compute_uv=False)[:, -1]
    assert inv_ms[2] == pytest.approx(sv.min(), rel=1e-9)
    assert inv_ms[1] == pytest.approx(np.abs(1 - cb * g[1, 1]).min(), rel=1e-12)


@pytest.fixture(scope="module")
def model_result(src):
    return pl.tune_per_leafspring(src, "ppf", (DEG,))


def test_six_parameter_search_on_the_model_respects_the_bounds_and_beats_identical(
    src, model_result
):
    r = model_result
    (e,), (same,) = r.evaluations, r.identical_evaluations
    assert e.stable and same.stable
    # checked independently on a finer frequency grid than the search's
    sp = src.sub_plant(DEG)
    f = np.unique(np.concatenate([cl.ms_frequency_grid(sp, n_log=6000, n_cluster=201)]))
    gm = np.asarray(e.gm)
    p = np.asarray(r.optimum)
    gain, zeta = (p[[0, 3]] * gm)[None], p[[1, 4]][None]
    wc = (p[[2, 5]] * 2 * math.pi * e.omega_par_hz)[None]
    fine = pl.pair_inv_ms(sp.response(f)[1:, 1:], f, "ppf", gain, zeta, wc)[0]
    assert np.all(fine >= 0.3 - 2e-3), fine
    # never worse than identical dampers under the same bounds, and the B damper differs
    assert r.searches[0].h2_min <= r.searches[0].identical_h2_min
    assert e.h2_closed <= same.h2_closed * (1 + 1e-9)
    assert e.peak_reduction_db > same.peak_reduction_db
    assert not np.allclose(p[:3], p[3:], rtol=0.02)
    # the refinement improved on the coarse grid's best
    assert r.searches[0].minimiser != r.searches[0].coarse_minimiser


def test_six_parameter_search_on_frf_data_finds_the_models_optimum(src, model_result):
    sp = src.sub_plant(DEG)
    f = np.unique(np.concatenate([np.geomspace(0.05, 5e4, 8000), cl.ms_frequency_grid(sp)]))
    frd = FrdSource({DEG: model_frd(src.model, DEG, f)}, name="exact")
    r = pl.tune_per_leafspring(frd, "ppf", (DEG,))
    assert r.source_kind == "frd"
    assert r.evaluations[0].gm == pytest.approx(model_result.evaluations[0].gm, rel=1e-3)
    np.testing.assert_allclose(r.optimum, model_result.optimum, rtol=0.05)
    assert r.evaluations[0].h2_reduction == pytest.approx(
        model_result.evaluations[0].h2_reduction, abs=5e-3
    )


def test_command_line_per_leafspring(tmp_path):
    import json
    import subprocess

    done = subprocess.run(
        ["flexhinge-tune", "--per-leafspring", "--law", "ppf", "--deflections", "8.5"]
        + ["--out", str(tmp_path)],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert done.returncode == 0, done.stderr
    assert "PPF on 'model' per leafspring" in done.stdout and "identical" in done.stdout
    (result,) = json.loads((tmp_path / "per_leafspring.json").read_text())
    assert set(result["optimum"]) == set(pl.PARAMETER_NAMES)
    (row,) = result["evaluations"]
    assert row["stable"] and min(row["inv_ms"].values()) >= 0.3 - 1e-3
