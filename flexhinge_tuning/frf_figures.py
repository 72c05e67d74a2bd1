"""Measured FRFs per deflection as the thesis draws them (figures 11-13), and their coherence.

`frf_curves` picks one channel out of per-deflection estimates (compute); `plot_frf_curves`
draws magnitude and coherence, one curve per deflection (render); `coherence_summary` gives the
numbers a reader checks the figure against (least and mean coherence over a band).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from flexhinge_tuning.frf import FrfEstimate

__all__ = ["FrfCurve", "coherence_summary", "frf_curves", "plot_frf_curves"]


@dataclass(frozen=True)
class FrfCurve:
    """One channel of a measured FRF at one deflection."""

    deflection_deg: float
    freq_hz: np.ndarray
    response: np.ndarray
    coherence: np.ndarray


def frf_curves(estimates: Mapping[float, FrfEstimate], output: str, input_: str) -> list[FrfCurve]:
    """The ``input_ -> output`` channel of every deflection's estimate, in deflection order.

    Parameters
    ----------
    estimates : mapping of float to FrfEstimate
        Deflection (deg) -> estimate (e.g. `flexhinge_bringup.experiment.frf_at_each_deflection`).
    output, input_ : str
        The channel.

    Returns
    -------
    list of FrfCurve
        One per deflection (a mapping holds each deflection once).
    """
    return [
        FrfCurve(
            float(deg),
            est.freq_hz,
            est.response(output, input_),
            est.coherence_of(output, input_),
        )
        for deg, est in sorted(estimates.items())
    ]


def coherence_summary(
    curves: list[FrfCurve], band_hz: tuple[float, float]
) -> dict[str, dict[str, float]]:
    """Least coherence (and where) and mean coherence over ``band_hz`` per deflection."""
    out: dict[str, dict[str, float]] = {}
    for c in curves:
        inside = (c.freq_hz >= band_hz[0]) & (c.freq_hz <= band_hz[1])
        if not inside.any():
            continue
        coh, f = c.coherence[inside], c.freq_hz[inside]
        i = int(np.argmin(coh))
        out[f"{c.deflection_deg:g}"] = {
            "min": float(coh[i]),
            "min_at_hz": float(f[i]),
            "mean": float(np.mean(coh)),
        }
    return out


def plot_frf_curves(
    path: Path,
    curves: list[FrfCurve],
    output: str,
    input_: str,
    title: str,
    coherence_min: float | None = None,
) -> None:
    """Magnitude (dB) and coherence of each curve, one colour and one legend entry per
    deflection; a dashed line at the coherence target if given."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(9, 7))
    ax = fig.add_subplot(2, 1, 1)
    axc = fig.add_subplot(2, 1, 2, sharex=ax)
    for c in curves:
        magnitude = 20 * np.log10(np.maximum(np.abs(c.response), 1e-300))
        (line,) = ax.semilogx(c.freq_hz, magnitude, label=f"{c.deflection_deg:g} deg")
        axc.semilogx(c.freq_hz, c.coherence, color=line.get_color())
    if coherence_min is not None and not math.isnan(coherence_min):
        axc.axhline(coherence_min, color="k", ls="--", lw=0.8, label=f"target {coherence_min:g}")
        axc.legend(fontsize=8, loc="lower left")
    ax.set_ylabel(f"|{input_} -> {output}| [dB]")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title(title)
    axc.set_ylabel("coherence")
    axc.set_xlabel("frequency [Hz]")
    axc.set_ylim(0, 1.02)
    axc.grid(True, which="both", alpha=0.3)
    fig.savefig(path, dpi=110)
