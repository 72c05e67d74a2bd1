"""``flexhinge-fit BAG... -o fitted.toml``: a calibration fitted to identification bags.

Examples::

    flexhinge-fit out/bags/open_loop_F out/bags/open_loop_V1a out/bags/open_loop_V2a -o fitted.toml
    flexhinge-plant -p model:=fitted.toml          # the emulator on the fitted model
    flexhinge-fit BAGS... --hold-out 2.8,5.7       # fit on the others, predict these, print errors
    flexhinge-fit BAGS... --hold-out 2.8,5.7 --hold-out 0,5.7   # two held-out checks

A bag that cannot support a fit gets one line naming the bag, the channel and the band, and exit
code 2; nothing is written then.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from collections.abc import Sequence
from pathlib import Path

from flexhinge_plant.interpolation import FREQUENCY_LAWS


def _deflections(text: str) -> list[float]:
    try:
        values = [float(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"must be comma-separated deflections in deg (e.g. 2.8,5.7), got {text!r}"
        ) from None
    if not values:
        raise argparse.ArgumentTypeError("must name at least one deflection in deg")
    return values


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="flexhinge-fit", description=__doc__.split("\n\n")[0].strip("`")
    )
    parser.add_argument("bags", nargs="+", type=Path, help="identification bag directories")
    parser.add_argument("-o", "--output", type=Path, help="the fitted calibration (.toml)")
    parser.add_argument("--name", default="fitted", help="meta.name of the fitted calibration")
    parser.add_argument(
        "--prior",
        default="model",
        help="calibration for what the bags do not show (default: 'model', the thesis' simulation)",
    )
    parser.add_argument(
        "--hold-out",
        type=_deflections,
        action="append",
        metavar="DEG,...",
        help="predict these deflections from a fit on the others and print the errors "
        "(repeat for more checks)",
    )
    parser.add_argument("--json", type=Path, help="also write the held-out results as JSON")
    parser.add_argument(
        "--report",
        type=Path,
        help="a report folder (report.md, report.json of flexhinge-experiment): add the "
        "held-out checks to it",
    )
    parser.add_argument(
        "--frequency-law",
        choices=FREQUENCY_LAWS,
        default="support_compliance",
        help="how the fitted frequencies are interpolated between deflections: 1/f^2 against "
        "sin^2(theta), a leafspring's support compliance (default), or PCHIP in the deflection",
    )
    parser.add_argument(
        "--min-coherence",
        type=float,
        default=0.9,
        help="median coherence F->z1, V1a->V1b, V2a->V2b need in their band (default 0.9)",
    )
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``flexhinge-fit``."""
    parser = _parser()
    args = parser.parse_args(argv)
    if args.output is None and args.hold_out is None:
        parser.error("give -o FITTED.toml, --hold-out DEG,..., or both")
    if args.report is not None and (
        args.hold_out is None or not (args.report / "report.json").is_file()
    ):
        parser.error("--report needs --hold-out and a folder holding report.md and report.json")
    if not 0.0 < args.min_coherence < 1.0:
        parser.error(f"--min-coherence must be in (0, 1), got {args.min_coherence:g}")
    if args.output is not None and args.output.suffix != ".toml":
        parser.error(f"-o must name a .toml file, got {args.output}")
    from flexhinge_fit.fit import fit_calibration
    from flexhinge_fit.measurements import FitDataError, load_measurements
    from flexhinge_plant.calibration import ModelFileError

    try:
        measurements = load_measurements(args.bags, min_coherence=args.min_coherence)
        splits = [_fit_deflections(measurements, held) for held in args.hold_out or []]
        if args.output is not None:
            fitted = fit_calibration(
                measurements, prior=args.prior, name=args.name, frequency_law=args.frequency_law
            )
            fitted.write(args.output)
            for note in fitted.notes:
                print(f"note: {note}")
            delays = ", ".join(f"{k} {v * 1e3:.3f} ms" for k, v in sorted(fitted.delays_s.items()))
            print(f"wrote {args.output} ({len(fitted.fits)} deflections; delays {delays})")
        if args.hold_out is not None:
            results = [_holdout(measurements, keep, args) for keep in splits]
            if args.json is not None:
                args.json.write_text(json.dumps([r.to_dict() for r in results], indent=2))
            if args.report is not None:
                _add_to_report(args.report, results, args.output)
    except (FitDataError, ModelFileError) as err:
        print(f"flexhinge-fit: {err}", file=sys.stderr)
        return 2
    except OSError as err:
        print(f"flexhinge-fit: {err.filename or ''}: {err.strerror}", file=sys.stderr)
        return 2
    return 0


def _fit_deflections(measurements, held: list[float]) -> list[float]:
    """The measured deflections a ``--hold-out`` check fits on (every one but ``held``)."""
    from flexhinge_fit.measurements import FitDataError

    have = measurements.deflections_deg
    missing = [h for h in held if not any(abs(d - h) < 1e-6 for d in have)]
    if missing:
        raise FitDataError(
            f"--hold-out: {', '.join(f'{h:g}' for h in missing)} deg not in the bags "
            f"(they have {', '.join(f'{d:g}' for d in have)} deg)"
        )
    return [d for d in have if not any(abs(d - h) < 1e-6 for h in held)]


def _holdout(measurements, keep: list[float], args: argparse.Namespace):
    """One held-out check: fit on ``keep``, predict the other measured deflections."""
    from flexhinge_fit.holdout import holdout_check

    result = holdout_check(measurements, keep, prior=args.prior, frequency_law=args.frequency_law)
    print("\n".join(result.lines()))
    return result


def _add_to_report(folder: Path, results, fitted: Path | None) -> None:
    """Append the held-out checks to a report: a section of report.md, ``model_update`` in
    report.json (written to a temporary name and renamed)."""
    from flexhinge_fit.holdout import holdout_markdown

    path = folder / "report.json"
    content = json.loads(path.read_text())
    content["model_update"] = {
        "fitted_calibration": None if fitted is None else str(fitted),
        "holdout": [r.to_dict() for r in results],
    }
    tmp = path.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(content, indent=2))
    os.replace(tmp, path)
    with open(folder / "report.md", "a") as md:
        md.write("\n" + holdout_markdown(results))


if __name__ == "__main__":
    sys.exit(main())
