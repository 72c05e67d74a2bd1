"""``flexhinge-robustness``: Monte Carlo robustness of the damper settings over model uncertainty.

Examples::

    flexhinge-robustness                          # 1000 samples, every law -> out/robustness
    flexhinge-robustness --samples 200 --laws ppf,rfc --calibration rig --out out/rob_rig
    flexhinge-robustness --uncertainty my.toml --workers 2 --seed 7
    flexhinge-robustness --scheduler tcp://10.0.0.5:8786   # a running dask cluster

Writes ``robustness.json`` (settings, samples and every per-sample figure), ``robustness.md`` and
``robustness.png`` into ``--out``; the files appear only once the study is complete.  The shipped
uncertainty file (``flexhinge_robustness/uncertainty.toml``) documents every field.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
from collections.abc import Sequence
from pathlib import Path

__all__ = ["main"]

PROG = "flexhinge-robustness"


class _ArgumentError(ValueError):
    """A command-line value out of its range."""


def _positive_int(name: str, text: str, lo: int = 1) -> int:
    try:
        value = int(text)
    except ValueError:
        raise _ArgumentError(f"--{name} must be an integer >= {lo}, got {text!r}") from None
    if value < lo:
        raise _ArgumentError(f"--{name} must be an integer >= {lo}, got {value}")
    return value


def _parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog=PROG, description=__doc__.splitlines()[0])
    ap.add_argument("--samples", default="1000", help="perturbed plants (default 1000)")
    ap.add_argument(
        "--laws", default=None, help="comma-separated laws (default: every law but off)"
    )
    ap.add_argument(
        "--calibration",
        default="model",
        help="nominal calibration: 'model', 'rig' or a .toml file (default model)",
    )
    ap.add_argument(
        "--uncertainty", default=None, help="uncertainty .toml (default: the shipped one)"
    )
    ap.add_argument("--out", default="out/robustness", help="output folder")
    ap.add_argument("--scheduler", default=None, help="tcp://host:port of a running scheduler")
    ap.add_argument("--workers", default="2", help="workers of the local cluster (default 2)")
    ap.add_argument("--seed", default="0", help="seed of the draws (default 0)")
    ap.add_argument("--grid", default="21", help="tuner grid points per axis (default 21)")
    ap.add_argument(
        "--deflections", default=None, help="comma-separated deflections, deg (default 2.8,5.7,8.5)"
    )
    return ap


def _write_outputs(out: Path, result) -> None:
    """Render all three files into temporary ones next to their places, then rename them in:
    an interrupted run leaves the folder as it was found, or complete."""
    from flexhinge_robustness.plot import robustness_plot
    from flexhinge_robustness.section import robustness_section

    out.mkdir(parents=True, exist_ok=True)
    writers = {
        "robustness.json": lambda p: p.write_text(json.dumps(result.to_dict(), indent=1)),
        "robustness.md": lambda p: p.write_text(robustness_section(result)),
        "robustness.png": lambda p: robustness_plot(result, p),
    }
    with tempfile.TemporaryDirectory(prefix=".robustness.", dir=out) as tmp:
        for name, write in writers.items():
            write(Path(tmp) / name)
        for name in writers:
            os.replace(Path(tmp) / name, out / name)


def _run(args: argparse.Namespace) -> int:
    from flexhinge_plant.calibration import load_calibration
    from flexhinge_plant.modal_model import DeflectionModel
    from flexhinge_robustness.cluster import study_client
    from flexhinge_robustness.study import DAMPING_LAWS, robustness_response
    from flexhinge_robustness.uncertainty import load_uncertainty
    from flexhinge_tuning.thesis import DEFLECTIONS_DEG

    samples = _positive_int("samples", args.samples)
    workers = _positive_int("workers", args.workers)
    seed = _positive_int("seed", args.seed, lo=0)
    grid = _positive_int("grid", args.grid, lo=2)
    laws = DAMPING_LAWS if args.laws is None else tuple(args.laws.split(","))
    bad = [law for law in laws if law not in DAMPING_LAWS]
    if bad or not laws:
        raise _ArgumentError(f"--laws must be some of {','.join(DAMPING_LAWS)}, got {args.laws!r}")
    try:
        degs = (
            DEFLECTIONS_DEG
            if args.deflections is None
            else tuple(float(d) for d in args.deflections.split(","))
        )
    except ValueError:
        raise _ArgumentError(
            f"--deflections must be comma-separated numbers (deg), got {args.deflections!r}"
        ) from None
    calibration = load_calibration(args.calibration)
    uncertainty = load_uncertainty(args.uncertainty)
    lo, hi = DeflectionModel(calibration).deflection_range_deg
    outside = [d for d in degs if not lo <= d <= hi]
    if outside:
        raise _ArgumentError(
            f"--deflections must be in [{lo:g}, {hi:g}] deg for '{calibration.meta.name}', "
            f"got {', '.join(f'{d:g}' for d in outside)}"
        )
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise _ArgumentError(f"--out {out} exists and is not a folder")
    with study_client(args.scheduler, workers) as client:
        result = robustness_response(
            client, calibration, laws, samples, uncertainty, seed=seed, deflections=degs, grid=grid
        )
    _write_outputs(out, result)
    for law in result.laws:
        p, lo_ci, hi_ci = result.probability_stable(law)
        peak = result.quantiles(law, "peak_reduction_db")
        h2 = result.quantiles(law, "h2_reduction")
        print(
            f"{law.upper()}: P(stable) {100 * p:.1f} % [{100 * lo_ci:.1f}, {100 * hi_ci:.1f}]; "
            f"peak reduction median {peak[1]:.1f} dB (5 % {peak[0]:.1f}); "
            f"H2 reduction median {100 * h2[1]:.1f} % (5 % {100 * h2[0]:.1f})"
        )
    rate = result.n_samples / result.elapsed_s
    print(
        f"{result.n_samples} samples in {result.elapsed_s:.1f} s on {result.n_workers} worker(s) "
        f"({rate:.2f} samples/s); report: {out}/robustness.md"
    )
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """Console entry point; returns the exit status."""
    args = _parser().parse_args(argv)
    from flexhinge_plant.calibration import ModelFileError
    from flexhinge_tuning import TuningInputError

    try:
        return _run(args)
    except (ModelFileError, TuningInputError, _ArgumentError, OSError, TimeoutError) as exc:
        print(f"{PROG}: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"{PROG}: interrupted; no files written", file=sys.stderr)
        return 130


if __name__ == "__main__":
    raise SystemExit(main())
