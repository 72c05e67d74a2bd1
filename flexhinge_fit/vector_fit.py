"""Weighted vector fitting (Gustavsen & Semlyen) of many responses with common poles, in z.

``vector_fit`` fits ``H_i(z) ~ sum_n r_in / (z - a_n) + d_i`` to sampled frequency responses
``H_i(e^{j w T})`` (``i`` over the channels), with poles ``a_n`` shared by every channel and a
weight per channel and frequency (here from the coherence).  Each iteration solves the linear
pole-relocation problem ``sigma(z) H_i(z) ~ p_i(z)`` with ``sigma(z) = 1 + sum c_n / (z - a_n)``
for ``c`` (the "fast" variant: one QR per channel, Gustavsen 2006, "Macromodeling of multiport
systems using a fast implementation of the vector fitting method") and takes the zeros of
``sigma`` as the new poles (the eigenvalues of ``A - b c^T``, poles outside the unit circle are
reflected).  Conjugate pole pairs are kept real through the usual real basis
``1/(z-a) + 1/(z-a*)``, ``j/(z-a) - j/(z-a*)``.

Why in ``z`` and not in ``s``: identification bags hold the response of the *sampled* rig (zero
order hold, 2 kHz), which is exactly rational in ``z`` with the poles ``exp(s T)`` of the
continuous plant, but not rational in ``s`` near the Nyquist frequency; the continuous poles are
then ``log(a) / T`` exactly (``z``-domain vector fitting, Wong & Lei 2004).

Why hand-written: scikit-rf's ``VectorFitting`` (the well-kept Python implementation) fits the
square S/Y/Z matrix of an N-port ``skrf.Network`` without per-sample weights; the responses here
are a non-square block (five outputs by three or four inputs, each input from its own bag) that
must be weighted by coherence, so neither the data nor the weighting fit its interface.  This is
the textbook algorithm in ~100 lines of numpy.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["VectorFitResult", "starting_poles", "vector_fit"]


@dataclass(frozen=True)
class VectorFitResult:
    """Poles (``z`` plane), residues and constants of a common-pole rational fit.

    Attributes
    ----------
    poles : numpy.ndarray
        (n,) complex; complex poles appear once (upper half plane) and stand for their pair.
    residues : numpy.ndarray
        (n_channels, n) complex, for the poles as listed (the pair's conjugate has the conjugate).
    constant : numpy.ndarray
        (n_channels,) real.
    rms_error : float
        Weighted RMS of the final fit.
    """

    poles: np.ndarray
    residues: np.ndarray
    constant: np.ndarray
    rms_error: float

    def response(self, z: np.ndarray) -> np.ndarray:
        """The fitted responses (n_channels, n_freq) at ``z``."""
        z = np.asarray(z)
        out = np.tile(self.constant[:, None].astype(complex), (1, z.size))
        for n, a in enumerate(self.poles):
            term = self.residues[:, n, None] / (z[None, :] - a)
            if a.imag > 0:
                term = term + np.conj(self.residues[:, n, None]) / (z[None, :] - np.conj(a))
            out += term
        return out


def starting_poles(freq_hz: np.ndarray, sample_rate_hz: float, n_pairs: int) -> np.ndarray:
    """Complex starting poles, log-spaced over the data band, lightly damped (1 %), in ``z``."""
    f = np.asarray(freq_hz, dtype=float)
    beta = 2 * math.pi * np.geomspace(max(f.min(), 1e-3), f.max(), n_pairs)
    s = -0.01 * beta + 1j * beta
    return np.exp(s / sample_rate_hz)


def _basis(z: np.ndarray, poles: np.ndarray) -> np.ndarray:
    """Real-coefficient basis (n_freq, n_columns) for the pole list."""
    cols = []
    for a in poles:
        if abs(a.imag) > 0:
            p, q = 1.0 / (z - a), 1.0 / (z - np.conj(a))
            cols += [p + q, 1j * p - 1j * q]
        else:
            cols.append(1.0 / (z - a.real))
    return np.column_stack(cols)


def _n_columns(poles: np.ndarray) -> int:
    return sum(2 if abs(a.imag) > 0 else 1 for a in poles)


def _relocate(poles: np.ndarray, c: np.ndarray) -> np.ndarray:
    """Zeros of ``sigma = 1 + sum c phi``: eig(A - b c^T) in the real form of the basis."""
    n = _n_columns(poles)
    a_mat = np.zeros((n, n))
    b_vec = np.zeros(n)
    k = 0
    for a in poles:
        if abs(a.imag) > 0:
            a_mat[k : k + 2, k : k + 2] = [[a.real, a.imag], [-a.imag, a.real]]
            b_vec[k] = 2.0
            k += 2
        else:
            a_mat[k, k] = a.real
            b_vec[k] = 1.0
            k += 1
    zeros = np.linalg.eigvals(a_mat - np.outer(b_vec, c))
    zeros = np.where(np.abs(zeros) > 1.0, 1.0 / np.conj(zeros), zeros)  # keep them stable
    upper = zeros[zeros.imag > 1e-12]
    real = zeros[np.abs(zeros.imag) <= 1e-12].real
    return np.concatenate([upper, real.astype(complex)])


def _residues(
    z: np.ndarray, data: np.ndarray, weights: np.ndarray, poles: np.ndarray
) -> tuple[np.ndarray, np.ndarray, float]:
    """Weighted least squares of residues and constants for fixed poles."""
    phi = np.column_stack([_basis(z, poles), np.ones_like(z)])
    n_ch = data.shape[0]
    coef = np.empty((n_ch, phi.shape[1]))
    err2, count = 0.0, 0
    for i in range(n_ch):
        w = weights[i]
        a = phi * w[:, None]
        rhs = data[i] * w
        x, *_ = np.linalg.lstsq(np.vstack([a.real, a.imag]), np.concatenate([rhs.real, rhs.imag]))
        coef[i] = x
        err2 += float(np.sum(np.abs(a @ x - rhs) ** 2))
        count += z.size
    residues = np.empty((n_ch, poles.size), dtype=complex)
    k = 0
    for n, a in enumerate(poles):
        if abs(a.imag) > 0:
            residues[:, n] = coef[:, k] + 1j * coef[:, k + 1]
            k += 2
        else:
            residues[:, n] = coef[:, k]
            k += 1
    return residues, coef[:, -1], math.sqrt(err2 / max(count, 1))


def vector_fit(
    z: np.ndarray,
    data: np.ndarray,
    weights: np.ndarray,
    poles: np.ndarray,
    *,
    iterations: int = 20,
) -> VectorFitResult:
    """Fit ``data`` (n_channels, n_freq) at ``z`` (n_freq,) with common poles.

    Parameters
    ----------
    z : numpy.ndarray
        ``exp(j 2 pi f / fs)`` of the data frequencies.
    data : numpy.ndarray
        Complex responses, one row per channel.
    weights : numpy.ndarray
        Non-negative weights, same shape as ``data`` (0 leaves a sample out).
    poles : numpy.ndarray
        Starting poles (:func:`starting_poles`).
    iterations : int
        Pole relocations.

    Returns
    -------
    VectorFitResult
        The poles after the last relocation and the residues fitted to them.
    """
    z = np.asarray(z, dtype=complex)
    data = np.asarray(data, dtype=complex)
    weights = np.asarray(weights, dtype=float)
    for _ in range(iterations):
        phi = _basis(z, poles)
        n = phi.shape[1]
        rows = []
        rhs_rows = []
        for i in range(data.shape[0]):
            w = weights[i]
            block = np.column_stack(
                [phi * w[:, None], w[:, None] + 0j, -(data[i] * w)[:, None] * phi]
            )
            target = data[i] * w
            real = np.vstack(
                [
                    np.column_stack([block.real, target.real]),
                    np.column_stack([block.imag, target.imag]),
                ]
            )
            r = np.linalg.qr(real, mode="r")  # R of [A | rhs]: its last column is Q^T rhs
            rows.append(r[n + 1 : 2 * n + 1, n + 1 : 2 * n + 1])
            rhs_rows.append(r[n + 1 : 2 * n + 1, -1])
        a = np.vstack(rows)
        b = np.concatenate(rhs_rows)
        scale = np.linalg.norm(a, axis=0)
        scale[scale == 0] = 1.0
        c, *_ = np.linalg.lstsq(a / scale, b)
        poles = _relocate(poles, c / scale)
    residues, constant, rms = _residues(z, data, weights, poles)
    return VectorFitResult(poles, residues, constant, rms)
