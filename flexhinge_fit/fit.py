"""Fit a calibration (the shipped ``.toml`` form) to identification bags: the Python API.

:func:`fit_calibration` takes :class:`~flexhinge_fit.measurements.Measurements` (from
:func:`~flexhinge_fit.measurements.load_measurements`) and a prior calibration, and returns a
:class:`FittedCalibration` whose ``text`` is a calibration file that ``flexhinge-plant -p
model:=fitted.toml`` and the tuner load like a shipped one.

Steps:

1. At every deflection, the modes, feed-through and actuator delays are fitted to the measured
   channels (:func:`flexhinge_fit.modal_fit.fit_deflection`: vector fitting, then variable
   projection), with each actuator's delay free.
2. The actuator channels are one per input in the file, not per deflection: each input's delay
   is the median of its per-deflection values, and every deflection is fitted again with the
   delays held there (the spread is reported).
3. The modes are matched across deflections by frequency and visibility pattern (the same
   set at every deflection, as the file requires; a mode not found at every deflection is left
   out and named in the notes); the parasitic mode is the one with the largest ``F -> z1`` peak
   in 12-200 Hz. Each mode's residues ``r[out, in] = c[out] b[in]`` are factored into ``b`` and
   ``c`` (rank one), split so that ``|b| = |c|`` on the mode's strongest collocated pair (``F ->
   z1``, ``V1a -> V1b``, ``V2a -> V2b`` or ``M -> theta``: the mass-normalised convention of the
   shipped files) with the same signs at every deflection, so that the plant's PCHIP
   interpolation between the tabulated deflections is smooth.
4. Between the tabulated deflections the frequencies follow the support-compliance law by default
   (``meta.frequency_law = "support_compliance"``: ``1/f**2`` interpolated against
   ``sin(theta)**2``, :class:`flexhinge_plant.interpolation.SupportComplianceTable`), the physics of
   a leafspring's support stiffness, rather than a cubic in the deflection; every other parameter
   is interpolated by the plant's PCHIP.
5. What the bags cannot show is taken from the prior calibration and marked so: modes outside
   the identified band (e.g. the 0.8 Hz nominal rotation when only 3-950 Hz was excited; they
   enter the fit as known terms), inputs not excited (their actuator channel, their column of
   the feed-through).  Modes inside the band that no measured channel sees are not in the file.
"""

from __future__ import annotations

import math
import statistics
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from scipy.optimize import linear_sum_assignment

from flexhinge_fit.calibration_toml import calibration_text
from flexhinge_fit.measurements import FitDataError, Measurements
from flexhinge_fit.modal_fit import DeflectionFit, FittedMode, FixedMode, fit_deflection
from flexhinge_fit.mode_factors import mode_factors
from flexhinge_fit.sampled_basis import PADE_ORDER
from flexhinge_plant.interpolation import FREQUENCY_LAWS

__all__ = ["FittedCalibration", "fit_calibration"]

INPUTS = ("M", "F", "V1a", "V2a")
OUTPUTS = ("theta", "z1", "z2", "V1b", "V2b")
COLLOCATED = (("z1", "F"), ("V1b", "V1a"), ("V2b", "V2a"), ("theta", "M"))
PEAK_BAND_HZ = (12.0, 200.0)
PARASITIC = "parasitic_z"


@dataclass
class FittedCalibration:
    """A fitted calibration.

    Attributes
    ----------
    document : dict
        The calibration as :func:`flexhinge_plant.calibration.parse_calibration` reads it.
    text : str
        The ``.toml`` text.
    fits : dict
        Deflection -> :class:`~flexhinge_fit.modal_fit.DeflectionFit` (second pass).
    delays_s : dict
        Input -> fitted actuator delay (s).
    delay_spread_s : dict
        Input -> (min, max) of the per-deflection delays of the first pass.
    notes : list of str
        What was taken from the prior, channels left out, modes dropped.
    """

    document: dict[str, Any]
    text: str
    fits: dict[float, DeflectionFit]
    delays_s: dict[str, float]
    delay_spread_s: dict[str, tuple[float, float]]
    notes: list[str] = field(default_factory=list)

    def write(self, path: str | Path) -> Path:
        """Write the ``.toml`` file."""
        path = Path(path)
        path.write_text(self.text)
        return path

    def model(self):
        """The fitted calibration as a plant model (``DeflectionModel``)."""
        import tomllib

        from flexhinge_plant.calibration import parse_calibration
        from flexhinge_plant.modal_model import DeflectionModel

        return DeflectionModel(
            parse_calibration(tomllib.loads(self.text), self.document["meta"]["name"])
        )


def _prior_fixed_modes(
    prior, deg: float, bands: Mapping[str, tuple[float, float]]
) -> list[FixedMode]:
    """The prior's modes at a deflection that lie outside the fitted band of every measured input
    that excites them (they enter the fit as known terms and go into the file as they are)."""
    lo, hi = prior.deflection_range_deg
    p = prior.modes_at(min(max(deg, lo), hi))
    kept = []
    for k, name in enumerate(p.names):
        f = float(p.frequency_hz[k])
        seen = [bands[i] for j, i in enumerate(INPUTS) if i in bands and p.b[k][j] != 0.0]
        if any(0.8 * b_lo <= f <= 1.1 * b_hi for b_lo, b_hi in seen):
            continue
        kept.append(
            FixedMode(
                name,
                f,
                float(p.damping[k]),
                dict(zip(INPUTS, map(float, p.b[k]), strict=True)),
                dict(zip(OUTPUTS, map(float, p.c[:, k]), strict=True)),
            )
        )
    return kept


def _parasitic_peak(mode) -> float:
    """A mode's ``F -> z1`` peak (``r / (2 zeta w^2)``) if it lies in the peak band, else 0."""
    r = abs(mode.residues.get(("z1", "F"), 0.0))
    w = 2 * math.pi * mode.frequency_hz
    inside = PEAK_BAND_HZ[0] <= mode.frequency_hz <= PEAK_BAND_HZ[1]
    return r / (2 * mode.damping * w * w) if inside else 0.0


MATCH_SHAPE_WEIGHT = 1.0
"""Weight of the visibility-pattern dissimilarity (``1 - cosine``) in the matching cost."""
MATCH_STRENGTH_WEIGHT = 0.25
"""Weight of ``|ln|`` of the ratio of the two visibility patterns' norms in the matching cost."""
MATCH_LEAVE_OUT_COST = 0.5
"""Cost of leaving a mode unmatched: a pair costing more is not the same mode (with identical
visibility, a frequency change of more than a factor ``exp(0.5) = 1.65``)."""


def _residue_scale(fits: Mapping[float, DeflectionFit]) -> dict[tuple[str, str], float]:
    """Channel -> the largest ``|residue|`` any mode has on it at any deflection."""
    scale: dict[tuple[str, str], float] = {}
    for fit in fits.values():
        for mode in fit.modes:
            for key, r in mode.residues.items():
                scale[key] = max(scale.get(key, 0.0), abs(r))
    return scale


def _match_cost(a: FittedMode, b: FittedMode) -> float:
    """How unlike two modes at two deflections are: ``|ln(f_a / f_b)|``, plus
    :data:`MATCH_SHAPE_WEIGHT` times ``1 - cosine`` of their visibility patterns (each channel's
    share of the measured response the mode accounts for next to its frequency,
    ``FittedMode.residue_share``, over the channels both were measured on), plus
    :data:`MATCH_STRENGTH_WEIGHT` times ``|ln|`` of the ratio of the patterns' norms.  Same
    frequency, same channels, same visibility: 0.  The shape term keeps a mode the piezo pairs
    see from being taken for a nearby one only ``F -> z2`` sees; the strength term keeps a
    fitting artefact that explains a few per cent of a channel from being taken for a mode that
    explains all of it.  Shares rather than residues: a residue of a channel that no mode
    dominates (``F -> z2`` next to the fixed shaker mode) would set that channel's scale and
    make an artefact look like a mode (measured on exact ``rig`` responses: the 153 Hz mode at 0
    deg taken for the 204 Hz one at 8.5 deg instead of the 141 Hz one)."""
    keys = [k for k in a.residue_share if k in b.residue_share]
    pa = np.array([a.residue_share[k] for k in keys])
    pb = np.array([b.residue_share[k] for k in keys])
    na, nb = float(np.linalg.norm(pa)), float(np.linalg.norm(pb))
    cost = abs(math.log(a.frequency_hz / b.frequency_hz))
    if na == 0.0 or nb == 0.0:
        return cost + MATCH_SHAPE_WEIGHT + MATCH_STRENGTH_WEIGHT * 10.0
    shape = 1.0 - float(pa @ pb) / (na * nb)
    return cost + MATCH_SHAPE_WEIGHT * shape + MATCH_STRENGTH_WEIGHT * abs(math.log(na / nb))


def _assign(cost: np.ndarray, leave_out: float) -> list[tuple[int, int]]:
    """Minimum-cost matching of rows to columns in which any row or column may stay unmatched
    at ``leave_out`` each (``linear_sum_assignment`` on the matrix padded with one "left out"
    slot per row and per column)."""
    n, m = cost.shape
    big = 1e6
    padded = np.zeros((n + m, m + n))
    padded[:n, :m] = cost
    padded[:n, m:] = np.where(np.eye(n, dtype=bool), leave_out, big)
    padded[n:, :m] = np.where(np.eye(m, dtype=bool), leave_out, big)
    rows, cols = linear_sum_assignment(padded)
    return [(int(r), int(c)) for r, c in zip(rows, cols, strict=True) if r < n and c < m]


def _match(fits: dict[float, DeflectionFit], notes: list[str]) -> list[list[int]]:
    """Indices of the same modes at every deflection, dropping the rest; the parasitic group first.

    The parasitic mode (largest ``F -> z1`` peak in 12-200 Hz) is matched to itself: it moves by
    a factor of two over the deflections, past other modes.  The others are matched to those of
    the deflection with fewest modes (``scipy.optimize.linear_sum_assignment``) at the cost of
    :func:`_match_cost` (frequency and visibility pattern).  A mode whose best pair costs
    more than :data:`MATCH_LEAVE_OUT_COST` stays unmatched; a mode unmatched at any deflection is
    left out of the file, which needs the same modes everywhere (each is named in ``notes``).
    """
    degs = sorted(fits)
    par = {d: int(np.argmax([_parasitic_peak(m) for m in fits[d].modes])) for d in degs}
    ref = min(degs, key=lambda d: len(fits[d].modes))
    others = {d: [k for k in range(len(fits[d].modes)) if k != par[d]] for d in degs}
    found: dict[float, dict[int, int]] = {}
    for d in degs:
        mine, theirs = others[d], others[ref]
        here, there = fits[d].modes, fits[ref].modes
        cost = np.array([[_match_cost(here[k], there[j]) for j in theirs] for k in mine]).reshape(
            len(mine), len(theirs)
        )
        found[d] = {theirs[c]: mine[r] for r, c in _assign(cost, MATCH_LEAVE_OUT_COST)}
    kept = [j for j in others[ref] if all(j in found[d] for d in degs)]
    for d in degs:
        used = {found[d][j] for j in kept}
        for k in sorted(set(others[d]) - used):
            notes.append(
                f"{d:g} deg: the mode at {fits[d].modes[k].frequency_hz:.1f} Hz is not found at "
                "every deflection and is left out (the file needs the same modes everywhere)"
            )
    return [[par[d] for d in degs]] + [[found[d][j] for d in degs] for j in kept]


def _index_of(fit: DeflectionFit, mode: FittedMode) -> int:
    """The index in ``fit.modes`` of the mode with ``mode``'s frequency and damping (a fit
    started from given modes keeps them)."""
    return int(
        np.argmin(
            [
                abs(m.frequency_hz - mode.frequency_hz) + abs(m.damping - mode.damping)
                for m in fit.modes
            ]
        )
    )


def _balance(
    c: dict[str, float], b: dict[str, float], pair: tuple[str, str]
) -> tuple[dict[str, float], dict[str, float]]:
    out, inp = pair
    if abs(c[out]) > 0 and abs(b[inp]) > 0:
        alpha = math.sqrt(abs(c[out]) / abs(b[inp]))
        b = {k: v * alpha for k, v in b.items()}
        c = {k: v / alpha for k, v in c.items()}
    if b[inp] < 0:
        b = {k: -v for k, v in b.items()}
        c = {k: -v for k, v in c.items()}
    return c, b


def _mode_tables(
    fits: dict[float, DeflectionFit], groups: list[list[int]], notes: list[str]
) -> dict[float, list[dict[str, Any]]]:
    degs = sorted(fits)
    scale = _residue_scale(fits)
    parasitic = int(
        np.argmax(
            [sum(_parasitic_peak(fits[d].modes[g[i]]) for i, d in enumerate(degs)) for g in groups]
        )
    )
    tables: dict[float, list[dict[str, Any]]] = {d: [] for d in degs}
    names = set()
    for j, group in enumerate(groups):
        first = fits[degs[0]].modes[group[0]]
        pair = max(
            COLLOCATED,
            key=lambda p: (
                abs(first.residues.get(p, 0.0)) / scale.get(p, 1.0) if scale.get(p) else 0.0
            ),
        )
        if j == parasitic:
            name = PARASITIC
        else:
            name = f"mode_{first.frequency_hz:.0f}hz"
            while name in names:
                name += "_"
        names.add(name)
        modes = {d: fits[d].modes[group[i]] for i, d in enumerate(degs)}
        factors = mode_factors(modes, OUTPUTS, INPUTS, name, notes)
        for d, mode in modes.items():
            c, b = _balance(*factors[d], pair)
            tables[d].append(
                {
                    "name": name,
                    "frequency_hz": mode.frequency_hz,
                    "damping": mode.damping,
                    "b": b,
                    "c": c,
                }
            )
    return tables


def fit_calibration(
    measurements: Measurements,
    *,
    prior: str | Path = "model",
    name: str = "fitted",
    n_pairs: int = 16,
    frequency_law: str = "support_compliance",
) -> FittedCalibration:
    """Fit a calibration to measured FRFs.

    Parameters
    ----------
    measurements : Measurements
        The measured channels per deflection.
    prior : str or pathlib.Path
        Calibration (shipped name or ``.toml``) for what the bags do not show.
    name : str
        ``meta.name`` of the fitted calibration.
    n_pairs : int
        Starting pole pairs of the vector fitting.
    frequency_law : str
        ``meta.frequency_law`` of the fitted file (one of
        :data:`flexhinge_plant.interpolation.FREQUENCY_LAWS`); ``"pchip"`` where the file cannot
        be symmetric (a negative deflection measured), with a note.

    Returns
    -------
    FittedCalibration
        The document, its text and the fit details.

    Raises
    ------
    FitDataError
        If fewer than one deflection was measured or no mode is found.
    """
    from flexhinge_plant.modal_model import DeflectionModel

    prior_model = DeflectionModel.from_file(prior)
    degs = measurements.deflections_deg
    if not degs:
        raise FitDataError("no deflection with usable channels in the bags")
    fs = measurements.sample_rate_hz
    notes = list(measurements.skipped)
    bands = {}
    for d in degs:
        for ch in measurements.channels[d]:
            lo, hi = bands.get(ch.input, (math.inf, 0.0))
            bands[ch.input] = (min(lo, ch.freq_hz.min()), max(hi, ch.freq_hz.max()))
    band = (min(b[0] for b in bands.values()), max(b[1] for b in bands.values()))
    fixed = {d: _prior_fixed_modes(prior_model, d, bands) for d in degs}
    first = {
        d: fit_deflection(d, measurements.channels[d], fs, fixed_modes=fixed[d], n_pairs=n_pairs)
        for d in degs
    }
    for d, fit in first.items():
        if not fit.modes:
            raise FitDataError(
                f"no lightly damped mode found at {d:g} deg in {band[0]:g}-{band[1]:g} Hz"
            )
    inputs = sorted(bands)
    delays = {k: statistics.median(first[d].delays_s[k] for d in degs) for k in inputs}
    spread = {
        k: (min(first[d].delays_s[k] for d in degs), max(first[d].delays_s[k] for d in degs))
        for k in inputs
    }
    groups = _match(first, notes)
    second = {}
    for i, d in enumerate(degs):
        initial = [
            (first[d].modes[g[i]].frequency_hz, first[d].modes[g[i]].damping) for g in groups
        ]
        second[d] = fit_deflection(
            d, measurements.channels[d], fs, fixed_modes=fixed[d], delays_s=delays, initial=initial
        )
    # the second fit lists each deflection's modes by frequency, and the groups cross (the
    # parasitic mode passes others as the deflection changes): find each group's mode again
    second_groups = [
        [_index_of(second[d], first[d].modes[g[i]]) for i, d in enumerate(degs)] for g in groups
    ]
    tables = _mode_tables(second, second_groups, notes)
    document = _document(
        name, prior_model, measurements, second, tables, fixed, delays, band, notes
    )
    document["meta"]["frequency_law"] = _frequency_law(frequency_law, document, notes)
    header = _header(name, prior_model.calibration.file, measurements, band, delays)
    return FittedCalibration(
        document, calibration_text(document, header), second, delays, spread, notes
    )


def _document(name, prior_model, measurements, fits, tables, fixed, delays, band, notes):
    prior_cal = prior_model.calibration
    actuators: dict[str, Any] = {}
    prior_name = prior_cal.meta.name
    for ch in prior_cal.actuators:
        if ch.input in delays:
            actuators[ch.input] = {
                "delay_s": delays[ch.input],
                "pade_order": PADE_ORDER,
                "note": f"{ch.input}: fitted delay (Pade order {PADE_ORDER}) to the bags",
            }
        else:
            actuators[ch.input] = {
                "lowpass_hz": ch.lowpass_hz,
                "lowpass_order": ch.lowpass_order,
                "lowpass_damping": ch.lowpass_damping,
                "delay_s": ch.delay_s,
                "pade_order": ch.pade_order,
                "note": f"{ch.input}: not excited in the bags, from the prior '{prior_name}'",
            }
            notes.append(f"actuator {ch.input}: not excited, taken from the prior")
    degs = sorted(fits)
    deflections = []
    for d in degs:
        ft: dict[str, dict[str, float]] = {}
        lo, hi = prior_model.deflection_range_deg
        prior_d = prior_model.modes_at(min(max(d, lo), hi)).d
        for o, out in enumerate(OUTPUTS):
            for i, inp in enumerate(INPUTS):
                if inp in delays:
                    value = fits[d].feedthrough.get((out, inp), 0.0)
                else:
                    value = float(prior_d[o, i])
                if value:
                    ft.setdefault(out, {})[inp] = value
        modes = [
            {
                "name": fm.name,
                "frequency_hz": fm.frequency_hz,
                "damping": fm.damping,
                "b": dict(fm.b),
                "c": dict(fm.c),
                "note": (
                    f"{fm.name}: outside the identified band, from the prior '{prior_name}'"
                    if d == degs[0]
                    else ""
                ),
            }
            for fm in fixed[d]
        ] + [dict(t, note="") for t in tables[d]]
        modes.sort(key=lambda m: m["frequency_hz"])
        excited = sorted({ch.input for ch in measurements.channels[d]})
        deflections.append(
            {
                "deflection_deg": d,
                "note": f"fitted: {len(tables[d])} modes from {', '.join(excited)}",
                "feedthrough": ft,
                "mode": modes,
            }
        )
    # the same mode order at every deflection (the first deflection's frequency order)
    order = [m["name"] for m in deflections[0]["mode"]]
    for table in deflections[1:]:
        table["mode"].sort(key=lambda m: order.index(m["name"]))
    kept = sorted({fm.name for fs in fixed.values() for fm in fs})
    if kept:
        notes.append(
            f"modes outside {band[0]:g}-{band[1]:g} Hz from the prior '{prior_cal.meta.name}': "
            + ", ".join(kept)
        )
    return {
        "meta": {
            "name": name,
            "description": (
                f"Fitted to identification bags at {', '.join(f'{d:g}' for d in degs)} deg "
                f"({band[0]:g}-{band[1]:g} Hz)."
            ),
            "source": (
                "flexhinge-fit: vector fitting and variable projection on the coherence-weighted "
                f"H1 estimates; out-of-band modes and unexcited inputs from '{prior_name}'."
            ),
            "modal_damping": prior_cal.meta.modal_damping,
            "symmetric": bool(prior_cal.meta.symmetric and min(degs) >= 0),
            "parasitic_mode": PARASITIC,
        },
        "actuator": actuators,
        "deflection": deflections,
    }


def _frequency_law(law: str, document: Mapping[str, Any], notes: list[str]) -> str:
    if law not in FREQUENCY_LAWS:
        raise ValueError(f"frequency_law must be one of {', '.join(FREQUENCY_LAWS)}, got {law!r}")
    if law == "support_compliance" and not document["meta"]["symmetric"]:
        notes.append("frequency law: a negative deflection was measured, so PCHIP, not symmetric")
        return "pchip"
    return law


def _header(
    name: str,
    prior: str,
    measurements: Measurements,
    band: tuple[float, float],
    delays: Mapping[str, float],
) -> list[str]:
    bags = sorted(set(measurements.sources.values()))
    lines = [
        f'flexhinge calibration "{name}", fitted by flexhinge-fit to identification bags:',
        *[f"  {b}" for b in bags],
        f"Band {band[0]:g}-{band[1]:g} Hz at {measurements.sample_rate_hz:g} Hz sampling; "
        f"prior for what the bags do not show: {prior}.",
        "Fitted actuator delays: "
        + ", ".join(f"{k} {v * 1e3:.4f} ms" for k, v in sorted(delays.items())),
        "",
        "Model (as in the shipped calibrations): at each tabulated deflection every mode adds",
        "c b^T / (s^2 + 2 zeta w s + w^2) to the 5x4 transfer matrix, w = 2 pi frequency_hz;",
        "'feedthrough' is the direct term D; every input then passes its actuator channel.",
    ]
    return lines
