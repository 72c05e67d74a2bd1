"""Identification bags -> the measured channels per deflection, with the checks a fit needs.

The bags are those ``flexhinge-ident`` (and the experiment) write: one excited input per bag, a
chirp per deflection, described in ``/ident/excitation_definition``.  They are read and turned
into H1 estimates with coherence by the experiment's own functions
(:func:`flexhinge_bringup.experiment.read_ident_bag`, :func:`frf_at_each_deflection`, which use
:class:`flexhinge_ident.bag_reader.BagReader` and :func:`flexhinge_tuning.frf.estimate_frf`).

A fit needs, at every deflection, ``F -> z1``, ``V1a -> V1b`` and ``V2a -> V2b`` with a median
coherence of at least ``min_coherence`` over the excited band; other channels (``F -> V1b``,
``V1a -> V2b``, ``V1a -> z1``, ``M -> theta``, ...) are used where their median coherence reaches
``optional_coherence``.  Anything else is one :class:`FitDataError` naming the bag, the channel
and the band.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from flexhinge_fit.modal_fit import ChannelData

__all__ = [
    "REQUIRED_CHANNELS",
    "FitDataError",
    "Measurements",
    "load_measurements",
]

REQUIRED_CHANNELS: tuple[tuple[str, str], ...] = (("F", "z1"), ("V1a", "V1b"), ("V2a", "V2b"))
"""(input, output) every deflection must have."""

OUTPUTS = ("theta", "z1", "z2", "V1b", "V2b")

FIT_BANDS_HZ: dict[str, tuple[float, float]] = {"F": (15.0, 150.0)}
"""Fitted band per excited input (within its chirp's band).  ``F``: above ~150 Hz the ``F -> z1``
response is a few nm per N, where z1's 1 nm resolution and the holders' reaction (the nominal
holder answers the theta the force causes, and its torque reaches z1) bias the H1 estimate by
10-20 % at a coherence of 0.99 (measured on a bag of the ``rig`` calibration); below ~15 Hz the
shaker mode (8 Hz) and the holders' loops (5 and 15 Hz crossovers) do the same."""


class FitDataError(ValueError):
    """Bags that cannot support a fit; the message names the bag, the channel and the band."""


@dataclass
class Measurements:
    """The usable channels per deflection, from one set of bags.

    Attributes
    ----------
    sample_rate_hz : float
        The rig's sample rate (from the chirp definitions).
    channels : dict
        Deflection (deg) -> list of :class:`ChannelData`.
    sources : dict
        ``(deflection, input) ->`` the bag it came from.
    skipped : list of str
        Channels left out for low coherence, one line each.
    every_channel : dict
        Deflection -> every measured channel, the low-coherence ones included (a loop closed
        numerically on the data needs all of them, e.g. ``V1a -> z1``).
    """

    sample_rate_hz: float
    channels: dict[float, list[ChannelData]]
    sources: dict[tuple[float, str], str]
    skipped: list[str]
    every_channel: dict[float, list[ChannelData]] = field(default_factory=dict)

    @property
    def deflections_deg(self) -> tuple[float, ...]:
        """Measured deflections, increasing."""
        return tuple(sorted(self.channels))

    def subset(self, deflections_deg: Sequence[float]) -> Measurements:
        """The same measurements at some deflections only."""
        keep = {
            d: v
            for d, v in self.channels.items()
            if any(abs(d - k) < 1e-9 for k in deflections_deg)
        }
        return Measurements(
            self.sample_rate_hz, keep, self.sources, self.skipped, self.every_channel
        )


def _band(definition: dict) -> tuple[float, float]:
    return float(definition["f0_hz"]), float(definition.get("f1_effective_hz", definition["f1_hz"]))


def load_measurements(
    bags: Sequence[str | Path],
    *,
    min_coherence: float = 0.9,
    optional_coherence: float = 0.95,
    fit_bands_hz: Mapping[str, tuple[float, float]] = FIT_BANDS_HZ,
) -> Measurements:
    """Read identification bags and keep the channels a fit can use.

    Parameters
    ----------
    bags : sequence of path
        Bag directories (one excited input each, any number of deflections).
    min_coherence : float
        Median coherence a required channel needs over its band.
    optional_coherence : float
        Median coherence an optional channel needs to be used.
    fit_bands_hz : mapping
        Input -> band the fit uses (the chirp's band otherwise; see :data:`FIT_BANDS_HZ`).

    Returns
    -------
    Measurements
        The channels per deflection.

    Raises
    ------
    FitDataError
        A bag that cannot be read or is not an identification bag, a required channel missing
        at a deflection, or a required channel with too little coherence in its band.
    """
    from flexhinge_bringup.experiment import frf_at_each_deflection, read_ident_bag
    from flexhinge_ident.bag_errors import BagError
    from flexhinge_tuning.errors import TuningInputError

    if not bags:
        raise FitDataError("no bags given: pass identification bags (one per excited input)")
    channels: dict[float, list[ChannelData]] = {}
    sources: dict[tuple[float, str], str] = {}
    skipped: list[str] = []
    every: dict[float, list[ChannelData]] = {}
    rates: set[float] = set()
    for bag in bags:
        try:
            record = read_ident_bag(bag)
            if not record.definitions:
                raise TuningInputError(
                    "not an identification bag (no /ident/excitation_definition)"
                )
            definition = record.definitions[0]
            fs = int(definition["period_samples"]) / float(definition["period_s"])
            estimates = frf_at_each_deflection(record, fs)
        except (BagError, TuningInputError, KeyError) as err:
            raise FitDataError(f"{bag}: {err}") from None
        rates.add(round(fs, 6))
        bands = {float(d["deflection_deg"]): _band(d) for d in record.definitions}
        for deg, est in estimates.items():
            input_name = est.input_names[0]
            lo, hi = bands[deg]
            limit = fit_bands_hz.get(input_name, (lo, hi))
            band = (max(lo, limit[0]), min(hi, limit[1]))
            if (deg, input_name) in sources:
                raise FitDataError(
                    f"{bag}: input {input_name} at {deg:g} deg is also in "
                    f"{sources[(deg, input_name)]}: give each input once per deflection"
                )
            sources[(deg, input_name)] = str(bag)
            for output in est.output_names:
                h = est.response(output, input_name)
                g2 = est.coherence_of(output, input_name)
                inside = (est.freq_hz >= band[0]) & (est.freq_hz <= band[1])
                ok = np.isfinite(h) & np.isfinite(g2) & inside
                median = float(np.median(g2[ok])) if ok.any() else 0.0
                if ok.any():
                    every.setdefault(deg, []).append(
                        ChannelData(
                            input_name, output, est.freq_hz[ok], h[ok], g2[ok], est.n_averages
                        )
                    )
                required = (input_name, output) in REQUIRED_CHANNELS
                where = f"{input_name} -> {output} at {deg:g} deg, {band[0]:g}-{band[1]:g} Hz"
                if required and median < min_coherence:
                    raise FitDataError(
                        f"{bag}: channel {where}: median coherence {median:.2f} is below "
                        f"{min_coherence:g}: too little coherence in the band to fit"
                    )
                if median < (min_coherence if required else optional_coherence):
                    skipped.append(f"{where}: median coherence {median:.2f}, not used")
                    continue
                channels.setdefault(deg, []).append(
                    ChannelData(input_name, output, est.freq_hz[ok], h[ok], g2[ok], est.n_averages)
                )
    if len(rates) != 1:
        raise FitDataError(f"the bags were recorded at different sample rates: {sorted(rates)} Hz")
    for deg, chans in sorted(channels.items()):
        have = {(ch.input, ch.output) for ch in chans}
        lo = min(ch.freq_hz.min() for ch in chans)
        hi = max(ch.freq_hz.max() for ch in chans)
        for input_name, output in REQUIRED_CHANNELS:
            if (input_name, output) not in have:
                raise FitDataError(
                    f"channel {input_name} -> {output} at {deg:g} deg, {lo:g}-{hi:g} Hz: missing "
                    f"(no bag excites {input_name} at {deg:g} deg); a fit needs "
                    + ", ".join(f"{i} -> {o}" for i, o in REQUIRED_CHANNELS)
                    + " at every deflection"
                )
    return Measurements(rates.pop(), channels, sources, skipped, every)
