"""Plant properties the normalised damper parameters refer to: ``omega_par`` and ``gm``.

Definitions (per deflection):

* ``omega_par`` -- the frequency of the parasitic mode.  From a model: the model's own
  :meth:`~flexhinge_plant.plant_model.PlantModel.parasitic_frequency_hz`.  From FRF data: the
  frequency of the largest peak of ``|F -> z1|`` in a band (default 12-200 Hz: above the 0.8 Hz
  nominal and ~8 Hz shaker modes, below the modes that only the piezo pairs see), refined by a
  local one-mode fit (:func:`peak_in_band`); if F -> z1 is missing, the peak of
  ``|V1a -> V1b|`` in the same band.
* ``gm`` -- the gain margin of the **leafspring-A loop alone**: the law with unit gain,
  ``C1 = C/K``, closed around ``V1a -> V1b`` with the law's own sign, damper B open
  (:mod:`flexhinge_tuning.gain_margin` gives the exact definition).  For PPF it is the DC point,
  ``gm = 1 / G_V1a->V1b(0)`` (independent of ``zeta_c`` and ``omega_c``); for RFC it is set by the
  phase of the actuator channel far above the band (~9 kHz on "model") and depends on the shape
  by less than 0.1 % over the thesis' window, so one value per deflection is used: the one at a
  reference shape (default the centre of the window, ``zeta_c = 0.255``,
  ``omega_c = 2 omega_par``), and the spread over the window's corners is reported.

From FRF data the PPF DC value is extrapolated from the lowest measured frequencies (the real
part fitted by ``g0 + g2 f^2`` below half the lowest resonance seen in V1a -> V1b) unless a DC
gain is given; an RFC margin cannot be determined from band-limited data (its crossing lies
above any identification band), so it must be given.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from flexhinge_tuning.errors import TuningInputError
from flexhinge_tuning.gain_margin import gain_margin_from_samples, loop_gain_margin

__all__ = [
    "DEFAULT_PEAK_BAND_HZ",
    "GM_REFERENCE_SHAPE",
    "GainMargin",
    "PlantProperties",
    "frd_dc_gain",
    "frd_gain_margin",
    "model_gain_margin",
    "omega_par_from_response",
    "peak_in_band",
]

DEFAULT_PEAK_BAND_HZ: tuple[float, float] = (12.0, 200.0)
"""Band searched for the parasitic peak in FRF data."""

GM_REFERENCE_SHAPE: tuple[float, float] = (0.255, 2.0)
"""``(zeta_c, omega_c/omega_par)`` at which a shape-dependent (RFC) gain margin is taken."""


@dataclass(frozen=True)
class GainMargin:
    """A leafspring-A gain margin.

    Attributes
    ----------
    value : float
        Linear gain margin (V/V).
    frequency_hz : float
        Where the loop crosses the positive real axis (0 = DC).
    law : str
        The law whose unit shape was used.
    zeta_ref, freq_ratio_ref : float
        The reference shape.
    spread : float
        Largest relative deviation of the margin over the window's corner shapes (nan if not
        evaluated).
    source : str
        How it was obtained.
    """

    value: float
    frequency_hz: float
    law: str
    zeta_ref: float
    freq_ratio_ref: float
    spread: float
    source: str


@dataclass(frozen=True)
class PlantProperties:
    """``omega_par`` and ``gm`` at one deflection, for one law."""

    deflection_deg: float
    omega_par_hz: float
    gm: GainMargin


def model_gain_margin(
    response,
    law: str,
    omega_par_hz: float,
    *,
    reference: tuple[float, float] = GM_REFERENCE_SHAPE,
    corners: tuple[tuple[float, float], ...] = (),
    f_max_hz: float = 20_000.0,
    lp_ratio: float | None = None,
) -> GainMargin:
    """Leafspring-A gain margin from a model response ``response(f_hz) -> V1a->V1b``.

    Parameters
    ----------
    response : callable
        ``G(freq_hz)`` of V1a -> V1b (must accept 0 Hz).
    law : {'ppf', 'rfc'}
        Law.
    omega_par_hz : float
        Parasitic frequency (scales the reference shape).
    reference : tuple of float
        ``(zeta_c, omega_c/omega_par)`` of the reference shape.
    corners : tuple of (zeta, ratio)
        Shapes over which the spread is evaluated (coarser search).
    f_max_hz : float
        Highest frequency searched.
    lp_ratio : float, optional
        Roll-off corner of ``rfc_lp``, ``omega_lp / omega_par``.
    """
    zr, wr = reference
    f_lp = None if lp_ratio is None else lp_ratio * omega_par_hz
    gm, f_at = loop_gain_margin(
        response, law, zr, wr * omega_par_hz, f_max_hz=f_max_hz, omega_lp_hz=f_lp
    )
    spread = math.nan
    if corners and math.isfinite(gm):
        vals = [
            loop_gain_margin(
                response,
                law,
                z,
                w * omega_par_hz,
                f_max_hz=f_max_hz,
                n_points=40_000,
                omega_lp_hz=f_lp,
            )[0]
            for z, w in corners
        ]
        spread = float(max(abs(v / gm - 1.0) for v in vals))
    return GainMargin(float(gm), float(f_at), law, zr, wr, spread, "model")


def _sdof_peak(f: np.ndarray, h: np.ndarray, i: int, half: int = 3):
    """Peak of a local one-mode fit ``(b2 s^2 + b1 s + b0) / (s^2 + a1 s + a0)`` (Levy's linear
    least squares) through the complex data within ``half`` bins of the sample maximum ``i``.
    Returns ``(f_peak, mag_peak)`` or ``None`` when the fit is not a lightly damped mode."""
    lo, hi = max(i - half, 0), min(i + half + 1, f.size)
    if hi - lo < 5:
        return None
    s = 2j * math.pi * f[lo:hi]
    hh = h[lo:hi]
    # hh (s^2 + a1 s + a0) = b2 s^2 + b1 s + b0  ->  [-hh s, -hh, s^2, s, 1] x = hh s^2
    a = np.column_stack([-hh * s, -hh, s * s, s, np.ones_like(s)])
    rhs = hh * s * s
    x, *_ = np.linalg.lstsq(
        np.vstack([a.real, a.imag]), np.concatenate([rhs.real, rhs.imag]), rcond=None
    )
    a1, a0, b2, b1, b0 = x
    if not (a0 > 0 and a1 > 0):
        return None
    w0 = math.sqrt(a0)
    zeta = a1 / (2 * w0)
    if zeta > 0.2 or not f[lo] <= w0 / (2 * math.pi) <= f[hi - 1]:
        return None
    ff = np.linspace(f[lo], f[hi - 1], 4001)
    ss = 2j * math.pi * ff
    mag = np.abs((b2 * ss * ss + b1 * ss + b0) / (ss * ss + a1 * ss + a0))
    k = int(np.argmax(mag))
    return float(ff[k]), float(mag[k])


def peak_in_band(
    freq_hz: np.ndarray, response: np.ndarray, band_hz: tuple[float, float], *, refine: str = "sdof"
) -> tuple[float, float]:
    """Largest ``|response|`` in a band: ``(frequency_hz, magnitude_db)``.

    FRF data sample a 0.5 %-damped peak coarsely (half-power width 0.3 Hz at 30 Hz, bins of
    0.5 Hz with a 2 s period), so the sample maximum reads low.  ``refine='sdof'`` (default)
    fits one mode to the complex data around the sample maximum and returns the fit's peak
    (exact on noise-free data of an isolated mode); when that fit is not a lightly damped mode,
    or with ``refine='parabola'``, a parabola through the three highest samples (dB over
    frequency) is used; ``refine='none'`` returns the sample maximum.
    """
    f = np.asarray(freq_hz, dtype=float)
    h = np.asarray(response)
    mag = np.abs(h)
    sel = np.nonzero((f >= band_hz[0]) & (f <= band_hz[1]) & np.isfinite(mag) & (mag > 0))[0]
    if sel.size == 0:
        raise TuningInputError(
            f"no frequency response data between {band_hz[0]:g} and "
            f"{band_hz[1]:g} Hz to find the resonance peak in"
        )
    i = int(sel[np.argmax(mag[sel])])
    db = 20 * np.log10(np.maximum(mag, 1e-300))
    if refine == "sdof":
        fit = _sdof_peak(f, h, i)
        if fit is not None and fit[1] >= mag[i]:
            return fit[0], 20 * math.log10(fit[1])
    if refine in ("sdof", "parabola") and 0 < i < f.size - 1:
        x = f[i - 1 : i + 2]
        y = db[i - 1 : i + 2]
        den = (x[0] - x[1]) * (x[0] - x[2]) * (x[1] - x[2])
        a = (x[2] * (y[1] - y[0]) + x[1] * (y[0] - y[2]) + x[0] * (y[2] - y[1])) / den
        b = (
            x[2] ** 2 * (y[0] - y[1]) + x[1] ** 2 * (y[2] - y[0]) + x[0] ** 2 * (y[1] - y[2])
        ) / den
        if a < 0:
            xv = -b / (2 * a)
            if x[0] <= xv <= x[2]:
                c = y[0] - a * x[0] ** 2 - b * x[0]
                return float(xv), float(a * xv * xv + b * xv + c)
    return float(f[i]), float(db[i])


def omega_par_from_response(
    freq_hz: np.ndarray,
    f_z1: np.ndarray | None,
    v1a_v1b: np.ndarray | None = None,
    band_hz: tuple[float, float] = DEFAULT_PEAK_BAND_HZ,
) -> float:
    """Parasitic frequency from FRF data: the F -> z1 peak in ``band_hz`` (else V1a -> V1b)."""
    if f_z1 is not None and np.any(np.isfinite(f_z1)):
        return peak_in_band(freq_hz, f_z1, band_hz)[0]
    if v1a_v1b is not None and np.any(np.isfinite(v1a_v1b)):
        return peak_in_band(freq_hz, v1a_v1b, band_hz)[0]
    raise TuningInputError("omega_par needs F -> z1 or V1a -> V1b frequency response data")


def frd_dc_gain(freq_hz: np.ndarray, response: np.ndarray, *, n_min: int = 3) -> float:
    """Extrapolate the DC gain of a piezo pair from FRF data.

    The real part is fitted by ``g0 + g2 f^2`` on the data below half the frequency of the
    lowest clear peak of ``|G|`` (at least ``n_min`` points; the lowest 5 % of the data if no
    peak is seen).
    """
    f = np.asarray(freq_hz, dtype=float)
    g = np.asarray(response)
    ok = np.isfinite(g) & (f > 0)
    f, g = f[ok], g[ok]
    if f.size < n_min:
        raise TuningInputError(
            f"DC-gain extrapolation needs at least {n_min} finite data "
            f"points of V1a -> V1b, got {f.size}"
        )
    mag = np.abs(g)
    inner = (
        np.nonzero((mag[1:-1] > mag[:-2]) & (mag[1:-1] > mag[2:]) & (mag[1:-1] > 1.05 * mag[0]))[0]
        + 1
    )
    limit = 0.5 * f[inner[0]] if inner.size else f[max(n_min, f.size // 20)]
    sel = f <= limit
    if sel.sum() < n_min:
        sel = np.zeros(f.size, dtype=bool)
        sel[:n_min] = True
    x = f[sel] ** 2
    design = np.column_stack([np.ones_like(x), x])
    coef, *_ = np.linalg.lstsq(design, g[sel].real, rcond=None)
    return float(coef[0])


def frd_gain_margin(
    freq_hz: np.ndarray,
    response: np.ndarray,
    law: str,
    omega_par_hz: float,
    *,
    dc_gain: float | None = None,
    reference: tuple[float, float] = GM_REFERENCE_SHAPE,
    lp_ratio: float | None = None,
) -> GainMargin:
    """Leafspring-A gain margin from V1a -> V1b FRF data (same definition as the model's).

    PPF: the DC point (``dc_gain`` or :func:`frd_dc_gain`) together with the in-band crossings.
    RFC: raises :class:`TuningInputError` (its crossing lies above any identification band).
    ``rfc_lp`` (roll-off corner ``lp_ratio * omega_par``): the crossings inside the data, which
    must then reach up to where the rolled-off loop crosses (near Nyquist on the rig).
    """
    if law == "rfc_lp":
        zr, wr = reference
        f = np.asarray(freq_hz, dtype=float)
        g = np.asarray(response)
        ok = np.isfinite(g) & (f > 0)
        f_lp = None if lp_ratio is None else lp_ratio * omega_par_hz
        gm, f_at = gain_margin_from_samples(
            f[ok], g[ok], law, zr, wr * omega_par_hz, omega_lp_hz=f_lp
        )
        return GainMargin(float(gm), float(f_at), law, zr, wr, math.nan, "FRF data")
    if law == "rfc":
        raise TuningInputError(
            "the RFC gain margin of leafspring A is set far above the identification band (by "
            "the actuator-channel phase, ~9 kHz on the 'model' calibration), so it cannot be "
            "taken from band-limited FRF data: pass gm explicitly (e.g. from the model)"
        )
    f = np.asarray(freq_hz, dtype=float)
    g = np.asarray(response)
    ok = np.isfinite(g) & (f > 0)
    g0 = frd_dc_gain(f, g) if dc_gain is None else float(dc_gain)
    if not g0 > 0:
        raise TuningInputError(
            f"V1a -> V1b has a DC gain of {g0:.4g} <= 0: PPF needs a "
            "positive collocated pair (check the sensor sign)"
        )
    zr, wr = reference
    ff = np.concatenate([[0.0], f[ok]])
    gg = np.concatenate([[complex(g0)], g[ok]])
    gm, f_at = gain_margin_from_samples(ff, gg, law, zr, wr * omega_par_hz)
    src = "FRF data, DC extrapolated" if dc_gain is None else "FRF data, DC given"
    return GainMargin(float(gm), float(f_at), law, zr, wr, math.nan, src)
