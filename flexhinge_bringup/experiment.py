"""``flexhinge-experiment``: the thesis' experiment end to end on the emulated rig.

1. Bring up the rig graph composed in this process, in lockstep, on the ``rig`` calibration
   (the emulated hardware; the stage holders are designed on it too).
2. Identify in partially open loop (holders on, dampers off) at 0 / 2.8 / 5.7 / 8.5 deg: a
   periodic chirp on F (the thesis' 100 mA on the voice coil), one on V1a and one on M; one bag
   each.  With ``--coherence 0.95`` (the command's default) the open-loop runs are in measured
   mode (`MEASURED`): they drop periods until the response has settled, keep four, and raise the
   amplitude until the coherence of the claimed channel (F -> z1, V1a -> V1b, M -> theta) is at
   least 0.95 over 10-200 Hz, or say in the bag's excitation definition that it was not.
3. From the bags: FRFs with coherence (H1 over the chirp periods), omega_par (the F -> z1 peak)
   and gm (the PPF gain margin of the leafspring-A loop, 1/G_V1a->V1b(0) extrapolated from the
   data) per deflection.
4. Tune PPF and RFC on the ``model`` calibration by the thesis' method (flexhinge_tuning).
5. Apply each tuned law, in normalised form with the measured gm and omega_par, to both
   dampers, one deflection at a time, and identify again in closed loop (chirp on F).  RFC's gm
   lies far above any identification band, so it is taken from the model.  A loop that trips the
   plant is reported unstable (as RFC was on the thesis' hardware); the fault is reset before the
   next run.
6. Write the report (Tables 1, 2, 5 as Markdown and JSON, figures as PNG, the thesis' figures
   11 and 13 from the bags with the coherence per deflection) into the output folder.
"""

from __future__ import annotations

import json
import math
import shutil
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from flexhinge_bringup.rig_session import RigSession
from flexhinge_runtime.arguments import OneLineParser, number, print_error, spec_type
from flexhinge_tuning.bag_frd import IdentRecord, frf_at_each_deflection

DEFLECTIONS_DEG = (0.0, 2.8, 5.7, 8.5)
TUNE_DEFLECTIONS_DEG = (2.8, 5.7, 8.5)
RIG_CALIBRATION = "rig"
"""The calibration of the emulated plant the experiment measures on (the thesis' hardware)."""
ROBUSTNESS_SAMPLES = 200
"""Perturbed plants of the main job's robustness study (the full study: flexhinge-robustness)."""
_OUTPUTS = ("theta", "z1", "z2", "V1b", "V2b")
#: Measured-mode identification parameters of the experiment (`flexhinge_ident.params`): the
#: coherence target over the claimed 10-200 Hz band, swept 10 % beyond it.
MEASURED = {
    "coherence_target": 0.95,
    "sweep_margin": 0.1,
    "kept_periods": 4,
    "max_transient_s": 20.0,
}
#: Wall time one identification run may take (a measured run at four deflections is up to
#: ~300 s of rig time; a loaded host steps the lockstep rig at a few hundred steps per second).
IDENT_TIMEOUT_S = 7200.0
#: How far each input's amplitude may be raised (the piezo sensors' ADC range bounds V1a).
MAX_AMPLITUDE_FACTOR = {"F": 4.0, "M": 4.0, "V1a": 1.0}
#: The thesis' figures drawn from the open-loop bags: file, input, output, caption.
#: (the report draws figure 12, F -> z1, as measured_F_z1.png)
THESIS_FIGURES = {
    ("M", "theta"): ("figure11_M_theta.png", "measured M -> theta, dampers off (thesis figure 11)"),
    ("F", "z1"): (None, "measured F -> z1, dampers off (thesis figure 12)"),
    ("V1a", "V1b"): (
        "figure13_V1a_V1b.png",
        "measured V1a -> V1b, dampers off (thesis figure 13)",
    ),
}


def read_ident_bag(path: str | Path) -> IdentRecord:
    """Sensor samples, applied actuator values, chirp definitions and the trip cause of an
    identification bag (`flexhinge_tuning.bag_frd.read_ident_bag`, plus the bag's custom data
    ``plant_fault``).

    Parameters
    ----------
    path : str or pathlib.Path
        The bag directory written by the identification node.

    Returns
    -------
    IdentRecord
        Series keyed by plant step.
    """
    from flexhinge_ident.bag_reader import BagReader
    from flexhinge_tuning import bag_frd

    record = bag_frd.read_ident_bag(path)
    reader = BagReader(path)
    try:
        record.trip_cause = reader.info().custom_data.get("plant_fault", "")
    finally:
        reader.close()
    return record


def identify(
    session: RigSession,
    name: str,
    bag: Path,
    *,
    input_name: str,
    deflections: Sequence[float],
    loop: str,
    period_s: float,
    n_periods: int,
    settle_s: float,
    log: Callable[[str], None],
    measured: dict[str, Any] | None = None,
) -> IdentRecord:
    """One identification run with the identification node, in the running graph.

    ``measured`` holds more identification parameters (e.g. ``MEASURED``: the measured mode).
    A run the plant did not hear in time (`IdentNode.unheard`: its join timed out, or the plant
    dropped it from its lockstep) is repeated once, with a line in the log and its bag kept as
    ``<bag>_unheard``; any other failure raises.
    """
    started = time.monotonic()
    settings = dict(period_s=period_s, n_periods=n_periods, settle_s=settle_s)
    ident = _run_ident(session, name, bag, input_name, loop, deflections, measured, **settings)
    if ident.state != "done" and ident.unheard:
        kept = bag.with_name(f"{bag.name}_unheard")
        if bag.exists():
            bag.rename(kept)
        log(f"  {name}: {ident.failure}; repeating the run once (the bag of the first: {kept})")
        if session.plant is not None and session.plant.fault:
            # running on without the excitation may have tripped an unstable loop: it trips
            # again in the repeated run if it is unstable, so the verdict stays the rig's
            log(f"  reset: {session.reset_fault()}")
        ident = _run_ident(session, name, bag, input_name, loop, deflections, measured, **settings)
    if ident.state != "done":
        raise RuntimeError(f"identification {name} failed: {ident.failure}")
    log(f"  {name}: {bag} ({time.monotonic() - started:.1f} s)")
    return read_ident_bag(bag)


def _run_ident(
    session: RigSession,
    name: str,
    bag: Path,
    input_name: str,
    loop: str,
    deflections: Sequence[float],
    measured: dict[str, Any] | None,
    *,
    period_s: float,
    n_periods: int,
    settle_s: float,
) -> Any:
    """Run one identification node in the session until it is done or failed; return it."""
    from rclpy.parameter import Parameter

    from flexhinge_ident.ident_node import IdentNode

    overrides = [
        Parameter("input", value=input_name),
        Parameter("loop", value=loop),
        Parameter("deflections_deg", value=",".join(f"{d:g}" for d in deflections)),
        Parameter("period_s", value=float(period_s)),
        Parameter("n_periods", value=int(n_periods)),
        Parameter("settle_s", value=float(settle_s)),
        Parameter("settle_tolerance_deg", value=0.05),
        Parameter("output", value=str(bag)),
        Parameter("exit_when_done", value=False),
        Parameter("progress_period_s", value=5.0),
        *(Parameter(k, value=v) for k, v in (measured or {}).items()),
    ]
    ident = IdentNode(session.context, node_name=name, parameter_overrides=overrides)
    session.add(ident)
    started = time.monotonic()
    try:
        while ident.state not in ("done", "failed"):
            if time.monotonic() - started > IDENT_TIMEOUT_S:
                raise TimeoutError(f"identification {name} did not finish")
            time.sleep(0.05)
    finally:
        session.retire(ident)
    return ident


def run_experiment(
    out: Path,
    *,
    period_s: float = 1.0,
    n_periods: int = 4,
    settle_s: float = 2.0,
    grid: int = 15,
    beyond: bool = True,
    log: Callable[[str], None] = print,
    coherence: float = 0.0,
    robustness_samples: int = ROBUSTNESS_SAMPLES,
) -> dict[str, Any]:
    """Run the whole experiment and write the report into ``out``; return the report content.

    ``coherence`` is the measured mode's target (0: fixed ``n_periods``, one dropped).
    ``robustness_samples`` perturbed plants test the tuned settings over model uncertainty
    (`flexhinge_robustness`, on a local dask cluster; 0 skips the study).
    """
    from flexhinge_plant.plant_model import load_model
    from flexhinge_tuning import tune
    from flexhinge_tuning.gain_margin import loop_gain_margin
    from flexhinge_tuning.plant_props import frd_gain_margin, omega_par_from_response
    from flexhinge_tuning.report import MeasuredDeflection, write_report
    from flexhinge_tuning.tuning import Grid

    out.mkdir(parents=True, exist_ok=True)
    bags = out / "bags"
    t0 = time.monotonic()
    log(f"flexhinge experiment -> {out}")
    session = RigSession(
        [
            "-p",
            f"plant:model:={RIG_CALIBRATION}",
            "-p",
            f"nominal_holder:calibration:={RIG_CALIBRATION}",
            "-p",
            f"shaker_holder:calibration:={RIG_CALIBRATION}",
            "-p",
            "plant:max_steps:=0",
        ],
        program="flexhinge-experiment",
    )
    session.spin_in_background()
    fs = session.plant.settings.rig.sample_rate_hz
    try:
        log("1. identification, partially open loop (holders on, dampers off)")
        common = dict(
            deflections=DEFLECTIONS_DEG,
            loop="partially_open",
            period_s=period_s,
            n_periods=n_periods,
            settle_s=settle_s,
            log=log,
        )
        measured_mode = {**MEASURED, "coherence_target": coherence} if coherence else None
        open_loop: dict[str, dict[float, Any]] = {}
        for name in ("F", "V1a", "M"):
            extra = (
                {**measured_mode, "max_amplitude_factor": MAX_AMPLITUDE_FACTOR[name]}
                if measured_mode
                else None
            )
            record = identify(
                session,
                f"ident_open_{name.lower()}",
                bags / f"open_loop_{name}",
                input_name=name,
                measured=extra,
                **common,
            )
            open_loop[name] = frf_at_each_deflection(record, fs)
        open_f, open_v = open_loop["F"], open_loop["V1a"]
        # closed loop: fixed periods, one dropped (the damped loops settle within a period and
        # reached coherence 0.99 so; a loop that trips the plant gives none however long it runs)
        closed_mode = None
        props = {}
        for deg in DEFLECTIONS_DEG:
            f = open_f[deg].freq_hz
            f_par = omega_par_from_response(f, open_f[deg].response("z1", "F"))
            gm = frd_gain_margin(
                open_v[deg].freq_hz, open_v[deg].response("V1b", "V1a"), "ppf", f_par
            ).value
            props[deg] = (f_par, gm)
            log(f"  {deg:4.1f} deg: omega_par {f_par:6.2f} Hz, gm (PPF, leafspring A) {gm:6.2f}")

        log("2. tuning on the 'model' calibration (thesis method)")
        results = {
            law: tune("model", law, deflections=TUNE_DEFLECTIONS_DEG, grid=Grid(n=grid))
            for law in ("ppf", "rfc")
        }
        for law, result in results.items():
            log(
                f"  {law.upper()}: K/gm, zeta_c, omega_c/omega_par = "
                f"({', '.join(f'{v:.3f}' for v in result.optimum)})"
            )

        log("3. tuned dampers on the emulated rig, closed-loop identification")
        model = load_model("model")
        measured: list[MeasuredDeflection] = []
        stability: dict[str, dict[float, bool]] = {}
        trip_causes: dict[str, dict[float, str]] = {}  # law -> deflection -> why it tripped
        for law, result in results.items():
            gain_ratio, zeta_c, freq_ratio = (float(v) for v in result.optimum)
            stability[law] = {}
            for i, deg in enumerate(DEFLECTIONS_DEG):
                f_par, gm_ppf = props[deg]
                if law == "ppf":
                    gm = gm_ppf
                else:  # above any identification band: from the model, as tuned
                    d_model = min(max(deg, 0.0), 8.5)
                    gm = loop_gain_margin(
                        lambda f, d=d_model: model.frequency_response(d, f)[3, 2],
                        "rfc",
                        zeta_c,
                        freq_ratio * model.parasitic_frequency_hz(d_model),
                    )[0]
                session.set("nominal_holder", deflection_deg=deg)
                for damper in ("damper_a", "damper_b"):
                    session.set(
                        damper,
                        law=law,
                        parameterisation="normalised",
                        gain_ratio=min(gain_ratio, 0.99),
                        zeta_c=zeta_c,
                        freq_ratio=freq_ratio,
                        gm=float(gm),
                        omega_par_hz=float(f_par),
                    )
                record = identify(
                    session,
                    f"ident_{law}_{i}",
                    bags / f"closed_loop_{law}_{i}",
                    input_name="F",
                    deflections=(deg,),
                    loop="closed",
                    period_s=period_s,
                    n_periods=n_periods,
                    settle_s=settle_s,
                    log=log,
                    measured=closed_mode,
                )
                stable = not record.faults and not session.plant.fault
                stability[law][deg] = stable
                if not stable:
                    trip_causes.setdefault(law, {})[deg] = record.trip_cause or session.plant.fault
                closed = frf_at_each_deflection(record, fs)[deg] if stable else None
                measured.append(
                    MeasuredDeflection(
                        deg,
                        open_f[deg],
                        closed,
                        law,
                        (gain_ratio, zeta_c, freq_ratio),
                        stable=stable,
                        plant=RIG_CALIBRATION,
                        trip_cause="" if stable else str(trip_causes[law][deg] or ""),
                    )
                )
                log(
                    f"  {law.upper()} at {deg:4.1f} deg: "
                    + ("stable" if stable else f"UNSTABLE: {trip_causes[law][deg]}")
                )
                for damper in ("damper_a", "damper_b"):
                    session.set(damper, law="off")
                if session.plant.fault:
                    log(f"  reset: {session.reset_fault()}")
        computed = None
        if beyond:  # flexhinge_bringup.beyond: per-leafspring and scheduled PPF on the rig
            from flexhinge_bringup.beyond import BeyondContext, run_beyond

            ctx = BeyondContext(
                session,
                identify,
                lambda record: frf_at_each_deflection(record, fs),
                open_f,
                open_v,
                props,
                bags,
                out,
                dict(period_s=period_s, n_periods=n_periods, settle_s=settle_s, log=log),
                log,
                measured_open={**measured_mode, "max_amplitude_factor": 1.0}
                if measured_mode
                else None,
                measured_closed=closed_mode,
                grid=grid,
            )
            computed = run_beyond(ctx, results["ppf"].optimum)
        session.set("nominal_holder", deflection_deg=0.0)
    finally:
        session.close()

    log("4. report")
    write_report(
        out,
        list(results.values()),
        measured=measured,
        title="flexhinge: the thesis experiment on the emulated rig",
    )
    summary = {
        "plant_properties": {
            f"{d:g}": {"omega_par_hz": p[0], "gm_ppf": p[1]} for d, p in props.items()
        },
        "stable_on_rig": {law: {f"{d:g}": s for d, s in v.items()} for law, v in stability.items()},
        "trip_causes": {law: {f"{d:g}": c for d, c in v.items()} for law, v in trip_causes.items()},
        "elapsed_s": time.monotonic() - t0,
    }
    path = out / "report.json"
    content = json.loads(path.read_text())
    figures = _thesis_figures(out, open_loop, coherence)
    summary["open_loop_coherence_10_200_hz"] = figures["coherence"]
    content["experiment"] = summary
    path.write_text(json.dumps(content, indent=2, default=_json_default))
    lines = [
        "",
        "## The experiment on the emulated rig ('rig' calibration)",
        "",
        "Measured in partially open loop (identification bags under `bags/`), then with the "
        "laws tuned on 'model' applied to both dampers (normalised, with the measured gm and "
        "omega_par; RFC's gm from the model). A law that tripped the plant is unstable.",
        "",
        "| deg | omega_par [Hz] | gm (PPF) | PPF | RFC |",
        "| --- | --- | --- | --- | --- |",
    ]
    if computed is not None:
        from flexhinge_bringup.beyond import render_beyond

        identical = {m.deflection_deg: m.closed_loop for m in measured if m.law == "ppf"}
        content["beyond_thesis"], section = render_beyond(
            out, computed, {d: f for d, f in identical.items() if f is not None}
        )
        path.write_text(json.dumps(content, indent=2, default=_json_default))
    for deg, (f_par, gm) in props.items():
        flags = [
            "stable"
            if stability[law][deg]
            else f"**UNSTABLE** (tripped: {trip_causes.get(law, {}).get(deg) or 'cause unknown'})"
            for law in ("ppf", "rfc")
        ]
        lines.append(f"| {deg:g} | {f_par:.2f} | {gm:.2f} | {flags[0]} | {flags[1]} |")
    lines += figures["markdown"]
    if computed is not None:
        lines += section
    if robustness_samples:
        log(f"5. robustness of the tuned settings: {robustness_samples} perturbed plants (dask)")
        content["robustness"], robustness_md = _robustness(out, results, robustness_samples)
        path.write_text(json.dumps(content, indent=2, default=_json_default))
        lines += ["", robustness_md]
    with open(out / "report.md", "a") as md:
        md.write("\n".join(lines) + "\n")
    log(f"done in {summary['elapsed_s']:.0f} s: {out / 'report.md'} and {out / 'report.json'}")
    return content


def _robustness(out: Path, results: dict[str, Any], n_samples: int) -> tuple[dict[str, Any], str]:
    """The tuned settings (as the tuner normalised them on 'model') over the shipped model
    uncertainty: the study's JSON, and its markdown section with ``robustness.png``."""
    from flexhinge_robustness.cluster import study_client
    from flexhinge_robustness.plot import robustness_plot
    from flexhinge_robustness.section import robustness_section
    from flexhinge_robustness.study import robustness_response

    settings = {law: tuple(r.optimum) for law, r in results.items()}
    with study_client() as client:
        study = robustness_response(client, "model", tuple(settings), n_samples, settings=settings)
    robustness_plot(study, out / "robustness.png")
    return study.to_dict(), robustness_section(study, figure="robustness.png", level=2)


def _thesis_figures(
    out: Path, open_loop: dict[str, dict[float, Any]], coherence: float
) -> dict[str, Any]:
    """The thesis' figures 11 and 13 from the open-loop bags, and the claimed channels'
    coherence over 10-200 Hz per deflection (JSON numbers and Markdown lines)."""
    from flexhinge_tuning.frf_figures import coherence_summary, frf_curves, plot_frf_curves

    numbers: dict[str, Any] = {}
    md = ["", "### Open-loop FRFs from the bags: coherence over 10-200 Hz", ""]
    md += ["| channel | deg | min coherence | at [Hz] | mean |", "| --- | --- | --- | --- | --- |"]
    pictures = []
    for (input_, output), (fname, caption) in THESIS_FIGURES.items():
        curves = frf_curves(open_loop[input_], output, input_)
        summary = coherence_summary(curves, (10.0, 200.0))
        numbers[f"{input_}->{output}"] = summary
        for deg, row in summary.items():
            md.append(
                f"| {input_} -> {output} | {deg} | {row['min']:.3f} | {row['min_at_hz']:.0f} | "
                f"{row['mean']:.3f} |"
            )
        if fname is not None:
            plot_frf_curves(out / fname, curves, output, input_, caption, coherence or None)
            pictures.append(f"- ![{fname}]({fname}) {caption}")
    return {"coherence": numbers, "markdown": [*md, "", *pictures]}


def _json_default(value: Any) -> Any:
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, np.generic):
        return value.item()
    return str(value)


def build_parser() -> OneLineParser:
    """The command line; the chirp options are checked by the identification's declarations."""
    from flexhinge_ident.params import IDENT_SPECS

    parser = OneLineParser(prog="flexhinge-experiment", description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", type=Path, default=Path("out"), help="output folder")
    period, periods, settle = (IDENT_SPECS[n] for n in ("period_s", "n_periods", "settle_s"))
    parser.add_argument(
        "--period",
        type=spec_type(period),
        default=1.0,
        help=f"chirp period, s, {period.range_text()}",
    )
    parser.add_argument(
        "--periods",
        type=spec_type(periods),
        default=4,
        help=f"chirp periods, the first dropped, {periods.range_text()}",
    )
    parser.add_argument(
        "--settle",
        type=spec_type(settle),
        default=2.0,
        help=f"settling time, s of rig time, {settle.range_text()}",
    )
    parser.add_argument(
        "--grid",
        type=number("grid", 15, low=2),
        default=15,
        help="tuning grid points per axis (the thesis laws and the rolled-off RFC)",
    )
    parser.add_argument(
        "--no-beyond",
        action="store_true",
        help="skip 'Beyond the thesis' (per-leafspring and scheduled PPF on the rig)",
    )
    parser.add_argument(
        "--robustness-samples",
        type=number("robustness-samples", ROBUSTNESS_SAMPLES, low=0),
        default=ROBUSTNESS_SAMPLES,
        help="perturbed plants of the robustness study of the tuned settings (0: none)",
    )
    parser.add_argument(
        "--coherence",
        type=number("coherence", 0.0, low=0.0, high=1.0, high_open=True),
        default=MEASURED["coherence_target"],
        help="open-loop identification in measured mode with this coherence target over "
        f"10-200 Hz (default {MEASURED['coherence_target']:g}; 0: fixed --periods, one dropped)",
    )
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``flexhinge-experiment``.

    A bad option or a run refused for its settings gets one line and exit status 2; an output
    folder the run created and left empty is removed again.
    """
    args = build_parser().parse_args(argv)
    created = not args.out.exists()
    try:
        run_experiment(
            args.out,
            period_s=args.period,
            n_periods=args.periods,
            settle_s=args.settle,
            grid=args.grid,
            beyond=not args.no_beyond,
            log=lambda text: print(text, flush=True),
            coherence=args.coherence,
            robustness_samples=args.robustness_samples,
        )
    except ValueError as err:
        return print_error("flexhinge-experiment", err)
    finally:
        if created and args.out.is_dir() and not any(p.is_file() for p in args.out.rglob("*")):
            shutil.rmtree(args.out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
