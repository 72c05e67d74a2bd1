"""Batched closed-loop numerics of the two-damper loop (pure numpy/scipy, no rclpy).

The loop of the thesis (figure 5): identical damping laws on leafsprings A and B,
``V1a = C_s V1b`` and ``V2a = C_s V2b``, with ``C_s = sigma K C1(s)`` the signed law of
:mod:`flexhinge_control.resonant` (``sigma`` = +1 PPF, -1 RFC; ``C1`` the unit-gain shape), whose
response (:func:`~flexhinge_control.resonant.unit_response`, re-exported here as
:func:`law_response`) and realisation (:func:`~flexhinge_control.resonant.unit_realisation`) are
used as they are: the law is defined there only.
The performance channel is F -> z1.  Only the 3x3 sub-plant ``[F, V1a, V2a] -> [z1, V1b, V2b]``
matters; it is put in a well-conditioned real modal realisation (2x2 blocks per mode, each mode
scaled so that its input and output gains have equal norms), which is what makes the
Lyapunov / eigenvalue routes accurate on this lightly damped model (docs/architecture.md,
"Tuning").

Everything here is vectorised over grid points ``P``:

Every function takes ``omega_lp`` (rad/s), the roll-off corner of the law ``rfc_lp`` (ignored by
PPF and RFC).

* :func:`closed_loop_batch` stacks the closed-loop ``(A, B, C, D)`` of F -> z1 for all points.
  The piezo feed-through makes the RFC loop algebraic (``u = D_c y``, ``y = ... + D_yu u``); it is
  resolved exactly with ``E = (I - D_c D_yu)^-1``.
* :func:`h2_batch` gives the H2 norm from the eigen-decomposition of the closed loop (the
  controllability Gramian in diagonal coordinates, ``P_ij = -b_i conj(b_j) / (l_i + conj(l_j))``:
  a vectorised Bartels-Stewart on the diagonalised system), with a per-point accuracy estimate;
  the few points where the eigenvectors are ill-conditioned (near pole coalescence) are recomputed
  with scipy's Lyapunov solver on the (balanced) closed loop.
* :func:`inv_ms_batch` gives ``1/Ms = min_w |1 + L(jw)|`` of the chosen loop on a frequency grid
  that clusters points around every lightly damped plant pole, refined per point by golden-section
  search on the exact response.
* :func:`closed_loop_f_z1` is the frequency-domain closed loop ``F -> z1`` from 3x3 response data
  (model or measured): ``H = G_zF + G_zu C_s (I - C_s G_yu)^-1 G_yF``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import scipy.linalg

from flexhinge_control.resonant import (
    FEEDBACK_SIGN,
    TUNABLE_LAWS,
    check_law,
    unit_realisation,
)
from flexhinge_control.resonant import unit_response as law_response
from flexhinge_tuning.errors import TuningInputError

__all__ = [
    "LOOPS",
    "SUB_INPUTS",
    "SUB_OUTPUTS",
    "SubPlant",
    "closed_loop_batch",
    "closed_loop_f_z1",
    "h2_batch",
    "h2_lyapunov",
    "inv_ms_batch",
    "inv_ms_from_response",
    "nyquist_encirclements",
    "inv_ms_grid",
    "law_response",
    "loop_distance",
    "ms_frequency_grid",
    "sub_plant",
]

SUB_INPUTS: tuple[str, ...] = ("F", "V1a", "V2a")
SUB_OUTPUTS: tuple[str, ...] = ("z1", "V1b", "V2b")

LOOPS: dict[str, str] = {
    "a": "leafspring-A loop alone (V1a -> V1b with damper A, damper B open): the loop the "
    "thesis takes gm on",
    "a_closed_b": "leafspring-A loop broken at V1a with damper B closed (loop-at-a-time)",
    "mimo": "2x2 damper loop: min over w of the smallest singular value of I - C_s G_yu",
}
"""Loops the sensitivity constraint can be taken on (``ms_loop``)."""


def _check_law(law: str) -> str:
    """The law check of :mod:`flexhinge_control.resonant`, raising :class:`TuningInputError`."""
    return check_law(law, TUNABLE_LAWS, TuningInputError)


# -- the sub-plant -----------------------------------------------------------------------------


@dataclass(frozen=True)
class SubPlant:
    """The 3x3 sub-plant ``[F, V1a, V2a] -> [z1, V1b, V2b]`` in a well-conditioned realisation.

    Attributes
    ----------
    a, b, c, d : numpy.ndarray
        Real realisation, ``a`` (n, n) block-diagonal (modal) unless ``modal`` is False.
    poles : numpy.ndarray
        (n,) complex poles.
    left, right : numpy.ndarray
        Diagonal coordinates: ``G(s) = right diag(1/(s - poles)) left + d`` with ``left`` (n, 3)
        and ``right`` (3, n); ``None`` when the state matrix is not safely diagonalisable.
    modal : bool
        Whether the realisation is the modal one (else: the given one, balanced).
    eigvec_cond : float
        Condition number of the given realisation's eigenvector matrix (a large one, > 1e8,
        means the matrices hold the modes poorly; the modal transform is then not used).
    """

    a: np.ndarray
    b: np.ndarray
    c: np.ndarray
    d: np.ndarray
    poles: np.ndarray
    left: np.ndarray | None
    right: np.ndarray | None
    modal: bool
    eigvec_cond: float = math.nan

    @property
    def n_states(self) -> int:
        """Number of states."""
        return self.a.shape[0]

    def response(self, freq_hz: np.ndarray) -> np.ndarray:
        """Frequency response (3, 3, nf) at ``freq_hz`` (any shape flattened)."""
        f = np.atleast_1d(np.asarray(freq_hz, dtype=float)).ravel()
        s = 2j * math.pi * f
        if self.left is not None and self.right is not None:
            inv = 1.0 / (s[None, :] - self.poles[:, None])
            return np.einsum("on,ni,nf->oif", self.right, self.left, inv) + self.d[:, :, None]
        n = self.n_states
        out = np.empty((3, 3, f.size), dtype=complex)
        for k, sk in enumerate(s):
            out[:, :, k] = self.c @ np.linalg.solve(sk * np.eye(n) - self.a, self.b) + self.d
        return out

    def entry_response(self, output: int, input_: int, freq_hz: np.ndarray) -> np.ndarray:
        """One entry of the response (``output``/``input_`` index the sub-plant channels)."""
        f = np.atleast_1d(np.asarray(freq_hz, dtype=float))
        if self.left is None or self.right is None:
            return self.response(f)[output, input_]
        s = 2j * math.pi * f
        res = self.right[output, :] * self.left[:, input_]
        return (res[None, :] / (s[:, None] - self.poles[None, :])).sum(axis=1) + self.d[
            output, input_
        ]

    def yu_response_per_point(self, freq_hz: np.ndarray) -> np.ndarray:
        """Piezo block ``G_yu`` (P, 2, 2) at one frequency per point (``freq_hz`` (P,))."""
        f = np.asarray(freq_hz, dtype=float)
        if self.left is None or self.right is None:
            return self.response_per_point(f)[:, 1:, 1:]
        s = 2j * math.pi * f
        inv = 1.0 / (s[:, None] - self.poles[None, :])
        res = (self.right[1:, :].T[:, :, None] * self.left[:, None, 1:]).reshape(-1, 4)
        return (inv @ res).reshape(-1, 2, 2) + self.d[None, 1:, 1:]

    def response_per_point(self, freq_hz: np.ndarray) -> np.ndarray:
        """Response (P, 3, 3) at one frequency per point (``freq_hz`` of shape (P,))."""
        f = np.asarray(freq_hz, dtype=float)
        if self.left is None or self.right is None:
            return np.moveaxis(self.response(f), -1, 0)
        s = 2j * math.pi * f
        inv = 1.0 / (s[:, None] - self.poles[None, :])
        return np.einsum("on,ni,pn->poi", self.right, self.left, inv) + self.d[None]


def sub_plant(
    a: np.ndarray,
    b: np.ndarray,
    c: np.ndarray,
    d: np.ndarray,
    inputs: tuple[int, int, int] = (1, 2, 3),
    outputs: tuple[int, int, int] = (1, 3, 4),
    *,
    cond_max: float = 1e8,
) -> SubPlant:
    """Build the well-conditioned 3x3 sub-plant from a full 5x4 realisation.

    Parameters
    ----------
    a, b, c, d : array_like
        Continuous-time realisation, inputs ``[M, F, V1a, V2a]``, outputs
        ``[theta, z1, z2, V1b, V2b]`` (or already reduced, with ``inputs``/``outputs`` chosen).
    inputs, outputs : tuple of int
        Columns ``F, V1a, V2a`` and rows ``z1, V1b, V2b``.
    cond_max : float
        Largest eigenvector-matrix condition number accepted for the modal transform; above it
        the given realisation is kept (balanced with ``scipy.linalg.matrix_balance``).

    Returns
    -------
    SubPlant
        Modal states that are exactly uncontrollable from the three inputs or unobservable from
        the three outputs are dropped (they cannot affect any closed loop of these channels).
    """
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)[:, list(inputs)]
    c = np.asarray(c, dtype=float)[list(outputs), :]
    d = np.asarray(d, dtype=float)[np.ix_(list(outputs), list(inputs))]
    n = a.shape[0]
    if a.shape != (n, n) or b.shape[0] != n or c.shape[1] != n:
        raise TuningInputError(
            f"inconsistent plant matrices: A {a.shape}, B {b.shape}, C {c.shape}"
        )
    if not (
        np.all(np.isfinite(a))
        and np.all(np.isfinite(b))
        and np.all(np.isfinite(c))
        and np.all(np.isfinite(d))
    ):
        raise TuningInputError("plant matrices contain NaN or inf")
    lam, vec = np.linalg.eig(a)
    cond = float(np.linalg.cond(vec)) if n else 1.0
    if n and cond < cond_max:
        cols: list[np.ndarray] = []
        blocks: list[np.ndarray] = []
        for k in np.argsort(np.abs(lam), kind="stable"):
            lk = lam[k]
            if abs(lk.imag) <= 1e-12 * max(abs(lk), 1e-300):
                v = vec[:, k].real
                cols.append((v / np.linalg.norm(v))[:, None])
                blocks.append(np.array([[lk.real]]))
            elif lk.imag > 0:
                v = vec[:, k] / np.linalg.norm(vec[:, k])
                cols.append(np.column_stack([v.real, v.imag]))
                blocks.append(np.array([[lk.real, lk.imag], [-lk.imag, lk.real]]))
        t = np.hstack(cols)
        bt = np.linalg.solve(t, b)
        ct = c @ t
        offsets = np.cumsum([0] + [blk.shape[0] for blk in blocks])
        bn = [np.linalg.norm(bt[offsets[i] : offsets[i + 1]]) for i in range(len(blocks))]
        cn = [np.linalg.norm(ct[:, offsets[i] : offsets[i + 1]]) for i in range(len(blocks))]
        keep_b, keep_a, keep_c = [], [], []
        bmax, cmax = max(bn), max(cn)
        for i, blk in enumerate(blocks):
            k0, k1 = offsets[i], offsets[i + 1]
            if bn[i] > 1e-12 * bmax and cn[i] > 1e-12 * cmax:
                scale = math.sqrt(bn[i] / cn[i])
                keep_a.append(blk)
                keep_b.append(bt[k0:k1] / scale)
                keep_c.append(ct[:, k0:k1] * scale)
        am = scipy.linalg.block_diag(*keep_a)
        bm = np.vstack(keep_b)
        cm = np.hstack(keep_c)
        lm, vm = np.linalg.eig(am)
        left = np.linalg.solve(vm, bm.astype(complex))
        right = cm @ vm
        return SubPlant(am, bm, cm, d, lm, left, right, True, cond)
    ab, (scale, _perm) = scipy.linalg.matrix_balance(a, permute=False, separate=True)
    return SubPlant(ab, b / scale[:, None], c * scale[None, :], d, lam, None, None, False, cond)


# -- closed loop ---------------------------------------------------------------------------------


def closed_loop_batch(
    sp: SubPlant,
    law: str,
    gain: np.ndarray,
    zeta: np.ndarray,
    wc: np.ndarray,
    omega_lp: float | np.ndarray | None = None,
):
    """Closed-loop F -> z1 realisations with both dampers closed, for every point.

    Parameters
    ----------
    sp : SubPlant
        The sub-plant.
    law : {'ppf', 'rfc', 'rfc_lp'}
        Law (its feedback sign is folded in).
    gain, zeta, wc : numpy.ndarray
        (P,) absolute gain K (V/V), damping, controller frequency (rad/s).
    omega_lp : numpy.ndarray, optional
        (P,) roll-off corner of ``rfc_lp`` (rad/s).

    Returns
    -------
    a : numpy.ndarray
        (P, m, m) state matrices, ``m = n + 2 nc`` (plant, damper A, damper B; ``nc`` the
        law's order).
    b, c : numpy.ndarray
        (P, m) input (F) and output (z1) vectors.
    d : numpy.ndarray
        (P,) direct term.
    well_posed : numpy.ndarray
        (P,) bool: ``det(I - D_c D_yu)`` is not (numerically) zero.
    """
    _check_law(law)
    gain = np.atleast_1d(np.asarray(gain, dtype=float))
    zeta = np.broadcast_to(np.asarray(zeta, dtype=float), gain.shape)
    wc = np.broadcast_to(np.asarray(wc, dtype=float), gain.shape)
    if omega_lp is not None:
        omega_lp = np.broadcast_to(np.asarray(omega_lp, dtype=float), gain.shape)
    p = gain.size
    n = sp.n_states
    sign = FEEDBACK_SIGN[law]
    ac1, bc1, cc1, dc1 = unit_realisation(law, zeta, wc, omega_lp)
    nc = ac1.shape[1]
    kd = sign * gain * dc1  # (P,) scalar D of each damper
    b_f, b_u = sp.b[:, 0], sp.b[:, 1:]
    c_z, c_y = sp.c[0], sp.c[1:]
    d_zf, d_zu = sp.d[0, 0], sp.d[0, 1:]
    d_yf, d_yu = sp.d[1:, 0], sp.d[1:, 1:]
    eye2 = np.eye(2)
    det = np.linalg.det(eye2[None] - kd[:, None, None] * d_yu[None])
    well_posed = np.abs(det) > 1e-9
    safe = np.where(well_posed, 1.0, 0.0)
    e = np.linalg.inv(eye2[None] - (kd * safe)[:, None, None] * d_yu[None])  # (P,2,2)
    # damper output matrix (P,2,2nc): u = cc_full xc + kd y
    cc_full = np.zeros((p, 2, 2 * nc))
    cc_full[:, 0, 0:nc] = (sign * gain)[:, None] * cc1
    cc_full[:, 1, nc : 2 * nc] = (sign * gain)[:, None] * cc1
    bc_full = np.zeros((p, 2 * nc, 2))
    bc_full[:, 0:nc, 0] = bc1
    bc_full[:, nc : 2 * nc, 1] = bc1
    ac_full = np.zeros((p, 2 * nc, 2 * nc))
    ac_full[:, 0:nc, 0:nc] = ac1
    ac_full[:, nc : 2 * nc, nc : 2 * nc] = ac1
    # u = E (cc xc + kd C_y x + kd D_yF F);  y = E (C_y x + D_yF F + D_yu cc xc)
    e_cy = np.einsum("pij,jn->pin", e, c_y)  # (P,2,n)
    e_cc = np.einsum("pij,pjk->pik", e, cc_full)  # (P,2,4)
    e_dyf = np.einsum("pij,j->pi", e, d_yf)  # (P,2)
    m = n + 2 * nc
    a = np.empty((p, m, m))
    a[:, :n, :n] = sp.a[None] + kd[:, None, None] * np.einsum("ni,pik->pnk", b_u, e_cy)
    a[:, :n, n:] = np.einsum("ni,pik->pnk", b_u, e_cc)
    a[:, n:, :n] = np.einsum("pki,pin->pkn", bc_full, e_cy)
    a[:, n:, n:] = ac_full + np.einsum("pki,ij,pjl->pkl", bc_full, d_yu, e_cc)
    b = np.empty((p, m))
    b[:, :n] = b_f[None] + kd[:, None] * np.einsum("ni,pi->pn", b_u, e_dyf)
    b[:, n:] = np.einsum("pki,pi->pk", bc_full, e_dyf)
    c = np.empty((p, m))
    c[:, :n] = c_z[None] + kd[:, None] * np.einsum("i,pin->pn", d_zu, e_cy)
    c[:, n:] = np.einsum("i,pik->pk", d_zu, e_cc)
    d = d_zf + kd * np.einsum("i,pi->p", d_zu, e_dyf)
    return a, b, c, d, well_posed


# -- H2 norm -----------------------------------------------------------------------------------


def h2_lyapunov(a: np.ndarray, b: np.ndarray, c: np.ndarray) -> float:
    """H2 norm of one stable ``(a, b, c)`` by scipy's Bartels-Stewart solver on the balanced
    realisation (``A P + P A^T + B B^T = 0``, ``||H||_2^2 = C P C^T``)."""
    ab, (scale, _perm) = scipy.linalg.matrix_balance(a, permute=False, separate=True)
    bb = np.asarray(b, dtype=float).reshape(-1, 1) / scale[:, None]
    cb = np.asarray(c, dtype=float).reshape(1, -1) * scale[None, :]
    gram = scipy.linalg.solve_continuous_lyapunov(ab, -bb @ bb.T)
    val = float((cb @ gram @ cb.T)[0, 0])
    return math.sqrt(val) if val > 0 else math.nan


def h2_batch(
    a: np.ndarray,
    b: np.ndarray,
    c: np.ndarray,
    d: np.ndarray,
    *,
    chunk: int = 1500,
    rel_guard: float = 1e7,
):
    """H2 norms and stability of stacked SISO systems.

    Parameters
    ----------
    a : numpy.ndarray
        (P, m, m).
    b, c : numpy.ndarray
        (P, m).
    d : numpy.ndarray
        (P,) direct term (a nonzero one makes the H2 norm infinite).
    chunk : int
        Points per eigen-decomposition batch (memory).
    rel_guard : float
        Points whose residue sum cancels by more than this factor (ill-conditioned
        eigenvectors) are recomputed with :func:`h2_lyapunov`.

    Returns
    -------
    h2 : numpy.ndarray
        (P,) H2 norm; ``inf`` for unstable systems or a nonzero direct term.
    max_real : numpy.ndarray
        (P,) largest real part of the poles (rad/s).
    n_fallback : int
        How many points were recomputed by the Lyapunov solver.
    """
    p = a.shape[0]
    h2 = np.empty(p)
    max_real = np.empty(p)
    n_fallback = 0
    for lo in range(0, p, chunk):
        hi = min(lo + chunk, p)
        lam, vec = np.linalg.eig(a[lo:hi])
        max_real[lo:hi] = lam.real.max(axis=1)
        bt = np.linalg.solve(vec, b[lo:hi, :, None].astype(complex))[..., 0]
        ct = np.einsum("pm,pmk->pk", c[lo:hi], vec)
        r = ct * bt  # residues of H(s) = sum r_i / (s - l_i)
        kernel = -1.0 / (lam[:, :, None] + np.conj(lam[:, None, :]))
        terms = r[:, :, None] * np.conj(r[:, None, :]) * kernel
        val = terms.sum(axis=(1, 2)).real
        mag = np.abs(terms).sum(axis=(1, 2))
        stable = max_real[lo:hi] < 0
        out = np.full(hi - lo, math.inf)
        good = stable & (val > 0) & (mag < rel_guard * np.maximum(val, 1e-300))
        out[good] = np.sqrt(val[good])
        redo = np.nonzero(stable & ~good)[0]
        for k in redo:
            out[k] = h2_lyapunov(a[lo + k], b[lo + k], c[lo + k])
            n_fallback += 1
        h2[lo:hi] = out
    h2[np.abs(d) > 0] = math.inf
    return h2, max_real, n_fallback


# -- sensitivity -------------------------------------------------------------------------------


def loop_distance(loop: str, cs: np.ndarray, g11, g12, g21, g22) -> np.ndarray:
    """Distance of the loop to the critical point (``|1 + L|``, or the smallest singular value of
    the return difference for ``'mimo'``), for the signed law response ``cs`` and the piezo
    block ``G_yu`` entries (all broadcasting)."""
    if loop == "a":
        return np.abs(1.0 - cs * g11)
    if loop == "a_closed_b":
        g11e = g11 + g12 * cs * g21 / (1.0 - cs * g22)
        return np.abs(1.0 - cs * g11e)
    if loop == "mimo":
        m11, m12, m21, m22 = 1.0 - cs * g11, -cs * g12, -cs * g21, 1.0 - cs * g22
        fro2 = np.abs(m11) ** 2 + np.abs(m12) ** 2 + np.abs(m21) ** 2 + np.abs(m22) ** 2
        det = np.abs(m11 * m22 - m12 * m21)
        smax = np.sqrt(0.5 * (fro2 + np.sqrt(np.maximum(fro2 * fro2 - 4 * det * det, 0.0))))
        return det / smax
    raise TuningInputError(f"ms_loop must be one of {tuple(LOOPS)}, got {loop!r}")


def ms_frequency_grid(sp: SubPlant, n_log: int = 1200, n_cluster: int = 41) -> np.ndarray:
    """Frequency grid (Hz) for ``min |1 + L|``: log-spaced over the plant's pole range (x0.05 ..
    x20) plus a cluster of points within +-10 half-bandwidths of every lightly damped pole."""
    wn = np.abs(sp.poles)
    wn = wn[wn > 0]
    f_lo = max(1e-3, 0.05 * wn.min() / (2 * math.pi)) if wn.size else 0.01
    f_hi = min(1e6, 20.0 * wn.max() / (2 * math.pi)) if wn.size else 1e4
    parts = [np.geomspace(f_lo, f_hi, n_log)]
    t = np.linspace(-10.0, 10.0, n_cluster)
    for p in sp.poles:
        if p.imag > 0:
            z = -p.real / abs(p)
            if z < 0.2:
                fp = abs(p) / (2 * math.pi)
                parts.append(fp * (1.0 + max(z, 1e-4) * t))
    f = np.unique(np.concatenate(parts))
    return f[f > 0]


def inv_ms_batch(
    sp: SubPlant,
    law: str,
    gain: np.ndarray,
    zeta: np.ndarray,
    wc: np.ndarray,
    loop: str = "a",
    freq_hz: np.ndarray | None = None,
    *,
    refine_iterations: int = 30,
    refine_below: float | None = None,
    omega_lp: float | None = None,
):
    """``1/Ms = min_w |1 + L(jw)|`` of the chosen loop for every point (model source).

    The minimum over a fixed grid (:func:`ms_frequency_grid`) is refined by golden-section
    search on the exact response between the grid neighbours of the minimiser.

    Parameters
    ----------
    sp : SubPlant
        The sub-plant.
    law : {'ppf', 'rfc'}
        Law.
    gain, zeta, wc : numpy.ndarray
        (P,) absolute gain, damping and controller frequency (rad/s).
    loop : str
        One of :data:`LOOPS`.
    freq_hz : numpy.ndarray, optional
        Search grid (default :func:`ms_frequency_grid`).
    refine_iterations : int
        Golden-section iterations (0: grid minimum only).
    refine_below : float, optional
        Refine only points whose grid minimum is below this value (the others cannot cross a
        constraint well below it); default: refine all.

    Returns
    -------
    inv_ms : numpy.ndarray
        (P,) the distance.
    f_at : numpy.ndarray
        (P,) frequency (Hz) where it is attained.
    """
    gain = np.atleast_1d(np.asarray(gain, dtype=float))
    zeta = np.broadcast_to(np.asarray(zeta, dtype=float), gain.shape)
    wc = np.broadcast_to(np.asarray(wc, dtype=float), gain.shape)
    return inv_ms_grid(
        sp,
        law,
        gain,
        zeta,
        wc,
        loop,
        freq_hz,
        refine_iterations=refine_iterations,
        refine_below=refine_below,
        structured=False,
        omega_lp=omega_lp,
    )


def inv_ms_grid(
    sp: SubPlant,
    law: str,
    gains: np.ndarray,
    zeta: np.ndarray,
    wc: np.ndarray,
    loop: str = "a",
    freq_hz: np.ndarray | None = None,
    *,
    refine_iterations: int = 30,
    refine_below: float | None = None,
    structured: bool = True,
    chunk_elements: int = 2_000_000,
    omega_lp: float | None = None,
):
    """:func:`inv_ms_batch` on a product grid: gains (nK,) x shapes (nS,) -> arrays (nK, nS).

    The law's unit shape is evaluated once per shape and scaled by each gain (the grid's
    structure), which is what makes a 21^3 search take a fraction of a second.  With
    ``structured=False`` the three arrays are per point (P,) instead and (P,) arrays are returned.
    """
    _check_law(law)
    if loop not in LOOPS:
        raise TuningInputError(f"ms_loop must be one of {tuple(LOOPS)}, got {loop!r}")
    f = ms_frequency_grid(sp) if freq_hz is None else np.asarray(freq_hz, dtype=float)
    g = sp.response(f)[1:, 1:]  # (2,2,nf)
    w = 2 * math.pi * f
    gains = np.atleast_1d(np.asarray(gains, dtype=float))
    zeta = np.atleast_1d(np.asarray(zeta, dtype=float))
    wc = np.atleast_1d(np.asarray(wc, dtype=float))
    if structured:
        out_shape = (gains.size, zeta.size)
        kk = np.repeat(gains, zeta.size)
        zz = np.tile(zeta, gains.size)
        ww = np.tile(wc, gains.size)
    else:
        out_shape = (gains.size,)
        kk, zz, ww = gains, zeta, wc
    inv_ms = np.empty(kk.size)
    f_at = np.empty(kk.size)
    if structured:
        ns = zeta.size
        step = max(1, chunk_elements // f.size)
        for lo in range(0, ns, step):
            hi = min(lo + step, ns)
            c1 = law_response(law, zeta[lo:hi, None], wc[lo:hi, None], w[None], omega_lp)
            q11 = c1 * g[0, 0][None] if loop == "a" else None
            for ik, kv in enumerate(gains):
                if q11 is not None:
                    dist = np.abs(1.0 - kv * q11)
                else:
                    dist = loop_distance(
                        loop, kv * c1, g[0, 0][None], g[0, 1][None], g[1, 0][None], g[1, 1][None]
                    )
                idx = np.argmin(dist, axis=1)
                sl = slice(ik * ns + lo, ik * ns + hi)
                inv_ms[sl] = dist[np.arange(hi - lo), idx]
                f_at[sl] = f[idx]
    else:
        step = max(1, chunk_elements // f.size)
        for lo in range(0, kk.size, step):
            hi = min(lo + step, kk.size)
            cs = kk[lo:hi, None] * law_response(
                law, zz[lo:hi, None], ww[lo:hi, None], w[None], omega_lp
            )
            dist = loop_distance(
                loop, cs, g[0, 0][None], g[0, 1][None], g[1, 0][None], g[1, 1][None]
            )
            idx = np.argmin(dist, axis=1)
            inv_ms[lo:hi] = dist[np.arange(hi - lo), idx]
            f_at[lo:hi] = f[idx]
    if refine_iterations > 0:
        sel = np.arange(kk.size) if refine_below is None else np.nonzero(inv_ms < refine_below)[0]
        if sel.size:
            i = np.searchsorted(f, f_at[sel])
            a_f = f[np.maximum(i - 1, 0)]
            b_f = f[np.minimum(i + 1, f.size - 1)]
            best_v, best_f = _golden(
                sp, law, loop, kk[sel], zz[sel], ww[sel], a_f, b_f, refine_iterations, omega_lp
            )
            better = best_v < inv_ms[sel]
            inv_ms[sel] = np.where(better, best_v, inv_ms[sel])
            f_at[sel] = np.where(better, best_f, f_at[sel])
    return inv_ms.reshape(out_shape), f_at.reshape(out_shape)


def _golden(sp, law, loop, gain, zeta, wc, a_f, b_f, iterations, omega_lp=None):
    """Vectorised golden-section minimisation of the loop distance over [a_f, b_f]."""
    ratio = (math.sqrt(5.0) - 1.0) / 2.0

    def value(fq: np.ndarray, m: np.ndarray) -> np.ndarray:
        g = sp.yu_response_per_point(fq)
        cs = gain[m] * law_response(law, zeta[m], wc[m], 2 * math.pi * fq, omega_lp)
        return loop_distance(loop, cs, g[:, 0, 0], g[:, 0, 1], g[:, 1, 0], g[:, 1, 1])

    everyone = np.arange(gain.size)
    lo, hi = a_f.copy(), b_f.copy()
    x1 = hi - ratio * (hi - lo)
    x2 = lo + ratio * (hi - lo)
    v1, v2 = value(x1, everyone), value(x2, everyone)
    for _ in range(iterations):
        left = v1 < v2
        # minimum in [lo, x2]: new x2 = x1, new x1 computed; else in [x1, hi]
        hi = np.where(left, x2, hi)
        lo = np.where(left, lo, x1)
        nx1 = np.where(left, hi - ratio * (hi - lo), x2)
        nx2 = np.where(left, x1, lo + ratio * (hi - lo))
        nv1 = np.where(left, 0.0, v2)
        nv2 = np.where(left, v1, 0.0)
        li = np.nonzero(left)[0]
        ri = np.nonzero(~left)[0]
        if li.size:
            nv1[li] = value(nx1[li], li)
        if ri.size:
            nv2[ri] = value(nx2[ri], ri)
        x1, x2, v1, v2 = nx1, nx2, nv1, nv2
    take1 = v1 <= v2
    return np.where(take1, v1, v2), np.where(take1, x1, x2)


def inv_ms_from_response(
    g_yu: np.ndarray,
    freq_hz: np.ndarray,
    law: str,
    gain: np.ndarray,
    zeta: np.ndarray,
    wc: np.ndarray,
    loop: str = "a",
    *,
    chunk_elements: int = 3_000_000,
    omega_lp: float | None = None,
):
    """``1/Ms`` on given response data ``g_yu`` (2, 2, nf) at ``freq_hz`` (FRD source; no
    refinement between data points).  Returns ``(inv_ms, f_at)`` like :func:`inv_ms_batch`."""
    f = np.asarray(freq_hz, dtype=float)
    inv_ms = np.empty(np.size(gain))
    f_at = np.empty(np.size(gain))
    for rows, cs in _law_response_chunks(law, gain, zeta, wc, f, chunk_elements, omega_lp):
        dist = loop_distance(
            loop, cs, g_yu[0, 0][None], g_yu[0, 1][None], g_yu[1, 0][None], g_yu[1, 1][None]
        )
        idx = np.argmin(dist, axis=1)
        inv_ms[rows] = dist[np.arange(idx.size), idx]
        f_at[rows] = f[idx]
    return inv_ms, f_at


def _law_response_chunks(law, gain, zeta, wc, freq_hz, chunk_elements, omega_lp):
    """``(rows, C_s(jw))`` over the points in chunks of about ``chunk_elements`` values: the
    signed law at every point (rows of the slice) and frequency, for the FRD functions below."""
    _check_law(law)
    gain = np.atleast_1d(np.asarray(gain, dtype=float))
    zeta = np.broadcast_to(np.asarray(zeta, dtype=float), gain.shape)
    wc = np.broadcast_to(np.asarray(wc, dtype=float), gain.shape)
    w = 2 * math.pi * np.asarray(freq_hz, dtype=float)
    step = max(1, chunk_elements // max(w.size, 1))
    for lo in range(0, gain.size, step):
        rows = slice(lo, min(lo + step, gain.size))
        yield (
            rows,
            gain[rows, None]
            * law_response(law, zeta[rows, None], wc[rows, None], w[None], omega_lp),
        )


def nyquist_encirclements(
    g_yu: np.ndarray,
    freq_hz: np.ndarray,
    law: str,
    gain: np.ndarray,
    zeta: np.ndarray,
    wc: np.ndarray,
    *,
    chunk_elements: int = 3_000_000,
    omega_lp: float | None = None,
) -> np.ndarray:
    """Encirclements of the origin by ``det(I - C_s G_yu)`` over response data (both dampers).

    The generalised Nyquist criterion for the 2x2 damper loop as the rig closes it (identical
    dampers on both leafsprings): with a stable plant (the stage held) and a stable law, the
    closed loop is stable if and only if ``det(I - C_s(jw) G_yu(jw))`` does not encircle the
    origin as ``w`` runs over the whole axis.  On data from ``f0`` to ``f1`` the count is
    ``(total phase change) / pi`` (the negative frequencies mirror the positive ones), exact when
    the loop gain is small below ``f0`` and above ``f1`` (true for RFC, whose gain vanishes at
    DC, and for any rolled-off law near Nyquist).  ``1/Ms`` is not a substitute: a lightly
    damped mode that the loop drives around ``-1`` gives a large Nyquist circle whose points can
    all stay well away from ``-1`` (measured on the sampled ``rig`` calibration at 2.8 deg:
    ``rfc_lp`` with ``K = 9`` unstable at 150 Hz with ``1/Ms = 0.21`` on the 2x2 loop).  The
    phase is unwrapped between data lines, so the lines must resolve the modes (on the sampled
    ``rig``, 0.25 Hz lines agree with the pole test; 1 Hz lines misjudge some points).

    Returns
    -------
    numpy.ndarray
        (P,) integer counts; 0 where the closed loop is stable.
    """
    tr = (g_yu[0, 0] + g_yu[1, 1])[None]
    dd = (g_yu[0, 0] * g_yu[1, 1] - g_yu[0, 1] * g_yu[1, 0])[None]
    out = np.empty(np.size(gain), dtype=int)
    for rows, c in _law_response_chunks(law, gain, zeta, wc, freq_hz, chunk_elements, omega_lp):
        det = 1.0 - c * tr + c * c * dd
        # the unwrapped phase's increments: the angle of each line's det over the previous one
        turn = np.angle(det[:, 1:] * det[:, :-1].conj()).sum(axis=1)
        out[rows] = np.rint(turn / math.pi).astype(int)
    return out


# -- frequency-domain closed loop --------------------------------------------------------------


def _f_z1_coefficients(g: np.ndarray):
    """Frequency-wise coefficients of ``H = G_zF + c (a1 + c a2) / (1 - c t + c^2 dd)``."""
    gzf, gz1, gz2 = g[0, 0], g[0, 1], g[0, 2]
    g11, g12, g21, g22 = g[1, 1], g[1, 2], g[2, 1], g[2, 2]
    gy1, gy2 = g[1, 0], g[2, 0]
    a1 = gz1 * gy1 + gz2 * gy2
    a2 = gz1 * (g12 * gy2 - g22 * gy1) + gz2 * (g21 * gy1 - g11 * gy2)
    return gzf, a1, a2, g11 + g22, g11 * g22 - g12 * g21


def closed_loop_f_z1(
    g: np.ndarray,
    freq_hz: np.ndarray,
    law: str,
    gain: np.ndarray,
    zeta: np.ndarray,
    wc: np.ndarray,
    *,
    chunk_elements: int = 4_000_000,
    omega_lp: float | None = None,
) -> np.ndarray:
    """Closed-loop F -> z1 response (P, nf) from 3x3 response data (both dampers closed).

    ``g`` is (3, 3, nf) ``[z1, V1b, V2b] x [F, V1a, V2a]``; with ``c = C_s(jw)`` the signed law,
    ``H = G_zF + c G_zu (I - c G_yu)^-1 G_yF``, written out for the 2x2 inverse as
    ``G_zF + c (a1 + c a2) / (1 - c tr(G_yu) + c^2 det(G_yu))`` (the algebraic loop is exact
    here: nothing is assumed about the direct terms).
    """
    gzf, a1, a2, tr, dd = (x[None] for x in _f_z1_coefficients(g))
    out = np.empty((np.size(gain), np.size(freq_hz)), dtype=complex)
    for rows, c in _law_response_chunks(law, gain, zeta, wc, freq_hz, chunk_elements, omega_lp):
        out[rows] = gzf + c * (a1 + c * a2) / (1.0 - c * (tr - c * dd))
    return out
