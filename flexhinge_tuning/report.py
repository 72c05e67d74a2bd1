"""Lab report of a tuning run: ``report.json``, ``report.md`` and PNG figures in a folder.

What a lab would put in its report, laid out like the thesis:

* **Table 1** -- tuned normalised parameters per law and source, next to the thesis' values,
  with the per-deflection minimisers and the optimal-region extent.
* **Table 2** -- per deflection: ``omega_par``, open-loop F -> z1 peak, H2 and peak reductions at
  the tuned parameters (and at the thesis' Table 1 parameters on the same plant), 1/Ms, next to the
  thesis' values.
* **Table 4** -- the thesis' parameter variations evaluated on the plant (figures 16/17).
* **Table 5** -- measured peak reductions on the (emulated) rig, from
  :class:`MeasuredDeflection` records (open loop and with the tuned PPF on), with the reduction
  the open-loop FRF predicts for the same parameters, next to the thesis' values.
* Cross-checks of the optimum (:func:`crosscheck_result`): H2 by three routes, 1/Ms by
  ``control.stability_margins``.

Computing is apart from rendering (as python-control's ``*_response`` / ``*_plot``):
:func:`report_response` evaluates everything into a :class:`ReportContent` (tables as rows of
dicts, the grid arrays); :func:`report_markdown`, :func:`report_json` and :func:`report_plot`
render it; :func:`write_report` does both and writes the files.

Figures: sensitivity surfaces (three 2-D projections + 3-D scatter, 1/Ms = 0.3 contour, optimal
region; thesis figures 7/8, B.2-B.7), F -> z1 open loop vs PPF vs RFC (figure 9), parameter
variations (figures 16/17), measured FRFs with coherence (figures 12-14).
"""

from __future__ import annotations

import json
import math
import warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import control
import numpy as np
from matplotlib.figure import Figure

from flexhinge_tuning.closed_loop import LOOPS, closed_loop_batch
from flexhinge_tuning.errors import TuningInputError
from flexhinge_tuning.plant_props import DEFAULT_PEAK_BAND_HZ, peak_in_band
from flexhinge_tuning.thesis import TABLE_1, TABLE_2, TABLE_4, TABLE_5, basis
from flexhinge_tuning.tuning import (
    DeflectionSearch,
    TuningResult,
    closed_loop_response,
    evaluate,
)

__all__ = [
    "MeasuredDeflection",
    "ReportContent",
    "crosscheck_result",
    "measured_table",
    "report_json",
    "report_markdown",
    "report_plot",
    "report_response",
    "write_report",
]


@dataclass
class MeasuredDeflection:
    """Identification results at one deflection (from bags), for Table 5 and figures 12-14.

    Attributes
    ----------
    deflection_deg : float
        Deflection.
    open_loop : FrfEstimate or control.FrequencyResponseData
        Partially open loop (holders on, dampers off); needs F -> z1, V1a -> V1b is plotted
        when present.
    closed_loop : FrfEstimate or control.FrequencyResponseData, optional
        With the dampers on (``law``/``params``); needs F -> z1.
    law : str
        Law of ``closed_loop`` (default ``'ppf'``).
    params : tuple of float, optional
        Normalised parameters applied (for the predicted reduction).
    variations : mapping, optional
        Label -> closed-loop FRF with a parameter variation (figures 16/17).
    stable : bool, optional
        Whether the closed loop stayed stable on the rig (``False``: the rig tripped, so there is
        no closed-loop FRF); ``None`` if not known.
    plant : str
        The calibration of the emulated plant the records were measured on (``"rig"`` in the
        experiment); it decides which thesis comparisons are calibration targets
        (:func:`flexhinge_tuning.thesis.basis`). ``""`` for hardware: every comparison is then a
        prediction.
    trip_cause : str
        Why the rig tripped when ``stable`` is ``False`` (the plant's fault, e.g.
        ``"V1b ADC over range"``); ``""`` if not known.
    """

    deflection_deg: float
    open_loop: Any
    closed_loop: Any = None
    law: str = "ppf"
    params: tuple[float, float, float] | None = None
    variations: Mapping[str, Any] = field(default_factory=dict)
    stable: bool | None = None
    plant: str = ""
    trip_cause: str = ""


def _channel(est: Any, output: str, input_: str):
    """``(freq_hz, H, coherence or None)`` of one channel of an FrfEstimate / FRD."""
    frd = (
        est.frd
        if hasattr(est, "frd") and not isinstance(est, control.FrequencyResponseData)
        else est
    )
    if not isinstance(frd, control.FrequencyResponseData):
        raise TuningInputError(
            f"measured data must be FrfEstimate or FrequencyResponseData, got {type(est).__name__}"
        )
    outs, ins = list(frd.output_labels), list(frd.input_labels)
    if output not in outs or input_ not in ins:
        return None
    o, i = outs.index(output), ins.index(input_)
    h = np.asarray(frd.frdata)[o, i]
    coh = est.coherence[o, i] if hasattr(est, "coherence") else None
    return np.asarray(frd.omega) / (2 * math.pi), h, coh


def _finite(x: Any) -> Any:
    """JSON-safe copy: numpy scalars to Python; non-finite floats to the strings "inf", "-inf",
    "nan" (strict JSON has no such numbers)."""
    if isinstance(x, Mapping):
        return {str(k): _finite(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_finite(v) for v in x]
    if isinstance(x, np.ndarray):
        return _finite(x.tolist())
    if isinstance(x, (np.bool_, bool)):
        return bool(x)
    if isinstance(x, (np.integer,)):
        return int(x)
    if isinstance(x, (float, np.floating)):
        v = float(x)
        return v if math.isfinite(v) else ("nan" if math.isnan(v) else ("inf" if v > 0 else "-inf"))
    return x


def _fmt(v: Any, spec: str = ".2f") -> str:
    if v is None:
        return "-"
    if isinstance(v, bool):
        return "yes" if v else "NO"
    try:
        fv = float(v)
    except (TypeError, ValueError):
        return str(v)
    if math.isnan(fv):
        return "-"
    if math.isinf(fv):
        return "inf"
    return format(fv, spec)


BASIS_MARK = "*"
BASIS_LEGEND = (
    f"Thesis figures marked {BASIS_MARK} are calibration targets: the emulator's calibration was "
    "fitted to them (`tools/calibrate_fit.py`), so agreement there shows the calibration, not "
    "validation. Unmarked thesis figures are predictions (`basis` in report.json)."
)


def _thesis_value(row: Mapping[str, Any], key: str, spec: str) -> str:
    """A thesis figure of a row as ``value`` plus the calibration-target mark when fitted."""
    value = (row.get("thesis") or {}).get(key)
    if value is None:
        return _fmt(value, spec)
    fitted = (row.get("basis") or {}).get(key) == "fitted"
    return _fmt(value, spec) + (BASIS_MARK if fitted else "")


def _table(header: Sequence[str], rows: Sequence[Sequence[Any]]) -> str:
    out = ["| " + " | ".join(header) + " |", "|" + "|".join(" --- " for _ in header) + "|"]
    out += ["| " + " | ".join(str(c) for c in r) + " |" for r in rows]
    return "\n".join(out)


def _tag(result: TuningResult) -> str:
    return f"{result.law}_{result.source_name}".replace("/", "_").replace(" ", "_")


# -- cross-checks ------------------------------------------------------------------------------


def crosscheck_result(result: TuningResult, *, n_freq: int = 2000) -> list[dict[str, Any]]:
    """Recompute the optimum at every deflection by independent routes (model sources only).

    Per deflection: H2 by the batch route, by python-control ``feedback`` + scipy Lyapunov on the
    balanced and on the raw realisation, by ``control.norm`` (as python-control returns it), by
    frequency-domain integration; ``1/Ms`` of the leafspring-A loop by the batch route and by
    ``control.stability_margins`` (FRD, returnall, min) and a direct ``min |1 + L|``.
    """
    from flexhinge_control.resonant import to_absolute
    from flexhinge_tuning.verification.crosscheck import h2_frequency_integral, python_control_point

    if result.source_kind != "model" or result.source is None:
        return []
    src = result.source
    out = []
    f_grid = np.geomspace(0.01, 2e5, n_freq)
    for e in result.evaluations:
        deg = e.deflection_deg
        wc = 2 * math.pi * e.omega_c_hz
        wl = None
        if e.lp_ratio is not None:  # the roll-off corner, normalised like omega_c
            lp_hz = to_absolute(
                1.0, 0.0, 1.0, gm=1.0, omega_par_hz=e.omega_par_hz, lp_ratio=e.lp_ratio
            )[3]
            wl = 2 * math.pi * lp_hz
        pc = python_control_point(
            src.model.state_space(deg),
            result.law,
            e.gain,
            e.zeta,
            wc,
            freq_hz=np.unique(np.concatenate([f_grid, [e.inv_ms_hz["a"]]])),
            omega_lp=wl,
        )
        a, _b, _c, _d, _ok = closed_loop_batch(
            src.sub_plant(deg),
            result.law,
            np.array([e.gain]),
            np.array([e.zeta]),
            np.array([wc]),
            omega_lp=wl,
        )
        poles = np.linalg.eigvals(a[0])

        def resp(w: np.ndarray, deg=deg, e=e, wc=wc, wl=wl) -> np.ndarray:
            from flexhinge_tuning.closed_loop import closed_loop_f_z1

            f = w / (2 * math.pi)
            return closed_loop_f_z1(
                src.response(deg, f),
                f,
                result.law,
                np.array([e.gain]),
                np.array([e.zeta]),
                np.array([wc]),
                omega_lp=wl,
            )[0]

        h2_int = h2_frequency_integral(resp, poles) if e.stable else math.inf
        out.append(
            {
                "deflection_deg": deg,
                "h2_batch": e.h2,
                "h2_python_control_lyap_balanced": pc["h2_lyap_balanced"],
                "h2_python_control_lyap_raw": pc["h2_lyap_raw"],
                "h2_python_control_norm": pc.get("h2_norm"),
                "h2_frequency_integral": h2_int,
                "h2_rel_diff_lyap": pc["h2_lyap_balanced"] / e.h2 - 1.0,
                "h2_rel_diff_integral": h2_int / e.h2 - 1.0,
                "stable_batch": e.stable,
                "stable_python_control": pc["stable"],
                "inv_ms_batch": e.inv_ms["a"],
                "inv_ms_stability_margins": pc["sm_stability_margins"],
                "inv_ms_direct": pc["sm_direct"],
            }
        )
    return out


# -- tables ------------------------------------------------------------------------------------


def _region_extent(s: DeflectionSearch, axes) -> list[list[float]]:
    idx = np.nonzero(s.region)
    return [[float(axes[i][idx[i]].min()), float(axes[i][idx[i]].max())] for i in range(3)]


def measured_table(
    measured: Sequence[MeasuredDeflection],
    results: Sequence[TuningResult] = (),
    band_hz: tuple[float, float] = DEFAULT_PEAK_BAND_HZ,
) -> list[dict[str, Any]]:
    """Table 5 rows from measured records: omega_par, open-loop peak, measured peak reduction,
    and the reduction predicted from the open-loop FRF (when it holds the 3x3 channels)."""
    from flexhinge_tuning.tuning import FrdSource

    rows = []
    for m in measured:
        ch = _channel(m.open_loop, "z1", "F")
        if ch is None:
            raise TuningInputError(f"measured open loop at {m.deflection_deg:g} deg has no F -> z1")
        f, h, _ = ch
        fpar, pk = peak_in_band(f, h, band_hz)
        row: dict[str, Any] = {
            "deflection_deg": m.deflection_deg,
            "omega_par_hz": fpar,
            "open_loop_db": pk,
            "peak_reduction_db": None,
            "predicted_reduction_db": None,
            "law": m.law,
            "params": list(m.params) if m.params else None,
            "stable": m.stable,
            "trip_cause": m.trip_cause or None,
        }
        if m.closed_loop is not None:
            chc = _channel(m.closed_loop, "z1", "F")
            if chc is not None:
                _, pkc = peak_in_band(chc[0], chc[1], (0.5 * fpar, 2.0 * fpar))
                _, pko = peak_in_band(f, h, (0.5 * fpar, 2.0 * fpar))
                row["peak_reduction_db"] = pko - pkc
        params = m.params
        if params is None:
            for r in results:
                if r.law == m.law:
                    params = r.optimum
                    break
        if params is not None:
            try:
                src = FrdSource({m.deflection_deg: m.open_loop}, gm=None, band_hz=band_hz)
                ev = evaluate(src, m.law, params, m.deflection_deg)
                row["predicted_reduction_db"] = ev.peak_reduction_db
                row["predicted_params"] = list(params)
            except TuningInputError as exc:
                row["predicted_note"] = str(exc)
        # the thesis' Table 5 holds the PPF measurements only
        thesis = TABLE_5.get(round(m.deflection_deg, 1)) if m.law == "ppf" else None
        row["thesis"] = thesis
        row["basis"] = _bases("table_5", m.law, thesis, m.plant)
        rows.append(row)
    return rows


# -- figures -----------------------------------------------------------------------------------


def _plot_sensitivity(path: Path, r: TuningResult, s: DeflectionSearch) -> None:
    axes = r.grid.axes()
    names = ("K/gm", "zeta_c", "omega_c/omega_par")
    ratio = np.where(s.feasible, s.h2 / s.h2_open, np.nan)
    finite = ratio[np.isfinite(ratio)]
    vmin, vmax = float(finite.min()), float(np.percentile(finite, 98))
    fig = Figure(figsize=(13, 10.5))
    fig.subplots_adjust(left=0.07, right=0.86, bottom=0.07, top=0.91, wspace=0.28, hspace=0.3)
    # thesis layout: (a) frequency-damping, (b) damping-gain, (c) 3-D, (d) frequency-gain
    planes = [(2, 1, "a"), (1, 0, "b"), (2, 0, "d")]
    positions = {"a": 1, "b": 2, "c": 3, "d": 4}
    thesis_pt = TABLE_1.get(r.law)  # none for a law the thesis did not tune (rfc_lp)
    mesh = None
    for xi, yi, tag in planes:
        ax = fig.add_subplot(2, 2, positions[tag])
        hidden = 3 - xi - yi
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            best = np.nanmin(ratio, axis=hidden)
        best_ms = np.max(s.inv_ms, axis=hidden)
        region_any = np.any(s.region, axis=hidden)
        # arrays indexed [i_first, i_second] with first < second in axis order
        first, second = sorted((xi, yi))
        z = best if xi == second else best.T  # want [y, x] for pcolormesh
        zm = best_ms if xi == second else best_ms.T
        reg = region_any if xi == second else region_any.T
        mesh = ax.pcolormesh(
            axes[xi], axes[yi], z, shading="nearest", cmap="viridis", vmin=vmin, vmax=vmax
        )
        if np.nanmin(zm) < r.ms_min < np.nanmax(zm):
            ax.contour(axes[xi], axes[yi], zm, levels=[r.ms_min], colors="magenta", linewidths=1.5)
        yy, xx = np.nonzero(reg)
        ax.scatter(axes[xi][xx], axes[yi][yy], s=10, c="red", label="optimal region (<2 %)")
        ax.plot(s.minimiser[xi], s.minimiser[yi], "k*", ms=12, label="minimiser")
        ax.plot(r.optimum[xi], r.optimum[yi], "wX", ms=9, mec="k", label="tuned (mean)")
        if thesis_pt is not None:
            ax.plot(
                thesis_pt[xi],
                thesis_pt[yi],
                "D",
                color="cyan",
                mec="k",
                ms=7,
                label="thesis Table 1",
            )
        ax.set_xlabel(names[xi])
        ax.set_ylabel(names[yi])
        ax.set_title(f"({tag}) best over {names[hidden]}")
        _ = first
    if mesh is not None:
        cax = fig.add_axes((0.89, 0.25, 0.018, 0.5))
        fig.colorbar(mesh, cax=cax, label="H2 / H2 open loop (feasible points)")
    ax3 = fig.add_subplot(2, 2, positions["c"], projection="3d")
    kk, zz, ww = np.meshgrid(*axes, indexing="ij")
    feas = s.feasible & ~s.region
    ax3.scatter(
        ww[feas],
        zz[feas],
        kk[feas],
        c=ratio[feas],
        cmap="viridis",
        vmin=vmin,
        vmax=vmax,
        s=3,
        alpha=0.25,
    )
    # constraint surface: feasible points with an infeasible (stable) neighbour in K
    edge = s.feasible[:-1] & ~s.feasible[1:] & s.stable[1:]
    ei = np.nonzero(edge)
    ax3.scatter(ww[ei], zz[ei], kk[ei], c="magenta", s=4, alpha=0.6)
    ax3.scatter(ww[s.region], zz[s.region], kk[s.region], c="red", s=8)
    ax3.set_xlabel(names[2])
    ax3.set_ylabel(names[1])
    ax3.set_zlabel(names[0])
    ax3.set_title("(c) feasible points, region red, 1/Ms bound magenta")
    fig.axes[0].legend(loc="upper right", fontsize=7)
    fig.suptitle(
        f"{r.law.upper()} on '{r.source_name}' at {s.deflection_deg:g} deg: H2 of "
        f"F->z1, 1/Ms >= {r.ms_min:g} on loop '{r.ms_loop}' (magenta)"
    )
    fig.savefig(path, dpi=110)


def _plot_bode(path: Path, by_law: Mapping[str, TuningResult], deg: float) -> None:
    any_r = next(iter(by_law.values()))
    src = any_r.source
    fpar = src.properties(deg, any_r.law, lp_ratio=any_r.lp_ratio).omega_par_hz
    fig = Figure(figsize=(12, 4.5))
    for k, (lo, hi) in enumerate(((0.3, 500.0), (0.6 * fpar, 1.6 * fpar))):
        ax = fig.add_subplot(1, 2, k + 1)
        f = np.geomspace(lo, hi, 4000)
        f0, h0 = closed_loop_response(src, None, None, deg, f)
        ax.semilogx(f0, 20 * np.log10(np.abs(h0)), "k", label="open loop")
        for law, color in (("ppf", "tab:blue"), ("rfc", "tab:red"), ("rfc_lp", "tab:green")):
            if law in by_law:
                r = by_law[law]
                fr, hr = closed_loop_response(r.source, law, r.optimum, deg, f, lp_ratio=r.lp_ratio)
                ax.semilogx(
                    fr,
                    20 * np.log10(np.abs(hr)),
                    color=color,
                    label=f"{law.upper()} {tuple(round(v, 3) for v in r.optimum)}",
                )
        ax.set_xlabel("frequency [Hz]")
        ax.set_ylabel("|F -> z1| [dB re 1 m/N]")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=8)
    fig.suptitle(f"F -> z1 at {deg:g} deg on '{any_r.source_name}' (thesis figure 9)")
    fig.savefig(path, dpi=110)


def _plot_variations(path: Path, r: TuningResult, deg: float) -> None:
    src = r.source
    fpar = src.properties(deg, r.law, lp_ratio=r.lp_ratio).omega_par_hz
    f = np.geomspace(0.6 * fpar, 1.6 * fpar, 3000) if r.source_kind == "model" else None
    fig = Figure(figsize=(12, 4.5))
    groups = (("frequency", "thesis figure 16"), ("gain/damping", "thesis figure 17"))
    for k, (word, fig_name) in enumerate(groups):
        ax = fig.add_subplot(1, 2, k + 1)
        f0, h0 = closed_loop_response(src, None, None, deg, f)
        ax.semilogx(f0, 20 * np.log10(np.abs(h0)), "k:", label="open loop")
        fo, ho = closed_loop_response(src, r.law, r.optimum, deg, f, lp_ratio=r.lp_ratio)
        ax.semilogx(fo, 20 * np.log10(np.abs(ho)), "k", lw=2, label="tuned")
        if r.law in TABLE_1:
            fo, ho = closed_loop_response(src, r.law, TABLE_1[r.law], deg, f)
            ax.semilogx(fo, 20 * np.log10(np.abs(ho)), "k--", label="thesis Table 1")
        for label, params in TABLE_4.get(r.law, ()):
            if label.startswith(word):
                fv, hv = closed_loop_response(src, r.law, params, deg, f)
                ax.semilogx(fv, 20 * np.log10(np.abs(hv)), label=f"{label} {params}")
        ax.set_xlabel("frequency [Hz]")
        ax.set_ylabel("|F -> z1| [dB]")
        ax.set_title(f"{r.law.upper()} {word} variations ({fig_name})")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=7)
    fig.suptitle(f"Table 4 variations at {deg:g} deg on '{r.source_name}'")
    fig.savefig(path, dpi=110)


def _plot_measured(
    path: Path,
    measured: Sequence[MeasuredDeflection],
    which: str,
    output: str,
    input_: str,
    title: str,
) -> bool:
    fig = Figure(figsize=(9, 7))
    ax = fig.add_subplot(2, 1, 1)
    axc = fig.add_subplot(2, 1, 2, sharex=ax)
    drew = False
    drawn: set[float] = set()  # the open loop is shared by every law at a deflection: once each
    for m in measured:
        est = m.open_loop if which == "open" else m.closed_loop
        if est is None or (which == "open" and m.deflection_deg in drawn):
            continue
        if which == "open":
            drawn.add(m.deflection_deg)
        ch = _channel(est, output, input_)
        if ch is None:
            continue
        f, h, coh = ch
        (line,) = ax.semilogx(f, 20 * np.log10(np.abs(h)), label=f"{m.deflection_deg:g} deg")
        if which == "closed":
            cho = _channel(m.open_loop, output, input_)
            if cho is not None:
                ax.semilogx(cho[0], 20 * np.log10(np.abs(cho[1])), ":", color=line.get_color())
        if coh is not None:
            axc.semilogx(f, coh, color=line.get_color())
        drew = True
    if not drew:
        return False
    ax.set_ylabel(f"|{input_} -> {output}| [dB]")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    axc.set_ylabel("coherence")
    axc.set_xlabel("frequency [Hz]")
    axc.set_ylim(0, 1.02)
    axc.grid(True, which="both", alpha=0.3)
    ax.set_title(title)
    fig.savefig(path, dpi=110)
    return True


def _plot_measured_variations(path: Path, m: MeasuredDeflection) -> bool:
    if not m.variations:
        return False
    fig = Figure(figsize=(9, 4.5))
    ax = fig.add_subplot(1, 1, 1)
    for label, est in (("open loop", m.open_loop), ("tuned", m.closed_loop), *m.variations.items()):
        if est is None:
            continue
        ch = _channel(est, "z1", "F")
        if ch is not None:
            ax.semilogx(ch[0], 20 * np.log10(np.abs(ch[1])), label=label)
    ax.set_xlabel("frequency [Hz]")
    ax.set_ylabel("|F -> z1| [dB]")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title(f"measured variations at {m.deflection_deg:g} deg (thesis figures 16/17)")
    fig.savefig(path, dpi=110)
    return True


# -- the report: computing -------------------------------------------------------------------


@dataclass(frozen=True)
class ReportContent:
    """Everything a report shows, computed (:func:`report_response`), nothing rendered yet.

    Attributes
    ----------
    title : str
        Report title.
    results : tuple of TuningResult
        The tuning results the report is about.
    measured : tuple of MeasuredDeflection
        Identification records (Table 5, figures 12-14).
    result_dicts : list of dict
        :meth:`TuningResult.to_dict` of every result.
    table_1, table_2, table_4, table_5 : list of dict
        Rows of the tables (JSON-able; non-finite floats as they are).
    crosschecks : dict
        Tag (law and source) -> rows of :func:`crosscheck_result`.
    grid_arrays : dict
        File stem -> the arrays of one search (axes, H2, 1/Ms, masks, open-loop H2).
    with_plots, with_variations : bool
        Whether figures are to be drawn, and whether Table 4 was evaluated.
    """

    title: str
    results: tuple[TuningResult, ...]
    measured: tuple[MeasuredDeflection, ...]
    result_dicts: list[dict[str, Any]]
    table_1: list[dict[str, Any]]
    table_2: list[dict[str, Any]]
    table_4: list[dict[str, Any]]
    table_5: list[dict[str, Any]]
    crosschecks: dict[str, list[dict[str, Any]]]
    grid_arrays: dict[str, dict[str, Any]]
    with_plots: bool = True
    with_variations: bool = True

    def to_json(self) -> dict[str, Any]:
        """The content of ``report.json`` (before the list of files is added)."""
        return {
            "title": self.title,
            "results": self.result_dicts,
            "table_1": self.table_1,
            "table_2": self.table_2,
            "table_4": self.table_4,
            "table_5": self.table_5,
            "crosschecks": self.crosschecks,
        }


def _bases(
    table: str, law: str, thesis: Mapping[str, Any] | None, calibration: str
) -> dict[str, str] | None:
    """Per compared figure, ``"fitted"`` (a calibration target) or ``"predicted"``."""
    if not thesis:
        return None
    return {q: basis(table, law, q, calibration) for q in thesis}


def _table_1_entry(r: TuningResult) -> dict[str, Any]:
    axes = r.grid.axes()
    return {
        "law": r.law,
        "source": r.source_name,
        "source_kind": r.source_kind,
        "grid": r.grid.to_dict(),
        "ms_min": r.ms_min,
        "ms_loop": r.ms_loop,
        "optimum": list(r.optimum),
        "thesis": list(TABLE_1[r.law]) if r.law in TABLE_1 else None,
        "basis": _bases(
            "table_1", r.law, dict.fromkeys(("gain_ratio", "zeta_c", "freq_ratio")), r.source_name
        ),
        "minimisers": {f"{s.deflection_deg:g}": list(s.minimiser) for s in r.searches},
        "region_extent": {f"{s.deflection_deg:g}": _region_extent(s, axes) for s in r.searches},
        "elapsed_s": r.elapsed_s,
        "n_evaluations": r.n_evaluations,
        "notes": list(r.notes),
    }


def _table_2_rows(r: TuningResult) -> list[dict[str, Any]]:
    rows = []
    for e in r.evaluations:
        deg = e.deflection_deg
        th = TABLE_2.get(r.law, {}).get(round(deg, 1)) if r.source_kind == "model" else None
        et = None
        if r.law in TABLE_1:
            try:
                et = evaluate(
                    r.source, r.law, TABLE_1[r.law], deg, ms_loop=r.ms_loop, ms_min=r.ms_min
                )
            except TuningInputError:
                et = None
        rows.append(
            {
                "law": r.law,
                "source": r.source_name,
                "deflection_deg": deg,
                "omega_par_hz": e.omega_par_hz,
                "open_loop_db": e.peak_open_db,
                "h2_reduction_pct": 100 * e.h2_reduction,
                "peak_reduction_db": e.peak_reduction_db,
                "inv_ms": e.inv_ms,
                "stable": e.stable,
                "feasible": e.feasible,
                "gm": e.gm,
                "absolute": {"gain": e.gain, "zeta_c": e.zeta, "omega_c_hz": e.omega_c_hz},
                "thesis": th,
                "basis": _bases("table_2", r.law, th, r.source_name),
                "thesis_table1_point": None
                if et is None
                else {
                    "h2_reduction_pct": 100 * et.h2_reduction,
                    "peak_reduction_db": et.peak_reduction_db,
                    "inv_ms": et.inv_ms,
                    "stable": et.stable,
                    "h2_vs_tuned": et.h2 / e.h2,
                },
            }
        )
    return rows


def _table_4_rows(r: TuningResult) -> list[dict[str, Any]]:
    rows = []
    for label, params in TABLE_4.get(r.law, ()):
        for s in r.searches:
            try:
                ev = evaluate(
                    r.source, r.law, params, s.deflection_deg, ms_loop=r.ms_loop, ms_min=r.ms_min
                )
            except TuningInputError:
                continue
            rows.append(
                {
                    "law": r.law,
                    "source": r.source_name,
                    "label": label,
                    "params": list(params),
                    **ev.to_dict(),
                }
            )
    return rows


def _grid_arrays(r: TuningResult) -> dict[str, dict[str, Any]]:
    k, z, w = r.grid.axes()
    return {
        f"grid_{_tag(r)}_{s.deflection_deg:g}deg": {
            "gain_ratio": k,
            "zeta": z,
            "freq_ratio": w,
            "h2": s.h2,
            "inv_ms": s.inv_ms,
            "stable": s.stable,
            "feasible": s.feasible,
            "region": s.region,
            "h2_open": s.h2_open,
        }
        for s in r.searches
    }


def report_response(
    results: Sequence[TuningResult],
    *,
    measured: Sequence[MeasuredDeflection] | None = None,
    plots: bool = True,
    crosscheck: bool = True,
    variations: bool = True,
    title: str = "flexhinge damper tuning report",
) -> ReportContent:
    """Compute the report's tables, rows and arrays (no file written, nothing rendered).

    Parameters
    ----------
    results : sequence of TuningResult
        Tuning results (any laws and sources).
    measured : sequence of MeasuredDeflection, optional
        Identification results for Table 5 and figures 12-14.
    plots, crosscheck, variations : bool
        Whether figures are wanted (recorded for the renderers); run the independent
        cross-checks of the optimum (model sources); evaluate the thesis' Table 4 variations.
    title : str
        Report title.

    Returns
    -------
    ReportContent
        The computed content; :func:`report_markdown`, :func:`report_json` and
        :func:`report_plot` render it, :func:`write_report` writes it all.
    """
    if not results and not measured:
        raise TuningInputError("write_report needs at least one TuningResult or measured record")
    crosschecks: dict[str, list[dict[str, Any]]] = {}
    if crosscheck:
        for r in results:
            cc = crosscheck_result(r)
            if cc:
                crosschecks[_tag(r)] = cc
    grid_arrays: dict[str, dict[str, Any]] = {}
    for r in results:
        grid_arrays.update(_grid_arrays(r))
    return ReportContent(
        title=title,
        results=tuple(results),
        measured=tuple(measured or ()),
        result_dicts=[r.to_dict() for r in results],
        table_1=[_table_1_entry(r) for r in results],
        table_2=[row for r in results for row in _table_2_rows(r)],
        table_4=[row for r in results for row in _table_4_rows(r)] if variations else [],
        table_5=measured_table(measured, results) if measured else [],
        crosschecks=crosschecks,
        grid_arrays=grid_arrays,
        with_plots=plots,
        with_variations=variations,
    )


# -- the report: rendering ---------------------------------------------------------------------

_METHOD_TEXT = (
    "Identical damping laws on leafsprings A and B (V1b -> V1a, V2b -> V2a), performance "
    "channel F -> z1 with both dampers closed. Normalised parameters K/gm, zeta_c, "
    "omega_c/omega_par: gm is the gain margin of the leafspring-A loop alone (unit-gain "
    "law closed around V1a -> V1b with the law's sign, damper B open; PPF: 1/G(0)), "
    "omega_par the parasitic frequency. Criterion: H2 norm of F -> z1 (model: exact, "
    "closed-loop eigen-decomposition with Lyapunov fallback; FRF data: frequency-domain "
    "integral over the measured band). Constraints: all closed-loop poles in the open "
    "left half plane (model) and 1/Ms >= bound on the stated loop. Optimal region "
    "H2 <= (1 + tol) H2min; tuned parameters = mean of the per-deflection minimisers."
)


def _md_table_1(c: ReportContent) -> list[str]:
    rows = []
    for entry in c.table_1:
        opt, th = entry["optimum"], entry["thesis"]
        mins = "; ".join(
            f"{deg}: ({m[0]:.3f}, {m[1]:.3f}, {m[2]:.3f})" for deg, m in entry["minimisers"].items()
        )
        rows.append(
            [
                entry["law"].upper(),
                entry["source"],
                *(
                    f"{o:.3f} ({t:.2f})" if th else f"{o:.3f} (not in the thesis)"
                    for o, t in zip(opt, th or opt, strict=True)
                ),
                mins,
                f"{'x'.join(str(v) for v in entry['grid']['n'])}, "
                f"1/Ms>={entry['ms_min']:g} on '{entry['ms_loop']}'",
            ]
        )
    if not rows:
        return []
    header = [
        "law",
        "source",
        "K/gm",
        "zeta_c",
        "omega_c/omega_par",
        "per-deflection minimisers",
        "grid / constraint",
    ]
    md = [
        "## Table 1: tuned normalised parameters (thesis value in brackets)",
        "",
        _table(header, rows),
        "",
        "The tuned parameters are predictions of the method on the calibration: no calibration "
        "was fitted to Table 1.",
        "",
    ]
    for entry in c.table_1:
        md += [f"- note ({entry['law'].upper()}, {entry['source']}): {n}" for n in entry["notes"]]
    md.append("")
    return md


def _md_searches(c: ReportContent) -> list[str]:
    rows = []
    for res in c.result_dicts:
        for sr in res["searches"]:
            rows.append(
                [
                    res["law"].upper(),
                    res["source"],
                    f"{sr['deflection_deg']:g}",
                    f"{sr['omega_par_hz']:.2f}",
                    f"{sr['gm']:.3f} @ {_fmt(sr['gm_frequency_hz'], '.0f')} Hz "
                    f"({sr['gm_source']}, spread {_fmt(sr['gm_spread'], '.1e')})",
                    f"{sr['h2_open']:.4e}",
                    f"{sr['n_stable']}/{sr['n_feasible']}/{sr['n_region']} of {sr['n_points']}",
                    str(sr["n_lyapunov_fallback"]),
                    sr["realisation"],
                ]
            )
    if not rows:
        return []
    header = [
        "law",
        "source",
        "deg",
        "omega_par [Hz]",
        "gm",
        "H2 open",
        "stable/feasible/region",
        "fallbacks",
        "realisation",
    ]
    return [
        "## Searches",
        "",
        "Per deflection: omega_par, gm (where the loop crosses, how obtained, relative "
        "spread over the window's corner shapes), open-loop H2, points stable / feasible "
        "/ in the optimal region, Lyapunov fallbacks, realisation used.",
        "",
        _table(header, rows),
        "",
    ]


def _ms_loop_of(c: ReportContent, law: str, source: str) -> str:
    for entry in c.table_1:
        if entry["law"] == law and entry["source"] == source:
            return entry["ms_loop"]
    raise KeyError((law, source))


def _md_table_2(c: ReportContent) -> list[str]:
    rows = []
    for row in c.table_2:
        loop = _ms_loop_of(c, row["law"], row["source"])
        et = row["thesis_table1_point"]
        ab = row["absolute"]
        rows.append(
            [
                row["law"].upper(),
                row["source"],
                f"{row['deflection_deg']:g}",
                f"{row['omega_par_hz']:.1f} ({_thesis_value(row, 'omega_par_hz', '.0f')})",
                f"{row['open_loop_db']:.1f} ({_thesis_value(row, 'open_loop_db', '.1f')})",
                f"{row['h2_reduction_pct']:.1f} ({_thesis_value(row, 'h2_reduction_pct', '.1f')})",
                f"{row['peak_reduction_db']:.1f} "
                f"({_thesis_value(row, 'peak_reduction_db', '.1f')})",
                f"{row['inv_ms'][loop]:.3f}",
                _fmt(row["stable"]),
                "-"
                if et is None
                else f"{et['h2_reduction_pct']:.1f} % / {et['peak_reduction_db']:.1f} dB / "
                f"{et['inv_ms'][loop]:.3f}",
                f"K={ab['gain']:.2f}, zeta={ab['zeta_c']:.3f}, fc={ab['omega_c_hz']:.1f} Hz",
            ]
        )
    if not rows:
        return []
    header = [
        "law",
        "source",
        "deg",
        "omega_par [Hz]",
        "open-loop peak [dB]",
        "H2 red. [%]",
        "peak red. [dB]",
        "1/Ms",
        "stable",
        "thesis Table-1 point here",
        "absolute",
    ]
    return [
        "## Table 2: effects of the tuned controllers on F -> z1 (thesis in brackets)",
        "",
        "H2 and peak reductions at the tuned (mean) parameters; last columns: the "
        "thesis' Table 1 parameters evaluated on the same plant (H2 reduction / peak "
        "reduction / 1/Ms), and the absolute parameters for the damper nodes. FRF "
        "sources: band-limited H2, stability not checked.",
        "",
        _table(header, rows),
        "",
        BASIS_LEGEND,
        "",
    ]


def _md_crosschecks(c: ReportContent) -> list[str]:
    rows = []
    for r in c.results:
        for x in c.crosschecks.get(_tag(r), ()):
            rows.append(
                [
                    r.law.upper(),
                    r.source_name,
                    f"{x['deflection_deg']:g}",
                    f"{x['h2_batch']:.6e}",
                    f"{100 * x['h2_rel_diff_lyap']:+.1e} %",
                    f"{100 * x['h2_rel_diff_integral']:+.1e} %",
                    _fmt(x["h2_python_control_norm"], ".4e"),
                    f"{x['inv_ms_batch']:.5f}",
                    f"{x['inv_ms_stability_margins']:.5f}",
                    f"{x['inv_ms_direct']:.5f}",
                ]
            )
    if not rows:
        return []
    header = [
        "law",
        "source",
        "deg",
        "H2 batch",
        "Lyapunov diff",
        "integral diff",
        "control.norm",
        "1/Ms batch",
        "stability_margins",
        "direct",
    ]
    return [
        "## Cross-checks of the optimum",
        "",
        "H2: batch route vs python-control `feedback` + scipy Lyapunov (balanced) and "
        "vs frequency-domain integration; `control.norm(sys, 2)` as returned. "
        "1/Ms of the leafspring-A loop: batch vs `stability_margins(frd, "
        "returnall=True)` (min) vs direct min |1+L| (2000-point log FRD plus the "
        "batch minimiser's frequency).",
        "",
        _table(header, rows),
        "",
    ]


def _md_table_4(c: ReportContent) -> list[str]:
    rows = [
        [
            row["law"].upper(),
            row["source"],
            row["label"],
            str(tuple(row["params"])),
            f"{row['deflection_deg']:g}",
            f"{row['h2_reduction_pct']:.1f}",
            f"{row['peak_reduction_db']:.1f}",
            f"{row['inv_ms'][row['ms_loop']]:.3f}",
            _fmt(row["stable"]),
        ]
        for row in c.table_4
    ]
    if not rows:
        return []
    header = [
        "law",
        "source",
        "variation",
        "(K/gm, zeta_c, omega_c/omega_par)",
        "deg",
        "H2 red. [%]",
        "peak red. [dB]",
        "1/Ms",
        "stable",
    ]
    return [
        "## Table 4: parameter variations evaluated on the plant",
        "",
        _table(header, rows),
        "",
    ]


def _md_table_5(c: ReportContent) -> list[str]:
    if not c.measured:
        return []
    rows5 = c.table_5
    predicted = any(x["predicted_reduction_db"] is not None for x in rows5)
    header = ["law", "deg", "omega_par [Hz]", "open-loop peak [dB]", "measured peak red. [dB]"]
    if predicted:
        header.append("predicted from open-loop FRF [dB]")

    def thesis_of(x: dict[str, Any], key: str) -> str:
        value = (x["thesis"] or {}).get(key)
        return "" if value is None else f" ({_thesis_value(x, key, '.1f')})"

    lines5 = []
    for x in rows5:
        measured_db = (
            f"UNSTABLE (rig tripped: {x.get('trip_cause') or 'cause unknown'})"
            if x["stable"] is False
            else _fmt(x["peak_reduction_db"], ".1f")
        )
        line = [
            str(x["law"]).upper(),
            f"{x['deflection_deg']:g}",
            f"{x['omega_par_hz']:.1f}{thesis_of(x, 'omega_par_hz')}",
            f"{x['open_loop_db']:.1f}{thesis_of(x, 'open_loop_db')}",
            measured_db + thesis_of(x, "peak_reduction_db"),
        ]
        if predicted:
            line.append(_fmt(x["predicted_reduction_db"], ".1f"))
        lines5.append(line)
    return [
        "## Table 5: measured effect of the tuned dampers (thesis' PPF figures in brackets)",
        "",
        _table(header, lines5),
        "",
        BASIS_LEGEND,
        "",
    ]


def report_markdown(content: ReportContent, figures: Sequence[str] = ()) -> str:
    """Render the content as the markdown of ``report.md``.

    Parameters
    ----------
    content : ReportContent
        From :func:`report_response`.
    figures : sequence of str
        File names of the figures (from :func:`report_plot`) to list under "Figures".
    """
    md: list[str] = [f"# {content.title}", "", "## Method", "", _METHOD_TEXT, ""]
    md += [f"- loop `{key}`: {text}" for key, text in LOOPS.items()]
    md.append("")
    md += _md_table_1(content)
    md += _md_searches(content)
    md += _md_table_2(content)
    md += _md_crosschecks(content)
    md += _md_table_4(content)
    md += _md_table_5(content)
    if content.with_plots:
        md += ["## Figures", ""]
        md += [f"- ![{name}]({name})" for name in figures]
    md.append("")
    return "\n".join(md)


def report_json(content: ReportContent, files: Sequence[str] = ()) -> dict[str, Any]:
    """Render the content as the (strict) JSON document of ``report.json``.

    Non-finite floats become the strings ``"inf"``, ``"-inf"``, ``"nan"``; ``files`` is added as
    the list of the paths written.
    """
    return _finite({**content.to_json(), "files": list(files)})


_MEASURED_FIGURES = (
    ("measured_F_z1.png", "open", "z1", "F", "measured F -> z1, dampers off (thesis figure 12)"),
    (
        "measured_V1a_V1b.png",
        "open",
        "V1b",
        "V1a",
        "measured V1a -> V1b, dampers off (thesis figure 13)",
    ),
    (
        "measured_damped_F_z1.png",
        "closed",
        "z1",
        "F",
        "measured F -> z1 with the tuned damper (thesis figure 14; dotted: open loop)",
    ),
)


def report_plot(content: ReportContent, folder: str | Path) -> list[Path]:
    """Draw the report's figures (PNG) into ``folder``; return their paths in report order."""
    out = Path(folder)
    paths: list[Path] = []
    for r in content.results:
        for s in r.searches:
            png = out / f"sensitivity_{_tag(r)}_{s.deflection_deg:g}deg.png"
            _plot_sensitivity(png, r, s)
            paths.append(png)
    by_source: dict[str, dict[str, TuningResult]] = {}
    for r in content.results:
        by_source.setdefault(r.source_name, {})[r.law] = r
    for name, by_law in by_source.items():
        first = next(iter(by_law.values()))
        for s in first.searches:
            png = out / f"bode_F_z1_{name}_{s.deflection_deg:g}deg.png"
            _plot_bode(png, by_law, s.deflection_deg)
            paths.append(png)
    if content.with_variations:
        for r in content.results:
            for s in r.searches:
                png = out / f"variations_{_tag(r)}_{s.deflection_deg:g}deg.png"
                _plot_variations(png, r, s.deflection_deg)
                paths.append(png)
    if content.measured:
        for fname, which, o, i, ttl in _MEASURED_FIGURES:
            if _plot_measured(out / fname, content.measured, which, o, i, ttl):
                paths.append(out / fname)
        for m in content.measured:
            png = out / f"measured_variations_{m.deflection_deg:g}deg.png"
            if _plot_measured_variations(png, m):
                paths.append(png)
    return paths


def write_report(
    folder: str | Path,
    results: Sequence[TuningResult],
    *,
    measured: Sequence[MeasuredDeflection] | None = None,
    plots: bool = True,
    crosscheck: bool = True,
    variations: bool = True,
    title: str = "flexhinge damper tuning report",
) -> dict[str, Any]:
    """Write ``report.json``, ``report.md``, the grid arrays (``.npz``) and the PNG figures.

    :func:`report_response` computes the content, :func:`report_markdown`,
    :func:`report_json` and :func:`report_plot` render it; this writes the files.

    Parameters
    ----------
    folder : str or pathlib.Path
        Output folder (created).
    results : sequence of TuningResult
        Tuning results (any laws and sources).
    measured : sequence of MeasuredDeflection, optional
        Identification results for Table 5 and figures 12-14.
    plots, crosscheck, variations : bool
        Write the figures; run the independent cross-checks of the optimum (model sources);
        evaluate the thesis' Table 4 variations.
    title : str
        Report title.

    Returns
    -------
    dict
        The report's content (what ``report.json`` holds) plus ``files``: the paths written.
    """
    out = Path(folder)
    if not results and not measured:
        raise TuningInputError("write_report needs at least one TuningResult or measured record")
    out.mkdir(parents=True, exist_ok=True)
    content = report_response(
        results,
        measured=measured,
        plots=plots,
        crosscheck=crosscheck,
        variations=variations,
        title=title,
    )
    npz_files = []
    for stem, arrays in content.grid_arrays.items():
        npz = out / f"{stem}.npz"
        np.savez_compressed(npz, **arrays)
        npz_files.append(str(npz))
    figures = report_plot(content, out) if plots else []
    (out / "report.md").write_text(
        report_markdown(content, [p.name for p in figures]), encoding="utf-8"
    )
    files = _file_order(content, npz_files, figures, plots)
    files += [str(out / "report.md"), str(out / "report.json")]
    report = {**content.to_json(), "files": files}
    (out / "report.json").write_text(
        json.dumps(report_json(content, files), indent=1), encoding="utf-8"
    )
    return report


def _file_order(
    content: ReportContent, npz_files: list[str], figures: list[Path], plots: bool
) -> list[str]:
    """The files in the order the report lists them: each search's arrays followed by its
    sensitivity figure, then the other figures."""
    if not plots:
        return list(npz_files)
    n_sens = sum(len(r.searches) for r in content.results)
    out: list[str] = []
    for npz, png in zip(npz_files, figures[:n_sens], strict=True):
        out += [npz, str(png)]
    return out + [str(p) for p in figures[n_sens:]]
