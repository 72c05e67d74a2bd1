"""Resonant damping laws of the thesis: PPF, RFC and off.

Continuous laws (thesis eqs. 1 and 2), with ``K`` the gain, ``zeta_c`` the
damping and ``omega_c`` the controller frequency:

* PPF, positive position feedback:
  ``C(s) = K wc^2 / (s^2 + 2 zeta_c wc s + wc^2)``, fed back *positively*,
  ``u = +C y``;
* RFC, resonant feedback control:
  ``C(s) = K s^2 / (s^2 + 2 zeta_c wc s + wc^2)``, fed back *negatively*,
  ``u = -C y``;
* ``off``: ``u = 0``.

Sign convention.  Every transfer returned here with ``signed=True`` (the
default) has the feedback sign folded in: the law is always
``u = C_signed(s) y`` with ``C_signed = +C`` for PPF and ``-C`` for RFC, where
``y`` is the piezo sensor voltage (V1b or V2b) and ``u`` the actuator voltage
(V1a or V2a).  With a plant ``y = P u`` the loop closes as
``control.feedback(P, C_signed, sign=+1)`` and the return ratio in
python-control's negative-feedback convention is ``L = -C_signed P``.  The
laws assume the collocated piezo pair has a positive DC gain ``P(0) > 0``
(the negative-imaginary convention under which PPF damps).

This module is the one definition of the laws: their names (:data:`LAWS`,
:data:`TUNABLE_LAWS`, :func:`check_law`), their frequency response
(:func:`unit_response`, :func:`continuous_tf`), their realisation
(:func:`unit_realisation`, :func:`continuous_ss`), their normalisation
(:func:`to_absolute`, :func:`to_normalised`) and their discretisation
(:func:`discretise`).  The damper, its parameters, the tuner's batched closed
loop and gain margin, and the experiment all use it.  The only other
formulations of the laws are the deliberately independent ones of the
verification helpers (``flexhinge_tuning.crosscheck.law_tf``), which check
the tuner against python-control.

Normalised parameters (thesis eqs. 7-9) are ``gain_ratio = K / gm``,
``zeta_c`` and ``freq_ratio = omega_c / omega_par``, with ``gm`` the (linear,
not dB) gain margin of the voltage-to-voltage loop the damper closes and
``omega_par`` the parasitic mode frequency; see :func:`to_absolute` and
:func:`to_normalised`.  Frequencies are in Hz throughout the API, despite
the ``omega`` in the names taken from the thesis.

Discretisation.  The runtime damper uses :func:`discretise` with
``method="tustin_prewarp"``: the bilinear map ``s = k (z - 1) / (z + 1)``
with ``k = wc / tan(wc T / 2)``.  It is the only one of the usual methods
that keeps the discrete response *exactly* equal to the continuous one at
``wc``: gain and, crucially for a damper, the +-90 deg phase that makes the
law act as a velocity feedback on the mode.  The mapping of frequencies is
monotone, so the resonance peak keeps its height exactly and its frequency
moves by less than 0.1 % for ``wc <= 200 Hz`` at 2 kHz.  Both laws stay
stable (the bilinear map takes the left half plane into the unit disc), the
order stays two, and the section has a direct feed-through (a sample of
computation delay is the plant's business, as on the rig).  Measured at
2 kHz and ``wc = 200 Hz`` (``zeta_c = 0.12``), against the continuous law:
ZOH puts the poles exactly at ``exp(p T)`` but adds about half a sample of
delay, so the phase at ``wc`` is 18 deg off (4.5 deg at 50 Hz) and the peak
height 0.14 dB (PPF) / 0.49 dB (RFC); pole-zero matching keeps the phase
within 0.5 deg but the peak is 0.56 dB low; plain Tustin moves the peak by
3 % and the phase at ``wc`` by 16 deg.  Tustin pre-warped: 0 deg and 0 dB at
``wc``, peak frequency within 0.1 % (see ``tests/test_control_resonant.py``).
Away from ``wc`` its only error is the frequency warping: the relative error
is below ``2 (1 - x / tan x)`` with ``x = pi max(f, fc) / fs``, i.e. below
1.7 % up to fs/20 and 6.7 % up to fs/10.

Why the bilinear map is written out (:func:`_bilinear`) rather than taken
from ``control.sample_system(..., 'tustin', prewarp_frequency=wc)``: a damper
re-discretises its law on every parameter change of the running graph (a
crossfade starts from it), so the call is on the damper's path.  Measured
(median of 5 x 200 calls, second-order PPF/RFC at 2 kHz, on the shared
2-core machine): :func:`discretise` 0.12-0.19 ms, ``scipy.signal.bilinear``
4.5-5.4 ms, ``control.sample_system`` 26-43 ms, i.e. 50-90 sample periods.
The results agree to 4e-12 relative (``tests/test_control_resonant.py``
checks it against ``control.sample_system``).  ``'zoh'`` uses
``scipy.signal.cont2discrete``; ``'matched'`` is written out because
python-control's ``matched`` maps only the finite zeros and matches the DC
gain, which RFC (double zero at ``s = 0``) does not have.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import control
import numpy as np
import scipy.signal

__all__ = [
    "DISCRETISATION_METHODS",
    "FEEDBACK_SIGN",
    "LAWS",
    "TUNABLE_LAWS",
    "SecondOrderSection",
    "check_law",
    "continuous_coefficients",
    "continuous_ss",
    "continuous_tf",
    "discretise",
    "to_absolute",
    "to_normalised",
    "unit_realisation",
    "unit_response",
]

LAWS: tuple[str, ...] = ("off", "ppf", "rfc")
"""Names of the damping laws (what a damper's ``law`` parameter accepts)."""

TUNABLE_LAWS: tuple[str, ...] = ("ppf", "rfc")
"""The laws with a controller (all but ``off``): what the tuner and the gain margin take."""

FEEDBACK_SIGN: dict[str, float] = {"off": 0.0, "ppf": 1.0, "rfc": -1.0}
"""Sign folded into the signed transfer: ``u = FEEDBACK_SIGN[law] * C(s) y``."""

DISCRETISATION_METHODS: tuple[str, ...] = ("tustin_prewarp", "tustin", "zoh", "matched")
"""Methods :func:`discretise` knows; ``tustin_prewarp`` is the one used at run time."""


def check_law(law: str, laws: tuple[str, ...] = LAWS, error: type[ValueError] = ValueError) -> str:
    """Return ``law`` if it is one of ``laws``, else raise ``error`` naming the allowed ones.

    Parameters
    ----------
    law : str
        Law name to check.
    laws : tuple of str, optional
        Allowed names (default :data:`LAWS`; the tuner passes :data:`TUNABLE_LAWS`).
    error : type, optional
        ``ValueError`` or a subclass of it (the tuner raises its ``TuningInputError``).

    Returns
    -------
    str
        ``law``, unchanged.
    """
    if law not in laws:
        raise error(f"law must be one of {', '.join(map(repr, laws))}, got {law!r}")
    return law


def to_absolute(
    gain_ratio: float,
    zeta_c: float,
    freq_ratio: float,
    *,
    gm: float,
    omega_par_hz: float,
) -> tuple[float, float, float]:
    """Convert normalised parameters to absolute ones (thesis eqs. 7-9).

    Parameters
    ----------
    gain_ratio : float
        ``K / gm``.
    zeta_c : float
        Controller damping (the same in both forms).
    freq_ratio : float
        ``omega_c / omega_par``.
    gm : float
        Linear gain margin of the damper's voltage-to-voltage loop (V/V).
    omega_par_hz : float
        Parasitic mode frequency in Hz.

    Returns
    -------
    gain : float
        ``K = gain_ratio * gm`` (V/V).
    zeta_c : float
        Unchanged.
    omega_c_hz : float
        ``freq_ratio * omega_par_hz`` (Hz).
    """
    return gain_ratio * gm, zeta_c, freq_ratio * omega_par_hz


def to_normalised(
    gain: float,
    zeta_c: float,
    omega_c_hz: float,
    *,
    gm: float,
    omega_par_hz: float,
) -> tuple[float, float, float]:
    """Convert absolute parameters to normalised ones (inverse of :func:`to_absolute`).

    Parameters
    ----------
    gain : float
        Controller gain ``K`` (V/V).
    zeta_c : float
        Controller damping.
    omega_c_hz : float
        Controller frequency in Hz.
    gm : float
        Linear gain margin of the loop (V/V), > 0.
    omega_par_hz : float
        Parasitic mode frequency in Hz, > 0.

    Returns
    -------
    gain_ratio, zeta_c, freq_ratio : float
        ``K / gm``, ``zeta_c``, ``omega_c / omega_par``.
    """
    if gm <= 0 or omega_par_hz <= 0:
        raise ValueError("gm and omega_par_hz must be > 0 to normalise")
    return gain / gm, zeta_c, omega_c_hz / omega_par_hz


def unit_response(
    law: str, zeta_c: np.ndarray, omega_c_rad_s: np.ndarray, w_rad_s: np.ndarray
) -> np.ndarray:
    """Signed unit-gain frequency response ``sigma C1(jw)`` (broadcasting all arguments).

    ``C1 = C / K``: PPF ``wc^2 / (s^2 + 2 zeta_c wc s + wc^2)``, RFC
    ``s^2 / (...)``; ``sigma = FEEDBACK_SIGN[law]``.  The law's response at
    gain ``K`` is ``K * unit_response(...)``.  Vectorised: the tuner evaluates
    it for whole grids of shapes at once.

    Parameters
    ----------
    law : {'ppf', 'rfc'}
        Damping law (one of :data:`TUNABLE_LAWS`).
    zeta_c : array_like
        Controller damping.
    omega_c_rad_s : array_like
        Controller frequency, rad/s.
    w_rad_s : array_like
        Frequencies, rad/s.

    Returns
    -------
    numpy.ndarray
        Complex response, shape of the broadcast arguments.
    """
    check_law(law, TUNABLE_LAWS)
    s = 1j * np.asarray(w_rad_s, dtype=float)
    wc = np.asarray(omega_c_rad_s, dtype=float)
    den = s * s + 2.0 * np.asarray(zeta_c) * wc * s + wc * wc
    num = wc * wc if law == "ppf" else s * s
    return FEEDBACK_SIGN[law] * num / den


def unit_realisation(
    law: str, zeta_c: np.ndarray, omega_c_rad_s: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Scaled state-space realisation of the *unsigned* unit-gain law, one per point.

    States ``x1 = wc^2 y / den`` and ``x2 = s x1 / wc`` (both of the size of
    ``y`` near ``wc``, which keeps the tuner's closed loops well conditioned).
    PPF: ``C1 = x1``; RFC: ``s^2 / den = 1 - x1 - 2 zeta_c x2``.

    Parameters
    ----------
    law : {'ppf', 'rfc'}
        Damping law.
    zeta_c, omega_c_rad_s : array_like
        (P,) controller damping and frequency (rad/s), or scalars.

    Returns
    -------
    ac : numpy.ndarray
        (P, 2, 2) state matrices.
    bc, cc : numpy.ndarray
        (P, 2) input and output vectors.
    dc : numpy.ndarray
        (P,) direct terms.
    """
    check_law(law, TUNABLE_LAWS)
    zeta = np.atleast_1d(np.asarray(zeta_c, dtype=float))
    wc = np.broadcast_to(np.asarray(omega_c_rad_s, dtype=float), zeta.shape)
    p = zeta.size
    ac = np.zeros((p, 2, 2))
    ac[:, 0, 1] = wc
    ac[:, 1, 0] = -wc
    ac[:, 1, 1] = -2.0 * zeta * wc
    bc = np.zeros((p, 2))
    bc[:, 1] = wc
    cc = np.zeros((p, 2))
    if law == "ppf":
        cc[:, 0] = 1.0
        dc = np.zeros(p)
    else:  # s^2/den = 1 - (2 zeta wc s + wc^2)/den = 1 - x1 - 2 zeta x2
        cc[:, 0] = -1.0
        cc[:, 1] = -2.0 * zeta
        dc = np.ones(p)
    return ac, bc, cc, dc


def continuous_coefficients(
    law: str, gain: float, zeta_c: float, omega_c_hz: float, *, signed: bool = True
) -> tuple[np.ndarray, np.ndarray]:
    """Numerator and denominator of the continuous law, highest power first.

    Parameters
    ----------
    law : {'off', 'ppf', 'rfc'}
        Damping law.
    gain, zeta_c, omega_c_hz : float
        Absolute parameters (V/V, -, Hz).
    signed : bool, optional
        Fold the feedback sign in (default), see the module docstring.

    Returns
    -------
    num, den : numpy.ndarray
        Length-3 coefficient arrays of ``s^2, s, 1``.
    """
    check_law(law)
    wc = 2.0 * math.pi * omega_c_hz
    den = np.array([1.0, 2.0 * zeta_c * wc, wc * wc])
    sign = FEEDBACK_SIGN[law] if signed else (0.0 if law == "off" else 1.0)
    if law == "rfc":
        num = np.array([gain, 0.0, 0.0])
    else:  # ppf, and off (sign 0)
        num = np.array([0.0, 0.0, gain * wc * wc])
    return sign * num, den


def continuous_tf(
    law: str, gain: float, zeta_c: float, omega_c_hz: float, *, signed: bool = True
) -> control.TransferFunction:
    """Continuous law as a python-control transfer function.

    Parameters
    ----------
    law : {'off', 'ppf', 'rfc'}
        Damping law.
    gain, zeta_c, omega_c_hz : float
        Absolute parameters (V/V, -, Hz).
    signed : bool, optional
        Fold the feedback sign in (default): ``u = C_signed * y``.

    Returns
    -------
    control.TransferFunction
        ``C_signed(s)`` (or ``C(s)`` with ``signed=False``); zero for ``off``.
    """
    num, den = continuous_coefficients(law, gain, zeta_c, omega_c_hz, signed=signed)
    if law == "off":
        return control.tf([0.0], [1.0])
    return control.tf(num, den)


def continuous_ss(
    law: str, gain: float, zeta_c: float, omega_c_hz: float, *, signed: bool = True
) -> control.StateSpace:
    """Continuous law as a python-control state-space system.

    Parameters
    ----------
    law : {'off', 'ppf', 'rfc'}
        Damping law.
    gain, zeta_c, omega_c_hz : float
        Absolute parameters (V/V, -, Hz).
    signed : bool, optional
        Fold the feedback sign in (default).

    Returns
    -------
    control.StateSpace
        :func:`unit_realisation` scaled by the (signed) gain: states
        ``x1 = wc^2 y / den`` and ``x2 = s x1 / wc``; empty (static zero) for
        ``off``.
    """
    check_law(law)
    if law == "off":
        return control.ss([], [], [], [[0.0]])
    ac, bc, cc, dc = unit_realisation(law, zeta_c, 2.0 * math.pi * omega_c_hz)
    k = (FEEDBACK_SIGN[law] if signed else 1.0) * gain
    return control.ss(ac[0], bc[0][:, None], k * cc[0][None, :], [[k * dc[0]]])


@dataclass(frozen=True)
class SecondOrderSection:
    """A discrete second-order section ``b(z^-1) / a(z^-1)``.

    Parameters
    ----------
    b : tuple of 3 floats
        Numerator coefficients of ``1, z^-1, z^-2``.
    a : tuple of 3 floats
        Denominator coefficients, ``a[0] == 1``.
    sample_rate_hz : float
        Sample rate the section was designed for.
    """

    b: tuple[float, float, float]
    a: tuple[float, float, float]
    sample_rate_hz: float

    @property
    def dt(self) -> float:
        """Sample period in seconds."""
        return 1.0 / self.sample_rate_hz

    @property
    def is_zero(self) -> bool:
        """Whether the section outputs zero whatever the input (law ``off``)."""
        return not any(self.b)

    def frequency_response(self, f_hz: np.ndarray | float) -> np.ndarray:
        """Evaluate ``H(exp(j 2 pi f T))``.

        Parameters
        ----------
        f_hz : array_like
            Frequencies in Hz.

        Returns
        -------
        numpy.ndarray
            Complex response.
        """
        zi = np.exp(-2j * np.pi * np.asarray(f_hz, dtype=float) / self.sample_rate_hz)
        b0, b1, b2 = self.b
        a0, a1, a2 = self.a
        return (b0 + b1 * zi + b2 * zi * zi) / (a0 + a1 * zi + a2 * zi * zi)

    def state_space(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Transposed direct form II realisation, as the runtime damper runs it.

        Returns
        -------
        a, b, c, d : numpy.ndarray
            ``x[k+1] = a x[k] + b u[k]``, ``y[k] = c x[k] + d u[k]``; the
            state is the one ``scipy.signal.lfilter`` returns as ``zf``.
        """
        b0, b1, b2 = self.b
        _, a1, a2 = self.a
        a = np.array([[-a1, 1.0], [-a2, 0.0]])
        b = np.array([[b1 - a1 * b0], [b2 - a2 * b0]])
        c = np.array([[1.0, 0.0]])
        d = np.array([[b0]])
        return a, b, c, d

    def to_control(self) -> control.TransferFunction:
        """Return the section as a discrete python-control transfer function."""
        return control.tf(list(self.b), list(self.a), self.dt)


def _bilinear(num: np.ndarray, den: np.ndarray, k: float) -> tuple[np.ndarray, np.ndarray]:
    """Substitute ``s = k (z - 1) / (z + 1)`` in a second-order ratio.

    Returns coefficients of ``1, z^-1, z^-2`` normalised to ``a[0] = 1``.
    """

    def sub(p: np.ndarray) -> np.ndarray:
        n2, n1, n0 = p
        return np.array(
            [
                n2 * k * k + n1 * k + n0,
                -2.0 * n2 * k * k + 2.0 * n0,
                n2 * k * k - n1 * k + n0,
            ]
        )

    bz, az = sub(num), sub(den)
    return bz / az[0], az / az[0]


def discretise(
    law: str,
    gain: float,
    zeta_c: float,
    omega_c_hz: float,
    sample_rate_hz: float,
    *,
    method: str = "tustin_prewarp",
    signed: bool = True,
) -> SecondOrderSection:
    """Discretise a damping law for a sample rate.

    Parameters
    ----------
    law : {'off', 'ppf', 'rfc'}
        Damping law.
    gain, zeta_c, omega_c_hz : float
        Absolute parameters (V/V, -, Hz); ``omega_c_hz`` must be below the
        Nyquist frequency.
    sample_rate_hz : float
        Sample rate in Hz.
    method : str, optional
        ``'tustin_prewarp'`` (default, used at run time; see the module
        docstring for why), ``'tustin'`` (no pre-warping), ``'zoh'``
        (step invariant) or ``'matched'`` (poles and zeros mapped by
        ``z = exp(s T)``, zeros at infinity to ``z = -1``; gain matched at
        DC for PPF and at the Nyquist frequency, i.e. the high-frequency
        gain, for RFC).
    signed : bool, optional
        Fold the feedback sign in (default).

    Returns
    -------
    SecondOrderSection
        The section.
    """
    check_law(law)
    if method not in DISCRETISATION_METHODS:
        raise ValueError(f"method must be one of {DISCRETISATION_METHODS}, got {method!r}")
    if law == "off":
        return SecondOrderSection((0.0, 0.0, 0.0), (1.0, 0.0, 0.0), float(sample_rate_hz))
    nyquist = sample_rate_hz / 2.0
    if not 0.0 < omega_c_hz < nyquist:
        raise ValueError(f"omega_c_hz must be in (0, {nyquist:g}), got {omega_c_hz:g}")
    dt = 1.0 / sample_rate_hz
    wc = 2.0 * math.pi * omega_c_hz
    num, den = continuous_coefficients(law, gain, zeta_c, omega_c_hz, signed=signed)
    if method in ("tustin_prewarp", "tustin"):
        k = wc / math.tan(wc * dt / 2.0) if method == "tustin_prewarp" else 2.0 / dt
        bz, az = _bilinear(num, den, k)
    elif method == "zoh":
        bz2, az, _ = scipy.signal.cont2discrete((np.trim_zeros(num, "f"), den), dt, method="zoh")
        bz = np.ravel(bz2)
        bz = np.concatenate([np.zeros(3 - bz.size), bz])
        bz, az = bz / az[0], az / az[0]
    else:  # matched
        poles = np.roots(den)
        az = np.real(np.poly(np.exp(poles * dt)))
        if law == "ppf":
            shape = np.array([1.0, 2.0, 1.0])  # two zeros at z = -1
            gain_here = np.polyval(az, 1.0) / np.polyval(shape, 1.0)
            bz = num[2] / den[2] * gain_here * shape
        else:
            shape = np.array([1.0, -2.0, 1.0])  # double zero at z = 1
            gain_here = np.polyval(az, -1.0) / np.polyval(shape, -1.0)
            bz = num[0] / den[0] * gain_here * shape
    return SecondOrderSection(
        tuple(float(v) for v in bz),  # type: ignore[arg-type]
        tuple(float(v) for v in az),  # type: ignore[arg-type]
        float(sample_rate_hz),
    )
