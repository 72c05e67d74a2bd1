"""Runtime damper for one leafspring.

:class:`Damper` turns piezo sensor voltages into actuator voltages, one
sample at a time, with the law and parameters of a validated
:class:`~flexhinge_control.damper_params.DamperSettings`:

* the law is a discrete second-order section (Tustin with pre-warping at
  ``omega_c``, see :mod:`flexhinge_control.resonant`), run in transposed
  direct form II, a state-space form with ``x = (z0, z1)``; the feedback
  sign is folded in, so ``u = C_signed y`` (PPF ``+C``, RFC ``-C``);
* the output is clipped to ``[output_min_v, output_max_v]`` (piezo
  amplifier range); :attr:`Damper.clipped` flags the last sample and
  :attr:`Damper.clip_count` counts them.  The filter is open loop (no
  integrator), so clipping needs no anti-windup: its state is unaffected;
* :meth:`Damper.configure` applies a complete new parameter set atomically
  (under a lock, between two :meth:`Damper.step` calls) and bumplessly.

Bumpless method: warm start plus crossfade.  The damper keeps the last
``history_s`` seconds of its input.  On a change, the new section's state
is computed by replaying that history through it (``scipy.signal.lfilter``,
tens of microseconds), so the new law starts in the state it would have
had if it had been running all along: no start-up transient, and no
lingering ring-down after the change (as there would be with a state chosen
only to match the old output and its rate).  The output then crossfades
from the old law (which keeps running) to the new one with a raised-cosine
weight over ``transition_s`` (default 20 ms): the extra sample-to-sample
change is at most ``(pi / 2) |y_new - y_old| / N`` for ``N`` samples, and the
output and its slope are continuous at both ends of the window.  A change
during a crossfade starts another one from the current blend (the blend
keeps running until the newest weight reaches 1).  ``off`` is a section
with zero output, so switching to and from ``off`` fades the same way.
Changes of the output limits alone apply at once, with no crossfade: they
protect the hardware.

The hot :meth:`Damper.step` path uses plain floats only (one history write
into a preallocated array); python-control is never used at run time.
"""

from __future__ import annotations

import math
import threading

import numpy as np
import scipy.signal

from flexhinge_control.damper_params import DamperSettings
from flexhinge_control.resonant import SecondOrderSection, SectionCascade, discretise

__all__ = ["Damper", "section_for"]


def section_for(settings: DamperSettings) -> SecondOrderSection | SectionCascade:
    """Return the discrete section that runs for ``settings``.

    Parameters
    ----------
    settings : DamperSettings
        Validated settings.

    Returns
    -------
    SecondOrderSection or SectionCascade
        Signed (``u = section * y``) Tustin pre-warped section (a cascade of
        two for ``rfc_lp``); a zero section for law ``off``.
    """
    gain, zeta_c, omega_c_hz = settings.effective_parameters()
    return discretise(
        settings.law,
        gain,
        zeta_c,
        omega_c_hz,
        settings.sample_rate_hz,
        omega_lp_hz=settings.effective_omega_lp_hz,
    )


def _stages(section: SecondOrderSection | SectionCascade) -> tuple[SecondOrderSection, ...]:
    """The second-order sections a law runs as, in signal order."""
    return section.sections if isinstance(section, SectionCascade) else (section,)


class _Stage:
    """A further second-order section of a cascade (transposed direct form II)."""

    __slots__ = ("b0", "b1", "b2", "a1", "a2", "z0", "z1")

    def __init__(self, section: SecondOrderSection) -> None:
        self.b0, self.b1, self.b2 = section.b
        _, self.a1, self.a2 = section.a
        self.z0 = 0.0
        self.z1 = 0.0

    def step(self, u: float) -> float:
        y = self.b0 * u + self.z0
        self.z0 = self.b1 * u - self.a1 * y + self.z1
        self.z1 = self.b2 * u - self.a2 * y
        return y


class _Layer:
    """One running section and its fade-in weight schedule."""

    __slots__ = (
        "b0",
        "b1",
        "b2",
        "a1",
        "a2",
        "z0",
        "z1",
        "zero",
        "ramp",
        "n",
        "section",
        "rest",
    )

    def __init__(self, section: SecondOrderSection | SectionCascade, ramp: list[float]) -> None:
        self.section = section
        first, *others = _stages(section)
        self.b0, self.b1, self.b2 = first.b
        _, self.a1, self.a2 = first.a
        self.rest = [_Stage(sec) for sec in others]  # empty for PPF / RFC
        self.zero = section.is_zero
        self.z0 = 0.0
        self.z1 = 0.0
        self.ramp = ramp  # weights for the samples after the switch; [] = already full
        self.n = 0

    def step(self, u: float) -> float:
        """Advance one sample (transposed direct form II)."""
        if self.zero:
            return 0.0
        y = self.b0 * u + self.z0
        self.z0 = self.b1 * u - self.a1 * y + self.z1
        self.z1 = self.b2 * u - self.a2 * y
        for stage in self.rest:
            y = stage.step(y)
        return y

    def warm_start(self, history: np.ndarray) -> None:
        """Set the states to those after running through ``history`` from rest."""
        x = history
        states = [self, *self.rest]
        for stage, sec in zip(states, _stages(self.section), strict=True):
            x, zf = scipy.signal.lfilter(sec.b, sec.a, x, zi=np.zeros(2))
            stage.z0, stage.z1 = float(zf[0]), float(zf[1])

    def weight(self) -> float:
        """Return the current fade-in weight and advance the schedule."""
        if self.n >= len(self.ramp):
            return 1.0
        w = self.ramp[self.n]
        self.n += 1
        return w


class Damper:
    """A runtime PPF/RFC/off damper for one leafspring.

    Parameters
    ----------
    settings : DamperSettings
        Initial validated settings (see
        :func:`flexhinge_control.damper_params.validate`).
    history_s : float, optional
        Length of the input history kept for warm starts, in seconds
        (default 2 s: the replayed start-up transient has decayed by
        ``exp(-zeta_c wc history_s)``, below 1e-3 for ``zeta_c wc > 3.5
        rad/s``, e.g. ``zeta_c = 0.12`` at 5 Hz or ``0.01`` at 56 Hz).

    Notes
    -----
    Call :meth:`step` once per sample with the sensor voltage; it returns the
    actuator voltage for the same step (the plant applies its own
    computation delay).  A non-finite input sample is replaced by the last
    finite one and counted in :attr:`nonfinite_count`, so one corrupted
    sample cannot poison the filter state.
    """

    def __init__(self, settings: DamperSettings, *, history_s: float = 2.0) -> None:
        if not isinstance(settings, DamperSettings):
            raise TypeError("settings must be a DamperSettings (use damper_params.validate)")
        if not history_s > 0:
            raise ValueError("history_s must be > 0")
        self._lock = threading.Lock()
        self._fs = settings.sample_rate_hz
        self._hist = np.zeros(max(8, int(math.ceil(history_s * self._fs))))
        self._settings = settings
        self._layers = [_Layer(section_for(settings), [])]
        self._lo = settings.output_min_v
        self._hi = settings.output_max_v
        self.reset()

    # -- state -----------------------------------------------------------------
    @property
    def settings(self) -> DamperSettings:
        """The settings currently applied."""
        return self._settings

    @property
    def sample_rate_hz(self) -> float:
        """Sample rate in Hz (fixed for the life of the damper)."""
        return self._fs

    @property
    def clipped(self) -> bool:
        """Whether the last output was clipped to the output limits."""
        return self._clipped

    @property
    def clip_count(self) -> int:
        """Number of clipped samples since construction or :meth:`reset`."""
        return self._clip_count

    @property
    def nonfinite_count(self) -> int:
        """Number of non-finite input samples replaced since the last reset."""
        return self._nonfinite_count

    @property
    def in_transition(self) -> bool:
        """Whether a bumpless crossfade is in progress."""
        return len(self._layers) > 1

    @property
    def last_output_v(self) -> float:
        """The last actuator voltage returned by :meth:`step`."""
        return self._last_output

    # -- run -------------------------------------------------------------------
    def step(self, v_sensor_v: float) -> float:
        """Process one sensor sample.

        Parameters
        ----------
        v_sensor_v : float
            Piezo sensor voltage (V1b or V2b), V.

        Returns
        -------
        float
            Actuator voltage (V1a or V2a), V, clipped to the output limits.
        """
        with self._lock:
            u = float(v_sensor_v)
            if not math.isfinite(u):
                self._nonfinite_count += 1
                u = self._last_input
            self._last_input = u
            pos = self._hpos
            self._hist[pos] = u
            pos += 1
            self._hpos = 0 if pos == self._hist.size else pos
            self._hcount += 1

            layers = self._layers
            if len(layers) == 1:
                y = layers[0].step(u)
            else:
                y = layers[0].step(u)
                last_full = 0
                for i in range(1, len(layers)):
                    layer = layers[i]
                    w = layer.weight()
                    y = (1.0 - w) * y + w * layer.step(u)
                    if w >= 1.0:
                        last_full = i
                if last_full:
                    del layers[:last_full]

            if y > self._hi:
                y = self._hi
                self._clipped = True
                self._clip_count += 1
            elif y < self._lo:
                y = self._lo
                self._clipped = True
                self._clip_count += 1
            else:
                self._clipped = False
            self._last_output = y
            return y

    def configure(self, new_settings: DamperSettings) -> None:
        """Apply a complete new parameter set, atomically and bumplessly.

        Parameters
        ----------
        new_settings : DamperSettings
            Validated settings for the same sample rate.

        Raises
        ------
        TypeError
            If ``new_settings`` is not a :class:`DamperSettings`.
        ValueError
            If it was validated for another sample rate.
        """
        if not isinstance(new_settings, DamperSettings):
            raise TypeError("new_settings must be a DamperSettings (use damper_params.merge)")
        if new_settings.sample_rate_hz != self._fs:
            raise ValueError(
                f"settings are for {new_settings.sample_rate_hz:g} Hz, the damper runs at "
                f"{self._fs:g} Hz; build a new Damper to change the sample rate"
            )
        section = section_for(new_settings)  # may be computed outside the lock
        n_fade = int(round(new_settings.transition_s * self._fs))
        ramp = [0.5 - 0.5 * math.cos(math.pi * k / n_fade) for k in range(1, n_fade + 1)]
        with self._lock:
            same_law = self._layers[-1].section == section
            if not same_law:
                layer = _Layer(section, ramp)
                if not layer.zero:
                    count = min(self._hcount, self._hist.size)
                    if count:
                        pos = self._hpos
                        hist = np.concatenate((self._hist[pos:], self._hist[:pos]))[-count:]
                        layer.warm_start(hist)
                if ramp:
                    self._layers.append(layer)
                else:
                    self._layers = [layer]
            self._settings = new_settings
            self._lo = new_settings.output_min_v
            self._hi = new_settings.output_max_v

    def reset(self) -> None:
        """Clear filter states, input history, any crossfade and the counters.

        The settings stay as they are.
        """
        with self._lock:
            last = self._layers[-1]
            self._layers = [_Layer(last.section, [])]
            self._hist[:] = 0.0
            self._hpos = 0
            self._hcount = 0
            self._last_input = 0.0
            self._last_output = 0.0
            self._clipped = False
            self._clip_count = 0
            self._nonfinite_count = 0
