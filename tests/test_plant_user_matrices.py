"""User-supplied per-deflection matrices (.npz / .mat): loading, validation, interpolation."""

from __future__ import annotations

import math
from pathlib import Path

import control as ct
import numpy as np
import pytest
import scipy.io

from flexhinge_plant.calibration import ModelFileError
from flexhinge_plant.modal_model import DeflectionModel
from flexhinge_plant.plant_model import PlantModel, load_model
from flexhinge_plant.sampled_rig import SampledRig
from flexhinge_plant.user_matrices import (
    UserMatrixModel,
    export_matrices,
    load_user_matrices,
    save_user_matrices,
)


def make_example(path: Path, deflections=(0.0, 4.0, 8.0)) -> Path:
    """A tiny example export, as a lab would write it: 3 modes in modal coordinates
    (nominal 0.8 Hz, shaker 8 Hz, parasitic 60 -> 40 Hz), piezo feed-through 0.02."""
    degs = np.asarray(deflections, dtype=float)
    n, nx = degs.size, 6
    a = np.zeros((n, nx, nx))
    b = np.zeros((n, nx, 4))
    c = np.zeros((n, 5, nx))
    d = np.zeros((n, 5, 4))
    for k, deg in enumerate(degs):
        freqs = [0.8, 8.0, 60.0 - 2.5 * deg]
        for i, f in enumerate(freqs):
            w = 2 * math.pi * f
            a[k, 2 * i : 2 * i + 2, 2 * i : 2 * i + 2] = [[0.0, 1.0], [-w * w, -0.01 * w]]
        b[k, 1, 0], c[k, 0, 0] = 4.47, 4.47  # M -> theta
        b[k, 3, 1], c[k, 2, 2] = 1.29, 1.29  # F -> z2
        b[k, 5, 1], c[k, 1, 4] = 0.3, 0.3 + 0.01 * deg  # F -> z1 (parasitic)
        b[k, 5, 2], c[k, 3, 4] = 0.01, 300.0  # V1a -> V1b (parasitic)
        d[k, 3, 2] = d[k, 4, 3] = 0.02
    return save_user_matrices(path, degs, a, b, c, d, symmetric=True, name="example")


def test_example_export_loads_and_behaves(tmp_path: Path) -> None:
    for suffix in (".npz", ".mat"):
        model = load_model(make_example(tmp_path / f"example{suffix}"))
        assert isinstance(model, UserMatrixModel) and isinstance(model, PlantModel)
        assert model.name == "example"
        assert model.deflection_range_deg == (-8.0, 8.0)
        assert model.n_states == 6
        # no parasitic_frequency_hz stored: estimated from the largest F->z1 peak above 15 Hz
        assert model.parasitic_frequency_hz(4.0) == pytest.approx(50.0, rel=1e-6)
        assert model.parasitic_frequency_hz(-4.0) == pytest.approx(50.0, rel=1e-6)
        f = model.eigenfrequencies_hz(8.0)
        np.testing.assert_allclose(f, [0.8, 8.0, 40.0], rtol=1e-9)
        # in between: element-wise interpolation of A keeps the frequency between the table
        assert 40.0 < model.parasitic_frequency_hz(6.0) < 50.0
        np.testing.assert_allclose(
            model.dc_gain(0.0)[3, 2], 0.02 + 0.01 * 300 / (2 * math.pi * 60) ** 2, rtol=1e-9
        )


def test_npz_and_mat_match_the_modal_model(tmp_path: Path) -> None:
    src = DeflectionModel.from_file("model")
    degs = src.calibration.deflection_deg
    f = np.geomspace(0.1, 2000, 300)
    for suffix in (".npz", ".mat"):
        path = export_matrices(src, degs, tmp_path / f"model{suffix}", symmetric=True)
        user = load_user_matrices(path)
        assert user.deflection_range_deg == src.deflection_range_deg
        for deg in (0.0, 5.7, -8.5):
            np.testing.assert_allclose(
                user.frequency_response(deg, f),
                src.frequency_response(deg, f),
                rtol=1e-7,
                atol=1e-14,
            )
            assert user.parasitic_frequency_hz(deg) == pytest.approx(
                src.parasitic_frequency_hz(deg)
            )
        # direct solve against python-control at an interpolated deflection
        sys = user.state_space(4.2)
        h_ct = ct.frequency_response(sys, 2 * np.pi * f).complex
        np.testing.assert_allclose(user.frequency_response(4.2, f), h_ct, rtol=1e-8, atol=1e-12)
        # a sampled rig runs on it
        rig = SampledRig(user)
        assert rig.step([0.0, 1.0, 0.0, 0.0]).shape == (5,)


def test_mat_file_in_matlab_layout_is_read(tmp_path: Path) -> None:
    path = make_example(tmp_path / "ex.mat")
    raw = scipy.io.loadmat(path)
    assert raw["A"].shape == (6, 6, 3)  # MATLAB's A(:, :, k)
    assert raw["deflection_deg"].shape == (1, 3)
    model = load_user_matrices(path)
    np.testing.assert_allclose(model.matrices(8.0)[0], np.moveaxis(raw["A"], -1, 0)[2])


def bad_file(tmp_path: Path, **changes) -> Path:
    path = make_example(tmp_path / "ok.npz")
    with np.load(path) as z:
        data = {k: z[k] for k in z.files}
    for key, value in changes.items():
        if value is None:
            data.pop(key)
        else:
            data[key] = value
    out = tmp_path / "bad.npz"
    np.savez(out, **data)
    return out


def test_invalid_files_give_clear_errors(tmp_path: Path) -> None:
    cases = [
        ({"B": None}, "B", "missing"),
        ({"C": np.zeros((3, 5, 5))}, "C", "must have shape (3, 5, 6)"),
        ({"A": np.zeros((2, 6, 6))}, "A", "must have shape (n, nx, nx) with n = 3"),
        (
            {"deflection_deg": np.array([0.0, 4.0, 4.0])},
            "deflection_deg[2]",
            "deflection_deg values must be strictly increasing",
        ),
        (
            {"deflection_deg": np.array([-1.0, 4.0, 8.0])},
            "deflection_deg[0]",
            "must be >= 0 when symmetric",
        ),
        (
            {"parasitic_frequency_hz": np.array([50.0, -1.0, 40.0])},
            "parasitic_frequency_hz",
            "finite values > 0",
        ),
    ]
    for changes, field, problem in cases:
        path = bad_file(tmp_path, **changes)
        with pytest.raises(ModelFileError) as info:
            load_user_matrices(path)
        assert info.value.field == field, changes
        assert problem in info.value.problem, (changes, info.value.problem)
        assert str(path) in str(info.value)
    d = np.zeros((3, 5, 4))
    d[1, 2, 3] = np.nan
    with pytest.raises(ModelFileError) as info:
        load_user_matrices(bad_file(tmp_path, D=d))
    assert info.value.field == "D[1]"
    assert "non-finite" in info.value.problem and "[2, 3]" in info.value.problem
    (tmp_path / "garbage.npz").write_bytes(b"not a zip file")
    with pytest.raises(ModelFileError, match="is not an .npz archive of arrays"):
        load_user_matrices(tmp_path / "garbage.npz")
    with pytest.raises(ValueError, match=r"outside the range .*\[-8, 8\]"):
        load_user_matrices(make_example(tmp_path / "e.npz")).matrices(8.5)
