"""Smooth interpolation of tabulated model data in the deflection angle.

Piecewise-cubic Hermite (PCHIP) interpolation: continuous with a continuous first derivative,
and it never overshoots the tabulated values (between two tabulated deflections every interpolated
value lies between the two tabulated ones when the data is monotone there, and a local extremum
of the table stays the extremum). With ``symmetric=True`` the table (deflections >= 0) is mirrored
to negative deflections, so the interpolant is even and, being PCHIP on mirrored data, has a zero
slope at 0: smooth through the undeflected state.

:class:`SupportComplianceTable` interpolates modal frequencies by a physical law instead: the
support stiffness of a leafspring falls as it deflects (the support load gains a bending
component that grows with ``sin(theta)``, so its bending compliance adds in series with a weight
``sin(theta)**2``), and a mode carried by that stiffness has ``1/omega**2 = m/k``. The table is
therefore interpolated as the compliance ``1/f**2`` against ``sin(theta)**2``, with PCHIP: through
every tabulated point, exactly that affine law between two of them.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.interpolate import PchipInterpolator

__all__ = [
    "FREQUENCY_LAWS",
    "DeflectionTable",
    "SupportComplianceTable",
    "check_deflection",
]

FREQUENCY_LAWS = ("pchip", "support_compliance")
"""How modal frequencies are interpolated in the deflection (``meta.frequency_law``)."""


def check_deflection(deflection_deg: float, lo: float, hi: float, what: str = "the model") -> float:
    """Return ``deflection_deg`` as float, or raise ``ValueError`` naming the range.

    Parameters
    ----------
    deflection_deg : float
        Requested deflection in degrees.
    lo, hi : float
        The range in degrees.
    what : str
        Name used in the message.

    Returns
    -------
    float
        The deflection (snapped into the range when outside by rounding error only).

    Raises
    ------
    ValueError
        If the deflection is not finite or outside ``[lo, hi]``.
    """
    deg = float(deflection_deg)
    tol = 1e-9 * max(1.0, abs(lo), abs(hi))
    if not math.isfinite(deg) or deg < lo - tol or deg > hi + tol:
        raise ValueError(
            f"deflection {deflection_deg!r} deg is outside the range of {what}: "
            f"[{lo:g}, {hi:g}] deg"
        )
    return min(max(deg, lo), hi)


class DeflectionTable:
    """Interpolate an array of tabulated values in the deflection.

    Parameters
    ----------
    deflection_deg : array_like
        (n,) strictly increasing tabulated deflections in degrees (all >= 0 if ``symmetric``).
    values : array_like
        (n, ...) tabulated values; any trailing shape.
    symmetric : bool
        Mirror the table to negative deflections (value at -d equals value at +d).
    what : str
        Name used in out-of-range messages.
    """

    def __init__(
        self,
        deflection_deg: np.ndarray,
        values: np.ndarray,
        symmetric: bool,
        what: str = "the model",
    ) -> None:
        x = np.asarray(deflection_deg, dtype=float)
        y = np.asarray(values, dtype=float)
        if x.ndim != 1 or y.shape[0] != x.size or x.size == 0:
            raise ValueError(f"need (n,) deflections and (n, ...) values, got {x.shape}, {y.shape}")
        if np.any(np.diff(x) <= 0):
            raise ValueError("deflections must be strictly increasing")
        if symmetric:
            if x[0] < 0:
                raise ValueError("a symmetric table needs deflections >= 0")
            neg = x[::-1] > 0
            x = np.concatenate([-x[::-1][neg], x])
            y = np.concatenate([y[::-1][neg], y])
        self.shape = y.shape[1:]
        self.what = what
        self.range_deg = (float(x[0]), float(x[-1]))
        self._flat = y.reshape(x.size, -1)
        self._pchip = (
            PchipInterpolator(x, self._flat, axis=0, extrapolate=False) if x.size > 1 else None
        )

    def __call__(self, deflection_deg: float) -> np.ndarray:
        """Return the interpolated values at a deflection (new array of shape ``self.shape``).

        Raises
        ------
        ValueError
            If the deflection is outside :attr:`range_deg` (the message names the range).
        """
        deg = check_deflection(deflection_deg, *self.range_deg, what=self.what)
        if self._pchip is None:
            return self._flat[0].reshape(self.shape).copy()
        return np.asarray(self._pchip(deg), dtype=float).reshape(self.shape)


class SupportComplianceTable:
    """Interpolate modal frequencies as a support compliance: ``1/f**2`` against ``sin(theta)**2``.

    The interpolant is even in the deflection (the compliance depends on ``sin(theta)**2``), has a
    zero slope at 0, passes through every tabulated frequency, and with PCHIP on the compliance it
    never leaves the range of two neighbouring tabulated values. With two tabulated deflections it
    is the series-compliance law ``1/f**2 = 1/f0**2 + beta sin(theta)**2`` itself.

    Parameters
    ----------
    deflection_deg : array_like
        (n,) strictly increasing tabulated deflections in degrees, all in [0, 90]. Below
        the first one (when it is not 0) the law of the first two continues to 0 deg.
    frequency_hz : array_like
        (n, m) tabulated frequencies (> 0) of m modes.
    what : str
        Name used in out-of-range messages.
    """

    def __init__(self, deflection_deg: np.ndarray, frequency_hz: np.ndarray, what: str) -> None:
        x = np.asarray(deflection_deg, dtype=float)
        f = np.asarray(frequency_hz, dtype=float)
        if x.ndim != 1 or f.ndim != 2 or f.shape[0] != x.size or x.size == 0:
            raise ValueError(
                f"need (n,) deflections and (n, m) frequencies, got {x.shape}, {f.shape}"
            )
        if np.any(np.diff(x) <= 0) or x[0] < 0 or x[-1] > 90:
            raise ValueError("deflections must be strictly increasing, in [0, 90] deg")
        if np.any(f <= 0):
            raise ValueError("frequencies must be > 0")
        self.what = what
        self.range_deg = (-float(x[-1]), float(x[-1]))
        s2, compliance = _sin2(x), 1.0 / f**2
        if x[0] > 0 and x.size > 1:
            # below the first tabulated deflection the first interval's law continues to 0 deg
            slope = (compliance[1] - compliance[0]) / (s2[1] - s2[0])
            at_zero = compliance[0] - slope * s2[0]
            at_zero = np.where(at_zero > 0, at_zero, compliance[0])
            s2, compliance = np.concatenate([[0.0], s2]), np.vstack([at_zero, compliance])
        self._compliance = compliance
        self._pchip = (
            PchipInterpolator(s2, compliance, axis=0, extrapolate=False) if s2.size > 1 else None
        )

    def __call__(self, deflection_deg: float) -> np.ndarray:
        """Return the (m,) interpolated frequencies in Hz at a deflection (even in the deflection).

        Raises
        ------
        ValueError
            If ``|deflection_deg|`` is outside the tabulated range (the message names the range).
        """
        deg = check_deflection(deflection_deg, *self.range_deg, what=self.what)
        if self._pchip is None:
            return 1.0 / np.sqrt(self._compliance[0])
        return 1.0 / np.sqrt(np.asarray(self._pchip(_sin2(abs(deg))), dtype=float))


def _sin2(deflection_deg):
    return np.sin(np.radians(deflection_deg)) ** 2
