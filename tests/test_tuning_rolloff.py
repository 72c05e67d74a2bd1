"""Tuning ``rfc_lp`` on FRF data: the damper loops measured to near Nyquist, the rig's loop
delay, the Nyquist stability check, and the roll-off corner as a tuning parameter.

The data are the exact responses of the sampled ``rig`` calibration (zero-order hold, in the
convention an identification bag measures), so the verdicts can be checked against the closed
loop's poles computed by python-control (`flexhinge_fit.prediction.sampled_loop`)."""

from __future__ import annotations

import math

import control
import numpy as np
import pytest

from flexhinge_fit.prediction import _sampled_plant, sampled_loop
from flexhinge_plant.plant_model import load_model
from flexhinge_tuning import FrdSource, TuningInputError
from flexhinge_tuning.closed_loop import nyquist_encirclements
from flexhinge_tuning.rolloff import tune_rolloff

FS_HZ = 2000.0
LOOP_DELAY_S = 2 / FS_HZ  # the damper's next-step answer plus the plant's one-sample delay
INPUTS, OUTPUTS = ["M", "F", "V1a", "V2a"], ["theta", "z1", "z2", "V1b", "V2b"]


@pytest.fixture(scope="module")
def rig():
    return load_model("rig")


def _sampled_frd(model, deg: float, freq_hz: np.ndarray) -> control.FrequencyResponseData:
    """The sampled plant's [F, V1a, V2a] -> [z1, V1b, V2b] at ``freq_hz``, as a named FRD."""
    plant = _sampled_plant(model, deg, FS_HZ)
    z = np.exp(2j * math.pi * freq_hz / FS_HZ)
    n = plant.A.shape[0]
    g = np.empty((3, 3, freq_hz.size), dtype=complex)
    for k, zk in enumerate(z):
        g[:, :, k] = plant.C @ np.linalg.solve(zk * np.eye(n) - plant.A, plant.B) + plant.D
    full = np.full((5, 4, freq_hz.size), np.nan, dtype=complex)
    full[np.ix_([1, 3, 4], [1, 2, 3])] = g
    return control.FrequencyResponseData(
        full, 2 * math.pi * freq_hz, inputs=INPUTS, outputs=OUTPUTS
    )


def _loops(frd: control.FrequencyResponseData) -> np.ndarray:
    g = np.asarray(frd.frdata)[np.ix_([3, 4], [2, 3])]
    f = np.asarray(frd.omega) / (2 * math.pi)
    return g * np.exp(-2j * math.pi * f * LOOP_DELAY_S)


def test_nyquist_count_agrees_with_the_closed_loop_poles(rig):
    """Over a spread of rfc_lp points at 8.5 deg, stable and unstable, the encirclement count
    on 0.25 Hz lines to 800 Hz says what the poles of the sampled closed loop say."""
    deg = 8.5
    f_par = rig.parasitic_frequency_hz(deg)
    freq = np.arange(10.0, 800.0, 0.25)
    g_yu = _loops(_sampled_frd(rig, deg, freq))
    points = [
        (k, z, q, lp)
        for k in (2.0, 6.0, 10.0, 20.0)
        for z in (0.05, 0.2)
        for q in (1.0, 1.5)
        for lp in (1.5, 6.0)
    ]
    k, z, q, lp = (np.array(v) for v in zip(*points, strict=True))
    verdicts = []
    for i in range(len(points)):  # the corner is a scalar of the law's response
        turns = nyquist_encirclements(
            g_yu,
            freq,
            "rfc_lp",
            k[i : i + 1],
            z[i : i + 1],
            2 * math.pi * q[i : i + 1] * f_par,
            omega_lp=2 * math.pi * lp[i] * f_par,
        )
        verdicts.append(bool(turns[0] == 0))
    poles = [
        sampled_loop(rig, deg, "rfc_lp", *p[:2], p[2] * f_par, omega_lp_hz=p[3] * f_par).stable
        for p in points
    ]
    assert verdicts == poles
    assert 0 < sum(poles) < len(poles)  # both verdicts occur


def test_loop_data_and_delay_feed_the_margins_and_the_block(rig):
    deg = 5.7
    band, wide = np.arange(10.0, 201.0, 1.0), np.arange(10.0, 800.0, 0.25)
    data, loops = {deg: _sampled_frd(rig, deg, band)}, {deg: _sampled_frd(rig, deg, wide)}
    plain = FrdSource(data)
    src = FrdSource(data, loop_data=loops, loop_delay_s=LOOP_DELAY_S)
    assert src.checks_stability and not plain.checks_stability
    f_loop, g_loop = src.loop_block(deg)
    assert f_loop[-1] == pytest.approx(799.75)
    np.testing.assert_allclose(g_loop, _loops(loops[deg]), rtol=1e-12)
    f, g = src.block(deg)
    _, g0 = plain.block(deg)
    np.testing.assert_allclose(g[:, 1:], g0[:, 1:] * np.exp(-2j * math.pi * f * LOOP_DELAY_S))
    np.testing.assert_allclose(g[:, 0], g0[:, 0])  # the F column is not the damper's
    # band-limited data see no rfc_lp gain-margin crossing; the wide loops do (the 150 Hz mode)
    gm = src.properties(deg, "rfc_lp", lp_ratio=3.0).gm
    assert math.isfinite(gm.value) and 100.0 < gm.frequency_hz < 200.0
    with pytest.raises(TuningInputError, match="no loop FRF data for 8.5 deg"):
        FrdSource({8.5: data[deg]}, loop_data=loops).loop_block(8.5)
    with pytest.raises(TuningInputError, match=r"loop_delay_s must be in \[0, 0.1\) s"):
        FrdSource(data, loop_delay_s=-1e-3)


def test_rolloff_tuning_on_the_data_picks_a_point_the_rig_holds(rig):
    """The corner search on the sampled rig's responses: the chosen rfc_lp point is stable by
    the closed loop's poles, and the 2x2 loop keeps 1/Ms >= 0.3."""
    deg = 8.5
    band, wide = np.arange(10.0, 201.0, 1.0), np.arange(10.0, 800.0, 0.25)
    src = FrdSource(
        {deg: _sampled_frd(rig, deg, band)},
        loop_data={deg: _sampled_frd(rig, deg, wide)},
        loop_delay_s=LOOP_DELAY_S,
    )
    tuning = tune_rolloff(src, deg, (1.5, 3.0, 6.0), grid=9, ms_loop="mimo")
    assert tuning.lp_ratio in (1.5, 3.0, 6.0) and len(tuning.candidates) == 3
    e = tuning.result.evaluations[0]
    assert e.stable is True and e.inv_ms["mimo"] >= 0.3
    r, z, q = tuning.optimum
    on_rig = sampled_loop(
        rig,
        deg,
        "rfc_lp",
        r * e.gm,
        z,
        q * e.omega_par_hz,
        omega_lp_hz=tuning.lp_ratio * e.omega_par_hz,
    )
    assert on_rig.stable
    assert tuning.to_dict()["lp_ratio"] == tuning.lp_ratio
