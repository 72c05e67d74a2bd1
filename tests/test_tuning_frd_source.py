"""Tuning on frequency response data directly (no model): plant properties from FRF data, H2 by
frequency-domain integration of the closed loop computed from the 5x4 data, Ms from the data."""

from __future__ import annotations

import math

import numpy as np
import pytest

from flexhinge_tuning.closed_loop import ms_frequency_grid
from flexhinge_tuning.errors import TuningInputError
from flexhinge_tuning.frf import INPUT_NAMES, assemble_frd, estimate_frf, periodic_chirp
from flexhinge_tuning.tuning import FrdSource, Grid, ModelSource, evaluate, tune
from flexhinge_tuning.verification.simulate import model_frd, simulate_record

DEGS = (2.8, 5.7, 8.5)


@pytest.fixture(scope="module")
def src() -> ModelSource:
    return ModelSource("model")


@pytest.fixture(scope="module")
def exact_frd(src: ModelSource):
    """The model's continuous 5x4 response on a wide, pole-resolving grid (0.05 Hz - 50 kHz)."""
    out = {}
    for deg in DEGS:
        f = np.unique(
            np.concatenate([np.geomspace(0.05, 5e4, 8000), ms_frequency_grid(src.sub_plant(deg))])
        )
        out[deg] = model_frd(src.model, deg, f)
    return out


@pytest.mark.parametrize("law", ["ppf", "rfc"])
def test_frd_source_reproduces_model_search(src: ModelSource, exact_frd, law: str) -> None:
    """On wide-band data the FRF route gives the model route's H2 (integration error < 0.1 %),
    1/Ms (< 0.01, data points only) and the same minimiser at every deflection."""
    grid = Grid(n=9)
    rm = tune(src, law, DEGS, grid)
    gm = {s.deflection_deg: s.gm.value for s in rm.searches} if law == "rfc" else None
    rf = tune(FrdSource(exact_frd, name="exact", gm=gm), law, DEGS, grid)
    assert rf.source_kind == "frd"
    for a, b in zip(rm.searches, rf.searches, strict=True):
        assert b.omega_par_hz == pytest.approx(a.omega_par_hz, abs=0.01)
        assert b.gm.value == pytest.approx(a.gm.value, rel=1e-4)
        assert b.h2_open == pytest.approx(a.h2_open, rel=1e-3)
        fin = np.isfinite(a.h2)
        assert np.max(np.abs(b.h2[fin] / a.h2[fin] - 1)) < 1e-3
        assert np.max(np.abs(b.inv_ms - a.inv_ms)) < 0.01
        assert b.minimiser == pytest.approx(a.minimiser)
    assert rf.optimum == pytest.approx(rm.optimum)


@pytest.fixture(scope="module")
def measured(src: ModelSource):
    """'Measured' 5x4 FRFs at 8.5 deg: one simulated periodic-chirp record per input (ZOH-sampled
    model at 2 kHz, 10-200 Hz, sensor noise), estimated and assembled."""
    fs, period = 2000.0, 4000
    amp = {"M": 0.05, "F": 1.0, "V1a": 50.0, "V2a": 50.0}
    ests = []
    for k, name in enumerate(INPUT_NAMES):
        sig, exc = periodic_chirp(fs, period, 5, 10.0, 200.0, amp[name])
        y = simulate_record(
            src.model,
            8.5,
            name,
            sig,
            fs,
            seed=k,
            steady_state_period=period,
            noise_std=[1e-5, 2e-9, 1e-6, 1e-3, 1e-3],
        )
        ests.append(estimate_frf(sig, y, fs, exc, input_name=name))
    return assemble_frd(ests)


def test_plant_properties_from_measured_frf(src: ModelSource, measured) -> None:
    """omega_par from the F -> z1 peak (0.5 Hz bins, parabola-refined) within 0.25 Hz; the PPF
    gm = 1/G(0), G(0) extrapolated from 10 Hz up, within 0.5 % of the model's."""
    fs = FrdSource({8.5: measured})
    props = fs.properties(8.5, "ppf")
    assert props.omega_par_hz == pytest.approx(41.0, abs=0.25)
    assert props.gm.value == pytest.approx(src.properties(8.5, "ppf").gm.value, rel=5e-3)
    assert props.gm.frequency_hz == 0.0
    with pytest.raises(TuningInputError, match="RFC gain margin .* pass gm explicitly"):
        fs.properties(8.5, "rfc")


def test_tuning_on_measured_frf(src: ModelSource, measured) -> None:
    """Model-free tuning on the measured band: it runs, its optimum is feasible on the data, and
    at the model-tuned PPF point the data predict the model's F -> z1 peak reduction within
    1.5 dB (the band-limited data carry the ZOH's phase lag, the model does not). Its H2 is
    band-limited (10-200 Hz: without the 0.8 / 8.5 Hz modes), so its optimum differs from the
    model's; that is reported, not hidden."""
    fs = FrdSource({8.5: measured}, name="measured")
    grid = Grid(n=9)
    r = tune(fs, "ppf", (8.5,), grid)
    e = r.evaluations[0]
    assert e.stable is None and e.inv_ms["a"] >= 0.3 and e.h2 < e.h2_open
    rm = tune(src, "ppf", (8.5,), grid)
    pred = evaluate(fs, "ppf", rm.optimum, 8.5)
    assert pred.peak_reduction_db == pytest.approx(rm.evaluations[0].peak_reduction_db, abs=1.5)
    assert any("stability is not checked" in n for n in r.notes)
    # RFC with the model's gain margin given explicitly: the band-limited data cannot see the
    # high-frequency loop gain that caps K/gm on the model (1/Ms -> 1 - K G(inf)), so the
    # FRF optimum takes a gain the model rejects -- the thesis' RFC failure, flagged in notes
    gm = src.properties(8.5, "rfc").gm.value
    rr = tune(FrdSource({8.5: measured}, gm=gm), "rfc", (8.5,), grid)
    assert rr.evaluations[0].gm == gm
    assert any("no roll-off" in n for n in rr.notes)
    on_model = evaluate(src, "rfc", rr.optimum, 8.5)
    assert rr.optimum[0] > 0.75 and on_model.inv_ms["a"] < 0.3


def test_frd_source_errors(measured) -> None:
    with pytest.raises(TuningInputError, match=r"no FRF data for 2.8 deg \(have: 8.5 deg\)"):
        FrdSource({8.5: measured}).properties(2.8, "ppf")
    sig, y, exc = _one_record()
    only_f = estimate_frf(sig, y, 2000.0, exc, input_name="F")
    with pytest.raises(TuningInputError, match="missing: V1a->z1"):
        tune(FrdSource({8.5: only_f}), "ppf", (8.5,), Grid(n=3))
    with pytest.raises(TuningInputError, match="at least one deflection"):
        FrdSource({})


def _one_record():
    """A record with only F excited (a bag of one identification run)."""
    sig, exc = periodic_chirp(2000.0, 400, 4, 10.0, 200.0)
    y = np.column_stack([np.sin(0.01 * np.arange(sig.size) + k) + sig for k in range(5)])
    return sig, y, exc


def test_zero_dc_gain_rejected(exact_frd) -> None:
    """A PPF loop needs a positive collocated pair: a sign-flipped sensor is named."""
    frd = exact_frd[8.5]
    data = np.asarray(frd.frdata).copy()
    data[3] *= -1.0
    import control

    flipped = control.frd(data, frd.omega, inputs=frd.input_labels, outputs=frd.output_labels)
    with pytest.raises(TuningInputError, match="DC gain of .*check the sensor sign"):
        FrdSource({8.5: flipped}).properties(8.5, "ppf")
    assert math.isfinite(FrdSource({8.5: frd}).properties(8.5, "ppf").gm.value)
