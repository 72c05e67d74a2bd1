"""FRF estimation from simulated records (ZOH-sampled model, periodic chirp + noise), and the
one clear error for each kind of bad input."""

from __future__ import annotations

import math

import numpy as np
import pytest

from flexhinge_tuning.errors import TuningInputError
from flexhinge_tuning.frf import (
    INPUT_NAMES,
    OUTPUT_NAMES,
    PeriodicExcitation,
    WelchExcitation,
    assemble_frd,
    estimate_frf,
    load_frf_set,
    periodic_chirp,
    save_frf_set,
)
from flexhinge_tuning.verification.simulate import sampled_response, simulate_record

FS = 2000.0
PERIOD = 4000  # 2 s: 0.5 Hz resolution
NOISE = [1e-5, 2e-9, 1e-6, 1e-3, 1e-3]  # the emulated rig's sensor noise levels (RigSettings)
AMPLITUDE = {"M": 0.05, "F": 1.0, "V1a": 50.0, "V2a": 50.0}


@pytest.fixture(scope="module")
def model():
    from flexhinge_plant.plant_model import load_model

    return load_model("model")


@pytest.fixture(scope="module")
def records(model):
    """One periodic-chirp record (10-200 Hz, 5 periods, first dropped) per input, 8.5 deg."""
    out = {}
    for k, name in enumerate(INPUT_NAMES):
        sig, exc = periodic_chirp(FS, PERIOD, 5, 10.0, 200.0, AMPLITUDE[name])
        y = simulate_record(
            model, 8.5, name, sig, FS, noise_std=NOISE, seed=k, steady_state_period=PERIOD
        )
        out[name] = (sig, y, exc)
    return out


def test_periodic_estimate_matches_sampled_model(model, records) -> None:
    """H1 from a periodic chirp (4 averaged periods) against the exact response of the
    ZOH-sampled model, every one of the 5x4 channels: where the coherence is >= 0.998 within
    10 % (median < 2.5 %: with 4 averages the coherence estimate is optimistic on the weak
    cross channels); F -> z1, V1a -> V1b and V2a -> V2b are coherent over all of 10-200 Hz and
    within 3 % (median < 0.5 %).  What is left is the sensor noise (it shrinks like
    1/sqrt(periods))."""
    n_checked = 0
    for name in INPUT_NAMES:
        sig, y, exc = records[name]
        est = estimate_frf(sig, y, FS, exc, input_name=name)
        assert est.method == "periodic" and est.n_averages == 4
        assert est.frd.input_labels == [name] and est.frd.output_labels == list(OUTPUT_NAMES)
        f = est.freq_hz
        assert f[0] == pytest.approx(10.0) and f[-1] == pytest.approx(200.0)
        assert np.allclose(np.diff(f), FS / PERIOD)
        assert np.allclose(est.frd.omega, 2 * math.pi * f)  # python-control wants rad/s
        ref_all = sampled_response(model, 8.5, name, f, FS)
        for o, out in enumerate(OUTPUT_NAMES):
            ref = ref_all[o]
            if not np.any(np.abs(ref) > 0):
                continue  # structurally zero channel (e.g. M -> z2)
            h = est.response(out, name)
            coh = est.coherence_of(out, name)
            good = coh >= 0.998
            if not good.any():
                continue
            err = np.abs(h - ref) / np.abs(ref)
            assert err[good].max() < 0.10 and np.median(err[good]) < 0.025, (name, out)
            n_checked += 1
            if (name, out) in (("F", "z1"), ("V1a", "V1b"), ("V2a", "V2b")):
                assert good.all()
                assert err.max() < 0.03 and np.median(err) < 0.005, (name, out)
    assert n_checked >= 8


def test_sampled_vs_continuous_model(model, records) -> None:
    """Against the continuous model, F -> z1 differs by the ZOH's sinc and half-sample delay:
    the estimate divided by that factor is within 3 % of the continuous response."""
    sig, y, exc = records["F"]
    est = estimate_frf(sig, y, FS, exc, input_name="F")
    f = est.freq_hz
    cont = model.frequency_response(8.5, f)[1, 1]
    x = math.pi * f / FS
    zoh = np.sinc(x / math.pi) * np.exp(-1j * x)
    err = np.abs(est.response("z1", "F") / zoh - cont) / np.abs(cont)
    assert np.median(err) < 0.01 and err.max() < 0.03


def test_welch_option_on_a_sweep(model) -> None:
    """A non-periodic log sweep with Hann-windowed Welch averaging: biased by leakage near the
    lightly damped peak (the reason for periodic excitation), good away from it."""
    n = 40_000
    t = np.arange(n) / FS
    from scipy.signal import chirp

    sig = chirp(t, 10.0, t[-1], 200.0, method="logarithmic")
    y = simulate_record(model, 8.5, "V1a", 50 * sig, FS, noise_std=NOISE, seed=3)
    est = estimate_frf(
        50 * sig, y, FS, WelchExcitation(2000, 10.0, 200.0, start_sample=4000), input_name="V1a"
    )
    assert est.method == "welch" and est.n_averages >= 30
    ref = sampled_response(model, 8.5, "V1a", est.freq_hz, FS)[3]
    good = est.coherence_of("V1b", "V1a") > 0.99
    err = np.abs(est.response("V1b", "V1a")[good] - ref[good]) / np.abs(ref[good])
    assert good.mean() > 0.5 and np.median(err) < 0.05


def test_assemble_full_5x4_and_save_load(records, tmp_path) -> None:
    ests = [estimate_frf(s, y, FS, e, input_name=n) for n, (s, y, e) in records.items()]
    full = assemble_frd(ests)
    assert np.asarray(full.frd.frdata).shape == (5, 4, full.freq_hz.size)
    assert full.frd.input_labels == list(INPUT_NAMES)
    assert full.coherence.shape == (5, 4, full.freq_hz.size)
    path = tmp_path / "frf.npz"
    save_frf_set(path, {8.5: full})
    back = load_frf_set(path)[8.5]
    assert np.array_equal(np.asarray(back.frd.frdata), np.asarray(full.frd.frdata))
    assert back.frd.output_labels == list(OUTPUT_NAMES)
    with pytest.raises(TuningInputError, match="missing: V2a"):
        assemble_frd(ests[:3])
    partial = assemble_frd(ests[:3], require_all=False)
    assert np.all(np.isnan(np.asarray(partial.frd.frdata)[:, 3]))


def _bad(match: str, *args, **kwargs) -> None:
    with pytest.raises(TuningInputError, match=match) as info:
        estimate_frf(*args, **kwargs)
    assert "\n" not in str(info.value)


def test_bad_input_gets_one_clear_error() -> None:
    sig, exc = periodic_chirp(FS, PERIOD, 5, 10.0, 200.0)
    y = np.zeros((sig.size, 5)) + 1e-3 * sig[:, None]
    # too short for the excitation (a bag cut off early)
    _bad(r"record too short: 12000 samples .* needs 20000", sig[:12000], y[:12000], FS, exc)
    # period too short for the lowest frequency
    _bad(
        r"period too short for the lowest frequency: 100 samples .* starts at 10 Hz",
        sig,
        y,
        FS,
        PeriodicExcitation(100, 200, 10.0, 200.0),
    )
    # not enough periods to average
    _bad(r"at least 2 averaged periods", sig, y, FS, PeriodicExcitation(PERIOD, 2, 10, 200))
    # no excitation
    _bad(r"no excitation: input 'F' is constant", np.zeros_like(sig), y, FS, exc)
    # inconsistent arrays
    _bad(
        r"inconsistent arrays: the input has 20000 samples, the outputs 19999", sig, y[:-1], FS, exc
    )
    _bad(r"not transposed", sig, y.T, FS, exc)
    _bad(
        r"inconsistent arrays: 5 output signals but 2 output names",
        sig,
        y,
        FS,
        exc,
        output_names=("z1", "V1b"),
    )
    _bad(r"'z1' has 10", sig, {"z1": np.zeros(10)}, FS, exc)
    # non-finite samples, sample rate, band
    y_nan = y.copy()
    y_nan[5, 1] = np.nan
    _bad(r"outputs z1 have NaN", sig, y_nan, FS, exc)
    _bad(r"sample rate must be a positive", sig, y, 0.0, exc)
    _bad(r"above the Nyquist frequency", sig, y, FS, PeriodicExcitation(PERIOD, 5, 10, 1500))
    # Welch: segment too short for the band, record too short for two segments
    _bad(
        r"segment too short for the lowest frequency", sig, y, FS, WelchExcitation(256, 10.0, 200.0)
    )
    _bad(
        r"record too short: .* give 1 Welch segment",
        sig[:5000],
        y[:5000],
        FS,
        WelchExcitation(4000, 10.0, 200.0),
    )


def test_excitation_from_chirp_definition(records) -> None:
    """The bag side's chirp definition (flexhinge_ident.chirp) maps onto the estimator's."""
    chirp = pytest.importorskip("flexhinge_ident.chirp")
    spec = chirp.ChirpSpec(1.0, "F", "linear", 10.0, 200.0, period_s=2.0, n_periods=5)
    exc = PeriodicExcitation.from_chirp_definition(
        spec.definition(start_step=1234), first_step=1000
    )
    assert (exc.period_samples, exc.n_periods, exc.drop_periods) == (PERIOD, 5, 1)
    assert exc.start_sample == 234 and exc.f_lo_hz == 10.0
    assert exc.f_hi_hz == pytest.approx(spec.f1_effective_hz)
    sig = np.concatenate([np.zeros(234), spec.signal(), np.zeros(10)])
    y = np.outer(sig, np.ones(5)) * 1e-3 + 1e-9
    est = estimate_frf(sig, y, FS, exc, input_name="F")
    assert np.allclose(est.response("z1", "F"), 1e-3)
    with pytest.raises(TuningInputError, match="chirp definition lacks 'period_samples'"):
        PeriodicExcitation.from_chirp_definition({"n_periods": 3})
