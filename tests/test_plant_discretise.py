"""Exact ZOH discretisation against scipy.signal and python-control."""

from __future__ import annotations

import control as ct
import numpy as np
import pytest
from scipy.signal import cont2discrete, lsim

from flexhinge_plant.discretise import fused_step_matrix, zoh, zoh_fused, zoh_state_space
from flexhinge_plant.modal_model import DeflectionModel

DT = 1 / 2000


@pytest.fixture(scope="module")
def plant() -> DeflectionModel:
    return DeflectionModel.from_file("rig")


def simulate(s: np.ndarray, nx: int, u: np.ndarray) -> np.ndarray:
    """Run the fused step matrix from x = 0 over inputs u (N, m); return y (N, p)."""
    x = np.zeros(nx)
    ys = []
    for uk in u:
        z = s @ np.concatenate([x, uk])
        x, y = z[:nx], z[nx:]
        ys.append(y)
    return np.array(ys)


def test_zoh_matches_scipy(plant: DeflectionModel) -> None:
    a, b, c, d = plant.matrices(3.3)
    ad, bd = zoh(a, b, DT)
    ad_s, bd_s, *_ = cont2discrete((a, b, c, d), DT, method="zoh")
    np.testing.assert_array_equal(ad, ad_s)  # scipy's own algorithm: the same bits
    np.testing.assert_array_equal(bd, bd_s)
    s = zoh_fused(a, b, c, d, DT)
    np.testing.assert_array_equal(s, fused_step_matrix(ad, bd, c, d))
    assert s.shape == (a.shape[0] + 5, a.shape[0] + 4)
    with pytest.raises(ValueError, match="dt must be > 0"):
        zoh(a, b, 0.0)


def test_step_response_at_sample_instants(plant: DeflectionModel) -> None:
    """The fused step reproduces the continuous step response of every channel exactly."""
    deg = 5.7
    sys = plant.state_space(deg)
    s = zoh_fused(*plant.matrices(deg), DT)
    n = 400
    t = np.arange(n) * DT
    for inp in range(4):
        u = np.zeros((n, 4))
        u[:, inp] = 1.0
        y = simulate(s, sys.nstates, u)
        ref = ct.step_response(sys, T=t, input=inp).outputs[:, 0, :].T  # (n, 5)
        scale = np.max(np.abs(ref), axis=0) + 1e-300
        assert np.max(np.abs(y - ref) / scale) < 1e-7, inp


def test_piecewise_constant_input_against_scipy_lsim(plant: DeflectionModel) -> None:
    """A random staircase input: ZOH is exact, scipy's lsim (linear interpolation) on a fine grid
    of the same staircase converges to it."""
    a, b, c, d = plant.matrices(1.0)
    rng = np.random.default_rng(1)
    n, sub = 60, 40
    u = rng.normal(size=(n, 4)) * np.array([0.1, 1.0, 50.0, 50.0])
    y = simulate(zoh_fused(a, b, c, d, DT), a.shape[0], u)
    t_fine = np.arange(n * sub) * (DT / sub)
    u_fine = np.repeat(u, sub, axis=0)
    _, y_fine, _ = lsim((a, b, c, d), u_fine, t_fine, interp=False)
    ref = y_fine[::sub]
    scale = np.max(np.abs(ref), axis=0)
    assert np.max(np.abs(y - ref) / scale) < 1e-6


def test_zoh_state_space_keeps_names_and_matches_python_control(plant: DeflectionModel) -> None:
    sys = plant.state_space(8.5)
    sd = zoh_state_space(sys, DT)
    ref = ct.sample_system(sys, DT, method="zoh")
    assert sd.dt == DT
    assert sd.input_labels == sys.input_labels and sd.output_labels == sys.output_labels
    np.testing.assert_allclose(sd.A, ref.A, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(sd.B, ref.B, rtol=1e-9, atol=1e-12)
