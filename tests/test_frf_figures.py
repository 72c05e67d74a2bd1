"""Measured-FRF figures: one curve and one legend entry per deflection (the report's
measured_F_z1.png and the thesis' figures 11 and 13), and the coherence numbers beside them."""

from __future__ import annotations

import math

import control
import numpy as np
from matplotlib.figure import Figure

from flexhinge_tuning import report
from flexhinge_tuning.frf import FrfEstimate
from flexhinge_tuning.frf_figures import coherence_summary, frf_curves, plot_frf_curves
from flexhinge_tuning.report import MeasuredDeflection
from flexhinge_tuning.tuning import ModelSource
from flexhinge_tuning.verification.simulate import model_frd

F_HZ = np.arange(10.0, 200.5, 1.0)


class _KeptFigure(Figure):
    """A real matplotlib figure that remembers itself, to read its legend after rendering."""

    made: list[Figure] = []

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        _KeptFigure.made.append(self)


def _legend(fig: Figure) -> list[str]:
    return [t.get_text() for t in fig.axes[0].get_legend().get_texts()]


def test_measured_f_z1_draws_each_deflection_once_whatever_the_laws(tmp_path, monkeypatch):
    rig = ModelSource("rig")
    measured = [
        MeasuredDeflection(deg, model_frd(rig.model, deg, F_HZ), None, law, (0.5, 0.1, 1.2))
        for law in ("ppf", "rfc")
        for deg in (2.8, 8.5)
    ]
    monkeypatch.setattr(report, "Figure", _KeptFigure)
    _KeptFigure.made.clear()
    assert report._plot_measured(tmp_path / "m.png", measured, "open", "z1", "F", "t")
    (fig,) = _KeptFigure.made
    assert _legend(fig) == ["2.8 deg", "8.5 deg"]  # was each twice, once per law
    assert len(fig.axes[0].get_lines()) == 2


def _estimate(deg: float, noise: float) -> FrfEstimate:
    rig = ModelSource("rig")
    frd = model_frd(rig.model, deg, F_HZ)
    coh = np.full(np.asarray(frd.frdata).shape, 1.0 - noise)
    coh[1, 1, -3:] = [0.9, 0.5, 0.8]  # F -> z1 at 198-200 Hz
    return FrfEstimate(frd, coh, F_HZ, 4, "periodic")


def test_curves_summary_and_figure_from_estimates_per_deflection(tmp_path):
    estimates = {8.5: _estimate(8.5, 0.01), 0.0: _estimate(0.0, 0.02)}
    curves = frf_curves(estimates, "z1", "F")
    assert [c.deflection_deg for c in curves] == [0.0, 8.5]
    exact = np.asarray(estimates[8.5].frd.frdata)[1, 1]
    assert np.array_equal(curves[1].response, exact)
    summary = coherence_summary(curves, (10.0, 200.0))
    assert summary["8.5"]["min"] == 0.5 and summary["8.5"]["min_at_hz"] == 199.0
    assert math.isclose(summary["8.5"]["mean"], (0.99 * 188 + 0.9 + 0.5 + 0.8) / 191)
    assert coherence_summary(curves, (10.0, 190.0))["0"]["min"] == 0.98
    path = tmp_path / "figure.png"
    plot_frf_curves(path, frf_curves(estimates, "theta", "M"), "theta", "M", "M -> theta", 0.95)
    assert path.stat().st_size > 10_000
    assert isinstance(estimates[0.0].frd, control.FrequencyResponseData)
