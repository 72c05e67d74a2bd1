"""Independent checks of the batch tuner (slow, straightforward routes; no rclpy).

* :func:`python_control_point` -- one grid point the way ``tools/calibrate_check.py`` does it:
  ``control.feedback`` of the model's own ``state_space`` with the two dampers (python-control
  realisations of the laws), poles, ``control.norm(.., 2)`` (reported as is: it returns ``inf`` for
  many of these loops), the H2 norm by scipy's Lyapunov solver on the balanced and on the raw
  realisation, and ``1/Ms`` of the leafspring-A loop from ``control.stability_margins`` on FRD
  data (``returnall=True``, smallest stability margin) and as a direct ``min |1 + L|``.
* :func:`h2_frequency_integral` -- ``sqrt(1/pi int_0^inf |H(jw)|^2 dw)`` on a grid that resolves
  every lightly damped pole (points spaced in units of the pole's half bandwidth).
* :func:`brute_force_search` -- a grid search with :func:`python_control_point` per point.

The laws are formulated here a second time, on purpose (:func:`law_tf`, python-control transfer
functions from the thesis' equations 1 and 2): this is the independent copy the tuner's law of
:mod:`flexhinge_control.resonant` is checked against, not a second definition to use.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Callable
from typing import Any

import control as ct
import numpy as np
import scipy.linalg
from scipy.integrate import trapezoid

from flexhinge_control.resonant import FEEDBACK_SIGN
from flexhinge_tuning.closed_loop import h2_lyapunov
from flexhinge_tuning.grid import Grid

__all__ = [
    "brute_force_search",
    "damper_block",
    "h2_frequency_integral",
    "law_tf",
    "python_control_closed_loop",
    "python_control_point",
]


def law_tf(
    law: str, gain: float, zeta: float, wc: float, omega_lp: float | None = None
) -> ct.TransferFunction:
    """Unsigned law as a python-control transfer function (``wc``, ``omega_lp`` in rad/s).

    The independent cross-check formulation of thesis eqs. 1 and 2 and of the roll-off of
    ``rfc_lp`` (a second-order low-pass of damping 0.3 at ``omega_lp``, written out here);
    the damper and the tuner use :mod:`flexhinge_control.resonant`.
    """
    num = [gain * wc**2] if law == "ppf" else [gain, 0.0, 0.0]
    tf = ct.tf(num, [1.0, 2 * zeta * wc, wc**2])
    if law == "rfc_lp":
        if omega_lp is None:
            raise ValueError("law 'rfc_lp' needs omega_lp")
        tf = tf * ct.tf([omega_lp**2], [1.0, 0.6 * omega_lp, omega_lp**2])
    return tf


def damper_block(c: ct.LTI) -> ct.StateSpace:
    """4x5 feedback block: V1b -> V1a and V2b -> V2a through identical controllers ``c``
    (continuous or discrete: the block has the sample time of ``c``)."""
    one = ct.ss(c)
    n = one.nstates
    a = np.kron(np.eye(2), one.A)
    b = np.zeros((2 * n, 5))
    cm = np.zeros((4, 2 * n))
    d = np.zeros((4, 5))
    for leg in range(2):
        b[leg * n : (leg + 1) * n, 3 + leg] = one.B[:, 0]
        cm[2 + leg, leg * n : (leg + 1) * n] = one.C[0]
        d[2 + leg, 3 + leg] = one.D[0, 0]
    return ct.ss(a, b, cm, d, one.dt)


def python_control_closed_loop(
    plant: ct.StateSpace,
    law: str,
    gain: float,
    zeta: float,
    wc: float,
    omega_lp: float | None = None,
) -> ct.StateSpace:
    """F -> z1 with both dampers closed, by ``control.feedback`` (positive for PPF)."""
    sign = int(FEEDBACK_SIGN[law])
    cl = ct.feedback(plant, damper_block(law_tf(law, gain, zeta, wc, omega_lp)), sign=sign)
    return ct.ss(cl.A, cl.B[:, [1]], cl.C[[1], :], cl.D[[1], [1]])


def python_control_point(
    plant: ct.StateSpace,
    law: str,
    gain: float,
    zeta: float,
    wc: float,
    *,
    freq_hz: np.ndarray | None = None,
    with_norm: bool = True,
    omega_lp: float | None = None,
) -> dict[str, Any]:
    """Evaluate one point the straightforward python-control way.

    Parameters
    ----------
    plant : control.StateSpace
        The 5x4 model (``model.state_space(deg)``).
    law, gain, zeta, wc : str, float
        Law and absolute parameters (``wc`` rad/s).
    freq_hz : numpy.ndarray, optional
        Grid for the leafspring-A loop's FRD (default 1 Hz - 200 kHz, 20,000 log points).
    with_norm : bool
        Also call ``control.norm(sys, 2)``.
    omega_lp : float, optional
        Roll-off corner of ``rfc_lp`` (rad/s; required for it, ignored by the others).

    Returns
    -------
    dict
        ``stable``, ``max_pole_real``, ``h2_norm`` (python-control), ``h2_lyap_balanced``,
        ``h2_lyap_raw``, ``sm_stability_margins`` (min of returnall), ``sm_direct``.
    """
    sys = python_control_closed_loop(plant, law, gain, zeta, wc, omega_lp)
    poles = ct.poles(sys)
    max_re = float(np.max(poles.real))
    out: dict[str, Any] = {"stable": max_re < 0, "max_pole_real": max_re}
    if with_norm:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            try:
                out["h2_norm"] = float(ct.norm(sys, 2))
            except Exception as exc:  # noqa: BLE001 - report whatever python-control does
                out["h2_norm"] = f"error: {exc}"
    if max_re < 0:
        out["h2_lyap_balanced"] = h2_lyapunov(sys.A, sys.B[:, 0], sys.C[0])
        raw = scipy.linalg.solve_continuous_lyapunov(sys.A, -sys.B @ sys.B.T)
        val = float((sys.C @ raw @ sys.C.T)[0, 0])
        out["h2_lyap_raw"] = math.sqrt(val) if val > 0 else math.nan
    else:
        out["h2_lyap_balanced"] = out["h2_lyap_raw"] = math.inf
    f = np.geomspace(1.0, 2e5, 20_000) if freq_hz is None else np.asarray(freq_hz, float)
    w = 2 * np.pi * f
    sign = FEEDBACK_SIGN[law]
    # L in negative-feedback form
    loop = -sign * law_tf(law, gain, zeta, wc, omega_lp) * plant[3, 2]
    data = ct.frequency_response(loop, w).complex.ravel()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        sm = np.atleast_1d(ct.stability_margins(ct.frd(data, w), returnall=True)[2])
    out["sm_stability_margins"] = float(np.min(sm)) if sm.size else math.inf
    out["sm_direct"] = float(np.min(np.abs(1.0 + data)))
    return out


def h2_frequency_integral(
    response: Callable[[np.ndarray], np.ndarray],
    poles: np.ndarray,
    *,
    n_log: int = 20_000,
    n_pole: int = 401,
) -> float:
    """``sqrt(1/pi int_0^inf |H(jw)|^2 dw)`` by the trapezoid rule on a pole-resolving grid.

    Parameters
    ----------
    response : callable
        ``H(w)`` with ``w`` in rad/s (array in, complex array out).
    poles : numpy.ndarray
        The system's poles (the grid clusters points within +-40 half bandwidths of every pole
        with damping below 0.3).
    """
    p = np.asarray(poles)
    wn = np.abs(p[np.abs(p) > 0])
    w_lo, w_hi = 1e-3 * wn.min(), 1e3 * wn.max()
    parts = [np.linspace(0.0, w_lo, 50), np.geomspace(w_lo, w_hi, n_log)]
    t = np.tan(np.linspace(-1.5, 1.5, n_pole)) / math.tan(1.5) * 40.0
    for pk in p:
        if pk.imag > 0 and -pk.real / abs(pk) < 0.3:
            pts = pk.imag + (-pk.real) * t
            parts.append(pts[pts > 0])
    w = np.unique(np.concatenate(parts))
    mag2 = np.abs(response(w)) ** 2
    return math.sqrt(trapezoid(mag2, w) / math.pi)


def brute_force_search(
    plant: ct.StateSpace,
    law: str,
    grid: Grid,
    gm: float,
    omega_par_hz: float,
    *,
    ms_min: float = 0.3,
    freq_hz: np.ndarray | None = None,
) -> dict[str, Any]:
    """Grid search with one straightforward python-control evaluation per point.

    H2 from scipy's Lyapunov solver on the balanced python-control closed loop, stability from
    its poles, ``1/Ms`` of the leafspring-A loop from ``stability_margins`` (returnall, min).

    Returns
    -------
    dict
        ``h2`` and ``inv_ms`` arrays (grid shape), ``stable``, ``minimiser`` (normalised),
        ``minimiser_index``.
    """
    kr, zz, wr = grid.points()
    h2 = np.full(kr.size, math.inf)
    inv_ms = np.empty(kr.size)
    stable = np.zeros(kr.size, dtype=bool)
    for i in range(kr.size):
        res = python_control_point(
            plant,
            law,
            kr[i] * gm,
            zz[i],
            wr[i] * 2 * math.pi * omega_par_hz,
            freq_hz=freq_hz,
            with_norm=False,
        )
        stable[i] = res["stable"]
        h2[i] = res["h2_lyap_balanced"]
        inv_ms[i] = min(res["sm_stability_margins"], res["sm_direct"])
    feasible = stable & np.isfinite(h2) & (inv_ms >= ms_min)
    masked = np.where(feasible, h2, math.inf)
    i = int(np.argmin(masked))
    return {
        "h2": h2.reshape(grid.shape),
        "inv_ms": inv_ms.reshape(grid.shape),
        "stable": stable.reshape(grid.shape),
        "feasible": feasible.reshape(grid.shape),
        "minimiser": (float(kr[i]), float(zz[i]), float(wr[i])),
        "minimiser_index": tuple(int(v) for v in np.unravel_index(i, grid.shape)),
    }
