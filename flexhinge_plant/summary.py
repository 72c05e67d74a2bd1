"""Print a short summary of a plant model (``flexhinge-model-summary``).

For each requested deflection: the modes (frequency, damping), the parasitic frequency, the F->z1
peak at it, the PPF gain margin ``gm = 1/G_V1a->V1b(0)`` and the torque that holds the deflection.
The closed-loop calibration figures are printed by ``tools/calibrate_check.py``.
"""

from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np

from flexhinge_plant.calibration import ModelFileError
from flexhinge_plant.plant_model import PlantModel, load_model
from flexhinge_runtime.arguments import OneLineParser

__all__ = ["DEFAULT_DEFLECTIONS_DEG", "main", "summarise"]

#: the deflections of the thesis
DEFAULT_DEFLECTIONS_DEG = (0.0, 2.8, 5.7, 8.5)


def _peak_db(model: PlantModel, deg: float, f0: float) -> tuple[float, float]:
    f = np.geomspace(0.7 * f0, 1.4 * f0, 20_001)
    mag = np.abs(model.frequency_response(deg, f)[1, 1])
    i = int(np.argmax(mag))
    return float(f[i]), 20 * math.log10(float(mag[i]))


def summarise(model: PlantModel, deflections: list[float] | None = None) -> str:
    """Return the summary text of a model.

    Parameters
    ----------
    model : PlantModel
        The model.
    deflections : list of float, optional
        Deflections in degrees; default: the tabulated ones (or the range ends and 0).

    Returns
    -------
    str
        Human-readable summary.
    """
    lo, hi = model.deflection_range_deg
    if deflections is None:
        cal = getattr(model, "calibration", None)
        deflections = (
            list(cal.deflection_deg)
            if cal is not None
            else [d for d in DEFAULT_DEFLECTIONS_DEG if lo <= d <= hi]
        )
    lines = [
        f"model {model.name!r}: {model.n_states} states, deflection range [{lo:g}, {hi:g}] deg"
    ]
    for deg in deflections:
        fp = model.parasitic_frequency_hz(deg)
        fpk, db = _peak_db(model, deg, fp)
        dc = model.dc_gain(deg)
        torque = math.radians(deg) / dc[0, 0] if dc[0, 0] else math.nan
        lines.append(
            f"  {deg:6.2f} deg: parasitic {fp:7.2f} Hz, F->z1 peak {db:7.2f} dB re 1 m/N "
            f"at {fpk:.2f} Hz, gm = 1/G_V1a->V1b(0) = {1 / dc[3, 2]:.2f}, holding "
            f"torque {torque:.3f} N*m"
        )
        modes_at = getattr(model, "modes_at", None)
        if modes_at is not None:
            p = modes_at(deg)
            lines.append(
                "           modes: "
                + ", ".join(
                    f"{n} {f:.4g} Hz ({100 * z:.2g} %)"
                    for n, f, z in zip(p.names, p.frequency_hz, p.damping, strict=True)
                )
            )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    """Command-line entry point."""
    ap = OneLineParser(prog="flexhinge-model-summary", description=__doc__.splitlines()[0])
    ap.add_argument(
        "models",
        nargs="*",
        help="'model', 'rig', .toml calibrations or .npz / .mat matrix files (default: model rig)",
    )
    ap.add_argument(
        "-c",
        "--calibration",
        action="append",
        default=[],
        metavar="NAME",
        help="a calibration or model file to summarise, as the positional ones (repeatable)",
    )
    ap.add_argument(
        "-d",
        "--deflection",
        type=float,
        action="append",
        help="deflection in degrees (repeatable); default: the tabulated ones",
    )
    ap.add_argument("--out", help="folder to write the Bode plot of F -> z1 into (bode_F_z1.png)")
    args = ap.parse_args(argv)
    try:
        models = [load_model(m) for m in (args.calibration + args.models) or ["model", "rig"]]
        for model in models:
            print(summarise(model, args.deflection))
        if args.out:
            from flexhinge_plant.bode_plot import plot_magnitude

            path = plot_magnitude(
                models, args.deflection or DEFAULT_DEFLECTIONS_DEG, Path(args.out) / "bode_F_z1.png"
            )
            print(f"Bode plot of F -> z1 written to {path}")
    except (ModelFileError, ValueError) as exc:
        print(f"flexhinge-model-summary: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
