"""Frequency responses of the zero-order-hold sampled rig, one mode and one actuator at a time.

An identification bag measures the rig as sampled (2 kHz, inputs held over each sample).  The
sampled rig latches ``y[k] = C x[k+1] + D u[k]`` at the end of step ``k``
(:mod:`flexhinge_plant.sampled_rig`), and the FRF estimate pairs the input applied over step
``k`` with that sample, so the measured response is ``H(z) = z C (z I - Ad)^-1 Bd + D`` at
``z = exp(j w T)``, with ``Ad, Bd`` the zero-order-hold discretisation of the continuous plant
(one sample ahead of :func:`flexhinge_tuning.verification.simulate.sampled_response`, which
leaves out the ``z``: a measured F -> z1 leads it by 0.5 ms, 10.6 deg at 60 Hz, on a bag of the
rig).  The fit is linear in the modal residues once the poles and the actuator delay are
fixed, so it needs the sampled response of each piece on its own: one mode behind one actuator
channel, and the actuator channel alone (for the feed-through).
"""

from __future__ import annotations

import math

import numpy as np

from flexhinge_plant.actuators import channel_state_space
from flexhinge_plant.calibration import ActuatorChannel
from flexhinge_plant.discretise import zoh

__all__ = ["actuator_channel", "sampled_mode_response", "sampled_response"]

PADE_ORDER = 2
"""Order of the Pade approximation of a fitted actuator delay (as in the shipped files)."""


def actuator_channel(input_name: str, delay_s: float) -> ActuatorChannel:
    """The fitted form of an actuator channel: a pure delay (Pade), no low-pass.

    Below a fraction of its corner a low-pass is a delay of ``1 / (2 pi f_c)`` to first order,
    and an identification band cannot tell the two apart, so one delay per input is fitted.
    """
    return ActuatorChannel(input_name, delay_s=float(max(delay_s, 0.0)), pade_order=PADE_ORDER)


def sampled_response(
    a: np.ndarray,
    b: np.ndarray,
    c: np.ndarray,
    d: float,
    freq_hz: np.ndarray,
    sample_rate_hz: float,
) -> np.ndarray:
    """``z C (zI - Ad)^-1 Bd + D`` of a single-input single-output system at ``freq_hz``.

    Evaluated through the eigen-decomposition of ``Ad`` (small systems with distinct poles).
    """
    z = np.exp(2j * math.pi * np.asarray(freq_hz, dtype=float) / sample_rate_hz)
    if a.shape[0] == 0:
        return np.full(z.shape, complex(d))
    ad, bd = zoh(a, b, 1.0 / sample_rate_hz)
    lam, vec = np.linalg.eig(ad)
    left = (c @ vec).ravel()
    right = np.linalg.solve(vec, bd).ravel()
    return z * ((left * right) @ (1.0 / (z[None, :] - lam[:, None]))) + d


def sampled_mode_response(
    frequency_hz: float,
    damping: float,
    channel: ActuatorChannel,
    freq_hz: np.ndarray,
    sample_rate_hz: float,
) -> np.ndarray:
    """Sampled response of ``1 / (s^2 + 2 zeta w s + w^2)`` behind an actuator channel."""
    w = 2 * math.pi * frequency_hz
    aa, ba, ca, da = channel_state_space(channel)
    na = aa.shape[0]
    a = np.zeros((2 + na, 2 + na))
    a[0, 1] = w  # q scaled by w: states (w q, q'), as in the modal model
    a[1, 0] = -w
    a[1, 1] = -2.0 * damping * w
    a[1, 2:] = ca[0]
    a[2:, 2:] = aa
    b = np.zeros((2 + na, 1))
    b[1, 0] = da[0, 0]
    b[2:, 0] = ba[:, 0]
    c = np.zeros((1, 2 + na))
    c[0, 0] = 1.0 / w
    return sampled_response(a, b, c, 0.0, freq_hz, sample_rate_hz)


def sampled_channel_response(
    channel: ActuatorChannel, freq_hz: np.ndarray, sample_rate_hz: float
) -> np.ndarray:
    """Sampled response of the actuator channel alone (what a feed-through term sees)."""
    aa, ba, ca, da = channel_state_space(channel)
    return sampled_response(aa, ba, ca, float(da[0, 0]), freq_hz, sample_rate_hz)
