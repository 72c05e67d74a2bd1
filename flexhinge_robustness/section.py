"""Rendering of a :class:`~.study.RobustnessResult` as a markdown section (for ``robustness.md``
and for inclusion in a larger report)."""

from __future__ import annotations

import math

import numpy as np

from flexhinge_robustness.study import RobustnessResult
from flexhinge_robustness.uncertainty import Distribution

__all__ = ["robustness_section"]


def _dist(d: Distribution, unit: str = "") -> str:
    params = ", ".join(f"{name} {value:g}" for name, value in d.parameters)
    lo, hi = d.support
    unit = f" {unit}" if unit else ""
    return f"{d.kind} ({params}); support [{lo:g}, {hi:g}]{unit}"


def _uncertainty_table(result: RobustnessResult) -> list[str]:
    u = result.uncertainty
    x = u.extra_modes
    rows = [
        ("parasitic frequency (factor)", _dist(u.parasitic_frequency)),
        ("modal damping (factor, per mode)", _dist(u.modal_damping)),
        ("piezo V -> V coupling (factor)", _dist(u.piezo_coupling)),
        (
            "extra modes (piezo pairs only)",
            f"0 .. {x.count_max} per sample; frequency {_dist(x.frequency_hz, 'Hz')}; "
            f"damping {_dist(x.damping)}; static V1a -> V1b gain {_dist(x.static_gain, 'V/V')}; "
            f"collocated with probability {x.collocated_probability:g}; leafspring B "
            f"{x.leafspring_b_ratio:g} x A",
        ),
        ("delay added to V1a, V2a", _dist(u.added_delay_s, "s")),
    ]
    return ["| quantity | distribution |", "|---|---|"] + [f"| {a} | {b} |" for a, b in rows]


def _fmt_q(values: list[float], scale: float = 1.0, digits: int = 1) -> str:
    if any(math.isnan(v) for v in values):
        return "-"
    return " / ".join(f"{scale * v:.{digits}f}" for v in values)


def _settings_text(st) -> str:
    """``(K/gm, zeta_c, omega_c/omega_par)``, or per deflection with the corner."""
    if st.normalised is not None:
        return "(" + ", ".join(f"{v:.3f}" for v in st.normalised) + ")"
    return " / ".join(
        f"{s.deflection_deg:g} deg: ({s.gain / s.gm:.3f}, {s.zeta_c:.3f}, {s.freq_ratio:.3f}; "
        f"lp_ratio {s.lp_ratio:g})"
        for s in st.per_deflection
    )


def _results_table(result: RobustnessResult) -> list[str]:
    degs = " / ".join(f"{d:g}" for d in result.deflections_deg)
    lines = [
        f"| law | settings (K/gm, zeta_c, omega_c/omega_par) | P(stable) at every deflection "
        f"[95 % CI] | P(stable) at {degs} deg | peak reduction dB, 5 / 50 / 95 % (nominal) | "
        f"H2 reduction %, 5 / 50 / 95 % (nominal) |",
        "|---|---|---|---|---|---|",
    ]
    for k, law in enumerate(result.laws):
        st = result.settings[k]
        p, lo, hi = result.probability_stable(law)
        per = " / ".join(f"{100 * v:.1f}" for v in result.stable[k].mean(axis=0))
        nominal_peak = " / ".join(f"{s.nominal_peak_reduction_db:.1f}" for s in st.per_deflection)
        nominal_h2 = " / ".join(f"{100 * s.nominal_h2_reduction:.1f}" for s in st.per_deflection)
        lines.append(
            f"| {law.upper()} | {_settings_text(st)}, {st.source} | {100 * p:.1f} % "
            f"[{100 * lo:.1f}, {100 * hi:.1f}] | {per} % | "
            f"{_fmt_q(result.quantiles(law, 'peak_reduction_db'))} ({nominal_peak}) | "
            f"{_fmt_q(result.quantiles(law, 'h2_reduction'), 100.0)} ({nominal_h2}) |"
        )
    return lines


def _drivers(result: RobustnessResult) -> list[str]:
    """Median perturbation of the unstable samples against the stable ones, per law (against all
    samples when none is stable)."""
    s = result.samples
    has_extra = s.extra_mode_count > 0
    quantities = {
        "parasitic frequency factor": s.parasitic_frequency_factor,
        "piezo coupling factor": s.piezo_coupling_factor,
        "added delay [us]": 1e6 * s.added_delay_s,
        "extra modes": s.extra_mode_count.astype(float),
    }
    lines = []
    for law in result.laws:
        bad = ~result.stable_everywhere(law)
        if not bad.any():
            continue
        good, other = (
            (~bad, "stable samples") if (~bad).any() else (np.ones_like(bad), "all samples")
        )
        parts = [
            f"{name} {np.median(v[bad]):.4g} ({other} {np.median(v[good]):.4g})"
            for name, v in quantities.items()
        ]
        share = 100.0 * has_extra[bad].mean()
        lines.append(
            f"- {law.upper()}, {int(bad.sum())} unstable samples: median {'; '.join(parts)}; "
            f"{share:.0f} % of them have an extra mode "
            f"({other} {100 * has_extra[good].mean():.0f} %)."
        )
    return lines


def robustness_section(
    result: RobustnessResult, *, figure: str | None = "robustness.png", level: int = 2
) -> str:
    """The study as a markdown section.

    Parameters
    ----------
    result : RobustnessResult
        The study.
    figure : str, optional
        Relative path of the PNG of :func:`~.plot.robustness_plot` to embed (None: no figure).
    level : int
        Heading level of the section (its sub-headings are one deeper).

    Returns
    -------
    str
        Markdown text ending in a newline.
    """
    h = "#" * level
    lines = [
        f"{h} Robustness of the damper settings over model uncertainty",
        "",
        f"Monte Carlo study on the '{result.calibration}' calibration: {result.n_samples} "
        f"perturbed plants (seed {result.seed}), each law's settings held fixed as tuned on the "
        f"nominal plant, evaluated at {', '.join(f'{d:g}' for d in result.deflections_deg)} deg "
        "by the tuner's own closed loop (continuous time, both dampers closed). Stability is "
        "taken from the closed-loop poles; the peak and H2 reductions of F -> z1 are over the "
        "stable samples. These are predictions of the model and the uncertainty below, not "
        "comparisons with the thesis.",
        "",
        f"{h}# Uncertainty (`{result.uncertainty.file}`)",
        "",
        *_uncertainty_table(result),
        "",
        f"{h}# Results",
        "",
        *_results_table(result),
        "",
    ]
    drivers = _drivers(result)
    if drivers:
        lines += ["What the unstable samples have in common:", "", *drivers, ""]
    if figure:
        lines += [f"![robustness of the damper settings]({figure})", ""]
    return "\n".join(lines)
