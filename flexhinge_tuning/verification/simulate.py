"""Simulated identification records (ZOH-sampled model), for tests, benchmarks and examples.

Pure numpy: the model frozen at one deflection, discretised exactly for a zero-order-hold input
(:func:`flexhinge_plant.discretise.zoh`), driven by an excitation on one input, with white
measurement noise.  :func:`sampled_response` is the exact frequency response of that sampled
system, the reference an H1 estimate from such a record converges to.
"""

from __future__ import annotations

import math

import control
import numpy as np

from flexhinge_plant.discretise import zoh
from flexhinge_tuning.errors import TuningInputError
from flexhinge_tuning.frf import INPUT_NAMES, OUTPUT_NAMES

__all__ = ["model_frd", "sampled_response", "simulate_record"]


def simulate_record(
    model,
    deflection_deg: float,
    input_name: str,
    signal: np.ndarray,
    sample_rate_hz: float,
    *,
    noise_std: np.ndarray | float = 0.0,
    seed: int = 0,
    steady_state_period: int | None = None,
) -> np.ndarray:
    """Simulate the sampled plant with ``signal`` on one input, the others zero.

    Parameters
    ----------
    model : PlantModel
        The plant model.
    deflection_deg : float
        Deflection (frozen).
    input_name : str
        ``'M'``, ``'F'``, ``'V1a'`` or ``'V2a'``.
    signal : numpy.ndarray
        (n,) input samples (held over each sample period).
    sample_rate_hz : float
        Sample rate.
    noise_std : float or array_like
        White noise added to each of the five outputs (scalar or (5,)).
    seed : int
        Noise seed.
    steady_state_period : int, optional
        Start in the periodic steady state of a ``signal`` with this period (samples): the
        initial state solves ``x0 = Phi^P x0 + (state after one period from rest)``.  Without
        it the record starts from rest, and the lightly damped 0.8 Hz / 8.5 Hz modes (time
        constants ~40 s / ~4 s with the holders open, as here) leave a transient.

    Returns
    -------
    numpy.ndarray
        (n, 5) outputs ``theta, z1, z2, V1b, V2b`` at the sample instants.
    """
    if input_name not in INPUT_NAMES:
        raise TuningInputError(f"input must be one of {INPUT_NAMES}, got {input_name!r}")
    a, b, c, d = model.matrices(deflection_deg)
    j = INPUT_NAMES.index(input_name)
    ad, bd = zoh(a, b[:, [j]], 1.0 / sample_rate_hz)
    u = np.asarray(signal, dtype=float)
    n = u.size
    # x[k] for all k: block recursion in chunks to keep it vectorised-ish
    x = np.zeros(a.shape[0])
    xs = np.empty((n, a.shape[0]))
    bv = bd[:, 0]
    if steady_state_period:
        p = int(steady_state_period)
        if p > n:
            raise TuningInputError(f"steady_state_period {p} exceeds the signal ({n} samples)")
        xp = np.zeros(a.shape[0])
        for k in range(p):
            xp = ad @ xp + bv * u[k]
        x = np.linalg.solve(np.eye(a.shape[0]) - np.linalg.matrix_power(ad, p), xp)
    for k in range(n):
        xs[k] = x
        x = ad @ x + bv * u[k]
    y = xs @ c.T + np.outer(u, d[:, j])
    noise = np.broadcast_to(np.asarray(noise_std, dtype=float), (5,))
    if np.any(noise > 0):
        y = y + np.random.default_rng(seed).standard_normal(y.shape) * noise[None, :]
    return y


def sampled_response(
    model, deflection_deg: float, input_name: str, freq_hz: np.ndarray, sample_rate_hz: float
) -> np.ndarray:
    """Exact response (5, n) of the ZOH-sampled plant from one input, at ``freq_hz``."""
    a, b, c, d = model.matrices(deflection_deg)
    j = INPUT_NAMES.index(input_name)
    ad, bd = zoh(a, b[:, [j]], 1.0 / sample_rate_hz)
    f = np.atleast_1d(np.asarray(freq_hz, dtype=float))
    z = np.exp(2j * math.pi * f / sample_rate_hz)
    n = a.shape[0]
    out = np.empty((c.shape[0], f.size), dtype=complex)
    for k, zk in enumerate(z):
        out[:, k] = c @ np.linalg.solve(zk * np.eye(n) - ad, bd[:, 0]) + d[:, j]
    return out


def model_frd(
    model, deflection_deg: float, freq_hz: np.ndarray, *, sample_rate_hz: float | None = None
) -> control.FrequencyResponseData:
    """The model's 5x4 response as a named ``control.FrequencyResponseData``.

    With ``sample_rate_hz`` the response of the ZOH-sampled plant (what an identification on the
    sampled rig converges to), else the continuous one.
    """
    f = np.atleast_1d(np.asarray(freq_hz, dtype=float))
    if sample_rate_hz is None:
        data = model.frequency_response(deflection_deg, f)
    else:
        data = np.stack(
            [
                sampled_response(model, deflection_deg, name, f, sample_rate_hz)
                for name in INPUT_NAMES
            ],
            axis=1,
        )
    return control.frd(
        data,
        2 * math.pi * f,
        inputs=list(INPUT_NAMES),
        outputs=list(OUTPUT_NAMES),
        name=f"{model.name}_{deflection_deg:g}deg".replace(".", "p"),
    )
