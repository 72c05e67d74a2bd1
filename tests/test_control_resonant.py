"""Tests of the PPF/RFC laws and their discretisation (flexhinge_control.resonant)."""

from __future__ import annotations

import math

import control
import numpy as np
import pytest
import scipy.signal

from flexhinge_control.resonant import (
    FEEDBACK_SIGN,
    continuous_ss,
    continuous_tf,
    discretise,
    to_absolute,
    to_normalised,
)

FS = 2000.0
TABLE1 = {"ppf": (0.51, 0.12, 1.30), "rfc": (0.67, 0.09, 1.25)}


def _peak(f: np.ndarray, mag: np.ndarray) -> tuple[float, float]:
    """Return the frequency and height of the largest magnitude (parabolic refinement)."""
    i = int(np.argmax(mag))
    y0, y1, y2 = np.log(mag[i - 1 : i + 2])
    shift = 0.5 * (y0 - y2) / (y0 - 2 * y1 + y2)
    df = f[1] - f[0]
    return f[i] + shift * df, math.exp(y1 - 0.25 * (y0 - y2) * shift)


def test_continuous_laws_match_thesis_equations() -> None:
    """Eqs. 1 and 2, with the feedback sign folded in (PPF +C, RFC -C)."""
    gain, zeta, fc = 0.7, 0.12, 53.3
    wc = 2 * math.pi * fc
    s = 1j * 2 * math.pi * np.array([3.0, 40.0, 53.3, 70.0, 400.0])
    ppf = gain * wc**2 / (s**2 + 2 * zeta * wc * s + wc**2)
    rfc = gain * s**2 / (s**2 + 2 * zeta * wc * s + wc**2)
    np.testing.assert_allclose(continuous_tf("ppf", gain, zeta, fc)(s), ppf, rtol=1e-12)
    np.testing.assert_allclose(continuous_tf("rfc", gain, zeta, fc)(s), -rfc, rtol=1e-12)
    np.testing.assert_allclose(
        continuous_tf("rfc", gain, zeta, fc, signed=False)(s), rfc, rtol=1e-12
    )
    for law in ("ppf", "rfc"):
        np.testing.assert_allclose(
            continuous_ss(law, gain, zeta, fc)(s),
            continuous_tf(law, gain, zeta, fc)(s),
            rtol=1e-10,
        )
    assert abs(continuous_tf("off", gain, zeta, fc)(s[0])) == 0.0
    assert FEEDBACK_SIGN == {"off": 0.0, "ppf": 1.0, "rfc": -1.0, "rfc_lp": -1.0}
    # thesis: -90 deg at wc for PPF (as C), +90 deg for RFC (as C)
    at_wc = 1j * wc
    assert np.angle(continuous_tf("ppf", 1, zeta, fc)(at_wc), deg=True) == pytest.approx(-90)
    assert np.angle(continuous_tf("rfc", 1, zeta, fc, signed=False)(at_wc), deg=True) == (
        pytest.approx(90)
    )


@pytest.mark.parametrize("law", ["ppf", "rfc"])
def test_normalised_absolute_round_trip(law: str) -> None:
    """Thesis eqs. 7-9 both ways, Table 1 and Table 4 values."""
    gm, fpar = 3.2, 41.0
    ratios = [TABLE1[law], (0.35, 0.09, 1.30), (0.88, 0.12, 1.25), (0.3, 0.01, 3.0)]
    for kbar, zeta, wbar in ratios:
        k, z, fc = to_absolute(kbar, zeta, wbar, gm=gm, omega_par_hz=fpar)
        assert (k, z, fc) == pytest.approx((kbar * gm, zeta, wbar * fpar))
        back = to_normalised(k, z, fc, gm=gm, omega_par_hz=fpar)
        assert back == pytest.approx((kbar, zeta, wbar), rel=1e-14)
    with pytest.raises(ValueError):
        to_normalised(1.0, 0.1, 50.0, gm=0.0, omega_par_hz=41.0)


def test_tustin_prewarp_matches_python_control() -> None:
    """The closed-form section equals control.sample_system('tustin', prewarp at wc)."""
    for law in ("ppf", "rfc"):
        sec = discretise(law, 0.7, 0.12, 53.3, FS)
        ref = control.sample_system(
            continuous_tf(law, 0.7, 0.12, 53.3),
            1 / FS,
            "tustin",
            prewarp_frequency=2 * math.pi * 53.3,
        )
        f = np.array([1.0, 20.0, 53.3, 90.0, 500.0, 950.0])
        np.testing.assert_allclose(
            sec.frequency_response(f), ref(np.exp(2j * math.pi * f / FS)), rtol=1e-9
        )
        zoh = control.sample_system(continuous_tf(law, 0.7, 0.12, 53.3), 1 / FS, "zoh")
        np.testing.assert_allclose(
            discretise(law, 0.7, 0.12, 53.3, FS, method="zoh").frequency_response(f),
            zoh(np.exp(2j * math.pi * f / FS)),
            rtol=1e-9,
        )


def test_state_space_realisation_is_lfilter_state() -> None:
    """The DF2T state space of a section reproduces lfilter, output and state."""
    sec = discretise("rfc", 1.3, 0.09, 51.25, FS)
    a, b, c, d = sec.state_space()
    u = np.random.default_rng(0).standard_normal(500)
    y_ref, zf = scipy.signal.lfilter(sec.b, sec.a, u, zi=np.zeros(2))
    x = np.zeros(2)
    y = np.empty_like(u)
    for k, uk in enumerate(u):
        y[k] = (c @ x + d[:, 0] * uk)[0]
        x = a @ x + b[:, 0] * uk
    np.testing.assert_allclose(y, y_ref, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(x, zf, rtol=1e-10, atol=1e-12)


@pytest.mark.parametrize("law", ["ppf", "rfc"])
@pytest.mark.parametrize("zeta", [0.01, 0.12, 0.5])
@pytest.mark.parametrize("fc", [20.0, 53.3, 100.0, 200.0])
def test_discrete_response_matches_continuous(law: str, zeta: float, fc: float) -> None:
    """Tustin pre-warped section versus the continuous law at 2 kHz.

    Stated tolerances: exact at wc (1e-9 relative).  Elsewhere the only error
    is the frequency warping of the bilinear map, bounded by
    ``2 (1 - x / tan x)`` with ``x = pi max(f, fc) / fs`` (about ``2 x^2 / 3``):
    below 1.7 % up to fs/20 (100 Hz) and below 6.7 % up to fs/10 (200 Hz) for
    wc in the band, and inside the bound on +-0.5 wc around wc.
    """
    hc = continuous_tf(law, 1.0, zeta, fc)
    sec = discretise(law, 1.0, zeta, fc, FS)
    at = 2 * math.pi * fc
    assert abs(sec.frequency_response(fc) / hc(1j * at) - 1) < 1e-9
    for f_lo, f_hi in ((0.5 * fc, 1.5 * fc), (0.5, FS / 20), (0.5, FS / 10)):
        f = np.linspace(f_lo, f_hi, 3000)
        ref = hc(2j * math.pi * f)
        rel = np.abs(sec.frequency_response(f) - ref) / np.abs(ref)
        x = math.pi * max(f_hi, fc) / FS
        assert rel.max() < 1.01 * 2 * (1 - x / math.tan(x)), (f_lo, f_hi, rel.max())
        if fc <= f_hi == FS / 20:
            assert rel.max() < 0.017
        if fc <= f_hi == FS / 10:
            assert rel.max() < 0.067


def _method_errors(law: str, zeta: float, fc: float, method: str) -> tuple[float, float, float]:
    """Return the phase error at wc (deg), peak frequency error (%) and peak height error (dB)."""
    hc = continuous_tf(law, 1.0, zeta, fc)
    sec = discretise(law, 1.0, zeta, fc, FS, method=method)
    dphi = math.degrees(np.angle(sec.frequency_response(fc) / hc(2j * math.pi * fc)))
    f = np.linspace(0.7 * fc, 1.3 * fc, 60001)
    fpk_c, pk_c = _peak(f, np.abs(hc(2j * math.pi * f)))
    fpk_d, pk_d = _peak(f, np.abs(sec.frequency_response(f)))
    return dphi, 100 * (fpk_d / fpk_c - 1), 20 * math.log10(pk_d / pk_c)


def test_discretisation_method_comparison_at_2khz() -> None:
    """Resonance at wc of Tustin pre-warped versus Tustin, ZOH and matched, wc up to 200 Hz.

    Measured (zeta_c = 0.12, PPF / RFC), at 2 kHz:

    ============  ==========================  ===================  ===============
    method        phase error at wc (deg)     peak frequency (%)   peak height (dB)
    ============  ==========================  ===================  ===============
    tustin_pre    0 / 0 (any wc)              +0.09 / -0.10 @200   0 / 0
    tustin        -1.0 @50 .. -15.7 @200      -0.2 .. -3.2         ~0
    zoh           -4.5 @50 .. -18.0 @200      -0.05 / -0.13        -0.14 / +0.49
    matched       -0.03 @50 .. -0.47 @200     -0.2 / 0             -0.56 / -0.56
    ============  ==========================  ===================  ===============

    The chosen method's stated errors: phase and gain at wc below 1e-6 deg
    and 1e-6 dB, peak height below 1e-3 dB, peak frequency below 0.1 %.
    """
    table = {}
    for law, zeta in (("ppf", 0.12), ("rfc", 0.12), ("ppf", 0.09), ("rfc", 0.01)):
        for fc in (20.0, 50.0, 100.0, 150.0, 200.0):
            for method in ("tustin_prewarp", "tustin", "zoh", "matched"):
                table[law, zeta, fc, method] = _method_errors(law, zeta, fc, method)
    for (_, _, _, method), (dphi, dfpk, dpk) in table.items():
        if method == "tustin_prewarp":
            assert abs(dphi) < 1e-6
            assert abs(dfpk) < 0.1
            assert abs(dpk) < 1e-3
    # the alternatives are measurably worse at high wc: ZOH loses ~half a sample of phase
    dphi_zoh = table["ppf", 0.12, 200.0, "zoh"][0]
    assert dphi_zoh == pytest.approx(-360 * 200 / FS / 2, abs=0.5)
    assert table["ppf", 0.12, 200.0, "tustin"][0] < -10
    assert abs(table["ppf", 0.12, 200.0, "tustin"][1]) > 2.5
    assert abs(table["ppf", 0.12, 200.0, "matched"][2]) > 0.4
    assert abs(table["rfc", 0.12, 200.0, "zoh"][2]) > 0.4


def test_discretise_rejects_bad_input() -> None:
    """Unknown law or method, and wc at or above Nyquist."""
    with pytest.raises(ValueError):
        discretise("dvf", 1.0, 0.1, 50.0, FS)
    with pytest.raises(ValueError):
        discretise("ppf", 1.0, 0.1, 50.0, FS, method="foh")
    with pytest.raises(ValueError):
        discretise("ppf", 1.0, 0.1, 1000.0, FS)
    assert discretise("off", 1.0, 0.1, 5000.0, FS).is_zero
