"""The batch closed-loop numerics against straightforward python-control / scipy routes."""

from __future__ import annotations

import math
import warnings

import control as ct
import numpy as np
import pytest

from flexhinge_tuning.closed_loop import (
    closed_loop_batch,
    closed_loop_f_z1,
    h2_batch,
    h2_lyapunov,
    inv_ms_batch,
    ms_frequency_grid,
)
from flexhinge_tuning.gain_margin import gain_margin_from_samples, loop_gain_margin
from flexhinge_tuning.tuning import ModelSource, evaluate
from flexhinge_tuning.verification.crosscheck import (
    h2_frequency_integral,
    law_tf,
    python_control_closed_loop,
    python_control_point,
)

SIGN = {"ppf": 1.0, "rfc": -1.0}


@pytest.fixture(scope="module")
def src() -> ModelSource:
    return ModelSource("model")


def _abs(src: ModelSource, law: str, deg: float, p: tuple[float, float, float]):
    props = src.properties(deg, law)
    return p[0] * props.gm.value, p[1], p[2] * 2 * math.pi * props.omega_par_hz


def test_sub_plant_matches_model_response(src: ModelSource) -> None:
    for deg in (2.8, 8.5):
        sp = src.sub_plant(deg)
        assert sp.modal
        f = np.geomspace(0.1, 5000, 400)
        ref = src.model.frequency_response(deg, f)[np.ix_([1, 3, 4], [1, 2, 3])]
        got = sp.response(f)
        assert np.max(np.abs(got - ref) / np.maximum(np.abs(ref), 1e-12 * np.abs(ref).max())) < 1e-8


@pytest.mark.parametrize(
    "law,point",
    [
        ("ppf", (0.51, 0.12, 1.30)),
        ("rfc", (0.67, 0.09, 1.25)),
        ("ppf", (0.9, 0.4, 2.7)),
        ("rfc", (0.35, 0.02, 1.1)),
    ],
)
def test_batch_closed_loop_equals_python_control_feedback(
    src: ModelSource, law: str, point
) -> None:
    deg = 5.7
    k, z, wc = _abs(src, law, deg, point)
    a, b, c, d, ok = closed_loop_batch(
        src.sub_plant(deg), law, np.array([k]), np.array([z]), np.array([wc])
    )
    assert ok[0] and d[0] == 0.0
    ref = python_control_closed_loop(src.model.state_space(deg), law, k, z, wc)
    # same poles (the uncontrollable M-actuator pole is dropped by the sub-plant)
    p_batch = np.sort_complex(np.linalg.eigvals(a[0]))
    p_ref = ct.poles(ref)
    for p in p_batch:
        assert np.min(np.abs(p_ref - p)) < 1e-6 * max(abs(p), 1.0)
    # same frequency response, state space vs frequency-domain formula vs python-control
    f = np.geomspace(1.0, 2000.0, 300)
    s = 2j * np.pi * f
    h_ss = np.array([c[0] @ np.linalg.solve(sk * np.eye(a.shape[1]) - a[0], b[0]) for sk in s])
    h_fd = closed_loop_f_z1(
        src.response(deg, f), f, law, np.array([k]), np.array([z]), np.array([wc])
    )[0]
    h_pc = ct.frequency_response(ref, 2 * np.pi * f).complex.ravel()
    assert np.max(np.abs(h_ss - h_pc) / np.abs(h_pc)) < 1e-7
    assert np.max(np.abs(h_fd - h_pc) / np.abs(h_pc)) < 1e-7


def test_calibration_figures_reproduced(src: ModelSource) -> None:
    """tools/calibrate_check.py prints for 'model' 8.5 deg: PPF at Table 1 peak -15.30 dB,
    H2 -21.0 %, 1/Ms(A) 0.28; RFC peak -14.74 dB, H2 -20.5 %, 1/Ms(A) 0.31."""
    e = evaluate(src, "ppf", (0.51, 0.12, 1.30), 8.5)
    assert e.peak_reduction_db == pytest.approx(15.30, abs=0.01)
    assert 100 * e.h2_reduction == pytest.approx(21.0, abs=0.05)
    assert e.inv_ms["a"] == pytest.approx(0.282, abs=0.002)
    assert e.peak_open_db == pytest.approx(-72.80, abs=0.01)
    r = evaluate(src, "rfc", (0.67, 0.09, 1.25), 8.5)
    assert r.peak_reduction_db == pytest.approx(14.74, abs=0.01)
    assert 100 * r.h2_reduction == pytest.approx(20.45, abs=0.05)
    assert r.inv_ms["a"] == pytest.approx(0.310, abs=0.002)


@pytest.mark.parametrize(
    "law,point", [("ppf", (0.65, 0.23, 1.8)), ("rfc", (0.67, 0.10, 1.3)), ("ppf", (0.4, 0.05, 1.1))]
)
def test_h2_three_routes(src: ModelSource, law: str, point) -> None:
    """Batch eigen route = scipy Lyapunov on the balanced python-control closed loop (1e-8) =
    frequency-domain integration (1e-4); python-control's norm() is only reported."""
    deg = 8.5
    k, z, wc = _abs(src, law, deg, point)
    a, b, c, d, _ = closed_loop_batch(
        src.sub_plant(deg), law, np.array([k]), np.array([z]), np.array([wc])
    )
    h2, max_re, _ = h2_batch(a, b, c, d)
    assert max_re[0] < 0
    pc = python_control_point(
        src.model.state_space(deg), law, k, z, wc, freq_hz=ms_frequency_grid(src.sub_plant(deg))
    )
    assert pc["stable"]
    assert pc["h2_lyap_balanced"] == pytest.approx(h2[0], rel=1e-8)
    poles = np.linalg.eigvals(a[0])

    def resp(w: np.ndarray) -> np.ndarray:
        f = w / (2 * np.pi)
        return closed_loop_f_z1(
            src.response(deg, f), f, law, np.array([k]), np.array([z]), np.array([wc])
        )[0]

    assert h2_frequency_integral(resp, poles) == pytest.approx(h2[0], rel=1e-4)


def test_h2_fallback_on_ill_conditioned_eigenvectors() -> None:
    """Near a double pole the eigenvector route loses accuracy: the guard hands such points to
    the Lyapunov solver, and both give the analytic value."""
    # H(s) = 1 / (s + 1)^2 realised with a nearly defective A: ||H||_2^2 = 1/4
    eps = 1e-9
    a = np.array([[-1.0, 1.0], [0.0, -1.0 - eps]])
    b = np.array([0.0, 1.0])
    c = np.array([1.0, 0.0])
    h2, max_re, n_fallback = h2_batch(a[None], b[None], c[None], np.zeros(1))
    assert n_fallback == 1
    assert h2[0] == pytest.approx(0.5, rel=1e-6)
    assert h2_lyapunov(a, b, c) == pytest.approx(0.5, rel=1e-6)


def test_unstable_points_are_inf(src: ModelSource) -> None:
    k, z, wc = _abs(src, "ppf", 8.5, (1.05, 0.1, 1.3))  # K G(0) > 1: a real pole in the RHP
    a, b, c, d, _ = closed_loop_batch(
        src.sub_plant(8.5), "ppf", np.array([k]), np.array([z]), np.array([wc])
    )
    h2, max_re, _ = h2_batch(a, b, c, d)
    assert max_re[0] > 0 and math.isinf(h2[0])


@pytest.mark.parametrize(
    "law,point",
    [
        ("ppf", (0.51, 0.12, 1.3)),
        ("rfc", (0.67, 0.09, 1.25)),
        ("ppf", (0.8, 0.3, 2.5)),
        ("rfc", (0.9, 0.4, 2.0)),
    ],
)
def test_inv_ms_against_stability_margins(src: ModelSource, law: str, point) -> None:
    """1/Ms of the leafspring-A loop: batch (grid + golden refinement) vs python-control's
    stability_margins(returnall=True) on FRD data and a direct min |1 + L| on a dense grid."""
    deg = 2.8
    k, z, wc = _abs(src, law, deg, point)
    inv_ms, f_at = inv_ms_batch(
        src.sub_plant(deg), law, np.array([k]), np.array([z]), np.array([wc]), "a"
    )
    plant = src.model.state_space(deg)
    loop = -SIGN[law] * law_tf(law, k, z, wc) * plant[3, 2]
    w = 2 * np.pi * np.geomspace(0.01, 2e5, 100_000)  # independent of the batch grid
    direct = np.min(np.abs(1 + ct.frequency_response(loop, w).complex.ravel()))
    f = np.unique(
        np.concatenate(
            [np.geomspace(0.01, 2e5, 5000), f_at[0] * (1 + np.linspace(-2e-3, 2e-3, 101))]
        )
    )
    w = 2 * np.pi * f
    data = ct.frequency_response(loop, w).complex.ravel()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        sm = np.atleast_1d(ct.stability_margins(ct.frd(data, w), returnall=True)[2])
    assert inv_ms[0] == pytest.approx(direct, abs=2e-5)
    # stability_margins only finds interior local minima (a PPF loop near K/gm = 1 has its
    # minimum at DC, which it misses); where it finds the minimum it agrees
    if point in ((0.51, 0.12, 1.3), (0.67, 0.09, 1.25)):  # interior minima: must be found
        assert sm.size and abs(sm.min() - direct) < 1e-3
    if sm.size and abs(sm.min() - direct) < 1e-3:
        assert inv_ms[0] == pytest.approx(sm.min(), abs=2e-5)


def test_gain_margin_definition_and_extension(src: ModelSource) -> None:
    deg = 5.7
    g = src.model.frequency_response
    gm_ppf, f_ppf = loop_gain_margin(lambda f: g(deg, f)[3, 2], "ppf", 0.12, 70.0)
    assert f_ppf == 0.0
    assert gm_ppf == pytest.approx(1.0 / src.model.dc_gain(deg)[3, 2], rel=1e-12)
    # python-control: 1 / dcgain of V1a -> V1b
    assert gm_ppf == pytest.approx(
        1.0 / float(np.real(ct.dcgain(src.model.state_space(deg)[3, 2]))), rel=1e-9
    )
    fpar = src.model.parasitic_frequency_hz(deg)
    gm_rfc, f_rfc = loop_gain_margin(lambda f: g(deg, f)[3, 2], "rfc", 0.09, 1.25 * fpar)
    assert 40 < gm_rfc < 60 and f_rfc > 5000
    # same as python-control's smallest gain margin of C1 G (FRD, returnall)
    w = 2 * np.pi * np.geomspace(1.0, 2e5, 20_000)
    loop = law_tf("rfc", 1.0, 0.09, 2 * np.pi * 1.25 * fpar) * src.model.state_space(deg)[3, 2]
    data = ct.frequency_response(loop, w).complex.ravel()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        gms = np.atleast_1d(ct.stability_margins(ct.frd(data, w), returnall=True)[0])
    assert gm_rfc == pytest.approx(float(gms[np.isfinite(gms) & (gms > 0)].min()), rel=1e-3)
    # the sampled-data extension gives the same on the same samples
    f = np.concatenate([[0.0], np.geomspace(0.01, 20_000.0, 200_000)])
    assert gain_margin_from_samples(f, g(deg, f)[3, 2], "rfc", 0.09, 1.25 * fpar) == (gm_rfc, f_rfc)
    # and misses a crossing outside the band it is given (why RFC needs gm from elsewhere)
    band = (f >= 10) & (f <= 200)
    assert (
        gain_margin_from_samples(f[band], g(deg, f[band])[3, 2], "rfc", 0.09, 1.25 * fpar)[0]
        > 2 * gm_rfc
    )
