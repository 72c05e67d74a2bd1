"""The damping law is defined once: the tuner's law is the damper's law.

The runtime damper (discrete, :mod:`flexhinge_control.damper`), its parameters
(:mod:`flexhinge_control.damper_params`), the tuner's batched closed loop and its gain margin
(:mod:`flexhinge_tuning.closed_loop`, :mod:`flexhinge_tuning.gain_margin`) and the tuner
(:mod:`flexhinge_tuning.tuning`) must run one and the same law, normalised the same way and
known under the same names.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from flexhinge_control import damper_params, resonant
from flexhinge_control.damper import Damper
from flexhinge_tuning import closed_loop, gain_margin, tuning
from flexhinge_tuning.errors import TuningInputError

FS = 2000.0
GM, OMEGA_PAR_HZ = 48.3, 41.0
TABLE1 = {"ppf": (0.51, 0.12, 1.30), "rfc": (0.67, 0.09, 1.25)}


def _measured_gain(damper: Damper, f_hz: float, n_periods: int = 80) -> complex:
    """Complex gain of the running damper at ``f_hz``: a sine through :meth:`Damper.step`,
    the steady-state output fitted by least squares (the first half of the record dropped)."""
    n = int(round(n_periods * FS / f_hz))
    t = np.arange(n) / FS
    x = np.sin(2 * math.pi * f_hz * t)
    y = np.array([damper.step(v) for v in x])
    keep = slice(n // 2, n)
    basis = np.column_stack(
        [np.sin(2 * math.pi * f_hz * t[keep]), np.cos(2 * math.pi * f_hz * t)[keep]]
    )
    (a, b), *_ = np.linalg.lstsq(basis, y[keep], rcond=None)
    return complex(a, b)  # y = a sin + b cos = Im((a + j b) e^{j w t})


@pytest.mark.parametrize("law", ["ppf", "rfc"])
def test_running_damper_matches_tuner_law_at_low_frequency(law: str) -> None:
    """The damper node's law, run sample by sample from normalised settings, equals the
    tuner's continuous law scaled with the tuner's normalisation, within the Tustin warping
    bound (``2 (1 - x / tan x)``, ``x = pi f / fs``) up to fs/20, and exactly at ``omega_c``."""
    ratio, zeta, freq_ratio = TABLE1[law]
    settings = damper_params.validate(
        {
            "law": law,
            "gain_ratio": ratio,
            "zeta_c": zeta,
            "freq_ratio": freq_ratio,
            "gm": GM,
            "omega_par_hz": OMEGA_PAR_HZ,
            "output_min_v": -1e4,
            "output_max_v": 1e4,
        },
        FS,
    )
    # the tuner's normalisation, as its evaluation of a point does it
    gain, zeta_c, fc = resonant.to_absolute(
        ratio, zeta, freq_ratio, gm=GM, omega_par_hz=OMEGA_PAR_HZ
    )
    assert settings.effective_parameters() == (gain, zeta_c, fc)
    wc = 2 * math.pi * fc
    for f_hz in (5.0, 20.0, fc, 80.0, 100.0):
        tuner = gain * closed_loop.law_response(law, zeta_c, wc, 2 * math.pi * f_hz)
        damper = Damper(settings)
        measured = _measured_gain(damper, f_hz)
        x = math.pi * max(f_hz, fc) / FS
        bound = 2 * (1 - x / math.tan(x)) + 1e-6
        assert abs(measured / tuner - 1.0) < bound, (law, f_hz, measured, tuner)
        if f_hz == fc:  # pre-warped: exact at omega_c, +-90 deg included
            assert abs(measured / tuner - 1.0) < 1e-6


@pytest.mark.parametrize("law", ["ppf", "rfc"])
def test_one_response_for_tuner_gain_margin_and_python_control(law: str) -> None:
    """The tuner's batched response, the gain margin's and the python-control transfer
    function of the damper module are the same function."""
    zeta, fc = 0.12, 53.3
    f = np.geomspace(0.1, 900.0, 200)
    w = 2 * math.pi * f
    batched = closed_loop.law_response(law, zeta, 2 * math.pi * fc, w)
    np.testing.assert_array_equal(gain_margin.unit_law_response(law, zeta, fc, f), batched)
    np.testing.assert_allclose(
        resonant.continuous_tf(law, 1.0, zeta, fc)(1j * w), batched, rtol=1e-12
    )
    np.testing.assert_allclose(
        resonant.continuous_ss(law, 1.0, zeta, fc)(1j * w), batched, rtol=1e-10
    )
    # the tuner's closed-loop realisation is the same law as well
    ac, bc, cc, dc = resonant.unit_realisation(law, zeta, 2 * math.pi * fc)
    sign = resonant.FEEDBACK_SIGN[law]
    resp = np.array(
        [sign * (cc[0] @ np.linalg.solve(1j * wk * np.eye(2) - ac[0], bc[0]) + dc[0]) for wk in w]
    )
    np.testing.assert_allclose(resp, batched, rtol=1e-10)


def test_normalisation_round_trip_and_damper_conversion() -> None:
    """to_absolute / to_normalised are inverse, vectorised (as the tuner's grid uses them) and
    the damper's parameter conversion goes through them."""
    ratios = np.array([0.3, 0.51, 0.99])
    freq_ratios = np.array([1.0, 1.3, 3.0])
    k, z, fc = resonant.to_absolute(ratios, 0.12, freq_ratios, gm=GM, omega_par_hz=OMEGA_PAR_HZ)
    np.testing.assert_array_equal(k, ratios * GM)
    np.testing.assert_array_equal(fc, freq_ratios * OMEGA_PAR_HZ)
    back = resonant.to_normalised(k, z, fc, gm=GM, omega_par_hz=OMEGA_PAR_HZ)
    np.testing.assert_allclose(back[0], ratios, rtol=1e-15)
    np.testing.assert_allclose(back[2], freq_ratios, rtol=1e-15)
    settings = damper_params.validate(
        {
            "law": "ppf",
            "gain_ratio": 0.51,
            "freq_ratio": 1.3,
            "gm": GM,
            "omega_par_hz": OMEGA_PAR_HZ,
        },
        FS,
    )
    absolute = damper_params.convert(settings, "absolute")
    assert (absolute.gain, absolute.omega_c_hz) == (0.51 * GM, 1.3 * OMEGA_PAR_HZ)
    again = damper_params.convert(absolute, "normalised")
    assert again.gain_ratio == pytest.approx(0.51, rel=1e-15)
    assert again.freq_ratio == pytest.approx(1.3, rel=1e-15)
    assert again.effective_parameters() == pytest.approx(settings.effective_parameters(), rel=1e-15)


def test_same_law_names_everywhere() -> None:
    """One list of names: the damper's parameter accepts LAWS, the tuner TUNABLE_LAWS (all
    but off), and both refuse other names with a message listing the allowed ones."""
    assert resonant.LAWS == ("off", *resonant.TUNABLE_LAWS)
    assert damper_params.DAMPER_SPECS["law"].choices == resonant.LAWS
    assert tuning.LAWS == resonant.TUNABLE_LAWS
    assert set(resonant.FEEDBACK_SIGN) == set(resonant.LAWS)
    for bad in ("off", "lqr"):
        with pytest.raises(TuningInputError, match="law must be one of 'ppf', 'rfc'"):
            tuning.tune("model", bad, (8.5,), 3)
        with pytest.raises(ValueError, match="law must be one of"):
            gain_margin.unit_law_response(bad, 0.1, 50.0, np.array([1.0]))
    with pytest.raises(damper_params.ParameterError, match="law"):
        damper_params.validate({"law": "lqr"}, FS)
    with pytest.raises(ValueError, match="law must be one of 'off', 'ppf', 'rfc'"):
        resonant.discretise("lqr", 1.0, 0.1, 50.0, FS)


# -- the rolled-off RFC (rfc_lp), known to the damper, the tuner and the gain margin ------------


def _rfc_lp_settings(lp_ratio: float = 4.0) -> damper_params.DamperSettings:
    return damper_params.validate(
        {
            "law": "rfc_lp",
            "gain_ratio": 0.5,
            "zeta_c": 0.09,
            "freq_ratio": 1.25,
            "lp_ratio": lp_ratio,
            "gm": GM,
            "omega_par_hz": OMEGA_PAR_HZ,
            "output_min_v": -1e4,
            "output_max_v": 1e4,
        },
        FS,
    )


def test_running_rfc_lp_damper_matches_continuous_law() -> None:
    """The damper runs RFC followed by the roll-off at lp_ratio * omega_par: its
    measured response equals the one continuous law within the Tustin warping bound, exactly
    at omega_c, and rolls off (unlike RFC) above the corner."""
    settings = _rfc_lp_settings()
    gain, zeta_c, fc, f_lp = resonant.to_absolute(
        0.5, 0.09, 1.25, gm=GM, omega_par_hz=OMEGA_PAR_HZ, lp_ratio=4.0
    )
    assert settings.effective_parameters() == (gain, zeta_c, fc)
    assert settings.effective_omega_lp_hz == f_lp == 4.0 * OMEGA_PAR_HZ
    wc, wl = 2 * math.pi * fc, 2 * math.pi * f_lp
    for f_hz in (5.0, 20.0, fc, 80.0, 100.0):
        law = gain * closed_loop.law_response("rfc_lp", zeta_c, wc, 2 * math.pi * f_hz, wl)
        measured = _measured_gain(Damper(settings), f_hz)
        x = math.pi * max(f_hz, f_lp) / FS
        assert abs(measured / law - 1.0) < 2 * (1 - x / math.tan(x)) + 1e-6, (f_hz, measured, law)
        if f_hz == fc:
            assert abs(measured / law - 1.0) < 1e-6
    # above the corner the rolled-off law falls as 1/f^2 while RFC stays at K
    rfc = damper_params.merge(settings, {"law": "rfc"})
    high = 600.0
    ratio = abs(_measured_gain(Damper(settings), high)) / abs(_measured_gain(Damper(rfc), high))
    assert ratio < (f_lp / high) ** 2 * 1.5


def test_rfc_lp_parameters_are_checked_and_converted() -> None:
    """lp_ratio is normalised like freq_ratio, refused beyond Nyquist, and converts."""
    with pytest.raises(damper_params.ParameterError, match="lp_ratio"):
        _rfc_lp_settings(lp_ratio=30.0)  # 30 * 41 Hz > 1 kHz
    absolute = damper_params.convert(_rfc_lp_settings(), "absolute")
    assert absolute.omega_lp_hz == 4.0 * OMEGA_PAR_HZ
    assert damper_params.convert(absolute, "normalised").lp_ratio == pytest.approx(4.0, rel=1e-15)


def test_tuner_and_gain_margin_take_rfc_lp() -> None:
    """tune(law='rfc_lp') searches with the roll-off in the loop: its gm is the gain margin of
    the rolled-off law, and its closed loop (H2, stability) is the one python-control builds
    from an independent formulation of the law (RFC tf times the roll-off tf, damping 0.3)."""
    import control as ct

    from flexhinge_plant.plant_model import load_model
    from flexhinge_tuning.closed_loop import h2_lyapunov
    from flexhinge_tuning.verification.crosscheck import damper_block

    result = tuning.tune("model", "rfc_lp", (8.5,), 3, lp_ratio=5.0)
    assert result.lp_ratio == 5.0 and result.to_dict()["lp_ratio"] == 5.0
    e = result.evaluations[0]
    model = load_model("model")
    fpar = model.parasitic_frequency_hz(8.5)
    poles = result.source.sub_plant(8.5).poles
    gm, _ = gain_margin.loop_gain_margin(  # the reference shape, as for RFC
        lambda f: model.frequency_response(8.5, f)[3, 2],
        "rfc_lp",
        0.255,
        2.0 * fpar,
        f_max_hz=max(20_000.0, 20.0 * float(np.abs(poles).max()) / (2 * math.pi)),
        omega_lp_hz=5.0 * fpar,
    )
    assert e.gm == pytest.approx(gm, rel=1e-12)
    assert e.gm != pytest.approx(tuning.evaluate("model", "rfc", result.optimum, 8.5).gm, rel=0.1)
    wc, wl = 2 * math.pi * e.omega_c_hz, 2 * math.pi * 5.0 * fpar
    law = ct.tf([e.gain, 0, 0], [1, 2 * e.zeta * wc, wc**2]) * ct.tf(
        [wl**2], [1, 2 * 0.3 * wl, wl**2]
    )
    cl = ct.feedback(model.state_space(8.5), damper_block(law), sign=-1)
    f_z1 = ct.ss(cl.A, cl.B[:, [1]], cl.C[[1], :], cl.D[[1], [1]])
    stable = bool(np.max(ct.poles(f_z1).real) < 0)
    assert e.stable is stable
    if stable:
        assert h2_lyapunov(f_z1.A, f_z1.B[:, 0], f_z1.C[0]) == pytest.approx(e.h2, rel=1e-6)
