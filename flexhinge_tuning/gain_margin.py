"""Gain margin of a leafspring's damping loop, the ``gm`` that normalises the damper gain.

The thesis normalises the damper gain by "the gain margin of the voltage to voltage transfer of
leafspring A" (eq. 7, ``K/gm``).  Made precise here: for a law with unit gain,
``C1(s) = C(s)/K`` (PPF ``wc^2/(s^2 + 2 zc wc s + wc^2)``, RFC ``s^2/(...)``; the law of
:func:`flexhinge_control.resonant.unit_response`) closed around the piezo pair ``G(s)``
(V1a -> V1b) with the law's own feedback sign ``sigma`` (+1 PPF, -1 RFC),
the loop ``u = K sigma C1 y`` loses stability when ``K sigma C1(jw) G(jw) = 1``.  ``gm`` is the
smallest ``K > 0`` for which that happens: ``1 / (sigma C1 G)`` at every frequency where
``sigma C1 G`` is real and positive, including ``w = 0``.

For PPF the smallest is the DC point, ``gm = 1 / G(0)`` (``C1(0) = 1``): the
negative-imaginary result (the loop is stable while the DC loop gain ``K G(0) < 1``).  For RFC
(``C1(0) = 0``, ``C1(inf) = 1``) it is set by the phase the actuator channel's delay and the
high-frequency dynamics add.  Only the leafspring's own loop is considered (the other damper
open), as in the thesis.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from flexhinge_control.resonant import TUNABLE_LAWS, check_law, unit_response


def unit_law_response(
    law: str,
    zeta_c: float,
    omega_c_hz: float,
    freq_hz: np.ndarray,
    omega_lp_hz: float | None = None,
) -> np.ndarray:
    """Frequency response of the law with unit gain, sign folded in (``sigma C1(jw)``), in Hz.

    :func:`flexhinge_control.resonant.unit_response` with its frequencies given in Hz.
    """
    check_law(law, TUNABLE_LAWS)
    wl = None if omega_lp_hz is None else 2 * math.pi * omega_lp_hz
    return unit_response(
        law, zeta_c, 2 * math.pi * omega_c_hz, 2 * math.pi * np.asarray(freq_hz, dtype=float), wl
    )


def loop_gain_margin(
    plant_response: Callable[[np.ndarray], np.ndarray],
    law: str,
    zeta_c: float,
    omega_c_hz: float,
    f_max_hz: float = 20_000.0,
    n_points: int = 200_000,
    omega_lp_hz: float | None = None,
) -> tuple[float, float]:
    """Smallest destabilising gain of the damper loop, and the frequency where it acts.

    Parameters
    ----------
    plant_response : callable
        ``G(freq_hz) -> complex ndarray``: the leafspring's voltage-to-voltage response
        (e.g. ``lambda f: model.frequency_response(deg, f)[3, 2]``).  Must accept ``f = 0``.
    law : {'ppf', 'rfc', 'rfc_lp'}
        The damping law (its feedback sign is part of the loop).
    zeta_c, omega_c_hz : float
        Controller damping and frequency.
    f_max_hz : float
        Highest frequency searched.
    n_points : int
        Log-spaced grid points between 0.01 Hz and ``f_max_hz`` (crossings are refined by
        linear interpolation of the imaginary part).
    omega_lp_hz : float, optional
        Roll-off corner of ``rfc_lp`` (Hz).

    Returns
    -------
    gm : float
        Linear gain margin (``inf`` if the loop never becomes real and positive).
    f_hz : float
        Frequency of the destabilising crossing (0 for the DC point).
    """
    f = np.concatenate([[0.0], np.geomspace(0.01, f_max_hz, n_points)])
    return gain_margin_from_samples(
        f, plant_response(f), law, zeta_c, omega_c_hz, omega_lp_hz=omega_lp_hz
    )


def gain_margin_from_samples(
    freq_hz: np.ndarray,
    response: np.ndarray,
    law: str,
    zeta_c: float,
    omega_c_hz: float,
    *,
    omega_lp_hz: float | None = None,
) -> tuple[float, float]:
    """The same definition as :func:`loop_gain_margin`, on sampled response data.

    For frequency response data (e.g. a measured V1a -> V1b FRF): the smallest ``K > 0`` with
    ``K sigma C1(jw) G(jw) = 1`` among the data points where ``sigma C1 G`` crosses the positive
    real axis (crossings refined by linear interpolation of the imaginary part) and, when
    ``freq_hz[0] == 0``, the DC point.  Only crossings inside the data's frequency range can be
    found: a margin set outside it is missed.

    Parameters
    ----------
    freq_hz : numpy.ndarray
        (n,) increasing frequencies in Hz (the first may be 0).
    response : numpy.ndarray
        (n,) complex ``G(j 2 pi f)``.
    law : {'ppf', 'rfc'}
        The damping law.
    zeta_c, omega_c_hz : float
        Controller damping and frequency.

    Returns
    -------
    gm : float
        Linear gain margin (``inf`` if no crossing is found).
    f_hz : float
        Frequency of the destabilising crossing (0 for the DC point, nan if none).
    """
    f = np.asarray(freq_hz, dtype=float)
    loop = unit_law_response(law, zeta_c, omega_c_hz, f, omega_lp_hz) * np.asarray(response)
    candidates: list[tuple[float, float]] = []
    start = 0
    if f[0] == 0.0:
        start = 1
        if abs(loop[0].imag) < 1e-12 * max(abs(loop[0]), 1e-300) and loop[0].real > 0:
            candidates.append((1.0 / loop[0].real, 0.0))
    im = loop.imag
    crossing = np.nonzero(np.signbit(im[start:-1]) != np.signbit(im[start + 1 :]))[0] + start
    for i in crossing:
        t = im[i] / (im[i] - im[i + 1])
        re = loop[i].real + t * (loop[i + 1].real - loop[i].real)
        if re > 0:
            candidates.append((1.0 / re, f[i] + t * (f[i + 1] - f[i])))
    if not candidates:
        return math.inf, math.nan
    return min(candidates)
