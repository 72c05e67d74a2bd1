"""Resonant damping laws of the thesis: PPF, RFC and off.

Continuous laws (thesis eqs. 1 and 2), with ``K`` the gain, ``zeta_c`` the
damping and ``omega_c`` the controller frequency:

* PPF, positive position feedback:
  ``C(s) = K wc^2 / (s^2 + 2 zeta_c wc s + wc^2)``, fed back *positively*,
  ``u = +C y``;
* RFC, resonant feedback control:
  ``C(s) = K s^2 / (s^2 + 2 zeta_c wc s + wc^2)``, fed back *negatively*,
  ``u = -C y``;
* RFC with roll-off, ``rfc_lp``: RFC followed by a second-order low-pass of
  damping ``zeta_lp = 0.3`` (:data:`LOWPASS_ZETA`, why there), ``C(s) = K s^2 /
  (s^2 + 2 zeta_c wc s + wc^2) * wl^2 / (s^2 + 2 zeta_lp wl s + wl^2)``, fed
  back negatively like RFC; the
  corner ``omega_lp`` (``wl``) is a parameter of the law, normalised like
  ``omega_c``: ``lp_ratio = omega_lp / omega_par``.  Plain RFC keeps its
  loop gain ``K`` up to far above the band, where the actuator channel's
  phase makes it unstable on the sampled rig; the roll-off takes the gain
  down there;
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
verification helpers (``flexhinge_tuning.verification.crosscheck.law_tf``), which check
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
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    import control
from dataclasses import dataclass

import numpy as np

__all__ = [
    "DISCRETISATION_METHODS",
    "FEEDBACK_SIGN",
    "LAWS",
    "DEFAULT_LP_RATIO",
    "LAW_ORDER",
    "LOWPASS_ZETA",
    "ROLLED_OFF_LAWS",
    "SectionCascade",
    "THESIS_LAWS",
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

LAWS: tuple[str, ...] = ("off", "ppf", "rfc", "rfc_lp")
"""Names of the damping laws (what a damper's ``law`` parameter accepts)."""

TUNABLE_LAWS: tuple[str, ...] = ("ppf", "rfc", "rfc_lp")
"""The laws with a controller (all but ``off``): what the tuner and the gain margin take."""

FEEDBACK_SIGN: dict[str, float] = {"off": 0.0, "ppf": 1.0, "rfc": -1.0, "rfc_lp": -1.0}
"""Sign folded into the signed transfer: ``u = FEEDBACK_SIGN[law] * C(s) y``."""

THESIS_LAWS: tuple[str, ...] = ("ppf", "rfc")
"""The thesis' two laws (the experiment and the per-leafspring search take these)."""

ROLLED_OFF_LAWS: tuple[str, ...] = ("rfc_lp",)
"""Laws with a low-pass roll-off, whose corner ``omega_lp`` is a parameter of the law."""

DEFAULT_LP_RATIO: float = 4.0
"""Default roll-off corner of ``rfc_lp``, ``omega_lp / omega_par`` (two octaves above the mode)."""

LOWPASS_ZETA: float = 0.3
"""Damping ``zeta_lp`` of the roll-off of ``rfc_lp``.

A design choice, made on the emulated ``rig`` and not a figure of the thesis.  Below its
corner a second-order low-pass lags the damper's phase at the mode, which costs damping; the
lag at half the corner is 43 deg for a Butterworth section (``zeta_lp = 1/sqrt(2)``) and 22 deg
at 0.3, while above the corner both fall as ``1/f^2``.  The price is a peak at the corner
(+4.8 dB at 0.3, +8.1 dB at 0.2), which the gain margin and the Nyquist check of the measured
loops account for.  Swept on the sampled ``rig`` (exact responses, the corner searched over
:data:`flexhinge_tuning.rolloff.DEFAULT_LP_RATIOS`, 15^3 grid, 1/Ms >= 0.3 on the 2x2 loop),
F -> z1 peak reduction at 0 / 2.8 / 5.7 / 8.5 deg, all stable:
``zeta_lp`` 0.707: 3.8 / 11.5 / 13.9 / 14.9 dB; 0.5: 4.3 / 11.8 / 14.2 / 16.6;
0.4: 4.6 / 12.7 / 15.6 / 17.6; 0.3: 4.9 / 13.7 / 16.4 / 18.8; 0.2: 5.6 / 15.5 / 16.3 / 15.4;
0.1: 2.9 / 9.8 / 12.3 / 14.7.  0.3 is the best of the sweep at 5.7 and 8.5 deg and keeps the
corner peak at half that of 0.2, in the band where a model is least known.
"""

LAW_ORDER: dict[str, int] = {"off": 0, "ppf": 2, "rfc": 2, "rfc_lp": 4}
"""Number of states of each law's realisation."""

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
    lp_ratio: float | None = None,
) -> tuple[float, ...]:
    """Convert normalised parameters to absolute ones (thesis eqs. 7-9).

    Works on numpy arrays as well (the tuner converts whole grids).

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
    lp_ratio : float, optional
        ``omega_lp / omega_par``, the roll-off corner of ``rfc_lp``.

    Returns
    -------
    gain : float
        ``K = gain_ratio * gm`` (V/V).
    zeta_c : float
        Unchanged.
    omega_c_hz : float
        ``freq_ratio * omega_par_hz`` (Hz).
    omega_lp_hz : float
        ``lp_ratio * omega_par_hz`` (Hz); only when ``lp_ratio`` is given.
    """
    out = (gain_ratio * gm, zeta_c, freq_ratio * omega_par_hz)
    return out if lp_ratio is None else (*out, lp_ratio * omega_par_hz)


def to_normalised(
    gain: float,
    zeta_c: float,
    omega_c_hz: float,
    *,
    gm: float,
    omega_par_hz: float,
    omega_lp_hz: float | None = None,
) -> tuple[float, ...]:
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
    omega_lp_hz : float, optional
        Roll-off corner of ``rfc_lp`` in Hz.

    Returns
    -------
    gain_ratio, zeta_c, freq_ratio : float
        ``K / gm``, ``zeta_c``, ``omega_c / omega_par``.
    lp_ratio : float
        ``omega_lp / omega_par``; only when ``omega_lp_hz`` is given.
    """
    if gm <= 0 or omega_par_hz <= 0:
        raise ValueError("gm and omega_par_hz must be > 0 to normalise")
    out = (gain / gm, zeta_c, omega_c_hz / omega_par_hz)
    return out if omega_lp_hz is None else (*out, omega_lp_hz / omega_par_hz)


def _check_lowpass(law: str, omega_lp: object) -> None:
    if law in ROLLED_OFF_LAWS and omega_lp is None:
        raise ValueError(f"law {law!r} needs its roll-off corner omega_lp")


def unit_response(
    law: str,
    zeta_c: np.ndarray,
    omega_c_rad_s: np.ndarray,
    w_rad_s: np.ndarray,
    omega_lp_rad_s: np.ndarray | None = None,
) -> np.ndarray:
    """Signed unit-gain frequency response ``sigma C1(jw)`` (broadcasting all arguments).

    ``C1 = C / K``: PPF ``wc^2 / (s^2 + 2 zeta_c wc s + wc^2)``, RFC
    ``s^2 / (...)``, ``rfc_lp`` RFC times ``wl^2 / (s^2 + 2 zeta_lp wl s + wl^2)``;
    ``sigma = FEEDBACK_SIGN[law]``.  The law's response at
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
    omega_lp_rad_s : array_like, optional
        Roll-off corner of ``rfc_lp``, rad/s (required for it, ignored by the others).

    Returns
    -------
    numpy.ndarray
        Complex response, shape of the broadcast arguments.
    """
    check_law(law, TUNABLE_LAWS)
    _check_lowpass(law, omega_lp_rad_s)
    s = 1j * np.asarray(w_rad_s, dtype=float)
    wc = np.asarray(omega_c_rad_s, dtype=float)
    den = s * s + 2.0 * np.asarray(zeta_c) * wc * s + wc * wc
    num = wc * wc if law == "ppf" else s * s
    if law in ROLLED_OFF_LAWS:
        wl = np.asarray(omega_lp_rad_s, dtype=float)
        return (
            FEEDBACK_SIGN[law]
            * (num / den)
            * (wl * wl / (s * s + 2.0 * LOWPASS_ZETA * wl * s + wl * wl))
        )
    return FEEDBACK_SIGN[law] * num / den


def unit_realisation(
    law: str,
    zeta_c: np.ndarray,
    omega_c_rad_s: np.ndarray,
    omega_lp_rad_s: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Scaled state-space realisation of the *unsigned* unit-gain law, one per point.

    States ``x1 = wc^2 y / den`` and ``x2 = s x1 / wc`` (both of the size of
    ``y`` near ``wc``, which keeps the tuner's closed loops well conditioned).
    PPF: ``C1 = x1``; RFC: ``s^2 / den = 1 - x1 - 2 zeta_c x2``; ``rfc_lp``:
    the RFC states followed by the roll-off's ``x3 = wl^2 v / den_lp`` and
    ``x4 = s x3 / wl`` (``v`` the RFC output), ``C1 = x3``.

    Parameters
    ----------
    law : {'ppf', 'rfc'}
        Damping law.
    zeta_c, omega_c_rad_s : array_like
        (P,) controller damping and frequency (rad/s), or scalars.
    omega_lp_rad_s : array_like, optional
        (P,) roll-off corner of ``rfc_lp`` (rad/s).

    Returns
    -------
    ac : numpy.ndarray
        (P, n, n) state matrices, ``n = LAW_ORDER[law]``.
    bc, cc : numpy.ndarray
        (P, n) input and output vectors.
    dc : numpy.ndarray
        (P,) direct terms.
    """
    check_law(law, TUNABLE_LAWS)
    _check_lowpass(law, omega_lp_rad_s)
    if law in ROLLED_OFF_LAWS:
        return _rolled_off_realisation(law, zeta_c, omega_c_rad_s, omega_lp_rad_s)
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


def _rolled_off_realisation(law, zeta_c, omega_c_rad_s, omega_lp_rad_s):
    """RFC (2 scaled states) in series with the roll-off (2 scaled states)."""
    ar, br, cr, dr = unit_realisation("rfc", zeta_c, omega_c_rad_s)
    p = ar.shape[0]
    wl = np.broadcast_to(np.asarray(omega_lp_rad_s, dtype=float), (p,))
    ac = np.zeros((p, 4, 4))
    ac[:, :2, :2] = ar
    ac[:, 2, 3] = wl
    ac[:, 3, 2] = -wl
    ac[:, 3, 3] = -2.0 * LOWPASS_ZETA * wl
    ac[:, 3, :2] = wl[:, None] * cr  # x4' gets wl * v, v = cr x_rfc + dr y
    bc = np.zeros((p, 4))
    bc[:, :2] = br
    bc[:, 3] = wl * dr
    cc = np.zeros((p, 4))
    cc[:, 2] = 1.0
    return ac, bc, cc, np.zeros(p)


def continuous_coefficients(
    law: str,
    gain: float,
    zeta_c: float,
    omega_c_hz: float,
    *,
    signed: bool = True,
    omega_lp_hz: float | None = None,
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
    omega_lp_hz : float, optional
        Roll-off corner of ``rfc_lp`` (Hz).

    Returns
    -------
    num, den : numpy.ndarray
        Coefficient arrays, highest power first: length 3 (``s^2, s, 1``), or
        5 for ``rfc_lp`` (the product of its two second-order factors).
    """
    check_law(law)
    _check_lowpass(law, omega_lp_hz)
    if law in ROLLED_OFF_LAWS:
        num, den = np.array([1.0]), np.array([1.0])
        for n, d in _factors(law, gain, zeta_c, omega_c_hz, omega_lp_hz, signed):
            num, den = np.polymul(num, n), np.polymul(den, d)
        return num, den
    wc = 2.0 * math.pi * omega_c_hz
    den = np.array([1.0, 2.0 * zeta_c * wc, wc * wc])
    sign = FEEDBACK_SIGN[law] if signed else (0.0 if law == "off" else 1.0)
    if law in ("rfc", "rfc_lp"):
        num = np.array([gain, 0.0, 0.0])
    else:  # ppf, and off (sign 0)
        num = np.array([0.0, 0.0, gain * wc * wc])
    return sign * num, den


def _factors(
    law: str,
    gain: float,
    zeta_c: float,
    omega_c_hz: float,
    omega_lp_hz: float | None,
    signed: bool,
) -> list[tuple[np.ndarray, np.ndarray]]:
    """The law as second-order factors ``(num, den)`` (length 3 each, ``s^2, s, 1``)."""
    if law not in ROLLED_OFF_LAWS:
        return [continuous_coefficients(law, gain, zeta_c, omega_c_hz, signed=signed)]
    sign = FEEDBACK_SIGN[law] if signed else 1.0
    wc = 2.0 * math.pi * omega_c_hz
    wl = 2.0 * math.pi * float(omega_lp_hz)  # type: ignore[arg-type]
    return [
        (sign * np.array([gain, 0.0, 0.0]), np.array([1.0, 2.0 * zeta_c * wc, wc * wc])),
        (np.array([0.0, 0.0, wl * wl]), np.array([1.0, 2.0 * LOWPASS_ZETA * wl, wl * wl])),
    ]


def continuous_tf(
    law: str,
    gain: float,
    zeta_c: float,
    omega_c_hz: float,
    *,
    signed: bool = True,
    omega_lp_hz: float | None = None,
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
    import control  # lazily: the damper nodes never need it (0.7 s of their start-up)

    num, den = continuous_coefficients(
        law, gain, zeta_c, omega_c_hz, signed=signed, omega_lp_hz=omega_lp_hz
    )
    if law == "off":
        return control.tf([0.0], [1.0])
    return control.tf(num, den)


def continuous_ss(
    law: str,
    gain: float,
    zeta_c: float,
    omega_c_hz: float,
    *,
    signed: bool = True,
    omega_lp_hz: float | None = None,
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
    import control  # lazily, as in continuous_tf

    check_law(law)
    if law == "off":
        return control.ss([], [], [], [[0.0]])
    wl = None if omega_lp_hz is None else 2.0 * math.pi * omega_lp_hz
    ac, bc, cc, dc = unit_realisation(law, zeta_c, 2.0 * math.pi * omega_c_hz, wl)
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
        import control  # lazily, as in continuous_tf

        return control.tf(list(self.b), list(self.a), self.dt)


@dataclass(frozen=True)
class SectionCascade:
    """Discrete second-order sections in series (the law ``rfc_lp``).

    Parameters
    ----------
    sections : tuple of SecondOrderSection
        The sections, in signal order.
    sample_rate_hz : float
        Sample rate.
    """

    sections: tuple[SecondOrderSection, ...]
    sample_rate_hz: float

    @property
    def dt(self) -> float:
        """Sample period in seconds."""
        return 1.0 / self.sample_rate_hz

    @property
    def is_zero(self) -> bool:
        """Whether the cascade outputs zero whatever the input."""
        return any(sec.is_zero for sec in self.sections)

    @property
    def b(self) -> tuple[float, ...]:
        """Numerator of the whole cascade (coefficients of ``1, z^-1, ...``)."""
        out = np.array([1.0])
        for sec in self.sections:
            out = np.polymul(out, sec.b)
        return tuple(float(v) for v in out)

    @property
    def a(self) -> tuple[float, ...]:
        """Denominator of the whole cascade, ``a[0] == 1``."""
        out = np.array([1.0])
        for sec in self.sections:
            out = np.polymul(out, sec.a)
        return tuple(float(v) for v in out)

    def frequency_response(self, f_hz: np.ndarray | float) -> np.ndarray:
        """Evaluate the product of the sections' responses at ``f_hz``."""
        out = np.ones_like(np.asarray(f_hz, dtype=float), dtype=complex)
        for sec in self.sections:
            out = out * sec.frequency_response(f_hz)
        return out

    def to_control(self) -> control.TransferFunction:
        """Return the cascade as a discrete python-control transfer function."""
        import control  # lazily, as in continuous_tf

        out = control.tf([1.0], [1.0], self.dt)
        for sec in self.sections:
            out = out * sec.to_control()
        return out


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
    omega_lp_hz: float | None = None,
) -> SecondOrderSection | SectionCascade:
    """Discretise a damping law for a sample rate.

    Parameters
    ----------
    law : {'off', 'ppf', 'rfc', 'rfc_lp'}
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
    omega_lp_hz : float, optional
        Roll-off corner of ``rfc_lp`` (Hz, below Nyquist).

    Returns
    -------
    SecondOrderSection or SectionCascade
        The section; for ``rfc_lp`` the cascade RFC section -> roll-off
        section, both mapped with the same bilinear constant (pre-warped at
        ``omega_c``: the cascade is the Tustin map of the whole law, exact at
        ``omega_c``; Tustin methods only).
    """
    check_law(law)
    _check_lowpass(law, omega_lp_hz)
    if method not in DISCRETISATION_METHODS:
        raise ValueError(f"method must be one of {DISCRETISATION_METHODS}, got {method!r}")
    if law == "off":
        return SecondOrderSection((0.0, 0.0, 0.0), (1.0, 0.0, 0.0), float(sample_rate_hz))
    nyquist = sample_rate_hz / 2.0
    if not 0.0 < omega_c_hz < nyquist:
        raise ValueError(f"omega_c_hz must be in (0, {nyquist:g}), got {omega_c_hz:g}")
    dt = 1.0 / sample_rate_hz
    wc = 2.0 * math.pi * omega_c_hz
    if law in ROLLED_OFF_LAWS:
        if not 0.0 < float(omega_lp_hz) < nyquist:  # type: ignore[arg-type]
            raise ValueError(f"omega_lp_hz must be in (0, {nyquist:g}), got {omega_lp_hz:g}")
        if method not in ("tustin_prewarp", "tustin"):
            raise ValueError(f"law {law!r} is discretised by Tustin only, got method {method!r}")
        k = wc / math.tan(wc * dt / 2.0) if method == "tustin_prewarp" else 2.0 / dt
        sections = []
        for num, den in _factors(law, gain, zeta_c, omega_c_hz, omega_lp_hz, signed):
            bz, az = _bilinear(num, den, k)
            sections.append(
                SecondOrderSection(
                    tuple(float(v) for v in bz),  # type: ignore[arg-type]
                    tuple(float(v) for v in az),  # type: ignore[arg-type]
                    float(sample_rate_hz),
                )
            )
        return SectionCascade(tuple(sections), float(sample_rate_hz))
    num, den = continuous_coefficients(law, gain, zeta_c, omega_c_hz, signed=signed)
    if method in ("tustin_prewarp", "tustin"):
        k = wc / math.tan(wc * dt / 2.0) if method == "tustin_prewarp" else 2.0 / dt
        bz, az = _bilinear(num, den, k)
    elif method == "zoh":
        import scipy.signal  # lazily: 0.9 s of a damper's start-up, for a method it seldom runs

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
