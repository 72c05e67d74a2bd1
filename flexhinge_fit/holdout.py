"""Held-out check: fit on some deflections, predict the others, compare with what was measured.

:func:`holdout_check` fits a calibration to the measurements at ``fit_deflections`` only, lets
the plant model interpolate it to each held-out deflection (the frequencies by the fit's
``frequency_law``, by default a leafspring's support compliance; everything else by PCHIP in the
deflection, as the plant does) and compares its predictions there with the measurements there:

* ``omega_par_hz``: the model's parasitic frequency vs the ``F -> z1`` peak of the data
  (:func:`flexhinge_tuning.plant_props.omega_par_from_response`);
* ``peak_f_z1_db``: the model's ``F -> z1`` peak vs the data's
  (:func:`~flexhinge_tuning.plant_props.peak_in_band`);
* ``gm_ppf``: the model's leafspring-A PPF gain margin vs the one from the ``V1a -> V1b`` data
  (:func:`~flexhinge_tuning.plant_props.frd_gain_margin`);
* ``ppf_peak_reduction_db``: the PPF loop closed numerically on the data
  (:func:`flexhinge_tuning.evaluate` on an :class:`~flexhinge_tuning.FrdSource`) vs the same
  evaluation on the model's sampled response at the same frequencies, so that both go through
  one computation and the difference is the model's.

The result is plain data (:meth:`HoldoutResult.to_dict`), for a report to render:

.. code-block:: python

    {
      "fit_deflections_deg": [0.0, 8.5],
      "predicted_deflections_deg": [2.8, 5.7],
      "frequency_law": "support_compliance",
      "ppf_point": [0.51, 0.12, 1.3],          # K/gm, zeta_c, omega_c/omega_par
      "rows": [                                 # one per held-out deflection and quantity
        {"deflection_deg": 2.8, "quantity": "omega_par_hz", "unit": "Hz",
         "predicted": 50.1, "measured": 45.6, "error": 4.5, "relative_error": 0.099},
        ...
      ],
    }
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from flexhinge_fit.measurements import FitDataError, Measurements

__all__ = ["HoldoutResult", "HoldoutRow", "holdout_check"]

PPF_POINT = (0.51, 0.12, 1.30)
"""The PPF point (K/gm, zeta_c, omega_c/omega_par) of the shipped calibrations' figures."""

_UNITS = {
    "omega_par_hz": "Hz",
    "peak_f_z1_db": "dB",
    "gm_ppf": "V/V",
    "ppf_peak_reduction_db": "dB",
}


@dataclass(frozen=True)
class HoldoutRow:
    """One predicted quantity at one held-out deflection."""

    deflection_deg: float
    quantity: str
    unit: str
    predicted: float
    measured: float

    @property
    def error(self) -> float:
        """Predicted minus measured."""
        return self.predicted - self.measured

    @property
    def relative_error(self) -> float:
        """Error over the measured value."""
        return self.error / abs(self.measured) if self.measured else math.nan


@dataclass
class HoldoutResult:
    """Held-out check result: :meth:`to_dict` is its plain-data form."""

    fit_deflections_deg: tuple[float, ...]
    predicted_deflections_deg: tuple[float, ...]
    ppf_point: tuple[float, float, float]
    frequency_law: str = "support_compliance"
    rows: list[HoldoutRow] = field(default_factory=list)

    def to_dict(self) -> dict[str, Any]:
        """JSON-able form (shape in the module docstring)."""
        return {
            "fit_deflections_deg": list(self.fit_deflections_deg),
            "predicted_deflections_deg": list(self.predicted_deflections_deg),
            "ppf_point": list(self.ppf_point),
            "frequency_law": self.frequency_law,
            "rows": [
                dict(asdict(r), error=r.error, relative_error=r.relative_error) for r in self.rows
            ],
        }

    def lines(self) -> list[str]:
        """The table as text lines."""
        out = [
            f"held-out check: fitted at {', '.join(f'{d:g}' for d in self.fit_deflections_deg)} "
            f"deg, predicted at {', '.join(f'{d:g}' for d in self.predicted_deflections_deg)} deg "
            f"(frequency law {self.frequency_law})",
            f"{'deg':>5}  {'quantity':<22} {'predicted':>11} {'measured':>11} {'error':>9}",
        ]
        for r in self.rows:
            rel = f" ({100 * r.relative_error:+.1f} %)" if r.unit in ("Hz", "V/V") else ""
            out.append(
                f"{r.deflection_deg:5.1f}  {r.quantity + ' [' + r.unit + ']':<22} "
                f"{r.predicted:11.4g} {r.measured:11.4g} {r.error:+9.3g}{rel}"
            )
        return out


_LAW_TEXT = {
    "support_compliance": "a leafspring's support compliance (`support_compliance`: 1/f^2 "
    "interpolated against sin^2(theta))",
    "pchip": "PCHIP in the deflection (`pchip`)",
}


def holdout_markdown(results: Sequence[HoldoutResult], level: int = 2) -> str:
    """Held-out checks as a markdown section, a table per check (a report's part; nothing
    computed here)."""
    laws = sorted({r.frequency_law for r in results})
    lines = [
        f"{'#' * level} A model from the bags: held-out check",
        "",
        "Calibrations fitted (`flexhinge-fit`, vector fitting) to the identification bags at some "
        "deflections only, used to predict the rig at the others, against what the bags measured "
        "there. These are predictions of a fitted model compared with the emulated rig's own "
        "measurements, not with the thesis. Between the fitted deflections the frequencies "
        f"follow {' / '.join(_LAW_TEXT[law] for law in laws)}; everything else is interpolated "
        "by PCHIP in the deflection.",
    ]
    for result in results:
        fit_at = ", ".join(f"{d:g}" for d in result.fit_deflections_deg)
        predicted_at = ", ".join(f"{d:g}" for d in result.predicted_deflections_deg)
        lines += [
            "",
            f"Fitted at {fit_at} deg, predicted at {predicted_at} deg; PPF at "
            f"{tuple(result.ppf_point)} (K/gm, zeta_c, omega_c/omega_par):",
            "",
            "| deg | quantity | predicted | measured | error |",
            "| --- | --- | --- | --- | --- |",
        ]
        for r in result.rows:
            rel = f" ({100 * r.relative_error:+.1f} %)" if r.unit in ("Hz", "V/V") else ""
            lines.append(
                f"| {r.deflection_deg:g} | {r.quantity} [{r.unit}] | {r.predicted:.4g} | "
                f"{r.measured:.4g} | {r.error:+.3g}{rel} |"
            )
    return "\n".join(lines) + "\n"


def _frd(channels, freq_hz: np.ndarray):
    """A 5x4 named FRD from measured channels on a common grid (NaN where not measured)."""
    import control

    inputs, outputs = ("M", "F", "V1a", "V2a"), ("theta", "z1", "z2", "V1b", "V2b")
    data = np.full((5, 4, freq_hz.size), np.nan + 0j)
    for ch in channels:
        idx = np.searchsorted(ch.freq_hz, freq_hz)
        idx = np.clip(idx, 0, ch.freq_hz.size - 1)
        hit = np.isclose(ch.freq_hz[idx], freq_hz)
        data[outputs.index(ch.output), inputs.index(ch.input), hit] = ch.response[idx[hit]]
    return control.frd(data, 2 * math.pi * freq_hz, inputs=list(inputs), outputs=list(outputs))


def _common_grid(channels) -> np.ndarray:
    need = [ch for ch in channels if (ch.input, ch.output) in _SUB]
    grid = need[0].freq_hz
    for ch in need[1:]:
        grid = grid[np.isin(np.round(grid, 6), np.round(ch.freq_hz, 6))]
    return grid


_SUB = {(i, o) for i in ("F", "V1a", "V2a") for o in ("z1", "V1b", "V2b")}


def _model_frd(model, deg: float, freq_hz: np.ndarray, sample_rate_hz: float):
    """The model's response as the bags measure it (sampled, the bag's alignment)."""
    import control

    from flexhinge_fit.prediction import _sampled_plant

    plant = _sampled_plant(model, deg, sample_rate_hz)
    g = control.frequency_response(plant, 2 * math.pi * freq_hz).complex
    data = np.full((5, 4, freq_hz.size), np.nan + 0j)
    for a, o in enumerate((1, 3, 4)):
        for b, i in enumerate((1, 2, 3)):
            data[o, i] = g[a, b]
    return control.frd(
        data,
        2 * math.pi * freq_hz,
        inputs=["M", "F", "V1a", "V2a"],
        outputs=["theta", "z1", "z2", "V1b", "V2b"],
    )


def holdout_check(
    measurements: Measurements,
    fit_deflections_deg: Sequence[float],
    *,
    prior: str = "model",
    ppf_point: tuple[float, float, float] = PPF_POINT,
    frequency_law: str = "support_compliance",
) -> HoldoutResult:
    """Fit at ``fit_deflections_deg``, predict every other measured deflection.

    Parameters
    ----------
    measurements : Measurements
        All measured deflections.
    fit_deflections_deg : sequence of float
        Deflections the calibration is fitted to (the others are predicted).
    prior : str
        Prior calibration (see :func:`flexhinge_fit.fit.fit_calibration`).
    ppf_point : tuple of float
        ``(K/gm, zeta_c, omega_c/omega_par)`` of the PPF loop compared.
    frequency_law : str
        How the fitted calibration interpolates its frequencies (see
        :func:`flexhinge_fit.fit.fit_calibration`).

    Returns
    -------
    HoldoutResult
        One row per held-out deflection and quantity.

    Raises
    ------
    FitDataError
        If a fit deflection was not measured, or no deflection is left to predict.
    """
    from flexhinge_fit.fit import fit_calibration
    from flexhinge_tuning import FrdSource, evaluate
    from flexhinge_tuning.plant_props import (
        DEFAULT_PEAK_BAND_HZ,
        frd_gain_margin,
        omega_par_from_response,
        peak_in_band,
    )

    have = measurements.deflections_deg
    fit_degs = []
    for d in fit_deflections_deg:
        match = [h for h in have if abs(h - float(d)) < 1e-6]
        if not match:
            raise FitDataError(
                f"--hold-out: {float(d):g} deg was not measured (bags have "
                f"{', '.join(f'{h:g}' for h in have)} deg)"
            )
        fit_degs.append(match[0])
    held = [d for d in have if d not in fit_degs]
    if not held or not fit_degs:
        raise FitDataError(
            "--hold-out needs at least one deflection to fit and one to predict (bags have "
            f"{', '.join(f'{h:g}' for h in have)} deg)"
        )
    fitted_calibration = fit_calibration(
        measurements.subset(fit_degs), prior=prior, name="held_out", frequency_law=frequency_law
    )
    fitted = fitted_calibration.model()
    fs = measurements.sample_rate_hz
    result = HoldoutResult(
        tuple(fit_degs),
        tuple(held),
        tuple(ppf_point),
        fitted_calibration.document["meta"]["frequency_law"],
    )
    lo, hi = fitted.deflection_range_deg
    for deg in held:
        chans = measurements.channels[deg]
        by = {(ch.input, ch.output): ch for ch in chans}
        f_z1, v1 = by[("F", "z1")], by[("V1a", "V1b")]
        predicted_deg = min(max(deg, lo), hi)
        f_dense = np.geomspace(DEFAULT_PEAK_BAND_HZ[0], DEFAULT_PEAK_BAND_HZ[1], 20000)
        h_model = fitted.frequency_response(predicted_deg, f_dense)[1, 1]
        measured = {
            "omega_par_hz": omega_par_from_response(f_z1.freq_hz, f_z1.response),
            "peak_f_z1_db": peak_in_band(f_z1.freq_hz, f_z1.response, DEFAULT_PEAK_BAND_HZ)[1],
        }
        measured["gm_ppf"] = frd_gain_margin(
            v1.freq_hz, v1.response, "ppf", measured["omega_par_hz"]
        ).value
        predicted = {
            "omega_par_hz": float(fitted.parasitic_frequency_hz(predicted_deg)),
            "peak_f_z1_db": peak_in_band(f_dense, h_model, DEFAULT_PEAK_BAND_HZ)[1],
            "gm_ppf": 1.0 / float(fitted.dc_gain(predicted_deg)[3, 2]),
        }
        every = measurements.every_channel.get(deg, chans)
        grid = _common_grid(every)
        if grid.size >= 8:
            data_src = FrdSource({deg: _frd(every, grid)}, name="measured")
            model_src = FrdSource(
                {deg: _model_frd(fitted, predicted_deg, grid, fs)},
                name="fitted",
                dc_gain={deg: float(fitted.dc_gain(predicted_deg)[3, 2])},
            )
            measured["ppf_peak_reduction_db"] = evaluate(
                data_src, "ppf", ppf_point, deg
            ).peak_reduction_db
            predicted["ppf_peak_reduction_db"] = evaluate(
                model_src, "ppf", ppf_point, deg
            ).peak_reduction_db
        for key in _UNITS:
            if key in measured:
                result.rows.append(
                    HoldoutRow(deg, key, _UNITS[key], float(predicted[key]), float(measured[key]))
                )
    return result
