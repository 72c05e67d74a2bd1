"""PID stage holders: the runtime controller (discrete, per sample).

See :mod:`flexhinge_control.pid` for the method; the design it runs comes
from :mod:`flexhinge_control.pid_design` through
:mod:`flexhinge_control.pid_params`.
"""

from __future__ import annotations

import math
import threading
from dataclasses import dataclass
from typing import Any

import control
import numpy as np
import scipy.signal

from flexhinge_control.pid_params import PidSettings

__all__ = ["PidController", "discretise_pid"]


@dataclass(frozen=True)
class _Discrete:
    """Discrete coefficients of a :class:`PidSettings` (internal)."""

    b: tuple[float, float, float, float]  # kp Lead LowPass, Tustin pre-warped, DF2T
    a: tuple[float, float, float, float]
    ci: float  # integrator: (wi / k) (z + 1) / (z - 1)
    rho: float  # back-calculation gain per sample
    pf: tuple[float, float, float, float, float, float] | None  # ZOH prefilter a11..b2
    rate_step: float  # max setpoint change per sample (inf = unlimited)


def discretise_pid(settings: PidSettings) -> dict[str, Any]:
    """Discrete coefficients the runtime controller uses (for inspection and tests).

    Parameters
    ----------
    settings : PidSettings
        Validated settings.

    Returns
    -------
    dict
        ``b``, ``a`` (the non-integrating part ``kp Lead LowPass`` as a
        third-order ``b(z^-1)/a(z^-1)``), ``ci`` (integrator coefficient),
        ``k`` (bilinear constant ``w0 / tan(w0 T / 2)``), ``rho``,
        ``prefilter`` (ZOH ``(Ad, Bd)`` or ``None``).
    """
    d, k = _discretise(settings)
    pf = None
    if d.pf is not None:
        a11, a12, a21, a22, b1, b2 = d.pf
        pf = (np.array([[a11, a12], [a21, a22]]), np.array([b1, b2]))
    return {"b": d.b, "a": d.a, "ci": d.ci, "k": k, "rho": d.rho, "prefilter": pf}


def _discretise(s: PidSettings) -> tuple[_Discrete, float]:
    """Compute the runtime coefficients for settings ``s``."""
    dt = 1.0 / s.sample_rate_hz
    w0 = 2.0 * math.pi * s.prewarp_hz
    k = w0 / math.tan(w0 * dt / 2.0)
    wi, wz, wp, wr = (
        2.0 * math.pi * f for f in (s.integrator_hz, s.lead_zero_hz, s.lead_pole_hz, s.rolloff_hz)
    )
    zr = s.rolloff_zeta
    # kp (1 + s/wz) / (1 + s/wp) * wr^2 / (s^2 + 2 zr wr s + wr^2), Tustin pre-warped at w0
    lead_rolloff = (
        s.kp
        * control.tf([1.0 / wz, 1.0], [1.0 / wp, 1.0])
        * control.tf([wr * wr], [1.0, 2.0 * zr * wr, wr * wr])
    )
    sampled = control.sample_system(lead_rolloff, dt, "tustin", prewarp_frequency=w0)
    bz = np.ravel(sampled.num[0][0])
    az = np.ravel(sampled.den[0][0])
    bz = np.concatenate([np.zeros(4 - bz.size), bz])
    b = tuple(float(x) for x in bz / az[0])
    a = tuple(float(x) for x in az / az[0])
    ci = wi / k
    tt = s.effective_antiwindup_time_s
    rho = 1.0 - math.exp(-dt / tt)
    pf = None
    if s.setpoint_filter_hz > 0.0:
        wf = 2.0 * math.pi * s.setpoint_filter_hz
        ac = np.array([[0.0, 1.0], [-wf * wf, -2.0 * wf]])
        bc = np.array([[0.0], [wf * wf]])
        ad, bd, *_ = scipy.signal.cont2discrete(
            (ac, bc, np.eye(2), np.zeros((2, 1))), dt, method="zoh"
        )
        em = np.hstack([ad, bd])
        pf = (
            float(em[0, 0]),
            float(em[0, 1]),
            float(em[1, 0]),
            float(em[1, 1]),
            float(em[0, 2]),
            float(em[1, 2]),
        )
    rate = s.setpoint_rate_limit_per_s
    rate_step = rate * dt if rate > 0.0 else math.inf
    return _Discrete(b, a, ci, rho, pf, rate_step), k  # type: ignore[arg-type]


class PidController:
    """Discrete PID stage holder (2-DOF, anti-windup, bumpless changes).

    Parameters
    ----------
    settings : PidSettings
        Validated settings (see :mod:`flexhinge_control.pid_params` and
        :meth:`PidDesign.to_params`).
    history_s : float, optional
        Error history kept for the warm start of a parameter change
        (default 0.5 s, i.e. > 30 time constants of the slowest
        non-integrating pole for a lead pole above 10 Hz).

    Notes
    -----
    Signal flow per sample::

        r -> rate limit -> prefilter F (ZOH, states r_f, dr_f/dt) -> r_f
        e = r_f - y
        v = kp Lead LowPass e   (Tustin, pre-warped at the crossover)
        u = v + integrator(v)   (Tustin, same pre-warping)
        command = clip(u);  integrator += rho (command - u)  (back-calculation)

    The feedback path (``y -> command``) is exactly the designed ``C``; the
    reference path adds ``F``, so a setpoint step starts with zero slope (no
    proportional or lead kick) and the loop's overshoot to setpoint changes
    is reduced.  The first :meth:`step` after construction or :meth:`reset`
    (without a measurement) starts the prefilter at the measurement, so the
    stage is taken from where it is to the setpoint smoothly.  A sample with a
    non-finite setpoint or measurement holds the last command and leaves the
    states untouched (counted in :attr:`nonfinite_count`).
    """

    def __init__(self, settings: PidSettings, *, history_s: float = 0.5) -> None:
        if not isinstance(settings, PidSettings):
            raise TypeError("settings must be a PidSettings (use pid_params.validate)")
        self._lock = threading.Lock()
        self._fs = settings.sample_rate_hz
        self._hist = np.zeros(max(8, int(math.ceil(history_s * self._fs))))
        self._apply_coefficients(settings)
        self.reset()

    def _apply_coefficients(self, settings: PidSettings) -> None:
        """Install the coefficients of ``settings`` (states untouched)."""
        d, _ = _discretise(settings)
        self._settings = settings
        self._d = d
        self._b0, self._b1, self._b2, self._b3 = d.b
        _, self._a1, self._a2, self._a3 = d.a
        self._ci = d.ci
        self._g0 = 1.0 + d.ci
        self._rho = d.rho
        self._pf = d.pf
        self._rate_step = d.rate_step
        self._lo = settings.output_min
        self._hi = settings.output_max

    # -- state -----------------------------------------------------------------
    @property
    def settings(self) -> PidSettings:
        """The settings currently applied."""
        return self._settings

    @property
    def saturated(self) -> bool:
        """Whether the last command was clipped."""
        return self._saturated

    @property
    def saturation_count(self) -> int:
        """Number of clipped samples since construction or :meth:`reset`."""
        return self._saturation_count

    @property
    def nonfinite_count(self) -> int:
        """Samples with a non-finite setpoint or measurement (command held, states frozen)."""
        return self._nonfinite_count

    @property
    def filtered_setpoint(self) -> float:
        """The conditioned setpoint ``r_f`` of the last step."""
        return self._rf

    @property
    def last_output(self) -> float:
        """The last command returned by :meth:`step`."""
        return self._last_output

    # -- run -------------------------------------------------------------------
    def reset(self, measurement: float | None = None, output: float = 0.0) -> None:
        """Clear the controller states.

        Parameters
        ----------
        measurement : float, optional
            Start the setpoint conditioning at this value.  By default the
            first :meth:`step` uses its measurement.
        output : float, optional
            Command the controller starts from (integrator preset), e.g. the
            command that currently holds the stage (default 0).
        """
        with self._lock:
            self._z0 = self._z1 = self._z2 = 0.0
            self._si = float(output)
            self._hist[:] = 0.0
            self._hpos = 0
            self._hcount = 0
            self._e_last = 0.0
            self._saturated = False
            self._saturation_count = 0
            self._nonfinite_count = 0
            self._last_output = float(output)
            self._started = measurement is not None
            start = 0.0 if measurement is None else float(measurement)
            self._rlim = self._rf = start
            self._rf_dot = 0.0

    def step(self, setpoint: float, measurement: float) -> float:
        """Compute the command for one sample.

        Parameters
        ----------
        setpoint : float
            Desired measurement (may change at any sample).
        measurement : float
            Measured stage position.

        Returns
        -------
        float
            Command, clipped to the output limits.
        """
        with self._lock:
            r = float(setpoint)
            y = float(measurement)
            if not (math.isfinite(r) and math.isfinite(y)):
                self._nonfinite_count += 1
                return self._last_output
            if not self._started:
                self._rlim = self._rf = y
                self._rf_dot = 0.0
                self._started = True
            # setpoint conditioning
            rs = self._rate_step
            dr = r - self._rlim
            if dr > rs:
                dr = rs
            elif dr < -rs:
                dr = -rs
            self._rlim += dr
            pf = self._pf
            if pf is None:
                self._rf = self._rlim
                self._rf_dot = 0.0
            else:
                a11, a12, a21, a22, b1, b2 = pf
                p, v, rl = self._rf, self._rf_dot, self._rlim
                self._rf = a11 * p + a12 * v + b1 * rl
                self._rf_dot = a21 * p + a22 * v + b2 * rl
            e = self._rf - y
            # error history for warm starts
            pos = self._hpos
            self._hist[pos] = e
            pos += 1
            self._hpos = 0 if pos == self._hist.size else pos
            self._hcount += 1
            self._e_last = e
            # kp Lead LowPass (DF2T), then integrator with back-calculation
            v = self._b0 * e + self._z0
            self._z0 = self._b1 * e - self._a1 * v + self._z1
            self._z1 = self._b2 * e - self._a2 * v + self._z2
            self._z2 = self._b3 * e - self._a3 * v
            u = self._g0 * v + self._si
            if u > self._hi:
                cmd = self._hi
            elif u < self._lo:
                cmd = self._lo
            else:
                cmd = u
            sat = cmd != u
            self._saturated = sat
            if sat:
                self._saturation_count += 1
            self._si += 2.0 * self._ci * v + self._rho * (cmd - u)
            self._last_output = cmd
            return cmd

    def configure(self, new_settings: PidSettings) -> None:
        """Apply a complete new parameter set, atomically and bumplessly.

        The new lead/roll-off state is warm-started by replaying the error
        history, and the integrator is re-initialised so that the command
        the new controller would give for the last error equals the old
        controller's; the conditioned setpoint ``(r_f, dr_f/dt)`` carries
        over unchanged (with a setpoint that is moving, a new prefilter corner
        then approaches its own lag with its own time constant: the reference
        stays continuous).  Disabling the prefilter (``setpoint_filter_hz =
        0``) makes the reference the raw (rate-limited) setpoint at once.

        Parameters
        ----------
        new_settings : PidSettings
            Validated settings for the same sample rate.

        Raises
        ------
        TypeError
            If ``new_settings`` is not a :class:`PidSettings`.
        ValueError
            If it was validated for another sample rate.
        """
        if not isinstance(new_settings, PidSettings):
            raise TypeError("new_settings must be a PidSettings (use pid_params.merge)")
        if new_settings.sample_rate_hz != self._fs:
            raise ValueError(
                f"settings are for {new_settings.sample_rate_hz:g} Hz, the controller runs at "
                f"{self._fs:g} Hz"
            )
        with self._lock:
            e = self._e_last
            u_old = self._g0 * (self._b0 * e + self._z0) + self._si
            old_b = (self._b0, self._b1, self._b2, self._b3)
            old_a = (1.0, self._a1, self._a2, self._a3)
            self._apply_coefficients(new_settings)
            if (self._b0, self._b1, self._b2, self._b3) != old_b or (
                1.0,
                self._a1,
                self._a2,
                self._a3,
            ) != old_a:
                count = min(self._hcount, self._hist.size)
                zf = np.zeros(3)
                if count:
                    pos = self._hpos
                    hist = np.concatenate((self._hist[pos:], self._hist[:pos]))[-count:]
                    _, zf = scipy.signal.lfilter(self._d.b, self._d.a, hist, zi=np.zeros(3))
                self._z0, self._z1, self._z2 = (float(x) for x in zf)
            self._si = u_old - self._g0 * (self._b0 * e + self._z0)
            if self._pf is None:
                self._rf = self._rlim
                self._rf_dot = 0.0
