"""Rendering of a :class:`~.study.RobustnessResult` as one PNG (matplotlib, no display needed).

Three panels: the probability of a stable closed loop per law (at every deflection, with its 95 %
Wilson interval, and per deflection), and the empirical CDFs of the F -> z1 peak reduction and
H2 reduction over the stable samples, with each law's nominal values marked.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from flexhinge_robustness.study import RobustnessResult

__all__ = ["robustness_plot"]


def _stability_panel(ax, result: RobustnessResult) -> None:
    laws = result.laws
    x = np.arange(len(laws))
    n_defl = len(result.deflections_deg)
    width = 0.8 / (n_defl + 1)
    for k, law in enumerate(laws):
        p, lo, hi = result.probability_stable(law)
        ax.bar(x[k], p, width, color=f"C{k}", yerr=[[p - lo], [hi - p]], capsize=4)
        ax.text(x[k] - 0.5 * width, 0.04, f"{100 * p:.1f} %", ha="left", fontsize=8, color="w")
        per = result.stable[k].mean(axis=0)
        for j in range(n_defl):
            ax.bar(x[k] + (j + 1) * width, per[j], width, color=f"C{k}", alpha=0.45)
    ax.set_xticks(x + 0.5 * n_defl * width)
    ax.set_xticklabels([law.upper() for law in laws])
    ax.set_ylim(0, 1.05)
    ax.set_ylabel("P(closed loop stable)")
    degs = ", ".join(f"{d:g}" for d in result.deflections_deg)
    ax.set_title(f"stability: all deflections (solid), {degs} deg (light)", fontsize=9)


def _ecdf_panel(ax, result: RobustnessResult, what: str, scale: float, label: str) -> None:
    for k, law in enumerate(result.laws):
        values = getattr(result, what)[k]
        values = np.sort(scale * values[np.isfinite(values)])
        if values.size:
            # of all samples x deflections: the unstable ones never reach the curve's top
            frac = np.arange(1, values.size + 1) / getattr(result, what)[k].size
            ax.step(values, frac, where="post", color=f"C{k}", label=law.upper())
        nominal = [scale * getattr(s, f"nominal_{what}") for s in result.settings[k].per_deflection]
        for j, v in enumerate(nominal):
            label = "nominal, per deflection" if j == k == 0 else None
            ax.axvline(v, color=f"C{k}", ls=":", lw=0.8, label=label)
    ax.set_xlabel(label)
    ax.set_ylabel("fraction of samples x deflections")
    ax.set_ylim(0, 1.02)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="upper left")
    ax.set_title("ECDF (unstable loops missing: a curve ends below 1)", fontsize=9)


def robustness_plot(result: RobustnessResult, path: str | Path) -> Path:
    """Draw the study's figure.

    Parameters
    ----------
    result : RobustnessResult
        The study.
    path : str or pathlib.Path
        PNG file to write.

    Returns
    -------
    pathlib.Path
        The file written.
    """
    path = Path(path)
    fig = Figure(figsize=(13, 4.2), layout="constrained")
    axes = fig.subplots(1, 3)
    _stability_panel(axes[0], result)
    _ecdf_panel(axes[1], result, "peak_reduction_db", 1.0, "F -> z1 peak reduction [dB]")
    _ecdf_panel(axes[2], result, "h2_reduction", 100.0, "F -> z1 H2 reduction [%]")
    fig.suptitle(
        f"Robustness of the damper settings on '{result.calibration}': "
        f"{result.n_samples} perturbed plants, seed {result.seed}",
        fontsize=10,
    )
    fig.savefig(path, dpi=110)
    return path
