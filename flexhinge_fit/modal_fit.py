"""Modal parameters of one deflection from measured FRFs: vector fitting, then a refinement.

1. **Weights.** Each measured channel (input -> output) is weighted per frequency by the inverse
   of the standard deviation of its H1 estimate relative to its magnitude,
   ``sigma_rel^2 = (1 - gamma^2) / (2 n_avg gamma^2)`` (Bendat & Piersol), so a bin counts by its
   coherence ``gamma^2`` and a channel of small magnitude counts as much as a large one.
2. **Poles, one input at a time.** :func:`flexhinge_fit.vector_fit.vector_fit` on the channels
   of one input (common poles, ``z`` domain); the lightly damped complex poles inside the band
   that carry a visible share of some channel's response are that input's candidate modes.  Per
   input, not on all channels at once: a mode only one input excites (the holder's ``M ->
   theta`` modes) is otherwise outbid for the common poles by the other inputs' channels and
   missed (measured on a main job's ``rig`` bags: ``M -> theta`` 6.3 dB off at 46 Hz when
   fitted jointly, 0.5 dB when fitted per input).
3. **Residues and delays.** Variable projection (Golub & Pereyra): the model of a channel is
   ``sum_m r_m phi_m(f) + D psi(f)`` with ``phi_m`` the sampled response of mode ``m`` behind the
   input's actuator channel (a Pade delay, :mod:`.sampled_basis`) and ``psi`` the actuator alone;
   for given frequencies, damping ratios and delays the residues ``r`` and the feed-through ``D``
   follow by weighted linear least squares.  Each input's delay is found by a bounded search of
   its channels' weighted residual; the frequencies and damping ratios stay those of the vector
   fitting.  Modes kept from the prior model (outside the identified band) enter as known terms.
4. **Selection.** An input's candidates that none of its channels needs are dropped
   (:func:`_prune`), the survivors of all inputs are pooled (the same mode found from two
   inputs once), and the pool is pruned again on all channels.

The result is per-channel residues ``r_m[output, input] = c_m[output] b_m[input]``; the rank-one
factorisation into ``b`` and ``c`` is done by :func:`rank_one`.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

from flexhinge_fit.sampled_basis import (
    actuator_channel,
    sampled_channel_response,
    sampled_mode_response,
)
from flexhinge_fit.vector_fit import starting_poles, vector_fit

__all__ = ["ChannelData", "DeflectionFit", "FixedMode", "FittedMode", "fit_deflection", "rank_one"]

PIEZO_INPUTS = ("V1a", "V2a")
PIEZO_OUTPUTS = ("V1b", "V2b")
MAX_MODE_DAMPING = 0.1
MIN_MODE_SHARE = 0.05
BAND_MARGIN = (0.8, 1.1)
"""A mode is fitted in a channel whose data reach from 0.8 x below to 1.1 x above it."""
MAX_DELAY_MS = 2.0
DELAY_GRID_MS = 0.05
"""Delays searched on a grid first: the residual is periodic in the delay with the period of
the highest fitted mode (1.3 ms at 750 Hz), so a local search alone can end a period off."""
MODEL_ERROR_FLOOR = 0.02
"""Relative error below which a bin is not trusted more (what the model cannot represent:
holder reactions, quantisation), so that a few bins of coherence 0.9999 do not rule the fit."""


@dataclass(frozen=True)
class ChannelData:
    """One measured channel: ``output`` over ``input`` at the FRF's frequencies."""

    input: str
    output: str
    freq_hz: np.ndarray
    response: np.ndarray
    coherence: np.ndarray
    n_averages: int

    def weights(self) -> np.ndarray:
        """Inverse relative standard deviation of the H1 estimate per bin (0 where unusable)."""
        g2 = np.clip(np.nan_to_num(self.coherence, nan=0.0), 1e-6, 0.9999)
        sigma_rel = np.sqrt(
            (1.0 - g2) / (2.0 * max(self.n_averages, 1) * g2) + MODEL_ERROR_FLOOR**2
        )
        mag = np.abs(self.response)
        ok = np.isfinite(self.response) & (mag > 0)
        w = np.zeros(self.response.shape)
        w[ok] = 1.0 / (sigma_rel[ok] * mag[ok])
        return w


@dataclass(frozen=True)
class FixedMode:
    """A mode taken as known (from the prior model): its b and c over the channel names."""

    name: str
    frequency_hz: float
    damping: float
    b: Mapping[str, float]
    c: Mapping[str, float]


@dataclass(frozen=True)
class FittedMode:
    """A mode fitted at one deflection.

    Attributes
    ----------
    frequency_hz, damping : float
        Natural frequency and damping ratio.
    residues : dict
        ``(output, input) -> c[output] b[input]`` over the measured channels.
    residue_sigma : dict
        Their standard errors (from the weighted least squares).
    residue_share : dict
        How much of each channel's measured response the mode accounts for next to its
        frequency (0-1, :func:`_share`): its visibility in that channel.
    """

    frequency_hz: float
    damping: float
    residues: dict[tuple[str, str], float]
    residue_sigma: dict[tuple[str, str], float] = field(default_factory=dict)
    residue_share: dict[tuple[str, str], float] = field(default_factory=dict)


@dataclass
class DeflectionFit:
    """The fit at one deflection.

    Attributes
    ----------
    deflection_deg : float
        Deflection.
    modes : list of FittedMode
        In increasing frequency.
    feedthrough : dict
        ``(output, input) -> D`` for the piezo pairs.
    delays_s : dict
        Input -> fitted actuator delay.
    rms_error : dict
        ``(output, input) ->`` weighted RMS residual (1 = the noise level the coherence implies).
    band_hz : dict
        Input -> (lowest, highest) fitted frequency.
    vector_fit_poles : int
        Poles the vector fitting ended with (all, before the selection).
    """

    deflection_deg: float
    modes: list[FittedMode]
    feedthrough: dict[tuple[str, str], float]
    delays_s: dict[str, float]
    rms_error: dict[tuple[str, str], float] = field(default_factory=dict)
    band_hz: dict[str, tuple[float, float]] = field(default_factory=dict)
    vector_fit_poles: int = 0


def _initial_modes(
    channels: Sequence[ChannelData], sample_rate_hz: float, n_pairs: int
) -> tuple[list[tuple[float, float]], int]:
    """(frequency, damping) of the modes vector fitting finds in the channels, and the number
    of complex poles it ended with."""
    grid = np.unique(np.concatenate([ch.freq_hz for ch in channels]))
    data = np.full((len(channels), grid.size), 0j)
    weights = np.zeros((len(channels), grid.size))
    for i, ch in enumerate(channels):
        idx = np.searchsorted(grid, ch.freq_hz)
        w = ch.weights()
        data[i, idx] = np.nan_to_num(ch.response)
        weights[i, idx] = w / max(np.median(w[w > 0]), 1e-300)
    z = np.exp(2j * math.pi * grid / sample_rate_hz)
    fit = vector_fit(z, data, weights, starting_poles(grid, sample_rate_hz, n_pairs))
    lo, hi = grid.min(), grid.max()
    found: list[tuple[float, float, float]] = []
    for n, pole in enumerate(fit.poles):
        if pole.imag <= 0:
            continue
        s = np.log(pole) * sample_rate_hz
        f_hz, zeta = abs(s) / (2 * math.pi), -s.real / abs(s)
        if not (0 < zeta < MAX_MODE_DAMPING and 0.9 * lo <= f_hz <= 1.02 * hi):
            continue
        # its share of the data at the measured bins next to it: a pole narrower than the bin
        # spacing that sits between bins (fitting one odd bin) has no share there
        near = np.argsort(np.abs(grid - f_hz))[:6]
        zk = np.exp(2j * math.pi * grid[near] / sample_rate_hz)
        share = 0.0
        for i in range(len(channels)):
            r = fit.residues[i, n]
            part = np.abs(r / (zk - pole) + np.conj(r) / (zk - np.conj(pole)))
            whole = np.abs(data[i, near])
            ok = (weights[i, near] > 0) & (whole > 0)
            if ok.any():
                share = max(share, float(np.max(part[ok] / whole[ok])))
        if share >= MIN_MODE_SHARE:
            found.append((f_hz, zeta, share))
    found.sort()
    merged: list[tuple[float, float, float]] = []
    for mode in found:
        if merged and mode[0] < 1.01 * merged[-1][0]:
            if mode[2] > merged[-1][2]:
                merged[-1] = mode
            continue
        merged.append(mode)
    return [(f, z) for f, z, _ in merged], int(np.sum(fit.poles.imag > 0))


def _log_parameters(modes: Sequence[tuple[float, float]]) -> np.ndarray:
    """The nonlinear parameters of :class:`_Projection`: log frequencies, then log dampings."""
    return np.array([math.log(f) for f, _ in modes] + [math.log(z) for _, z in modes])


def _same_mode(a: tuple[float, float], b: tuple[float, float]) -> bool:
    """Two (frequency, damping) poles closer in ``s`` than half the wider one's half-power
    half-width ``zeta w``: the same mode found from two inputs.  (The parasitic mode at 45.6 Hz,
    0.5 %, and a holder mode at 46.0 Hz, 1 %, at 2.8 deg are two.)"""
    (fa, za), (fb, zb) = a, b
    sa = 2 * math.pi * fa * complex(-za, math.sqrt(1 - za * za))
    sb = 2 * math.pi * fb * complex(-zb, math.sqrt(1 - zb * zb))
    return abs(sa - sb) < 0.5 * max(za * abs(sa), zb * abs(sb))


def _input_modes(
    channels: Sequence[ChannelData],
    sample_rate_hz: float,
    n_pairs: int,
    fixed_modes: Sequence[FixedMode],
    delays_s: Mapping[str, float] | None,
    keep_ratio: float,
) -> tuple[list[tuple[float, float]], int, dict[str, float]]:
    """The modes each input's channels need, pooled over the inputs (see the module docstring).

    Returns the pooled (frequency, damping) list, the vector fittings' pole count, and each
    input's delay (searched with that input's own candidates unless ``delays_s`` gives it).
    """
    pooled: list[tuple[float, float]] = []
    n_vf = 0
    delays: dict[str, float] = {}
    for name in sorted({ch.input for ch in channels}):
        mine = [ch for ch in channels if ch.input == name]
        found, n = _initial_modes(mine, sample_rate_hz, n_pairs)
        n_vf += n
        if not found:
            continue
        x = _log_parameters(found)
        if delays_s is None:
            probe = _Projection(mine, sample_rate_hz, len(found), [name], fixed_modes, None)
            delays[name] = _delay_search(probe, x, [name])[name]
        else:
            delays[name] = delays_s[name]
        problem = _Projection(
            mine, sample_rate_hz, len(found), [name], fixed_modes, {name: delays[name]}
        )
        keep = _prune(problem, x, keep_ratio) if len(found) > 1 else [0]
        for k in keep:
            if not any(_same_mode(found[k], other) for other in pooled):
                pooled.append(found[k])
    return sorted(pooled), n_vf, delays


class _Projection:
    """Weighted residual of the channels for given nonlinear parameters (variable projection)."""

    def __init__(
        self,
        channels: Sequence[ChannelData],
        sample_rate_hz: float,
        n_modes: int,
        inputs: Sequence[str],
        fixed: Sequence[FixedMode],
        fixed_delays: Mapping[str, float] | None,
    ) -> None:
        self.channels = channels
        self.fs = sample_rate_hz
        self.n_modes = n_modes
        self.inputs = list(inputs)
        self.fixed = fixed
        self.fixed_delays = fixed_delays
        self.weights = [ch.weights() for ch in channels]
        self._cache_key: bytes | None = None
        self._cache: dict = {}

    def unpack(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray, dict[str, float]]:
        m = self.n_modes
        f, zeta = np.exp(x[:m]), np.exp(x[m : 2 * m])
        if self.fixed_delays is not None:
            delays = dict(self.fixed_delays)
        else:
            delays = {name: float(x[2 * m + k]) * 1e-3 for k, name in enumerate(self.inputs)}
        return f, zeta, delays

    def solve(self, x: np.ndarray, keep: Sequence[int] | None = None):
        f, zeta, delays = self.unpack(x)
        key = x.tobytes()
        if self._cache_key != key:  # the bases depend on x only: reused while pruning
            self._cache_key, self._cache = key, {}
        bases = self._cache
        idx = np.arange(self.n_modes) if keep is None else np.asarray(list(keep), dtype=int)
        out = []
        coefs = []
        for ch, w in zip(self.channels, self.weights, strict=True):
            if ch.input not in bases:
                act = actuator_channel(ch.input, delays[ch.input])
                cols = [
                    sampled_mode_response(fi, zi, act, ch.freq_hz, self.fs)
                    for fi, zi in zip(f, zeta, strict=True)
                ]
                psi = sampled_channel_response(act, ch.freq_hz, self.fs)
                fixed = [
                    sampled_mode_response(fm.frequency_hz, fm.damping, act, ch.freq_hz, self.fs)
                    for fm in self.fixed
                ]
                bases[ch.input] = (np.column_stack(cols), psi, fixed)
            phi, psi, fixed = bases[ch.input]
            phi = phi[:, idx]
            target = np.nan_to_num(ch.response).copy()
            for fm, resp in zip(self.fixed, fixed, strict=True):
                target -= fm.c.get(ch.output, 0.0) * fm.b.get(ch.input, 0.0) * resp
            has_d = ch.input in PIEZO_INPUTS and ch.output in PIEZO_OUTPUTS
            # a mode outside this channel's band is not identifiable in it (its residue would
            # only absorb the misfit): left out of the channel, its residue there unknown
            inside = (f[idx] >= BAND_MARGIN[0] * ch.freq_hz.min()) & (
                f[idx] <= BAND_MARGIN[1] * ch.freq_hz.max()
            )
            a = np.column_stack([phi[:, inside], psi]) if has_d else phi[:, inside]
            aw = a * w[:, None]
            tw = target * w
            scale = np.linalg.norm(aw, axis=0)
            scale[scale == 0] = 1.0
            design = np.vstack([aw.real, aw.imag]) / scale
            sol, *_ = np.linalg.lstsq(design, np.concatenate([tw.real, tw.imag]))
            sol = sol / scale
            res = aw @ sol - tw
            out.append(np.concatenate([res.real, res.imag]))
            # standard errors of the coefficients: diag((A^T A)^-1) times the residual variance
            dof = max(design.shape[0] - design.shape[1], 1)
            var = float(np.sum(np.abs(res) ** 2)) / dof
            sigma = np.sqrt(np.diag(np.linalg.pinv(design.T @ design)) * var) / scale
            r = np.full(idx.size, np.nan)
            r_sigma = np.full(idx.size, np.nan)
            n_in = int(inside.sum())
            r[inside] = sol[:n_in]
            r_sigma[inside] = sigma[:n_in]
            coefs.append((r, r_sigma, float(sol[-1]) if has_d else None))
        return np.concatenate(out), coefs, (f, zeta, delays)

    def residual(self, x: np.ndarray) -> np.ndarray:
        return self.solve(x)[0]

    def mode_bases(self, input_name: str) -> np.ndarray:
        """The modes' sampled responses (n_freq, n_modes) on ``input_name``'s channels at the
        parameters of the last :meth:`solve`."""
        return self._cache[input_name][0]


SHARE_BINS = 3
"""Measured bins nearest a mode over which its share of a channel is taken."""


def _share(
    channel: ChannelData, weights: np.ndarray, part: np.ndarray, frequency_hz: float
) -> float:
    """How much of a channel's measured response a mode accounts for next to its frequency:
    the largest ``|mode term| / |H|`` over the :data:`SHARE_BINS` nearest usable bins (weight
    above 0), at most 1 (0 without a usable bin)."""
    whole = np.abs(np.nan_to_num(channel.response))
    usable = np.flatnonzero((weights > 0) & (whole > 0))
    if usable.size == 0:
        return 0.0
    near = usable[np.argsort(np.abs(channel.freq_hz[usable] - frequency_hz))[:SHARE_BINS]]
    return float(min(np.max(np.abs(part[near]) / whole[near]), 1.0))


def _delay_search(problem: _Projection, x_modes: np.ndarray, inputs: Sequence[str]) -> dict:
    """Each input's delay by a bounded scalar search (it only moves that input's channels)."""
    from scipy.optimize import minimize_scalar

    delays = {name: 0.0 for name in inputs}
    for name in inputs:
        sub = _Projection(
            [ch for ch in problem.channels if ch.input == name],
            problem.fs,
            problem.n_modes,
            [name],
            problem.fixed,
            None,
        )

        def cost(ms: float, sub=sub) -> float:
            return float(np.sum(sub.residual(np.concatenate([x_modes, [ms]])) ** 2))

        grid = np.arange(0.0, MAX_DELAY_MS + 1e-9, DELAY_GRID_MS)
        k = int(np.argmin([cost(v) for v in grid]))
        lo, hi = grid[max(k - 1, 0)], grid[min(k + 1, grid.size - 1)]
        best = minimize_scalar(cost, bounds=(lo, hi), method="bounded", options={"xatol": 1e-5})
        delays[name] = float(best.x) * 1e-3
    return delays


def _prune(problem: _Projection, x: np.ndarray, keep_ratio: float) -> list[int]:
    """Modes whose removal raises some channel's weighted residual by more than ``keep_ratio``."""
    m = problem.n_modes
    keep = list(range(m))
    changed = True
    while changed and len(keep) > 1:
        changed = False
        base = _channel_costs(problem, x, keep)
        gains = []
        for k in keep:
            trial = [j for j in keep if j != k]
            costs = _channel_costs(problem, x, trial)
            gains.append(max(c / max(b, 1e-300) for c, b in zip(costs, base, strict=True)))
        weakest = int(np.argmin(gains))
        if gains[weakest] < 1.0 + keep_ratio:
            del keep[weakest]
            changed = True
    return keep


def _channel_costs(problem: _Projection, x: np.ndarray, keep: Sequence[int]) -> list[float]:
    res = problem.solve(x, keep)[0]
    out, start = [], 0
    for ch in problem.channels:
        n = 2 * ch.freq_hz.size
        out.append(float(np.sum(res[start : start + n] ** 2)))
        start += n
    return out


def fit_deflection(
    deflection_deg: float,
    channels: Sequence[ChannelData],
    sample_rate_hz: float,
    *,
    fixed_modes: Sequence[FixedMode] = (),
    delays_s: Mapping[str, float] | None = None,
    initial: Sequence[tuple[float, float]] | None = None,
    n_pairs: int = 16,
    keep_ratio: float = 0.05,
) -> DeflectionFit:
    """Fit the modes, feed-through and actuator delays of one deflection.

    The modes' frequencies and damping ratios are those of the vector fitting of each input's
    channels (exact on noise-free data of the sampled rig); each input's delay is found by a
    bounded scalar search of the weighted residual of its channels (residues and feed-through by
    linear least squares at every trial delay), and modes that no channel needs (removing one
    raises no channel's weighted residual by ``keep_ratio`` or more) are removed one at a time,
    first among each input's candidates on its channels, then among the pooled survivors on all
    channels.  With ``initial`` given, those modes are used as they are (no search, no pruning).

    Parameters
    ----------
    deflection_deg : float
        The deflection the data were measured at.
    channels : sequence of ChannelData
        The measured channels.
    sample_rate_hz : float
        The rig's sample rate.
    fixed_modes : sequence of FixedMode
        Known modes (taken from a prior model, outside the band).
    delays_s : mapping, optional
        Actuator delays to hold fixed (input -> s); fitted when omitted.
    initial : sequence of (frequency_hz, damping), optional
        The modes (default: from vector fitting).
    n_pairs : int
        Complex starting pole pairs of the vector fitting.
    keep_ratio : float
        Pruning threshold (see above).

    Returns
    -------
    DeflectionFit
        The fitted modes and terms.
    """
    inputs = sorted({ch.input for ch in channels})
    n_vf = 0
    prune = initial is None
    if initial is None:
        initial, n_vf, found_delays = _input_modes(
            channels, sample_rate_hz, n_pairs, fixed_modes, delays_s, keep_ratio
        )
        if delays_s is None and set(found_delays) == set(inputs):
            delays_s = found_delays
    m = len(initial)
    x_modes = _log_parameters(initial)
    if delays_s is None:
        probe = _Projection(channels, sample_rate_hz, m, inputs, fixed_modes, None)
        delays_s = _delay_search(probe, x_modes, inputs)
    problem = _Projection(channels, sample_rate_hz, m, inputs, fixed_modes, delays_s)
    if prune and m > 1:
        keep = _prune(problem, x_modes, keep_ratio)
        x_modes = np.concatenate([x_modes[:m][keep], x_modes[m:][keep]])
        m = len(keep)
        problem = _Projection(channels, sample_rate_hz, m, inputs, fixed_modes, delays_s)
    res, coefs, (f, zeta, delays) = problem.solve(x_modes)
    modes = [FittedMode(float(f[k]), float(zeta[k]), {}) for k in range(m)]
    feedthrough: dict[tuple[str, str], float] = {}
    rms: dict[tuple[str, str], float] = {}
    start = 0
    for ch, w, (r, r_sigma, d) in zip(channels, problem.weights, coefs, strict=True):
        phi = problem.mode_bases(ch.input)
        for k in range(m):
            if np.isfinite(r[k]):
                key = (ch.output, ch.input)
                modes[k].residues[key] = float(r[k])
                modes[k].residue_sigma[key] = float(r_sigma[k])
                modes[k].residue_share[key] = _share(ch, w, r[k] * phi[:, k], float(f[k]))
        if d is not None:
            feedthrough[(ch.output, ch.input)] = d
        n = 2 * ch.freq_hz.size
        part = res[start : start + n]
        start += n
        used = max(int(np.count_nonzero(w)), 1)
        rms[(ch.output, ch.input)] = float(math.sqrt(np.sum(part**2) / used))
    order = np.argsort([md.frequency_hz for md in modes])
    band = {
        name: (
            float(min(ch.freq_hz.min() for ch in channels if ch.input == name)),
            float(max(ch.freq_hz.max() for ch in channels if ch.input == name)),
        )
        for name in inputs
    }
    return DeflectionFit(
        float(deflection_deg),
        [modes[k] for k in order],
        feedthrough,
        {k: float(v) for k, v in delays.items()},
        rms,
        band,
        n_vf,
    )


def rank_one(
    residues: Mapping[tuple[str, str], float],
    sigma: Mapping[tuple[str, str], float],
    outputs: Sequence[str],
    inputs: Sequence[str],
) -> tuple[dict[str, float], dict[str, float]]:
    """``c[output]``, ``b[input]`` with ``c b ~ residues`` over the measured channels.

    Weighted rank-one approximation: ``scipy.optimize.least_squares`` on
    ``(c_o b_i - r_oi) / sigma_oi`` (``sigma`` the standard errors of the residues), started
    from the SVD of the row- and column-equilibrated matrix (unmeasured entries 0).  Entries
    such as ``F -> V1b`` are the only link between the ``F``/``z1`` block and the piezo block,
    so they must be fitted, not outweighed: an alternating scheme converges far too slowly with
    weights that span ten decades.  The ``b`` / ``c`` split is fixed by the caller.
    """
    from scipy.optimize import least_squares

    keys = [
        (o, i)
        for (o, i) in residues
        if o in outputs
        and i in inputs
        and sigma.get((o, i), 0.0) > 0
        and np.isfinite(sigma[(o, i)])
    ]
    if not keys:
        return {o: 0.0 for o in outputs}, {i: 0.0 for i in inputs}
    rows = [outputs.index(o) for o, _ in keys]
    cols = [inputs.index(i) for _, i in keys]
    r = np.array([residues[k] for k in keys])
    s = np.array([sigma[k] for k in keys])
    mat = np.zeros((len(outputs), len(inputs)))
    mat[rows, cols] = r
    row_scale = np.max(np.abs(mat), axis=1)
    col_scale = np.max(np.abs(mat), axis=0)
    row_scale[row_scale == 0] = 1.0
    col_scale[col_scale == 0] = 1.0
    u, sv, vt = np.linalg.svd(mat / np.outer(row_scale, col_scale))
    c0 = u[:, 0] * math.sqrt(sv[0]) * row_scale
    b0 = vt[0] * math.sqrt(sv[0]) * col_scale
    n_out = len(outputs)

    def residual(x: np.ndarray) -> np.ndarray:
        return (x[:n_out][rows] * x[n_out:][cols] - r) / s

    x = least_squares(residual, np.concatenate([c0, b0]), x_scale="jac", method="trf").x
    seen_o = set(rows)
    seen_i = set(cols)
    c = [float(x[k]) if k in seen_o else 0.0 for k in range(n_out)]
    b = [float(x[n_out + k]) if k in seen_i else 0.0 for k in range(len(inputs))]
    return dict(zip(outputs, c, strict=True)), dict(zip(inputs, b, strict=True))
