"""Actuator-channel dynamics: amplifier / current-loop low-pass and a Pade-approximated delay.

Each plant input passes through ``H(s) = lowpass(s) * pade(s)`` before it reaches the structure.
Without some actuator-channel lag, the gain margin of an RFC loop on a collocated piezo pair is
infinite (docs/architecture.md, "Tuning"), so the calibrations carry it explicitly.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.linalg import matrix_balance

from flexhinge_plant.calibration import ActuatorChannel

__all__ = ["channel_frequency_response", "channel_state_space", "pade_coefficients"]


def pade_coefficients(order: int) -> np.ndarray:
    """Return the denominator coefficients of the ``[n/n]`` Pade approximant of ``exp(-x)``.

    Parameters
    ----------
    order : int
        Approximation order ``n >= 1``.

    Returns
    -------
    numpy.ndarray
        ``c[k]``, k = 0..n, such that ``exp(-x) ~ sum((-1)^k c[k] x^k) / sum(c[k] x^k)``;
        ``c[0] = 1``.
    """
    n = int(order)
    return np.array(
        [
            math.factorial(2 * n - k)
            * math.factorial(n)
            / (math.factorial(2 * n) * math.factorial(k) * math.factorial(n - k))
            for k in range(n + 1)
        ]
    )


def _pade_normalised(order: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Balanced realisation of the Pade approximant of ``exp(-x)`` in the variable ``x``."""
    c = pade_coefficients(order)
    n = order
    den = c / c[n]  # monic, ascending powers
    num = c * (-1.0) ** np.arange(n + 1) / c[n]
    d = num[n]  # (-1)^n
    rem = num[:n] - d * den[:n]  # strictly proper remainder, ascending powers
    a = np.zeros((n, n))
    a[:-1, 1:] = np.eye(n - 1)
    a[-1, :] = -den[:n]
    b = np.zeros((n, 1))
    b[-1, 0] = 1.0
    cm = rem.reshape(1, n)
    a_bal, (scale, _perm) = matrix_balance(a, permute=False, separate=True)
    b_bal = b / scale[:, None]
    c_bal = cm * scale[None, :]
    return a_bal, b_bal, c_bal, np.array([[d]])


def channel_state_space(
    ch: ActuatorChannel,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Return a well-scaled state-space realisation ``(A, B, C, D)`` of one actuator channel.

    Parameters
    ----------
    ch : ActuatorChannel
        The channel's low-pass and delay.

    Returns
    -------
    tuple of numpy.ndarray
        ``A`` (n, n), ``B`` (n, 1), ``C`` (1, n), ``D`` (1, 1); ``n = ch.n_states`` (may be 0).
        Low-pass states come first (output, then derivative / corner frequency), then the delay.
    """
    if ch.lowpass_hz > 0:
        wc = 2 * math.pi * ch.lowpass_hz
        if ch.lowpass_order == 1:
            a1, b1 = np.array([[-wc]]), np.array([[wc]])
            c1, d1 = np.array([[1.0]]), np.zeros((1, 1))
        else:
            z = ch.lowpass_damping
            a1 = wc * np.array([[0.0, 1.0], [-1.0, -2.0 * z]])
            b1 = np.array([[0.0], [wc]])
            c1, d1 = np.array([[1.0, 0.0]]), np.zeros((1, 1))
    else:
        a1, b1, c1, d1 = np.zeros((0, 0)), np.zeros((0, 1)), np.zeros((1, 0)), np.ones((1, 1))
    if ch.delay_s > 0:
        a2, b2, c2, d2 = _pade_normalised(ch.pade_order)
        a2 = a2 / ch.delay_s
        b2 = b2 / ch.delay_s
    else:
        a2, b2, c2, d2 = np.zeros((0, 0)), np.zeros((0, 1)), np.zeros((1, 0)), np.ones((1, 1))
    n1, n2 = a1.shape[0], a2.shape[0]
    a = np.zeros((n1 + n2, n1 + n2))
    a[:n1, :n1] = a1
    a[n1:, :n1] = b2 @ c1
    a[n1:, n1:] = a2
    b = np.vstack([b1, b2 @ d1])
    c = np.hstack([d2 @ c1, c2])
    d = d2 @ d1
    return a, b, c, d


def channel_frequency_response(ch: ActuatorChannel, freq_hz: np.ndarray) -> np.ndarray:
    """Evaluate a channel's transfer function directly from its formula.

    Parameters
    ----------
    ch : ActuatorChannel
        The channel.
    freq_hz : array_like
        Frequencies in Hz.

    Returns
    -------
    numpy.ndarray
        Complex response, same shape as ``freq_hz`` (independent of :func:`channel_state_space`).
    """
    s = 2j * math.pi * np.asarray(freq_hz, dtype=float)
    h = np.ones_like(s)
    if ch.lowpass_hz > 0:
        wc = 2 * math.pi * ch.lowpass_hz
        if ch.lowpass_order == 1:
            h = h * wc / (s + wc)
        else:
            h = h * wc**2 / (s**2 + 2 * ch.lowpass_damping * wc * s + wc**2)
    if ch.delay_s > 0:
        c = pade_coefficients(ch.pade_order)
        x = s * ch.delay_s
        powers = np.stack([x**k for k in range(len(c))])
        num = np.tensordot(c * (-1.0) ** np.arange(len(c)), powers, axes=1)
        den = np.tensordot(c, powers, axes=1)
        h = h * num / den
    return h
