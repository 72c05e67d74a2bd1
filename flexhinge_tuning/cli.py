"""``flexhinge-tune``: tune PPF / RFC on a model (or saved FRF data) and write the lab report.

Examples::

    flexhinge-tune                                  # 'model' calibration, both laws -> out/tuning
    flexhinge-tune --model rig --law ppf --grid 15 --out out/tuning_rig
    flexhinge-tune --frd measured_frf.npz --law ppf # tune on saved FRF data, no model
    flexhinge-tune --per-leafspring                 # dampers A and B tuned independently

The FRF file is what :func:`flexhinge_tuning.frf.save_frf_set` writes.
"""

from __future__ import annotations

import sys
from collections.abc import Sequence
from typing import Any

from flexhinge_control.resonant import TUNABLE_LAWS
from flexhinge_runtime.arguments import OneLineParser, number
from flexhinge_tuning.closed_loop import LOOPS
from flexhinge_tuning.errors import TuningInputError
from flexhinge_tuning.thesis import DEFLECTIONS_DEG

__all__ = ["main"]


def main(argv: Sequence[str] | None = None) -> int:
    """Console entry point; returns the exit status."""
    ap = OneLineParser(prog="flexhinge-tune", description=__doc__.splitlines()[0])
    ap.add_argument(
        "--model",
        default="model",
        help="calibration name ('model', 'rig'), .toml, or .npz/.mat matrices (default: model)",
    )
    ap.add_argument(
        "--frd",
        default=None,
        help="tune on saved FRF data (.npz from save_frf_set) instead of a model",
    )
    ap.add_argument(
        "--bags",
        nargs="+",
        default=None,
        metavar="BAG",
        help="tune on measured data: identification bags (one per excited input F, V1a, V2a) "
        "or folders of them; RFC needs --gm",
    )
    ap.add_argument(
        "--loop-bags",
        nargs="+",
        default=None,
        metavar="BAG",
        help="with --bags: V1a and V2a identification bags up to near Nyquist for the damper "
        "loops (gm, 1/Ms and a Nyquist stability check on them)",
    )
    ap.add_argument(
        "--loop-delay-samples",
        type=number("loop_delay_samples", 2, low=0.0),
        default=None,
        help="samples the running damper adds to the measured loops (default: 2, the emulated "
        "rig's, with --loop-bags; else 0)",
    )
    ap.add_argument("--law", nargs="+", choices=TUNABLE_LAWS, default=["ppf", "rfc"])
    ap.add_argument(
        "--lp-ratio",
        nargs="+",
        type=number("lp_ratio", 4.0, low=1.0, high=40.0),
        default=None,
        metavar="R",
        help="rfc_lp roll-off corner omega_lp/omega_par in [1, 40]; several: searched as a fourth "
        "parameter at each deflection (writes rolloff.json into --out)",
    )
    ap.add_argument(
        "--deflections",
        nargs="+",
        type=float,
        default=None,
        metavar="DEG",
        help=f"deflections to tune at (default {', '.join(f'{d:g}' for d in DEFLECTIONS_DEG)}; "
        "with --bags: those of them the bags hold, else every one they hold)",
    )
    ap.add_argument(
        "--grid",
        type=number("grid", 21, low=2),
        nargs="+",
        default=[21],
        metavar="N",
        help="points per axis (one value, or three: K/gm zeta omega)",
    )
    ap.add_argument(
        "--ms-min",
        type=number("ms_min", 0.3, low=0.0, high=1.0, high_open=True),
        default=0.3,
        help="bound on 1/Ms, in [0, 1) (default 0.3)",
    )
    ap.add_argument(
        "--ms-loop",
        choices=tuple(LOOPS),
        default="a",
        help="loop the 1/Ms bound is taken on (default a: leafspring A alone)",
    )
    ap.add_argument(
        "--region-tol",
        type=number("region_tol", 0.02, low=0.0),
        default=0.02,
        help="optimal region: H2 <= (1 + tol) H2min, tol >= 0 (default 0.02)",
    )
    ap.add_argument(
        "--gm",
        type=number("gm", 1.0, low=0.0, low_open=True),
        default=None,
        help="gain margin to use, > 0 (required for RFC on FRF data)",
    )
    ap.add_argument(
        "--per-leafspring",
        action="store_true",
        help="search dampers A and B independently (six parameters, 1/Ms >= --ms-min on loop "
        "A, loop B and the 2x2 loop); writes per_leafspring.json into --out",
    )
    ap.add_argument(
        "--gm-b", type=float, default=None, help="leafspring-B gain margin (--per-leafspring)"
    )
    ap.add_argument("--out", default="out/tuning", help="report folder (default out/tuning)")
    ap.add_argument("--no-plots", action="store_true")
    ap.add_argument("--no-crosscheck", action="store_true")
    ap.add_argument("--quiet", action="store_true", help="no progress bar")
    args = ap.parse_args(argv)

    from flexhinge_plant.calibration import ModelFileError
    from flexhinge_tuning.report import write_report
    from flexhinge_tuning.tuning import FrdSource, Grid, ModelSource, text_progress, tune

    try:
        grid = Grid(n=args.grid[0] if len(args.grid) == 1 else tuple(args.grid))
        deflections = list(args.deflections or DEFLECTIONS_DEG)
        if args.bags and (args.frd or args.model != "model"):
            raise TuningInputError("--bags tunes on measured data: give neither --frd nor --model")
        if args.bags:
            source, bag_deflections = bag_source(
                args.bags, args.gm, args.deflections, args.loop_bags, args.loop_delay_samples
            )
            if args.deflections is None:
                deflections = [d for d in DEFLECTIONS_DEG if d in bag_deflections]
                deflections = deflections or bag_deflections
        elif args.loop_bags:
            raise TuningInputError("--loop-bags goes with --bags")
        if args.frd and args.bags is None:
            from flexhinge_tuning.frf import load_frf_set

            data = load_frf_set(args.frd)
            source = FrdSource(data, name="frd", gm=args.gm)
        elif args.bags is None:
            source = ModelSource(args.model, gm=args.gm)
        if args.per_leafspring:
            from flexhinge_tuning.per_leafspring import run_per_leafspring

            run_per_leafspring(
                source, args.law, args.deflections, grid, args.ms_min, args.out, args.gm_b
            )
            return 0
        results = []
        for law in args.law:
            if law == "rfc_lp" and args.lp_ratio and len(args.lp_ratio) > 1:
                _search_corners(source, deflections, grid, args)
                continue
            progress = None if args.quiet else text_progress()
            r = tune(
                source,
                law,
                deflections,
                grid,
                ms_min=args.ms_min,
                ms_loop=args.ms_loop,
                region_tol=args.region_tol,
                progress=progress,
                lp_ratio=args.lp_ratio[0] if args.lp_ratio else None,
            )
            results.append(r)
            opt = ", ".join(f"{v:.3f}" for v in r.optimum)
            print(
                f"{law.upper()} on '{r.source_name}': K/gm, zeta_c, omega_c/omega_par = "
                f"({opt}) in {r.elapsed_s:.1f} s"
            )
            for e in r.evaluations:
                print(
                    f"  {e.deflection_deg:4.1f} deg: omega_par {e.omega_par_hz:6.1f} Hz, "
                    f"gm {e.gm:6.2f} -> K {e.gain:6.2f}, fc {e.omega_c_hz:6.1f} Hz; "
                    f"H2 -{100 * e.h2_reduction:4.1f} %, peak -{e.peak_reduction_db:4.1f} dB, "
                    f"1/Ms {e.inv_ms[args.ms_loop]:.3f}"
                    + ("" if e.stable is not False else " UNSTABLE")
                )
            for note in r.notes:
                print(f"  note: {note}")
        if not results:
            return 0
        rep = write_report(
            args.out, results, plots=not args.no_plots, crosscheck=not args.no_crosscheck
        )
    except (TuningInputError, ModelFileError, OSError) as exc:
        print(f"flexhinge-tune: {exc}", file=sys.stderr)
        return 2
    print(f"report: {args.out}/report.md ({len(rep['files'])} files)")
    return 0


def _search_corners(source: Any, deflections: Sequence[float], grid: Any, args: Any) -> None:
    """``rfc_lp`` with its corner searched at each deflection (`flexhinge_tuning.rolloff`);
    prints each deflection's choice and writes ``rolloff.json`` into ``args.out``."""
    import json
    from pathlib import Path

    from flexhinge_tuning.rolloff import tune_rolloff

    out = {}
    for deg in deflections:
        t = tune_rolloff(source, deg, args.lp_ratio, grid, ms_min=args.ms_min, ms_loop=args.ms_loop)
        e = t.result.evaluations[0]
        r, z, q = t.optimum
        print(
            f"RFC_LP at {deg:g} deg on '{t.result.source_name}': lp_ratio {t.lp_ratio:g}, "
            f"K/gm, zeta_c, omega_c/omega_par = ({r:.3f}, {z:.3f}, {q:.3f}); gm {e.gm:.2f}, "
            f"peak -{e.peak_reduction_db:.1f} dB, 1/Ms {e.inv_ms[args.ms_loop]:.3f}"
            + {True: "", False: " UNSTABLE", None: " (stability not checked)"}[e.stable]
        )
        out[f"{deg:g}"] = t.to_dict()
        for note in t.result.notes:
            print(f"  note: {note}")
    folder = Path(args.out)
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "rolloff.json").write_text(json.dumps(out, indent=2) + "\n")
    print(f"corner search: {folder / 'rolloff.json'}")


def bag_source(
    paths: Sequence[str],
    gm: float | None,
    deflections_deg: Sequence[float] | None = None,
    loop_paths: Sequence[str] | None = None,
    loop_delay_samples: float | None = None,
) -> tuple[Any, list[float]]:
    """An `FrdSource` of the FRFs measured in identification bags (at ``deflections_deg``, or
    every deflection they hold), and its deflections.

    ``loop_paths``: V1a / V2a bags up to near Nyquist for the damper loops; the loops are then
    delayed by ``loop_delay_samples`` (default 2, the emulated rig's) at the bags' sample rate.
    """
    from flexhinge_tuning.bag_frd import frd_from_bags
    from flexhinge_tuning.tuning import FrdSource

    data = frd_from_bags(paths, deflections_deg=deflections_deg)
    loops, delay = None, loop_delay_samples or 0.0
    if loop_paths:
        loops = frd_from_bags(loop_paths, inputs=("V1a", "V2a"), deflections_deg=sorted(data))
        delay = 2.0 if loop_delay_samples is None else loop_delay_samples
    delay_s = delay / _sample_rate_hz(loop_paths or paths) if delay else 0.0
    source = FrdSource(data, name="bags", gm=gm, loop_data=loops, loop_delay_s=delay_s)
    return source, sorted(data)


def _sample_rate_hz(paths: Sequence[str]) -> float:
    """The sample rate of the first identification bag among ``paths``."""
    from flexhinge_tuning.bag_frd import ident_bags, read_ident_bag

    record = read_ident_bag(ident_bags(paths)[0])
    return float(record.definitions[0]["sample_rate_hz"])


if __name__ == "__main__":
    raise SystemExit(main())
