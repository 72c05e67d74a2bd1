"""Plant protection: when the emulated rig trips, and why (pure Python and numpy, no rclpy).

Two kinds of trip, checked after every step:

- an output beyond its physical range (|theta|, |z1|, |z2|, |V1b|, |V2b| against the trip limits),
  or a non-finite output;
- a limit cycle against the limits: an actuator saturated, or a piezo sensor ADC over range, in a
  quarter or more of the samples of a sliding window (an unstable loop ends there, not in
  infinity).

`Protection` keeps the sliding window; the plant node asks it for a cause after each step and
trips on a non-empty one.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Protocol

import numpy as np

#: what the saturation window watches, in the order of the rig's flags
LIMITED = ("M", "F", "V1a", "V2a", "V1b ADC", "V2b ADC")


class Limits(Protocol):
    """Trip limits (`flexhinge_plant.plant_params.TripLimits`), true values in SI units."""

    theta_rad: float
    z1_m: float
    z2_m: float
    piezo_v: float
    saturation_window: int


def range_cause(y: np.ndarray, limits: Limits, step: int) -> str:
    """Why the true outputs ``y`` = [theta, z1, z2, V1b, V2b] trip the plant, or ``""``.

    Parameters
    ----------
    y : numpy.ndarray
        True outputs after the step.
    limits : Limits
        Trip limits.
    step : int
        Step number, named for a non-finite output.
    """
    theta, z1, z2, v1b, v2b = y.tolist()
    piezo = limits.piezo_v
    if (  # the usual case, cheaply (NaN fails every comparison)
        -limits.theta_rad <= theta <= limits.theta_rad
        and -limits.z1_m <= z1 <= limits.z1_m
        and -limits.z2_m <= z2 <= limits.z2_m
        and -piezo <= v1b <= piezo
        and -piezo <= v2b <= piezo
    ):
        return ""
    if not all(math.isfinite(v) for v in (theta, z1, z2, v1b, v2b)):
        return f"non-finite plant output at step {step}"
    for name, value, limit, unit in (
        ("theta", math.degrees(theta), math.degrees(limits.theta_rad), "deg"),
        ("z1", z1, limits.z1_m, "m"),
        ("z2", z2, limits.z2_m, "m"),
        ("V1b", v1b, piezo, "V"),
        ("V2b", v2b, piezo, "V"),
    ):
        if abs(value) > limit:
            return f"|{name}| = {abs(value):.4g} {unit} beyond the trip limit {limit:.4g} {unit}"
    return ""


class Protection:
    """The saturation trip's sliding window over the rig's limited-channel flags."""

    def __init__(self) -> None:
        self._ring = np.zeros((0, len(LIMITED)), dtype=bool)
        self._counts = np.zeros(len(LIMITED), dtype=np.int64)
        self._total = 0

    def saturation_cause(
        self, step: int, window: int, limited: bool, flags: Callable[[], np.ndarray]
    ) -> str:
        """Trip cause if a channel was at its limit in >= 1/4 of the last ``window`` samples.

        Parameters
        ----------
        step : int
            Step just taken (its slot in the ring).
        window : int
            Window length in samples; 0 disables the check.
        limited : bool
            Whether any channel was limited at this step (with nothing counted either, the
            check costs nothing).
        flags : callable
            Returns this step's flags in the order of `LIMITED` (called only when ``limited``
            or something is still counted).
        """
        if not window or (not limited and not self._total):
            return ""
        if self._ring.shape[0] != window:
            self._ring = np.zeros((window, len(LIMITED)), dtype=bool)
            self._counts[:] = 0
        slot = step % window
        new = flags()
        self._counts += new.astype(np.int64) - self._ring[slot]
        self._ring[slot] = new
        self._total = int(self._counts.sum())
        worst = int(np.argmax(self._counts))
        count = int(self._counts[worst])
        if 4 * count < window:
            return ""
        state = "saturated" if worst < 4 else "over range"
        return f"{LIMITED[worst]} {state} in {count} of the last {window} samples"

    def clear(self) -> None:
        """Start counting afresh (after a fault reset)."""
        self._ring[:] = False
        self._counts[:] = 0
        self._total = 0
