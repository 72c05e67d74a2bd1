"""Tuning sources: a plant model or measured FRF data, and the properties taken from them.

A source gives the tuner what it needs at a deflection: the 3x3 sub-plant ``[F, V1a, V2a] ->
[z1, V1b, V2b]`` (as a realisation, :class:`ModelSource`, or as response data, :class:`FrdSource`)
and the plant properties that normalise the law (``omega_par`` and ``gm``, :mod:`.plant_props`).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import control
import numpy as np

from flexhinge_tuning.closed_loop import SUB_INPUTS, SUB_OUTPUTS, SubPlant, sub_plant
from flexhinge_tuning.errors import TuningInputError
from flexhinge_tuning.plant_props import (
    DEFAULT_PEAK_BAND_HZ,
    GM_REFERENCE_SHAPE,
    GainMargin,
    PlantProperties,
    frd_gain_margin,
    model_gain_margin,
    omega_par_from_response,
)

__all__ = ["FrdSource", "ModelSource", "as_source"]


class ModelSource:
    """A plant model as tuning source (a calibration name, file, or PlantModel object).

    Parameters
    ----------
    model : str, pathlib.Path or PlantModel
        ``"model"`` / ``"rig"``, a ``.toml`` / ``.npz`` / ``.mat`` file, or a loaded model.
    name : str, optional
        Name in reports (default: the model's).
    gm_reference : tuple of float
        Reference shape of a shape-dependent gain margin (see :mod:`.plant_props`).
    gm : float or mapping, optional
        Override gm (one value, or per deflection).
    """

    kind = "model"

    def __init__(
        self,
        model: Any,
        *,
        name: str | None = None,
        gm_reference: tuple[float, float] = GM_REFERENCE_SHAPE,
        gm: float | Mapping[float, float] | None = None,
    ) -> None:
        if isinstance(model, (str, Path)):
            from flexhinge_plant.plant_model import load_model

            model = load_model(model)
        for attr in ("matrices", "frequency_response", "parasitic_frequency_hz"):
            if not hasattr(model, attr):
                raise TuningInputError(f"model source needs a PlantModel (missing .{attr})")
        self.model = model
        self.name = name or str(getattr(model, "name", "model"))
        self.gm_reference = gm_reference
        self._gm_override = gm
        self._plants: dict[float, SubPlant] = {}
        self._props: dict[tuple[float, str, float | None], PlantProperties] = {}

    def _check_deflection(self, deg: float) -> float:
        lo, hi = self.model.deflection_range_deg
        deg = float(deg)
        if not lo - 1e-9 <= deg <= hi + 1e-9:
            raise TuningInputError(
                f"deflection {deg:g} deg is outside the model's range [{lo:g}, {hi:g}] deg"
            )
        return deg

    def sub_plant(self, deg: float) -> SubPlant:
        """The well-conditioned 3x3 sub-plant at a deflection (cached)."""
        deg = self._check_deflection(deg)
        if deg not in self._plants:
            self._plants[deg] = sub_plant(*self.model.matrices(deg))
        return self._plants[deg]

    def response(self, deg: float, freq_hz: np.ndarray) -> np.ndarray:
        """Exact 3x3 response ``[z1, V1b, V2b] x [F, V1a, V2a]`` (the model's own evaluation)."""
        deg = self._check_deflection(deg)
        full = self.model.frequency_response(deg, np.asarray(freq_hz, dtype=float))
        return full[np.ix_([1, 3, 4], [1, 2, 3])]

    def properties(
        self, deg: float, law: str, corners=(), lp_ratio: float | None = None
    ) -> PlantProperties:
        """``omega_par`` and ``gm`` at a deflection for a law (cached); ``lp_ratio`` is the
        roll-off corner of ``rfc_lp`` (its gm depends on it)."""
        deg = self._check_deflection(deg)
        key = (deg, law, lp_ratio)
        if key not in self._props:
            fpar = float(self.model.parasitic_frequency_hz(deg))
            sp = self.sub_plant(deg)
            f_max = max(20_000.0, 20.0 * float(np.abs(sp.poles).max()) / (2 * math.pi))
            override = self._gm_override
            if override is not None:
                val = override[deg] if isinstance(override, Mapping) else float(override)
                gm = GainMargin(float(val), math.nan, law, *self.gm_reference, math.nan, "given")
            else:
                gm = model_gain_margin(
                    lambda f: sp.entry_response(1, 1, f),
                    law,
                    fpar,
                    reference=self.gm_reference,
                    corners=tuple(corners),
                    f_max_hz=f_max,
                    lp_ratio=lp_ratio,
                )
            if not (math.isfinite(gm.value) and gm.value > 0):
                raise TuningInputError(
                    f"the leafspring-A gain margin for {law.upper()} at {deg:g} deg is "
                    f"{gm.value}: K/gm is undefined (an RFC loop needs actuator-channel lag in "
                    "the model, docs/architecture.md, Tuning); pass gm explicitly"
                )
            self._props[key] = PlantProperties(deg, fpar, gm)
        return self._props[key]


def _frd_channels(
    frd: Any, deg: float, outputs: tuple[str, ...], inputs: tuple[str, ...], need: str
) -> tuple[np.ndarray, np.ndarray]:
    """(freq_hz, G (len(outputs), len(inputs), nf)) of named channels of an FRD (or FrfEstimate).

    ``need`` says in the error what the channels are for.
    """
    if hasattr(frd, "frd") and not isinstance(frd, control.FrequencyResponseData):
        frd = frd.frd
    if not isinstance(frd, control.FrequencyResponseData):
        raise TuningInputError(
            f"FRF data at {deg:g} deg must be a control."
            f"FrequencyResponseData, got {type(frd).__name__}"
        )
    ins, outs = list(frd.input_labels), list(frd.output_labels)
    missing = [f"{i}->{o}" for o in outputs for i in inputs if i not in ins or o not in outs]
    if missing:
        raise TuningInputError(
            f"{need} at {deg:g} deg needs the responses from {', '.join(inputs)} to "
            f"{', '.join(outputs)} (one identification per input); missing: {', '.join(missing)}"
        )
    data = np.asarray(frd.frdata)
    g = data[np.ix_([outs.index(o) for o in outputs], [ins.index(i) for i in inputs])]
    bad = [
        f"{inputs[i]}->{outputs[o]}"
        for o in range(len(outputs))
        for i in range(len(inputs))
        if not np.all(np.isfinite(g[o, i]))
    ]
    if bad:
        raise TuningInputError(
            f"FRF data at {deg:g} deg has NaN/inf entries in "
            f"{', '.join(bad)} (an input was not identified?)"
        )
    f = np.asarray(frd.omega, dtype=float) / (2 * math.pi)
    if f.size < 8:
        raise TuningInputError(f"FRF data at {deg:g} deg has only {f.size} frequencies")
    return f, g


def _frd_block(frd: Any, deg: float) -> tuple[np.ndarray, np.ndarray]:
    """(freq_hz, G (3,3,nf)) of the sub-plant channels from a named FRD (or FrfEstimate)."""
    return _frd_channels(frd, deg, SUB_OUTPUTS, SUB_INPUTS, "FRF-based tuning")


class FrdSource:
    """Measured (or simulated) FRF data as tuning source: no model involved.

    Parameters
    ----------
    data : mapping
        Deflection (deg) -> ``control.FrequencyResponseData`` (or an
        :class:`~flexhinge_tuning.frf.FrfEstimate`) with inputs including ``F, V1a, V2a`` and
        outputs including ``z1, V1b, V2b`` (e.g. the 5x4 of :func:`~.frf.assemble_frd`).
    name : str
        Name in reports.
    band_hz : tuple of float
        Band searched for the parasitic peak.
    gm : float or mapping, optional
        Gain margin (one value or per deflection); required for RFC.
    dc_gain : float or mapping, optional
        V1a -> V1b DC gain for the PPF margin (default: extrapolated from the data).
    omega_par_hz : mapping, optional
        Override the parasitic frequency per deflection.
    h2_band_hz : tuple of float, optional
        Restrict the H2 integration to a band (default: all data).
    loop_data : mapping, optional
        Deflection -> FRD with the damper loops ``V1a, V2a -> V1b, V2b`` measured over a wider
        band than ``data`` (up to near Nyquist), for what decides stability: ``gm`` and
        ``1/Ms`` (:meth:`loop_block`).  A law that keeps its gain far above the parasitic
        mode (RFC) is destabilised by modes beyond the F identification's band, where ``data``
        sees nothing.  Default: the loops of ``data``.
    loop_delay_s : float, optional
        Delay the running damper adds to the measured loops, s: an identification bag measures
        from the *applied* actuator value, while a damper's command computed from the sample of
        step ``k`` takes effect ``n`` steps later (on the emulated rig ``n = 1 +
        computation_delay_samples``, i.e. 2 samples, 1 ms at 2 kHz).  It multiplies the V1a and
        V2a columns of :meth:`block` and :meth:`loop_block` by ``exp(-j w loop_delay_s)``; at
        the parasitic mode it is a few degrees, near Nyquist it is what decides the stability
        of a law whose gain stays up there.  Default 0 (the data as measured).
    """

    kind = "frd"

    def __init__(
        self,
        data: Mapping[float, Any],
        *,
        name: str = "measured",
        band_hz: tuple[float, float] = DEFAULT_PEAK_BAND_HZ,
        gm: float | Mapping[float, float] | None = None,
        dc_gain: float | Mapping[float, float] | None = None,
        omega_par_hz: Mapping[float, float] | None = None,
        h2_band_hz: tuple[float, float] | None = None,
        loop_data: Mapping[float, Any] | None = None,
        loop_delay_s: float = 0.0,
    ) -> None:
        if not data:
            raise TuningInputError("FRF source needs data for at least one deflection")
        if not (math.isfinite(loop_delay_s) and 0.0 <= loop_delay_s < 0.1):
            raise TuningInputError(f"loop_delay_s must be in [0, 0.1) s, got {loop_delay_s!r}")
        self.loop_delay_s = float(loop_delay_s)
        self.name = name
        self.band_hz = band_hz
        self.h2_band_hz = h2_band_hz
        self._gm = gm
        self._dc = dc_gain
        self._fpar = dict(omega_par_hz or {})
        self._data = {float(k): v for k, v in data.items()}
        self._loop_data = {float(k): v for k, v in (loop_data or {}).items()}
        self._blocks: dict[float, tuple[np.ndarray, np.ndarray]] = {}
        self._loop_blocks: dict[float, tuple[np.ndarray, np.ndarray]] = {}
        self._props: dict[tuple[float, str, float | None], PlantProperties] = {}

    def _key(self, deg: float) -> float:
        for k in self._data:
            if abs(k - float(deg)) < 1e-6:
                return k
        have = ", ".join(f"{k:g}" for k in sorted(self._data))
        raise TuningInputError(f"no FRF data for {float(deg):g} deg (have: {have} deg)")

    @staticmethod
    def _pick(value: Any, deg: float) -> Any:
        if value is None or not isinstance(value, Mapping):
            return value
        for k, v in value.items():
            if abs(float(k) - deg) < 1e-6:
                return v
        return None

    def block(self, deg: float) -> tuple[np.ndarray, np.ndarray]:
        """``(freq_hz, G)`` with ``G`` (3, 3, nf) ``[z1, V1b, V2b] x [F, V1a, V2a]``."""
        k = self._key(deg)
        if k not in self._blocks:
            f, g = _frd_block(self._data[k], k)
            g = g.copy()
            g[:, 1:] *= self._delay(f)
            self._blocks[k] = (f, g)
        return self._blocks[k]

    def _delay(self, freq_hz: np.ndarray) -> np.ndarray:
        """``exp(-j w loop_delay_s)`` at ``freq_hz`` (ones for no delay)."""
        return np.exp(-2j * math.pi * freq_hz * self.loop_delay_s)

    @property
    def checks_stability(self) -> bool:
        """Whether closed-loop stability is judged on the data: with ``loop_data`` (the loops
        measured to near Nyquist), by the Nyquist criterion
        (:func:`~flexhinge_tuning.closed_loop.nyquist_encirclements`); without, not at all
        (band-limited data cannot say what the loop does above the band)."""
        return bool(self._loop_data)

    def loop_block(self, deg: float) -> tuple[np.ndarray, np.ndarray]:
        """``(freq_hz, G)`` with ``G`` (2, 2, nf) ``[V1b, V2b] x [V1a, V2a]``: the damper loops,
        from ``loop_data`` where given (its own frequencies), else from :meth:`block`."""
        k = self._key(deg)
        if k not in self._loop_blocks:
            wide = self._pick(self._loop_data, k) if self._loop_data else None
            if self._loop_data and wide is None:
                have = ", ".join(f"{d:g}" for d in sorted(self._loop_data))
                raise TuningInputError(f"no loop FRF data for {k:g} deg (have: {have} deg)")
            if wide is None:
                f, g = self.block(k)  # the delay is in already
                self._loop_blocks[k] = (f, g[1:, 1:])
            else:
                f, g = _frd_channels(
                    wide, k, SUB_OUTPUTS[1:], SUB_INPUTS[1:], "the damper loops' FRF data"
                )
                self._loop_blocks[k] = (f, g * self._delay(f))
        return self._loop_blocks[k]

    def h2_weights(self, deg: float) -> np.ndarray:
        """Trapezoid weights (rad/s) of the H2 integral on the data frequencies."""
        f, _ = self.block(deg)
        w = 2 * math.pi * f
        sel = np.ones(f.size, dtype=bool)
        if self.h2_band_hz is not None:
            sel = (f >= self.h2_band_hz[0]) & (f <= self.h2_band_hz[1])
            if sel.sum() < 2:
                raise TuningInputError(f"no FRF data inside h2_band_hz {self.h2_band_hz}")
        wt = np.zeros(f.size)
        idx = np.nonzero(sel)[0]
        dw = np.diff(w[idx])
        wt[idx[:-1]] += 0.5 * dw
        wt[idx[1:]] += 0.5 * dw
        return wt

    def properties(
        self, deg: float, law: str, corners=(), lp_ratio: float | None = None
    ) -> PlantProperties:
        """``omega_par`` and ``gm`` from the data (gm for RFC must be given)."""
        k = self._key(deg)
        key = (k, law, lp_ratio)
        if key not in self._props:
            f, g = self.block(k)
            fpar = self._pick(self._fpar, k)
            if fpar is None:
                fpar = omega_par_from_response(f, g[0, 0], g[1, 1], self.band_hz)
            given = self._pick(self._gm, k)
            if given is not None:
                gm = GainMargin(float(given), math.nan, law, *GM_REFERENCE_SHAPE, math.nan, "given")
            else:
                f_loop, g_loop = self.loop_block(k)
                gm = frd_gain_margin(
                    f_loop,
                    g_loop[0, 0],
                    law,
                    float(fpar),
                    dc_gain=self._pick(self._dc, k),
                    lp_ratio=lp_ratio,
                )
            if not (math.isfinite(gm.value) and gm.value > 0):
                raise TuningInputError(
                    f"gain margin from the FRF data at {k:g} deg is {gm.value}; pass gm explicitly"
                )
            self._props[key] = PlantProperties(k, float(fpar), gm)
        return self._props[key]


def as_source(source: Any) -> ModelSource | FrdSource:
    """Wrap a model name / file / PlantModel or a mapping of FRDs into a tuning source."""
    if isinstance(source, (ModelSource, FrdSource)):
        return source
    if isinstance(source, Mapping):
        return FrdSource(source)
    return ModelSource(source)
