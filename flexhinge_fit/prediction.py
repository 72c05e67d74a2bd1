"""What a model predicts the rig will do: plant figures and the damped loop as the rig samples it.

* :func:`plant_figures`: ``omega_par``, the ``F -> z1`` peak and the PPF ``gm`` of a model at a
  deflection, by the tuner's own functions (:func:`flexhinge_tuning.evaluate` on a
  :class:`~flexhinge_tuning.ModelSource`).
* :func:`sampled_loop`: both dampers closed around the **sampled** plant, as on the rig: the
  plant's zero-order-hold discretisation in the convention an identification bag measures
  (``y[k] = C x[k+1] + D u[k]``, :mod:`flexhinge_fit.sampled_basis`), the damper's own
  discretisation of the law (:func:`flexhinge_control.resonant.discretise`, Tustin pre-warped),
  and the rig's loop delay: a command computed from the sample latched at the end of step ``k``
  is applied over step ``k + loop_delay_samples`` (2 on the emulated rig: the damper answers
  the sample of step ``k`` with the command for step ``k + 1``, and the plant's one-sample
  computation delay adds one).  The continuous-time evaluation of the tuner cannot say what the
  rig does with RFC: on the ``rig`` calibration the continuous loop is stable and the sampled
  one is not (as the thesis' hardware).  Closed with python-control (``feedback``, ``poles``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import control as ct
import numpy as np

from flexhinge_plant.discretise import zoh

__all__ = ["LoopPrediction", "PlantFigures", "absolute_law", "plant_figures", "sampled_loop"]

#: sub-plant inputs (F, V1a, V2a) and outputs (z1, V1b, V2b) as indices of the 5x4 model
_IN, _OUT = [1, 2, 3], [1, 3, 4]


@dataclass(frozen=True)
class PlantFigures:
    """Open-loop figures of a model at a deflection."""

    deflection_deg: float
    omega_par_hz: float
    peak_f_z1_db: float
    gm_ppf: float
    gm_rfc: float


@dataclass(frozen=True)
class LoopPrediction:
    """Both dampers closed around the sampled plant.

    Attributes
    ----------
    stable : bool
        Every closed-loop pole strictly inside the unit circle.
    max_abs_pole : float
        Largest closed-loop pole magnitude.
    peak_open_db, peak_closed_db : float
        ``F -> z1`` peak without / with the dampers (closed: ``inf`` when unstable).
    """

    stable: bool
    max_abs_pole: float
    peak_open_db: float
    peak_closed_db: float

    @property
    def peak_reduction_db(self) -> float:
        """Open minus closed peak (nan when unstable)."""
        return self.peak_open_db - self.peak_closed_db if self.stable else math.nan


def plant_figures(model: Any, deflection_deg: float) -> PlantFigures:
    """``omega_par``, the ``F -> z1`` peak and the PPF / RFC ``gm`` by the tuner's functions."""
    from flexhinge_tuning import ModelSource, evaluate

    source = ModelSource(model)
    ppf = evaluate(source, "ppf", (0.5, 0.1, 1.3), deflection_deg)
    gm_rfc = source.properties(deflection_deg, "rfc").gm.value
    return PlantFigures(
        float(deflection_deg), ppf.omega_par_hz, ppf.peak_open_db, ppf.gm, float(gm_rfc)
    )


def absolute_law(
    model: Any, deflection_deg: float, law: str, normalised: tuple[float, float, float]
) -> tuple[float, float, float]:
    """``(K, zeta_c, omega_c_hz)`` of a normalised point, with the model's gm and omega_par."""
    from flexhinge_tuning import ModelSource

    props = ModelSource(model).properties(deflection_deg, law)
    r, zeta, q = normalised
    return r * props.gm.value, zeta, q * props.omega_par_hz


def _sampled_plant(model: Any, deflection_deg: float, sample_rate_hz: float) -> ct.StateSpace:
    """``z C (zI - Ad)^-1 Bd + D`` of the 3x3 sub-plant as a discrete state space."""
    a, b, c, d = model.matrices(deflection_deg)
    dt = 1.0 / sample_rate_hz
    ad, bd = zoh(a, b[:, _IN], dt)
    cc, dd = c[_OUT], d[np.ix_(_OUT, _IN)]
    return ct.ss(ad, bd, cc @ ad, cc @ bd + dd, dt)


def _peak_db(system: ct.StateSpace, f0_hz: float) -> float:
    """Largest ``|F -> z1|`` in ``[0.5, 2] f0`` (dB), refined by the tuner's peak finder.

    The response is summed over the eigenvalues of ``A`` (python-control's pointwise solve of
    a 40-state system at 3000 frequencies takes seconds; the modal sum milliseconds).
    """
    from flexhinge_tuning.plant_props import peak_in_band

    f = np.linspace(0.5 * f0_hz, 2.0 * f0_hz, 3000)
    z = np.exp(2j * math.pi * f * system.dt)
    lam, vec = np.linalg.eig(system.A)
    left = system.C[0] @ vec
    right = np.linalg.solve(vec, system.B[:, 0])
    h = (left * right) @ (1.0 / (z[None, :] - lam[:, None])) + system.D[0, 0]
    return peak_in_band(f, h, (0.5 * f0_hz, 2.0 * f0_hz))[1]


def sampled_loop(
    model: Any,
    deflection_deg: float,
    law: str,
    gain: float,
    zeta_c: float,
    omega_c_hz: float,
    *,
    sample_rate_hz: float = 2000.0,
    loop_delay_samples: int = 2,
    omega_lp_hz: float | None = None,
) -> LoopPrediction:
    """Close identical dampers on both leafsprings around the sampled plant.

    Parameters
    ----------
    model : PlantModel
        The plant.
    deflection_deg : float
        Deflection.
    law : {'ppf', 'rfc', 'rfc_lp'}
        Law (its feedback sign folded in).
    gain, zeta_c, omega_c_hz : float
        Absolute damper parameters.
    sample_rate_hz : float
        The rig's sample rate.
    loop_delay_samples : int
        Steps between the sample a command is computed from and the step it is applied over.
    omega_lp_hz : float, optional
        Roll-off corner of ``rfc_lp`` (Hz).

    Returns
    -------
    LoopPrediction
        Stability and the ``F -> z1`` peaks.
    """
    from flexhinge_control.resonant import discretise

    dt = 1.0 / sample_rate_hz
    plant = _sampled_plant(model, deflection_deg, sample_rate_hz)
    section = discretise(law, gain, zeta_c, omega_c_hz, sample_rate_hz, omega_lp_hz=omega_lp_hz)
    delay = ct.tf([1.0], [1.0] + [0.0] * loop_delay_samples, dt)
    one = ct.ss(ct.tf(list(section.b), list(section.a), dt) * delay)
    n = one.nstates
    k_a = np.zeros((2 * n, 2 * n))
    k_b = np.zeros((2 * n, 3))
    k_c = np.zeros((3, 2 * n))
    k_d = np.zeros((3, 3))
    for leg in range(2):
        s = slice(leg * n, (leg + 1) * n)
        k_a[s, s] = one.A
        k_b[s, 1 + leg] = one.B[:, 0]
        k_c[1 + leg, s] = one.C[0]
        k_d[1 + leg, 1 + leg] = one.D[0, 0]
    dampers = ct.ss(k_a, k_b, k_c, k_d, dt)
    closed = ct.feedback(plant, dampers, sign=+1)
    poles = ct.poles(closed)
    max_abs = float(np.max(np.abs(poles)))
    f0 = float(model.parasitic_frequency_hz(deflection_deg))
    open_db = _peak_db(plant, f0)
    stable = max_abs < 1.0
    closed_db = _peak_db(closed, f0) if stable else math.inf
    return LoopPrediction(stable, max_abs, open_db, closed_db)
