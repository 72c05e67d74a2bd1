"""PID stage holders: the loop-shaping design (continuous time, offline).

See :mod:`flexhinge_control.pid` for the method and its defaults; the
controller that runs the design at a sample rate is
:mod:`flexhinge_control.pid_runtime`.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import control
import numpy as np
import scipy.optimize

__all__ = ["LoopMargins", "PidDesign", "controller_tf", "design_pid", "loop_margins"]


def controller_tf(
    kp: float,
    integrator_hz: float,
    lead_zero_hz: float,
    lead_pole_hz: float,
    rolloff_hz: float,
    rolloff_zeta: float,
) -> control.TransferFunction:
    """Continuous PID of the holders as a transfer function.

    Parameters
    ----------
    kp : float
        Gain.
    integrator_hz : float
        Integrator corner: the factor ``(1 + wi/s)``.
    lead_zero_hz, lead_pole_hz : float
        Lead ``(1 + s/wz) / (1 + s/wp)``.
    rolloff_hz, rolloff_zeta : float
        Roll-off ``wr^2 / (s^2 + 2 zr wr s + wr^2)``.

    Returns
    -------
    control.TransferFunction
        ``C(s)``.
    """
    wi, wz, wp, wr = (
        2.0 * math.pi * f for f in (integrator_hz, lead_zero_hz, lead_pole_hz, rolloff_hz)
    )
    integ = control.tf([1.0, wi], [1.0, 0.0])
    lead = control.tf([1.0 / wz, 1.0], [1.0 / wp, 1.0])
    roll = control.tf([wr * wr], [1.0, 2.0 * rolloff_zeta * wr, wr * wr])
    return kp * integ * lead * roll


def _controller_response(
    w: np.ndarray, kp: float, wi: float, wz: float, wp: float, wr: float, zr: float
) -> np.ndarray:
    """Evaluate ``C(j w)`` in numpy (w in rad/s)."""
    s = 1j * w
    return (
        kp
        * (1.0 + wi / s)
        * (1.0 + s / wz)
        / (1.0 + s / wp)
        * wr
        * wr
        / (s * s + 2.0 * zr * wr * s + wr * wr)
    )


def _siso_response(plant: control.LTI, w: np.ndarray) -> np.ndarray:
    """Evaluate a continuous SISO plant at ``j w``."""
    return np.asarray(plant(1j * np.asarray(w, dtype=float)), dtype=complex).reshape(-1)


@dataclass(frozen=True)
class LoopMargins:
    """Margins of a loop gain ``L(j w)`` found by direct evaluation.

    Attributes
    ----------
    crossovers_hz : tuple of float
        Gain crossover frequencies (``|L| = 1``), ascending.
    phase_margins_deg : tuple of float
        Phase margin at each crossover, in [-180, 180) like python-control.
    phase_crossovers_hz : tuple of float
        Frequencies where ``L`` crosses the negative real axis.
    phase_crossover_gains : tuple of float
        ``|L|`` at each phase crossover.
    modulus_margin : float
        ``min |1 + L|`` (= ``1 / Ms``; python-control's ``sm``).
    modulus_margin_hz : float
        Where it is reached.
    """

    crossovers_hz: tuple[float, ...]
    phase_margins_deg: tuple[float, ...]
    phase_crossovers_hz: tuple[float, ...]
    phase_crossover_gains: tuple[float, ...]
    modulus_margin: float
    modulus_margin_hz: float

    @property
    def phase_margin_deg(self) -> float:
        """Phase margin of smallest magnitude over all crossovers (``inf`` if none).

        Same choice as ``control.stability_margins``: a crossover where ``L``
        is near ``+1`` (phase margin near -180 deg, in the low-frequency
        region of a conditionally stable loop) does not hide the binding one.
        """
        return min(self.phase_margins_deg, key=abs, default=math.inf)

    @property
    def gain_margin(self) -> float:
        """Upper gain margin: smallest factor ``1/|L| > 1`` at a phase crossover.

        ``inf`` if the loop never crosses the negative real axis with
        ``|L| < 1``.
        """
        return min((1.0 / g for g in self.phase_crossover_gains if g < 1.0), default=math.inf)

    @property
    def lower_gain_margin(self) -> float:
        """Gain reduction margin: largest factor ``1/|L| < 1`` at a phase crossover.

        A conditionally stable loop (integrator on a mass) goes unstable if
        its gain is *reduced* by this factor; 0 if there is no such crossing.
        """
        return max((1.0 / g for g in self.phase_crossover_gains if g > 1.0), default=0.0)


def loop_margins(
    loop: Callable[[np.ndarray], np.ndarray],
    f_lo_hz: float,
    f_hi_hz: float,
    *,
    points_per_decade: int = 4000,
) -> LoopMargins:
    """Find crossovers and margins of a loop gain by direct evaluation.

    Parameters
    ----------
    loop : callable
        ``loop(w)`` returns ``L(j w)`` for an array of ``w`` in rad/s.
    f_lo_hz, f_hi_hz : float
        Frequency range searched, Hz.
    points_per_decade : int, optional
        Grid density (default 4000: 0.06 % spacing, enough for the 0.5 %
        modal damping of the hinge); crossings are refined by root finding.

    Returns
    -------
    LoopMargins
        Crossovers and margins.
    """
    decades = math.log10(f_hi_hz / f_lo_hz)
    w = (
        2.0
        * math.pi
        * np.logspace(
            math.log10(f_lo_hz),
            math.log10(f_hi_hz),
            max(64, int(decades * points_per_decade)),
        )
    )
    lw = loop(w)

    def scalar(x: float) -> complex:
        return complex(loop(np.array([x]))[0])

    def log_mag(x: float) -> float:
        return math.log(abs(scalar(x)))

    def imag(x: float) -> float:
        return scalar(x).imag

    mag = np.log(np.abs(lw))
    idx = np.nonzero(np.diff(np.sign(mag)) != 0)[0]
    wgc = [scipy.optimize.brentq(log_mag, w[i], w[i + 1], xtol=1e-12 * w[i]) for i in idx]
    pms = [float(np.remainder(np.angle(scalar(x), deg=True), 360.0) - 180.0) for x in wgc]

    im = lw.imag
    idx = np.nonzero((np.diff(np.sign(im)) != 0) & (lw.real[:-1] < 0) & (lw.real[1:] < 0))[0]
    wpc = [scipy.optimize.brentq(imag, w[i], w[i + 1], xtol=1e-12 * w[i]) for i in idx]
    gains = [abs(scalar(x)) for x in wpc]

    dist = np.abs(1.0 + lw)
    i = int(np.argmin(dist))
    lo, hi = w[max(i - 1, 0)], w[min(i + 1, w.size - 1)]
    res = scipy.optimize.minimize_scalar(
        lambda x: abs(1.0 + scalar(x)),
        bounds=(lo, hi),
        method="bounded",
        options={"xatol": 1e-10 * w[i]},
    )
    sm, wsm = (float(res.fun), float(res.x)) if res.fun < dist[i] else (float(dist[i]), w[i])
    to_hz = 1.0 / (2.0 * math.pi)
    return LoopMargins(
        crossovers_hz=tuple(float(x) * to_hz for x in wgc),
        phase_margins_deg=tuple(pms),
        phase_crossovers_hz=tuple(float(x) * to_hz for x in wpc),
        phase_crossover_gains=tuple(float(g) for g in gains),
        modulus_margin=sm,
        modulus_margin_hz=wsm * to_hz,
    )


@dataclass(frozen=True)
class PidDesign:
    """Result of :func:`design_pid`.

    Attributes
    ----------
    kp, integrator_hz, lead_zero_hz, lead_pole_hz, rolloff_hz, rolloff_zeta : float
        Controller parameters (see :func:`controller_tf`).
    lead_phase_deg : float
        Phase lead of the lead network at its centre.
    target_crossover_hz : float
        Requested crossover.
    crossover_hz : float
        Achieved gain crossover nearest to the target.
    margins : LoopMargins
        Margins of ``L = C P e^{-s delay}`` by direct evaluation.
    closed_loop_stable : bool
        All closed-loop poles in the open left half plane (delay by a
        4th-order Pade approximant).
    delay_s : float
        Loop delay the design accounted for.
    controller : control.TransferFunction
        ``C(s)``.
    loop : control.TransferFunction or control.StateSpace
        ``C(s) P(s)`` (without the delay).
    """

    kp: float
    integrator_hz: float
    lead_zero_hz: float
    lead_pole_hz: float
    rolloff_hz: float
    rolloff_zeta: float
    lead_phase_deg: float
    target_crossover_hz: float
    crossover_hz: float
    margins: LoopMargins
    closed_loop_stable: bool
    delay_s: float
    controller: control.TransferFunction
    loop: Any

    @property
    def phase_margin_deg(self) -> float:
        """Phase margin (smallest magnitude over the crossovers), degrees."""
        return self.margins.phase_margin_deg

    @property
    def gain_margin(self) -> float:
        """Upper gain margin, linear (``inf`` if none)."""
        return self.margins.gain_margin

    @property
    def gain_margin_db(self) -> float:
        """Upper gain margin in dB."""
        gm = self.margins.gain_margin
        return math.inf if math.isinf(gm) else 20.0 * math.log10(gm)

    @property
    def modulus_margin(self) -> float:
        """Modulus margin ``1/Ms = min |1 + L|``."""
        return self.margins.modulus_margin

    def to_params(self, *, setpoint_filter_ratio: float = 0.5, **overrides: Any) -> dict[str, Any]:
        """Parameters for :class:`PidController` (see :mod:`~flexhinge_control.pid_params`).

        Parameters
        ----------
        setpoint_filter_ratio : float, optional
            Setpoint prefilter corner as a fraction of the crossover
            (default 0.5).
        **overrides
            Further parameters (e.g. ``output_min``, ``output_max``).

        Returns
        -------
        dict
            Request for :func:`flexhinge_control.pid_params.validate`.
        """
        params: dict[str, Any] = {
            "kp": self.kp,
            "integrator_hz": self.integrator_hz,
            "lead_zero_hz": self.lead_zero_hz,
            "lead_pole_hz": self.lead_pole_hz,
            "rolloff_hz": self.rolloff_hz,
            "rolloff_zeta": self.rolloff_zeta,
            "setpoint_filter_hz": setpoint_filter_ratio * self.crossover_hz,
        }
        params.update(overrides)
        return params


def design_pid(
    plant: control.LTI,
    crossover_hz: float,
    *,
    integrator_ratio: float = 0.1,
    phase_margin_deg: float = 35.0,
    lead_phase_deg: float | None = None,
    rolloff_ratio: float = 6.0,
    rolloff_zeta: float = 0.7,
    delay_s: float = 0.0,
    max_lead_deg: float = 75.0,
) -> PidDesign:
    """Design a stage-holder PID by loop shaping.

    Parameters
    ----------
    plant : control.LTI
        Continuous SISO plant from the command to the measurement (e.g.
        ``M -> theta``, ``F -> z2``).
    crossover_hz : float
        Target gain crossover.
    integrator_ratio : float, optional
        Integrator corner as a fraction of the crossover (default 0.1).
    phase_margin_deg : float, optional
        Target phase margin; the lead is sized to reach it at the crossover
        (default 35 deg).  Ignored if ``lead_phase_deg`` is given.
    lead_phase_deg : float, optional
        Fixed lead phase instead (``fp/fz = (1 + sin phi) / (1 - sin phi)``).
    rolloff_ratio : float, optional
        Roll-off frequency as a multiple of the crossover (default 6).
    rolloff_zeta : float, optional
        Roll-off damping (default 0.7).
    delay_s : float, optional
        Loop delay to account for (e.g. ``1.5 / fs``: one sample of
        computation delay plus half a sample for the ZOH).
    max_lead_deg : float, optional
        Largest lead allowed (default 75 deg); above it the design fails.

    Returns
    -------
    PidDesign
        Controller, achieved crossover, margins, closed-loop stability.  The
        design does not raise on an unstable loop (e.g. a plant with strong
        non-collocated modes near the crossover): check
        :attr:`PidDesign.closed_loop_stable` and the margins before use.

    Raises
    ------
    ValueError
        If the plant is not continuous SISO, or the target phase margin
        needs more lead than ``max_lead_deg``.
    """
    if not plant.issiso() or not plant.isctime():
        raise ValueError("plant must be a continuous SISO system")
    if not crossover_hz > 0:
        raise ValueError("crossover_hz must be > 0")
    wc = 2.0 * math.pi * crossover_hz
    wi = integrator_ratio * wc
    wr = rolloff_ratio * wc

    def plant_resp(w: np.ndarray) -> np.ndarray:
        return _siso_response(plant, w) * np.exp(-1j * w * delay_s)

    p_wc = complex(plant_resp(np.array([wc]))[0])
    base = _controller_response(np.array([wc]), 1.0, wi, wc, wc, wr, rolloff_zeta)[0] * p_wc
    if lead_phase_deg is None:
        pm0 = float(np.remainder(np.angle(base, deg=True), 360.0) - 180.0)
        lead_phase_deg = max(0.0, phase_margin_deg - pm0)
    if not 0.0 <= lead_phase_deg <= max_lead_deg:
        raise ValueError(
            f"the design needs {lead_phase_deg:.1f} deg of lead at {crossover_hz:g} Hz, more "
            f"than max_lead_deg = {max_lead_deg:g}; lower the crossover or the phase margin"
        )
    sphi = math.sin(math.radians(lead_phase_deg))
    alpha = (1.0 + sphi) / (1.0 - sphi)
    wz, wp = wc / math.sqrt(alpha), wc * math.sqrt(alpha)
    unit = _controller_response(np.array([wc]), 1.0, wi, wz, wp, wr, rolloff_zeta)[0] * p_wc
    kp = float(1.0 / abs(unit))

    def loop_resp(w: np.ndarray) -> np.ndarray:
        return _controller_response(w, kp, wi, wz, wp, wr, rolloff_zeta) * plant_resp(w)

    margins = loop_margins(loop_resp, crossover_hz / 1000.0, crossover_hz * 1000.0)
    achieved = min(margins.crossovers_hz, key=lambda f: abs(f - crossover_hz), default=math.nan)
    to_hz = 1.0 / (2.0 * math.pi)
    ctrl = controller_tf(kp, wi * to_hz, wz * to_hz, wp * to_hz, wr * to_hz, rolloff_zeta)
    loop = ctrl * plant
    closed = loop
    if delay_s > 0:
        num, den = control.pade(delay_s, 4)
        closed = loop * control.tf(num, den)
    poles = control.poles(control.feedback(closed, 1))
    return PidDesign(
        kp=kp,
        integrator_hz=wi * to_hz,
        lead_zero_hz=wz * to_hz,
        lead_pole_hz=wp * to_hz,
        rolloff_hz=wr * to_hz,
        rolloff_zeta=rolloff_zeta,
        lead_phase_deg=lead_phase_deg,
        target_crossover_hz=crossover_hz,
        crossover_hz=achieved,
        margins=margins,
        closed_loop_stable=bool(np.all(np.real(poles) < 0.0)),
        delay_s=delay_s,
        controller=ctrl,
        loop=loop,
    )
