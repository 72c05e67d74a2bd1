"""Exact zero-order-hold discretisation and the fused plant step matrix.

For piecewise-constant inputs the ZOH discretisation is exact at the sample instants:
``expm([[A, B], [0, 0]] T) = [[Ad, Bd], [0, I]]``, computed by ``scipy.linalg.expm`` of that
augmented matrix (:func:`zoh_state_space` by ``control.sample_system``).  That is
``scipy.signal.cont2discrete(..., method="zoh")`` line for line, with the same matrices bit for
bit (``tests/test_plant_discretise.py`` checks it against scipy's).  It is called directly
because importing ``scipy.signal`` and python-control (the latter now imported only where a
``control.StateSpace`` is asked for) doubled the start-up of every plant process:
``python benchmarks/node_start.py`` measured 1.06 s against 2.22 s to import the plant node's
module.  The sampled rig discretises the model at every 0.05 deg grid angle it visits.  The
fused step matrix ``S = [[Ad, Bd], [C, D]]`` makes a plant step one matrix product: ``[x_next;
y] = S @ [x; u]``, where ``y = C x + D u`` is the output at the current sample (with the input
applied at it).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
import scipy.linalg

if TYPE_CHECKING:
    import control

__all__ = ["fused_step_matrix", "zoh", "zoh_fused", "zoh_state_space"]


def zoh(a: np.ndarray, b: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Discretise ``dx/dt = A x + B u`` exactly for inputs held constant over each sample.

    Parameters
    ----------
    a : numpy.ndarray
        (n, n) continuous-time state matrix.
    b : numpy.ndarray
        (n, m) continuous-time input matrix.
    dt : float
        Sample period in seconds (> 0).

    Returns
    -------
    tuple of numpy.ndarray
        ``Ad`` (n, n) and ``Bd`` (n, m) with ``x[k+1] = Ad x[k] + Bd u[k]``.

    Raises
    ------
    ValueError
        If ``dt`` is not positive or the shapes do not match.
    """
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    if not dt > 0:
        raise ValueError(f"sample period dt must be > 0, got {dt!r}")
    n = a.shape[0]
    if a.shape != (n, n) or b.ndim != 2 or b.shape[0] != n:
        raise ValueError(f"shapes A {a.shape} and B {b.shape} do not match")
    m = b.shape[1]
    augmented = np.vstack((np.hstack((a, b)), np.zeros((m, n + m))))
    ms = scipy.linalg.expm(dt * augmented)[:n, :]
    return np.ascontiguousarray(ms[:, :n]), np.ascontiguousarray(ms[:, n:])


def fused_step_matrix(ad: np.ndarray, bd: np.ndarray, c: np.ndarray, d: np.ndarray) -> np.ndarray:
    """Return ``S = [[Ad, Bd], [C, D]]`` so that ``[x_next; y] = S @ [x; u]``.

    Parameters
    ----------
    ad, bd, c, d : numpy.ndarray
        Discrete-time realisation, shapes (n, n), (n, m), (p, n), (p, m).

    Returns
    -------
    numpy.ndarray
        (n + p, n + m) C-contiguous float array.
    """
    return np.ascontiguousarray(np.block([[ad, bd], [c, d]]), dtype=float)


def zoh_fused(a: np.ndarray, b: np.ndarray, c: np.ndarray, d: np.ndarray, dt: float) -> np.ndarray:
    """ZOH-discretise a continuous realisation and return its fused step matrix.

    Parameters
    ----------
    a, b, c, d : numpy.ndarray
        Continuous-time realisation.
    dt : float
        Sample period in seconds.

    Returns
    -------
    numpy.ndarray
        The fused step matrix, see :func:`fused_step_matrix`.
    """
    ad, bd = zoh(a, b, dt)
    return fused_step_matrix(ad, bd, np.asarray(c, dtype=float), np.asarray(d, dtype=float))


def zoh_fused_end_sample(
    a: np.ndarray, b: np.ndarray, c: np.ndarray, d: np.ndarray, dt: float
) -> np.ndarray:
    """Fused step matrix whose output is sampled at the END of the step.

    ``[x_next; y_next] = S @ [x; u]`` with ``y_next = C x_next + D u``: the sensors latched at
    ``t_{k+1}``, just before the next command is applied (the feed-through sees the input held
    over the step).  This is what a sampled-data rig measures at the tick that ends a period.

    Parameters
    ----------
    a, b, c, d : numpy.ndarray
        Continuous-time realisation.
    dt : float
        Sample period in seconds.

    Returns
    -------
    numpy.ndarray
        ``[[Ad, Bd], [C Ad, C Bd + D]]``, C-contiguous.
    """
    ad, bd = zoh(a, b, dt)
    c = np.asarray(c, dtype=float)
    d = np.asarray(d, dtype=float)
    return fused_step_matrix(ad, bd, c @ ad, c @ bd + d)


def zoh_state_space(sys: control.StateSpace, dt: float) -> control.StateSpace:
    """ZOH-discretise a continuous ``control.StateSpace``, keeping its signal names.

    Parameters
    ----------
    sys : control.StateSpace
        Continuous-time system.
    dt : float
        Sample period in seconds.

    Returns
    -------
    control.StateSpace
        Discrete-time system with ``sys.dt == dt``.
    """
    import control

    return control.sample_system(sys, dt, method="zoh", name=f"{sys.name}_zoh")
