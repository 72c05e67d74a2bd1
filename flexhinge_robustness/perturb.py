"""Perturbed plants: draw the samples of an :class:`~.uncertainty.Uncertainty` and apply one to a
calibration.

A sample is applied to the :class:`~flexhinge_plant.calibration.Calibration` itself (a new
calibration with changed modes, feed-through and actuator delays), and the plant is then built by
the plant package's own :class:`~flexhinge_plant.modal_model.DeflectionModel`: the study sees the
perturbed plant exactly as the emulator would run it.

Reproducibility.  All samples are drawn at once, before any work is distributed, from
``numpy.random.SeedSequence(seed)``; each uncertain quantity has its own child stream, so the
draws of one quantity do not change when another quantity's distribution is edited, and the
samples do not depend on how they are later split among workers.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from flexhinge_plant.calibration import INPUT_NAMES, OUTPUT_NAMES, Calibration, Mode
from flexhinge_robustness.uncertainty import Uncertainty

__all__ = ["PIEZO_INPUTS", "PIEZO_OUTPUTS", "PlantSamples", "draw_samples", "perturbed_calibration"]

PIEZO_INPUTS: tuple[str, ...] = ("V1a", "V2a")
"""Piezo actuator inputs (their coupling and their channel delay are perturbed)."""

PIEZO_OUTPUTS: tuple[str, ...] = ("V1b", "V2b")
"""Piezo sensor outputs."""

_STREAMS = (
    "parasitic_frequency",
    "modal_damping",
    "piezo_coupling",
    "extra_count",
    "extra_frequency",
    "extra_damping",
    "extra_gain",
    "extra_sign",
    "delay",
)


@dataclass(frozen=True)
class PlantSamples:
    """The drawn perturbations of ``n`` samples (arrays indexed by sample first).

    Attributes
    ----------
    parasitic_frequency_factor : numpy.ndarray
        (n,) factor on the parasitic mode's frequency.
    modal_damping_factor : numpy.ndarray
        (n, m) factor on each calibrated mode's damping ratio.
    piezo_coupling_factor : numpy.ndarray
        (n,) factor on the piezo voltage-to-voltage coupling.
    extra_mode_count : numpy.ndarray
        (n,) number of extra modes of each sample.
    extra_frequency_hz, extra_damping : numpy.ndarray
        (n, count_max) of each extra-mode slot (slots beyond the count are unused).
    extra_static_gain : numpy.ndarray
        (n, count_max) signed static V1a -> V1b gain (> 0: collocated).
    added_delay_s : numpy.ndarray
        (n,) delay added to the V1a and V2a channels.
    leafspring_b_ratio : float
        Leafspring B's gains on the extra modes relative to A's.
    """

    parasitic_frequency_factor: np.ndarray
    modal_damping_factor: np.ndarray
    piezo_coupling_factor: np.ndarray
    extra_mode_count: np.ndarray
    extra_frequency_hz: np.ndarray
    extra_damping: np.ndarray
    extra_static_gain: np.ndarray
    added_delay_s: np.ndarray
    leafspring_b_ratio: float

    def __len__(self) -> int:
        return int(self.parasitic_frequency_factor.shape[0])

    def take(self, lo: int, hi: int) -> PlantSamples:
        """Samples ``lo .. hi - 1`` (a chunk for one task)."""
        arrays = {
            f.name: getattr(self, f.name)[lo:hi]
            for f in dataclasses.fields(self)
            if f.name != "leafspring_b_ratio"
        }
        return PlantSamples(**arrays, leafspring_b_ratio=self.leafspring_b_ratio)

    def to_dict(self) -> dict[str, list]:
        """JSON-able arrays."""
        return {
            f.name: np.asarray(getattr(self, f.name)).tolist() for f in dataclasses.fields(self)
        }


def draw_samples(uncertainty: Uncertainty, n_modes: int, n: int, seed: int) -> PlantSamples:
    """Draw ``n`` perturbations for a calibration with ``n_modes`` modes.

    Parameters
    ----------
    uncertainty : Uncertainty
        The distributions.
    n_modes : int
        Number of calibrated modes (each has its own damping factor).
    n : int
        Number of samples.
    seed : int
        Seed of ``numpy.random.SeedSequence``.

    Returns
    -------
    PlantSamples
        The draws; the same ``seed`` gives the same arrays.
    """
    streams = dict(
        zip(
            _STREAMS,
            (np.random.default_rng(s) for s in np.random.SeedSequence(seed).spawn(len(_STREAMS))),
            strict=True,
        )
    )
    extra = uncertainty.extra_modes
    slots = (n, extra.count_max)
    collocated = streams["extra_sign"].random(slots) < extra.collocated_probability
    return PlantSamples(
        parasitic_frequency_factor=uncertainty.parasitic_frequency.draw(
            streams["parasitic_frequency"], n
        ),
        modal_damping_factor=uncertainty.modal_damping.draw(streams["modal_damping"], (n, n_modes)),
        piezo_coupling_factor=uncertainty.piezo_coupling.draw(streams["piezo_coupling"], n),
        extra_mode_count=streams["extra_count"].integers(0, extra.count_max, n, endpoint=True),
        extra_frequency_hz=extra.frequency_hz.draw(streams["extra_frequency"], slots),
        extra_damping=extra.damping.draw(streams["extra_damping"], slots),
        extra_static_gain=np.where(collocated, 1.0, -1.0)
        * extra.static_gain.draw(streams["extra_gain"], slots),
        added_delay_s=uncertainty.added_delay_s.draw(streams["delay"], n),
        leafspring_b_ratio=extra.leafspring_b_ratio,
    )


def _scaled_mode(
    mode: Mode, damping_factor: float, frequency_factor: float, b_scale, c_scale
) -> Mode:
    """A mode with its damping, frequency and gains scaled (factors of 1 leave it exact)."""
    return dataclasses.replace(
        mode,
        frequency_hz=mode.frequency_hz * frequency_factor,
        damping=mode.damping * damping_factor,
        b=tuple(v * s for v, s in zip(mode.b, b_scale, strict=True)),
        c=tuple(v * s for v, s in zip(mode.c, c_scale, strict=True)),
    )


def _extra_mode(name: str, frequency_hz: float, damping: float, static_gain: float, ratio: float):
    """A mode seen only by the piezo pairs with static V1a -> V1b gain ``static_gain``:
    ``b[V1a] c[V1b] / w^2 = static_gain`` (split evenly, the sign on the sensor side)."""
    w = 2.0 * math.pi * frequency_hz
    gain = w * math.sqrt(abs(static_gain))
    b = dict.fromkeys(INPUT_NAMES, 0.0) | {"V1a": gain, "V2a": ratio * gain}
    sign = math.copysign(1.0, static_gain)
    c = dict.fromkeys(OUTPUT_NAMES, 0.0) | {"V1b": sign * gain, "V2b": sign * ratio * gain}
    return Mode(name, frequency_hz, damping, tuple(b.values()), tuple(c.values()))


def perturbed_calibration(calibration: Calibration, samples: PlantSamples, i: int) -> Calibration:
    """The calibration with sample ``i`` applied at every tabulated deflection.

    Parameters
    ----------
    calibration : Calibration
        The nominal calibration.
    samples : PlantSamples
        The drawn perturbations.
    i : int
        Which sample.

    Returns
    -------
    Calibration
        Parasitic frequency, every mode's damping and the piezo coupling scaled, the extra modes
        appended, the delay added to the V1a / V2a channels.  A sample of factors 1, no extra
        mode and no added delay returns a calibration equal to the nominal one.
    """
    coupling = math.sqrt(float(samples.piezo_coupling_factor[i]))
    b_scale = tuple(coupling if n in PIEZO_INPUTS else 1.0 for n in INPUT_NAMES)
    c_scale = tuple(coupling if n in PIEZO_OUTPUTS else 1.0 for n in OUTPUT_NAMES)
    damping = samples.modal_damping_factor[i]
    f_par = float(samples.parasitic_frequency_factor[i])
    parasitic = calibration.meta.parasitic_mode
    extra = tuple(
        _extra_mode(
            f"extra_{k}",
            float(samples.extra_frequency_hz[i, k]),
            float(samples.extra_damping[i, k]),
            float(samples.extra_static_gain[i, k]),
            samples.leafspring_b_ratio,
        )
        for k in range(int(samples.extra_mode_count[i]))
    )
    deflections = []
    for defl in calibration.deflections:
        modes = tuple(
            _scaled_mode(
                mode,
                float(damping[j]),
                f_par if mode.name == parasitic else 1.0,
                b_scale,
                c_scale,
            )
            for j, mode in enumerate(defl.modes)
        )
        feedthrough = tuple(
            tuple(v * c_scale[o] * b_scale[k] for k, v in enumerate(row))
            for o, row in enumerate(defl.feedthrough)
        )
        deflections.append(dataclasses.replace(defl, modes=modes + extra, feedthrough=feedthrough))
    added = float(samples.added_delay_s[i])
    actuators = tuple(
        dataclasses.replace(ch, delay_s=ch.delay_s + added) if ch.input in PIEZO_INPUTS else ch
        for ch in calibration.actuators
    )
    return dataclasses.replace(calibration, actuators=actuators, deflections=tuple(deflections))
