""" "Beyond the thesis": per-leafspring and deflection-scheduled PPF, measured on the emulated rig.

The thesis' Discussion leaves open points a user of the emulator tries next; this part of the
main job measures them on the emulated rig (the ``rig`` calibration, identification in closed
loop with the F chirp, exactly as the thesis' Table 5 PPF figures are measured):

* ``ppf_per_leafspring``: dampers A and B tuned independently on the ``model`` calibration
  (:mod:`flexhinge_tuning.per_leafspring`), applied with the measured ``omega_par`` and each
  leafspring's own measured ``gm`` (``gm_A`` from the V1a chirp, ``gm_B`` from a V2a chirp);
* ``ppf_scheduled``: the identical-damper PPF optimum with deflection schedules made from the
  open-loop identification bags (:mod:`flexhinge_control.schedule`), identified over the four
  deflections in one run while the stage moves and the dampers follow it;
* ``rfc_rolloff``: RFC with a second-order roll-off (law ``rfc_lp``), tuned per deflection on
  the open-loop bags of this job with its corner as a fourth parameter
  (:mod:`flexhinge_tuning.rolloff`); the damper loops are identified up to near Nyquist
  (:data:`WIDE_F1_FRACTION`), so that ``gm`` and ``1/Ms`` see the modes and the sampled
  actuator channel that make plain RFC trip the rig.

Compute (:func:`run_beyond`, :func:`beyond_summary`) is apart from rendering
(:func:`beyond_markdown`, :func:`beyond_plots`).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from flexhinge_tuning.plant_props import frd_gain_margin, peak_in_band

#: The thesis' Table 5: measured PPF peak reduction on the hardware, dB.
THESIS_TABLE5_PPF_DB = {0.0: 6.0, 2.8: 13.9, 5.7: 15.3, 8.5: 16.8}
DAMPERS = ("damper_a", "damper_b")
#: End of the wide-band V1a / V2a chirps as a fraction of the sample rate (0.4: 800 Hz at 2 kHz,
#: 880 Hz with the measured mode's 10 % sweep margin, below the 1 kHz Nyquist frequency).
WIDE_F1_FRACTION = 0.4
#: Period of the wide-band chirps, s: their lines 1 / period apart.  The Nyquist stability check
#: unwraps the phase of det(I - C G) between lines, and the rig's 0.5 %-damped modes need lines
#: 0.25 Hz apart for it (on the sampled 'rig' calibration, over 243 rfc_lp points: 0.25 Hz lines
#: agree with the pole test at all but the boundary points, 1 Hz lines miss 15 %).
WIDE_PERIOD_S = 4.0
#: The grid (points per axis, the thesis' window) of the rolled-off RFC's search at each corner,
#: unless the main job names its own (``--grid``).
ROLLOFF_GRID = 15
#: The loop the rolled-off RFC's 1/Ms bound applies to: the 2x2 loop the rig closes.
ROLLOFF_MS_LOOP = "mimo"


def measured_peak_reduction_db(open_frf: Any, closed_frf: Any, omega_par_hz: float) -> float:
    """Open minus closed F -> z1 peak in [0.5, 2] omega_par, dB, from two FRF estimates."""
    band = (0.5 * omega_par_hz, 2.0 * omega_par_hz)
    _, open_db = peak_in_band(open_frf.freq_hz, open_frf.response("z1", "F"), band)
    _, closed_db = peak_in_band(closed_frf.freq_hz, closed_frf.response("z1", "F"), band)
    return open_db - closed_db


@dataclass
class BeyondRun:
    """One damper configuration measured at every deflection."""

    name: str
    law: str
    parameters: dict[str, Any]
    rows: list[dict[str, Any]] = field(default_factory=list)
    closed: dict[float, Any] = field(default_factory=dict)

    def add(self, deg: float, stable: bool, reduction_db: float | None, **extra: Any) -> None:
        """Record one deflection."""
        row = {
            "deflection_deg": deg,
            "stable": stable,
            "measured_peak_reduction_db": reduction_db,
            "thesis_table5_ppf_db": THESIS_TABLE5_PPF_DB.get(deg),
        }
        row.update(extra)
        self.rows.append(row)

    def to_dict(self) -> dict[str, Any]:
        """The ``beyond_thesis`` entry."""
        return {"law": self.law, "parameters": self.parameters, "deflections": self.rows}


@dataclass
class BeyondContext:
    """What the main job hands over: its graph, measurements and the identification call."""

    session: Any
    identify: Callable[..., Any]
    frfs: Callable[[Any], dict[float, Any]]
    open_f: Mapping[float, Any]
    open_v1a: Mapping[float, Any]
    props: Mapping[float, tuple[float, float]]
    bags: Path
    out: Path
    common: dict[str, Any]
    log: Callable[[str], None]
    measured_open: dict[str, Any] | None = None
    measured_closed: dict[str, Any] | None = None
    grid: int = ROLLOFF_GRID


def _apply(session: Any, settings: Mapping[str, Mapping[str, Any]]) -> None:
    for damper, values in settings.items():
        session.set(damper, **values)


def _closed_loop(ctx: BeyondContext, run: BeyondRun, name: str, deflections: Sequence[float]):
    """Identify F in closed loop with the dampers as set; record each deflection in ``run``."""
    common = {**ctx.common, "deflections": tuple(deflections), "loop": "closed"}
    record = ctx.identify(
        ctx.session, name, ctx.bags / name, input_name="F", measured=ctx.measured_closed, **common
    )
    fault = ctx.session.plant.fault
    stable = not record.faults and not fault
    closed = ctx.frfs(record) if stable else {}
    for deg in deflections:
        f_par = ctx.props[deg][0]
        if deg in closed:
            run.closed[deg] = closed[deg]
            red = measured_peak_reduction_db(ctx.open_f[deg], closed[deg], f_par)
        else:
            red = None
        run.add(deg, deg in closed, red)
        ctx.log(
            f"  {run.name} at {deg:4.1f} deg: "
            + (f"peak -{red:.1f} dB" if red is not None else f"UNSTABLE: {fault}")
        )
    for damper in DAMPERS:
        ctx.session.set(damper, law="off", schedule="")
    if fault:
        ctx.log(f"  reset: {ctx.session.reset_fault()}")
    return record


def run_per_leafspring(ctx: BeyondContext, open_v2a: Mapping[float, Any]) -> BeyondRun:
    """Dampers A and B tuned independently on 'model', measured at every deflection."""
    from flexhinge_tuning.per_leafspring import tune_per_leafspring

    result = tune_per_leafspring("model", "ppf", (2.8, 5.7, 8.5))
    a, b = result.damper_parameters("a"), result.damper_parameters("b")
    ctx.log(
        f"  per-leafspring PPF on 'model' ({result.elapsed_s:.1f} s): A {a}, B {b}; predicted "
        + ", ".join(
            f"{e.deflection_deg:g} deg -{e.peak_reduction_db:.1f} dB "
            f"(identical -{s.peak_reduction_db:.1f} dB)"
            for e, s in zip(result.evaluations, result.identical_evaluations, strict=True)
        )
    )
    run = BeyondRun("ppf_per_leafspring", "ppf", {"a": a, "b": b, "tuning": result.to_dict()})
    for i, deg in enumerate(sorted(ctx.props)):
        f_par, gm_a = ctx.props[deg]
        v2 = open_v2a[deg]
        gm_b = frd_gain_margin(v2.freq_hz, v2.response("V2b", "V2a"), "ppf", f_par).value
        ctx.session.set("nominal_holder", deflection_deg=deg)
        common = {"law": "ppf", "parameterisation": "normalised", "omega_par_hz": f_par}
        _apply(
            ctx.session,
            {
                "damper_a": {**common, **a, "gm": gm_a},
                "damper_b": {**common, **b, "gm": float(gm_b)},
            },
        )
        _closed_loop(ctx, run, f"closed_loop_ppf_per_leafspring_{i}", (deg,))
        run.rows[-1]["gm_b"] = float(gm_b)
    return run


def run_scheduled(
    ctx: BeyondContext, open_v2a: Mapping[float, Any], ppf_optimum: Sequence[float]
) -> tuple[BeyondRun, Path]:
    """The identical PPF optimum with schedules from the open-loop bags, one run over the
    stroke; returns the run and its bag."""
    from flexhinge_bringup.schedule_cli import table_from_frfs
    from flexhinge_control.schedule import write_schedule

    r, z, q = (float(v) for v in ppf_optimum)
    tables = {}
    for leafspring, v_frfs in (("a", ctx.open_v1a), ("b", open_v2a)):
        table = table_from_frfs(ctx.open_f, v_frfs, leafspring=leafspring, source="bags:open_loop")
        tables[f"damper_{leafspring}"] = write_schedule(
            ctx.out / f"schedule_{leafspring}.json", table
        )
    params = {"gain_ratio": min(r, 0.99), "zeta_c": z, "freq_ratio": q}
    run = BeyondRun(
        "ppf_scheduled",
        "ppf",
        {**params, "schedules": {d: p.name for d, p in tables.items()}},
    )
    degs = sorted(ctx.props)
    first = ctx.props[degs[0]]
    ctx.session.set("nominal_holder", deflection_deg=degs[0])
    _apply(
        ctx.session,
        {
            d: {
                "law": "ppf",
                "parameterisation": "normalised",
                **params,
                "omega_par_hz": first[0],
                "gm": first[1],
                "schedule": str(p),
            }
            for d, p in tables.items()
        },
    )
    name = "closed_loop_ppf_scheduled"
    _closed_loop(ctx, run, name, degs)
    return run, ctx.bags / name


def identify_wide_loops(ctx: BeyondContext) -> dict[float, Any]:
    """V1a and V2a chirps up to :data:`WIDE_F1_FRACTION` of the sample rate at every
    deflection (open loop); per deflection the joined ``V1a, V2a -> V1b, V2b`` estimate."""
    from flexhinge_tuning.frf import assemble_frd

    fs = ctx.session.plant.settings.rig.sample_rate_hz
    common = {
        **ctx.common,
        "deflections": tuple(sorted(ctx.props)),
        "loop": "partially_open",
        "period_s": WIDE_PERIOD_S,
    }
    band = {"f0_hz": 10.0, "f1_hz": WIDE_F1_FRACTION * fs}
    per_input: dict[float, dict[str, Any]] = {}
    for name in ("V1a", "V2a"):
        record = ctx.identify(
            ctx.session,
            f"ident_open_{name.lower()}_wide",
            ctx.bags / f"open_loop_{name}_wide",
            input_name=name,
            measured={**(ctx.measured_open or {}), **band},
            **common,
        )
        for deg, estimate in ctx.frfs(record).items():
            per_input.setdefault(deg, {})[name] = estimate
    return {
        deg: assemble_frd(both, require_all=False, name=f"loops_{deg:g}_deg".replace(".", "p"))
        for deg, both in per_input.items()
    }


def run_rfc_rolloff(ctx: BeyondContext, open_v2a: Mapping[float, Any]) -> BeyondRun:
    """``rfc_lp`` tuned per deflection on this job's bags (F, V1a, V2a in band; the loops wide),
    then measured at every deflection with identical dampers."""
    from flexhinge_tuning.frf import assemble_frd
    from flexhinge_tuning.rolloff import tune_rolloff
    from flexhinge_tuning.sources import FrdSource

    loops = identify_wide_loops(ctx)
    data = {
        deg: assemble_frd(
            {"F": ctx.open_f[deg], "V1a": ctx.open_v1a[deg], "V2a": open_v2a[deg]},
            require_all=False,
            name=f"bags_{deg:g}_deg".replace(".", "p"),
        )
        for deg in sorted(ctx.props)
    }
    rig = ctx.session.plant.settings.rig
    # the damper answers step k's sample with the command for k + 1; the plant adds its own delay
    loop_delay_s = (1 + rig.computation_delay_samples) / rig.sample_rate_hz
    source = FrdSource(data, name="bags:open_loop", loop_data=loops, loop_delay_s=loop_delay_s)
    tunings = {
        deg: tune_rolloff(source, deg, grid=ctx.grid, ms_loop=ROLLOFF_MS_LOOP)
        for deg in sorted(ctx.props)
    }
    run = BeyondRun(
        "rfc_rolloff",
        "rfc_lp",
        {"per_deflection": {f"{deg:g}": t.to_dict() for deg, t in tunings.items()}},
    )
    for i, (deg, tuning) in enumerate(tunings.items()):
        e, gm_hz = tuning.result.evaluations[0], tuning.result.searches[0].gm.frequency_hz
        ctx.log(
            f"  RFC_LP at {deg:4.1f} deg on the bags: lp_ratio {tuning.lp_ratio:g}, (K/gm, zeta_c, "
            f"omega_c/omega_par) = {_triple(tuning.damper_parameters())}, gm {e.gm:.2f} "
            f"(crossing at {gm_hz:.0f} Hz), predicted "
            f"-{e.peak_open_db - e.peak_closed_db:.1f} dB"
        )
        ctx.session.set("nominal_holder", deflection_deg=deg)
        settings = {
            "law": "rfc_lp",
            "parameterisation": "normalised",
            **tuning.damper_parameters(),
            "gain_ratio": min(tuning.optimum[0], 0.99),
            "gm": float(e.gm),
            "omega_par_hz": float(e.omega_par_hz),
        }
        _apply(ctx.session, {d: settings for d in DAMPERS})
        _closed_loop(ctx, run, f"closed_loop_rfc_rolloff_{i}", (deg,))
        run.rows[-1]["lp_ratio"] = tuning.lp_ratio
        run.rows[-1]["predicted_peak_reduction_db"] = e.peak_open_db - e.peak_closed_db
    return run


def scheduled_time_series(bag: Path) -> dict[str, np.ndarray]:
    """Stage angle and the dampers' running controller frequency over rig time, from a bag."""
    from flexhinge_msgs.msg import SensorSample

    from flexhinge_ident.bag_reader import BagReader
    from msg_schemas import topics
    from msg_schemas.codec import LoopCodec

    theta_t, theta = [], []
    state: dict[str, tuple[list[float], list[float]]] = {"a": ([], []), "b": ([], [])}
    reader = BagReader(bag)
    try:
        wanted = [topics.DAMPER_STATE_A.name, topics.DAMPER_STATE_B.name]
        for _, msg in reader.decoded_messages(wanted):
            t = msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec
            state[msg.leafspring][0].append(t)
            state[msg.leafspring][1].append(msg.omega_c_hz)
        codec = LoopCodec(SensorSample)
        for i, message in enumerate(reader.messages([topics.SENSORS.name])):
            if i % 20:
                continue
            sec, nanosec, _, _, theta_rad, *_ = codec.decode(message.data)
            theta_t.append(sec + 1e-9 * nanosec)
            theta.append(math.degrees(theta_rad))
    finally:
        reader.close()
    out = {"t_s": np.array(theta_t), "theta_deg": np.array(theta)}
    for leafspring, (t, w) in state.items():
        out[f"t_{leafspring}_s"] = np.array(t)
        out[f"omega_c_{leafspring}_hz"] = np.array(w)
    return out


def run_beyond(ctx: BeyondContext, ppf_optimum: Sequence[float]) -> dict[str, Any]:
    """Identify V2a, then measure per-leafspring and scheduled PPF; return what to render."""
    ctx.log("5. beyond the thesis: per-leafspring and deflection-scheduled PPF on the rig")
    common = {**ctx.common, "deflections": tuple(sorted(ctx.props)), "loop": "partially_open"}
    record = ctx.identify(
        ctx.session,
        "ident_open_v2a",
        ctx.bags / "open_loop_V2a",
        input_name="V2a",
        measured=ctx.measured_open,
        **common,
    )
    open_v2a = ctx.frfs(record)
    runs = [run_per_leafspring(ctx, open_v2a)]
    scheduled, bag = run_scheduled(ctx, open_v2a, ppf_optimum)
    runs.append(scheduled)
    runs.append(run_rfc_rolloff(ctx, open_v2a))
    ctx.session.set("nominal_holder", deflection_deg=0.0)
    return {"runs": runs, "scheduled_bag": bag, "open_f": ctx.open_f, "props": ctx.props}


def render_beyond(
    out: Path, computed: Mapping[str, Any], identical: Mapping[float, Any]
) -> tuple[dict[str, Any], list[str]]:
    """``beyond_thesis`` for report.json and the Markdown section with its figures.

    ``identical``: the closed-loop F FRFs of the identical-damper PPF measured by the main job.
    """
    identical_db = {
        deg: measured_peak_reduction_db(computed["open_f"][deg], frf, computed["props"][deg][0])
        for deg, frf in identical.items()
    }
    summary = beyond_summary(computed, identical_db)
    figures = beyond_plots(out, computed, identical)
    return summary, beyond_markdown(summary, figures)


def beyond_summary(computed: Mapping[str, Any], identical: Mapping[float, float]) -> dict:
    """``report.json``'s ``beyond_thesis``: per configuration, the parameters and per deflection
    ``deflection_deg``, ``stable``, ``measured_peak_reduction_db`` (and the identical-damper PPF
    reduction measured in the same job, ``identical_ppf_db``)."""
    out: dict[str, Any] = {}
    for run in computed["runs"]:
        entry = run.to_dict()
        for row in entry["deflections"]:
            row["identical_ppf_db"] = identical.get(row["deflection_deg"])
        out[run.name] = entry
    return out


def beyond_markdown(summary: Mapping[str, Any], figures: Sequence[str]) -> list[str]:
    """The report section "Beyond the thesis"."""
    names = [n for n in ("ppf_per_leafspring", "ppf_scheduled", "rfc_rolloff") if n in summary]
    lines = [
        "",
        "## Beyond the thesis",
        "",
        "Measured on the emulated rig ('rig' calibration), F -> z1 peak reduction in closed-loop "
        "identification (dB), next to the thesis' Table 5 PPF figures (hardware) and the "
        "identical-damper PPF measured above. `ppf_per_leafspring`: A and B tuned independently "
        "on 'model' (six parameters, 1/Ms >= 0.3 on loop A, loop B and the 2x2 loop), each "
        "normalised by its own measured gm. `ppf_scheduled`: the identical PPF optimum with "
        "omega_par and gm following the measured angle (schedules from the open-loop bags), "
        "one identification over the whole stroke. `rfc_rolloff`: RFC with a second-order "
        "roll-off (damping 0.3), tuned at each deflection on this job's open-loop bags "
        "(damper loops identified to near Nyquist with 0.25 Hz lines, gm from them, the rig's "
        "2-sample loop delay added; 1/Ms >= 0.3 on the 2x2 loop and stability by the Nyquist "
        "criterion on the measured loops; the corner lp_ratio = omega_lp/omega_par searched as "
        "a fourth parameter), both dampers alike. The plain RFC with the thesis' parameters is "
        "in the Table 5 comparison above.",
        "",
        "| deg | thesis Table 5 PPF | identical PPF | " + " | ".join(names) + " |",
        "| --- | --- | --- | " + " | ".join("---" for _ in names) + " |",
    ]
    rows = {n: {r["deflection_deg"]: r for r in summary[n]["deflections"]} for n in names}
    for deg in sorted(next(iter(rows.values()))):
        first = rows[names[0]][deg]
        cells = [
            _db(first.get("thesis_table5_ppf_db")),
            _db(first.get("identical_ppf_db")),
        ]
        for n in names:
            row = rows[n].get(deg, {})
            cells.append(
                _db(row.get("measured_peak_reduction_db"))
                if row.get("stable")
                else "**UNSTABLE** (plant tripped)"
            )
        lines.append(f"| {deg:g} | " + " | ".join(cells) + " |")
    if "ppf_per_leafspring" in summary:
        p = summary["ppf_per_leafspring"]["parameters"]
        lines += [
            "",
            "Per-leafspring PPF (K/gm, zeta_c, omega_c/omega_par): A "
            + _triple(p["a"])
            + ", B "
            + _triple(p["b"])
            + ".",
        ]
    if "rfc_rolloff" in summary:
        lines += ["", "Rolled-off RFC per deflection (tuned on the bags, then measured):", ""]
        lines += [
            "| deg | lp_ratio | K/gm, zeta_c, omega_c/omega_par | gm | predicted on the bags, dB "
            "| measured on the rig, dB |",
            "| --- | --- | --- | --- | --- | --- |",
        ]
        measured = {r["deflection_deg"]: r for r in summary["rfc_rolloff"]["deflections"]}
        for t in summary["rfc_rolloff"]["parameters"]["per_deflection"].values():
            row = measured.get(t["deflection_deg"], {})
            lines.append(
                f"| {t['deflection_deg']:g} | {t['lp_ratio']:g} | {_triple(t)} | {t['gm']:.2f} "
                f"| {_db(t['predicted_peak_reduction_db'])} | "
                + (_db(row.get("measured_peak_reduction_db")) if row.get("stable") else "UNSTABLE")
                + " |"
            )
    lines += [""] + [f"![{f}]({f})" for f in figures]
    return lines


def _db(value: float | None) -> str:
    return "-" if value is None or not math.isfinite(value) else f"{value:.1f}"


def _triple(p: Mapping[str, float]) -> str:
    return f"({p['gain_ratio']:.3f}, {p['zeta_c']:.3f}, {p['freq_ratio']:.3f})"


def beyond_plots(
    out: Path, computed: Mapping[str, Any], identical: Mapping[float, Any]
) -> list[str]:
    """F -> z1 open and closed loop per deflection, and the scheduled run over time (PNG)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = []
    degs = sorted(computed["open_f"])
    fig, axes = plt.subplots(2, 2, figsize=(11, 7), sharex=True)
    for ax, deg in zip(axes.ravel(), degs, strict=False):
        f_par = computed["props"][deg][0]
        curves = [("open loop", computed["open_f"][deg]), ("identical PPF", identical.get(deg))]
        curves += [(run.name, run.closed.get(deg)) for run in computed["runs"]]
        for label, frf in curves:
            if frf is None:
                continue
            sel = (frf.freq_hz >= 0.4 * f_par) & (frf.freq_hz <= 2.5 * f_par)
            mag = 20 * np.log10(np.abs(frf.response("z1", "F")[sel]))
            ax.semilogx(frf.freq_hz[sel], mag, label=label)
        ax.set_title(f"{deg:g} deg (omega_par {f_par:.1f} Hz)")
        ax.set_ylabel("|F -> z1| [dB re m/N]")
        ax.grid(True, which="both", alpha=0.3)
    axes[0, 0].legend(fontsize=8)
    for ax in axes[1]:
        ax.set_xlabel("frequency [Hz]")
    fig.suptitle("Beyond the thesis: F -> z1 measured on the emulated rig")
    fig.tight_layout()
    name = "beyond_F_z1.png"
    fig.savefig(out / name, dpi=110)
    plt.close(fig)
    names.append(name)

    series = scheduled_time_series(computed["scheduled_bag"])
    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(10, 6), sharex=True)
    t0 = series["t_s"][0] if series["t_s"].size else 0.0
    ax1.plot(series["t_s"] - t0, series["theta_deg"])
    ax1.set_ylabel("stage angle theta [deg]")
    for leafspring in "ab":
        ax2.step(
            series[f"t_{leafspring}_s"] - t0,
            series[f"omega_c_{leafspring}_hz"],
            where="post",
            label=f"damper {leafspring.upper()}",
        )
    ax2.set_ylabel("running omega_c [Hz]")
    ax2.set_xlabel("rig time [s]")
    ax2.legend()
    for ax in (ax1, ax2):
        ax.grid(True, alpha=0.3)
    fig.suptitle("Scheduled PPF: the dampers follow the stage over the stroke")
    fig.tight_layout()
    name = "beyond_scheduled_run.png"
    fig.savefig(out / name, dpi=110)
    plt.close(fig)
    names.append(name)
    return names
