"""The deflection-dependent 5x4 modal model of the flexure hinge.

Inputs ``u = [M, F, V1a, V2a]`` (N*m, N, V, V), outputs ``y = [theta, z1, z2, V1b, V2b]``
(rad, m, m, V, V). At a deflection ``theta0`` the model is

``G(s) = (sum_i c_i b_i^T / (s^2 + 2 zeta_i w_i s + w_i^2) + D) diag(H_k(s))``

with the modal parameters interpolated (PCHIP, in deflection) between tabulated deflections (the
frequencies optionally by the support-compliance law, ``meta.frequency_law``) and
``H_k`` the actuator-channel dynamics of input ``k``.

State vector (the same meaning at every deflection, so a running plant can change the angle
without resetting): for each mode, in calibration order, ``[w_ref q, dq/dt]`` with ``q`` the
modal coordinate and ``w_ref`` a fixed per-mode scale (geometric mean of its tabulated angular
frequencies); then the actuator-channel states, input by input (see
:func:`flexhinge_plant.actuators.channel_state_space`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from flexhinge_plant.actuators import channel_frequency_response, channel_state_space
from flexhinge_plant.calibration import (
    INPUT_NAMES,
    OUTPUT_NAMES,
    Calibration,
    Deflection,
    load_calibration,
)
from flexhinge_plant.interpolation import DeflectionTable, SupportComplianceTable

if TYPE_CHECKING:
    import control

__all__ = ["DeflectionModel", "ModalParameters", "named_state_space"]


@dataclass(frozen=True)
class ModalParameters:
    """Modal parameters at one deflection (read-only arrays).

    Attributes
    ----------
    deflection_deg : float
        The deflection they were evaluated at.
    names : tuple of str
        Mode names.
    frequency_hz : numpy.ndarray
        (m,) undamped natural frequencies.
    damping : numpy.ndarray
        (m,) modal damping ratios.
    b : numpy.ndarray
        (m, 4) input gains.
    c : numpy.ndarray
        (5, m) output gains.
    d : numpy.ndarray
        (5, 4) direct feed-through.
    """

    deflection_deg: float
    names: tuple[str, ...]
    frequency_hz: np.ndarray
    damping: np.ndarray
    b: np.ndarray
    c: np.ndarray
    d: np.ndarray

    def residues(self) -> np.ndarray:
        """Return the modal residues ``c_i b_i^T`` as an array (m, 5, 4)."""
        return np.einsum("om,mi->moi", self.c, self.b)


class DeflectionModel:
    """Deflection-dependent modal model built from a calibration.

    Parameters
    ----------
    calibration : Calibration
        A validated calibration (see :func:`flexhinge_plant.calibration.load_calibration`).

    Attributes
    ----------
    calibration : Calibration
        The calibration the model was built from.
    input_names, output_names : tuple of str
        ``("M", "F", "V1a", "V2a")`` and ``("theta", "z1", "z2", "V1b", "V2b")``.
    mode_names : tuple of str
        Mode names, in state order.
    n_states : int
        Number of states of :meth:`state_space` (2 per mode plus the actuator states).
    """

    input_names = INPUT_NAMES
    output_names = OUTPUT_NAMES

    def __init__(self, calibration: Calibration) -> None:
        self.calibration = calibration
        self.mode_names = calibration.mode_names
        self.name = calibration.meta.name
        self._par_index = self.mode_names.index(calibration.meta.parasitic_mode)
        m, ni, no = len(self.mode_names), len(INPUT_NAMES), len(OUTPUT_NAMES)
        self._m = m
        self._sizes = (m, m, m * ni, no * m, no * ni)
        table = np.array([self._pack(d) for d in calibration.deflections])
        self._table = DeflectionTable(
            calibration.deflection_deg,
            table,
            calibration.meta.symmetric,
            what=f"calibration {self.name!r}",
        )
        freqs = np.array([[mo.frequency_hz for mo in d.modes] for d in calibration.deflections])
        self._frequency_table = (
            SupportComplianceTable(
                calibration.deflection_deg, freqs, what=f"calibration {self.name!r}"
            )
            if calibration.meta.frequency_law == "support_compliance"
            else None
        )
        self._w_ref = 2 * math.pi * np.exp(np.mean(np.log(freqs), axis=0))
        # Actuator-channel realisations (deflection independent).
        self._act = [channel_state_space(ch) for ch in calibration.actuators]
        self._n_act = sum(a[0].shape[0] for a in self._act)
        self.n_states = 2 * m + self._n_act
        self.state_names = tuple(
            [f"{n}.{k}" for n in self.mode_names for k in ("wq", "qdot")]
            + [f"act.{ch.input}.{j}" for ch in calibration.actuators for j in range(ch.n_states)]
        )
        self._act_blocks = self._actuator_blocks()

    @classmethod
    def from_file(cls, source: str | Path) -> DeflectionModel:
        """Load a calibration file (or shipped name ``"model"`` / ``"rig"``) and build the model.

        Parameters
        ----------
        source : str or pathlib.Path
            Path of a ``.toml`` calibration or the name of a shipped one.

        Returns
        -------
        DeflectionModel
            The model.
        """
        return cls(load_calibration(source))

    # -- parameters --------------------------------------------------------------------------

    @staticmethod
    def _pack(defl: Deflection) -> np.ndarray:
        f = [mo.frequency_hz for mo in defl.modes]
        z = [mo.damping for mo in defl.modes]
        b = [mo.b for mo in defl.modes]
        c = np.array([mo.c for mo in defl.modes]).T
        return np.concatenate([f, z, np.ravel(b), np.ravel(c), np.ravel(defl.feedthrough)])

    @property
    def deflection_range_deg(self) -> tuple[float, float]:
        """The deflection range ``(lo, hi)`` in degrees the model is defined on."""
        return self._table.range_deg

    @property
    def parasitic_mode(self) -> str:
        """Name of the parasitic (mode-of-interest) mode."""
        return self.mode_names[self._par_index]

    def modes_at(self, deflection_deg: float) -> ModalParameters:
        """Return the interpolated modal parameters at a deflection.

        Parameters
        ----------
        deflection_deg : float
            Deflection in degrees, within :attr:`deflection_range_deg`.

        Returns
        -------
        ModalParameters
            Frequencies, damping ratios, gains and feed-through at that deflection.

        Raises
        ------
        ValueError
            If the deflection is outside the range (the message names the range).
        """
        vec = self._table(deflection_deg)
        deg = min(max(float(deflection_deg), self._table.range_deg[0]), self._table.range_deg[1])
        m, ni, no = self._m, len(INPUT_NAMES), len(OUTPUT_NAMES)
        parts = np.split(vec, np.cumsum(self._sizes)[:-1])
        arrays = [
            parts[0] if self._frequency_table is None else self._frequency_table(deflection_deg),
            parts[1],
            parts[2].reshape(m, ni),
            parts[3].reshape(no, m),
            parts[4].reshape(no, ni),
        ]
        for a in arrays:
            a.setflags(write=False)
        return ModalParameters(deg, self.mode_names, *arrays)

    def parasitic_frequency_hz(self, deflection_deg: float) -> float:
        """Return the frequency (Hz) of the parasitic mode at a deflection."""
        return float(self.modes_at(deflection_deg).frequency_hz[self._par_index])

    # -- realisations ------------------------------------------------------------------------

    def _actuator_blocks(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Block-diagonal actuator realisation: u (4) -> u_eff (4)."""
        na, ni = self._n_act, len(INPUT_NAMES)
        a = np.zeros((na, na))
        b = np.zeros((na, ni))
        c = np.zeros((ni, na))
        d = np.zeros((ni, ni))
        k = 0
        for i, (ai, bi, ci, di) in enumerate(self._act):
            n = ai.shape[0]
            a[k : k + n, k : k + n] = ai
            b[k : k + n, i] = bi[:, 0]
            c[i, k : k + n] = ci[0]
            d[i, i] = di[0, 0]
            k += n
        return a, b, c, d

    def matrices(
        self, deflection_deg: float
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Return the continuous-time realisation ``(A, B, C, D)`` at a deflection.

        Parameters
        ----------
        deflection_deg : float
            Deflection in degrees.

        Returns
        -------
        tuple of numpy.ndarray
            ``A`` (n, n), ``B`` (n, 4), ``C`` (5, n), ``D`` (5, 4); state order as in the module
            docstring.
        """
        p = self.modes_at(deflection_deg)
        m = self._m
        w = 2 * math.pi * p.frequency_hz
        wr = self._w_ref
        nm = 2 * m
        am = np.zeros((nm, nm))
        idx = np.arange(m)
        am[2 * idx, 2 * idx + 1] = wr
        am[2 * idx + 1, 2 * idx] = -(w**2) / wr
        am[2 * idx + 1, 2 * idx + 1] = -2.0 * p.damping * w
        bm = np.zeros((nm, len(INPUT_NAMES)))
        bm[2 * idx + 1, :] = p.b
        cm = np.zeros((len(OUTPUT_NAMES), nm))
        cm[:, 2 * idx] = p.c / wr
        dm = np.array(p.d)
        aa, ba, ca, da = self._act_blocks
        n = self.n_states
        a = np.zeros((n, n))
        a[:nm, :nm] = am
        a[:nm, nm:] = bm @ ca
        a[nm:, nm:] = aa
        b = np.vstack([bm @ da, ba])
        c = np.hstack([cm, dm @ ca])
        d = dm @ da
        return a, b, c, d

    def state_space(self, deflection_deg: float) -> control.StateSpace:
        """Return the model at a deflection as a named ``control.StateSpace``.

        Parameters
        ----------
        deflection_deg : float
            Deflection in degrees.

        Returns
        -------
        control.StateSpace
            Inputs ``M, F, V1a, V2a``; outputs ``theta, z1, z2, V1b, V2b``; modal realisation
            with the actuator-channel states appended.
        """
        return named_state_space(self, deflection_deg)

    def actuator_response(self, freq_hz: np.ndarray) -> np.ndarray:
        """Return the actuator-channel responses (4, n) at ``freq_hz`` (Hz)."""
        f = np.atleast_1d(np.asarray(freq_hz, dtype=float))
        return np.array([channel_frequency_response(ch, f) for ch in self.calibration.actuators])

    def frequency_response(self, deflection_deg: float, freq_hz: np.ndarray) -> np.ndarray:
        """Evaluate the 5x4 frequency response by the modal sum.

        Independent of :meth:`state_space` and python-control (it sums the modal fractions and
        multiplies by the actuator channels' formulas), so the two can cross-check each other.

        Parameters
        ----------
        deflection_deg : float
            Deflection in degrees.
        freq_hz : array_like
            Frequencies in Hz, shape (n,).

        Returns
        -------
        numpy.ndarray
            Complex array (5, 4, n): ``H[output, input, frequency]``.
        """
        p = self.modes_at(deflection_deg)
        f = np.atleast_1d(np.asarray(freq_hz, dtype=float))
        w = 2 * math.pi * f
        wi = 2 * math.pi * p.frequency_hz
        den = wi[:, None] ** 2 - w[None, :] ** 2 + 2j * (p.damping * wi)[:, None] * w[None, :]
        h = np.einsum("om,mi,mn->oin", p.c, p.b, 1.0 / den) + p.d[:, :, None]
        return h * self.actuator_response(f)[None, :, :]

    def dc_gain(self, deflection_deg: float) -> np.ndarray:
        """Return the static gain matrix (5, 4) at a deflection."""
        return self.frequency_response(deflection_deg, np.array([0.0]))[:, :, 0].real


def named_state_space(model: Any, deflection_deg: float) -> control.StateSpace:
    """``model.matrices(deflection_deg)`` as a ``control.StateSpace`` with the rig's names.

    Parameters
    ----------
    model : DeflectionModel or UserMatrixModel
        Anything with ``matrices(deg)``, ``state_names`` and ``name``.
    deflection_deg : float
        Deflection in degrees.

    Returns
    -------
    control.StateSpace
        Inputs ``M, F, V1a, V2a``, outputs ``theta, z1, z2, V1b, V2b``, named
        ``<model>_<deg>deg``.
    """
    import control  # not at module level: it would add 0.7 s to every plant process's start

    a, b, c, d = model.matrices(deflection_deg)
    return control.ss(
        a,
        b,
        c,
        d,
        inputs=list(INPUT_NAMES),
        outputs=list(OUTPUT_NAMES),
        states=list(model.state_names),
        name=f"{model.name}_{float(deflection_deg):g}deg".replace(".", "p"),
    )
