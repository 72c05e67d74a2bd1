"""``flexhinge-schedule``: write a deflection schedule table for a damper.

A schedule (see `flexhinge_control.schedule`) tabulates ``omega_par(theta)`` and ``gm(theta)``
of one leafspring's loop.  Two sources:

* a model calibration (``--model rig``, or a calibration / matrices file): ``omega_par`` is the
  model's parasitic mode, ``gm`` the loop's gain margin by the tuner's definition
  (`flexhinge_tuning.plant_props.model_gain_margin`), on a fine deflection grid;
* identification bags (``--bags F_bag V1a_bag``): per identified deflection, ``omega_par`` is the
  measured F -> z1 peak and the PPF ``gm`` is taken from the measured V1a -> V1b (V2a -> V2b for
  leafspring B) FRF (`flexhinge_tuning.plant_props.frd_gain_margin`).

Use it live: ``flexhinge-param set /damper_a law:=ppf schedule:=/path/table.json``.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from flexhinge_control.schedule import ScheduleError, ScheduleTable, write_schedule

#: leafspring -> (output index V1b/V2b, input index V1a/V2a) in the 5x4 plant, and FRF names
LOOP_CHANNELS = {"a": (3, 2, "V1b", "V1a"), "b": (4, 3, "V2b", "V2a")}
MODEL_LAWS = ("ppf", "rfc")


def table_from_model(
    calibration: str,
    *,
    leafspring: str = "a",
    laws: Sequence[str] = MODEL_LAWS,
    deflections_deg: Sequence[float] | None = None,
) -> ScheduleTable:
    """A schedule from a model calibration.

    Parameters
    ----------
    calibration : str
        ``'model'``, ``'rig'`` or a calibration / matrices file.
    leafspring : {'a', 'b'}
        Whose loop.
    laws : sequence of str
        Laws to tabulate ``gm`` for.
    deflections_deg : sequence of float, optional
        Table points; default every 0.5 deg over the model's non-negative range (the modes
        move smoothly: PCHIP through 0.5 deg points is within 0.1 % of the model's omega_par).

    Returns
    -------
    ScheduleTable
    """
    from flexhinge_plant.plant_model import load_model
    from flexhinge_tuning.gain_margin import loop_gain_margin
    from flexhinge_tuning.plant_props import GM_REFERENCE_SHAPE

    model = load_model(calibration)
    lo, hi = model.deflection_range_deg
    if deflections_deg is None:
        deflections_deg = np.round(np.arange(max(lo, 0.0), hi + 1e-9, 0.5), 6)
    out, inp = LOOP_CHANNELS[leafspring][:2]
    w = [model.parasitic_frequency_hz(d) for d in deflections_deg]
    zr, wr = GM_REFERENCE_SHAPE
    gm = {
        law: tuple(
            # the tuner's definition (plant_props.model_gain_margin) on 20,000 points instead
            # of 200,000: the same margin to 1e-7 here, ten times faster
            loop_gain_margin(
                lambda f, d=d: model.frequency_response(d, f)[out, inp],
                law,
                zr,
                wr * wp,
                n_points=20_000,
            )[0]
            for d, wp in zip(deflections_deg, w, strict=True)
        )
        for law in laws
    }
    return ScheduleTable(
        tuple(float(d) for d in deflections_deg),
        tuple(w),
        gm,
        leafspring=leafspring,
        source=f"model:{calibration}",
        law_parameters={law: {"zeta_c": zr, "freq_ratio": wr} for law in laws if law != "ppf"},
    )


def table_from_frfs(
    f_frfs: Mapping[float, Any],
    v_frfs: Mapping[float, Any],
    *,
    leafspring: str = "a",
    source: str = "FRF data",
) -> ScheduleTable:
    """A schedule from measured FRFs: F chirps and chirps on the leafspring's actuator.

    Parameters
    ----------
    f_frfs, v_frfs : mapping of float to FrfEstimate
        Per deflection, the estimate of the F chirp and of the V1a (A) / V2a (B) chirp.
    leafspring : {'a', 'b'}
        Whose loop.
    source : str
        Recorded in the table.

    Returns
    -------
    ScheduleTable
        ``omega_par`` (the F -> z1 peak) and the PPF ``gm`` (from V1a -> V1b or V2a -> V2b) at
        each deflection both hold.
    """
    from flexhinge_tuning.errors import TuningInputError
    from flexhinge_tuning.plant_props import frd_gain_margin, omega_par_from_response

    _, _, sensor, actuator = LOOP_CHANNELS[leafspring]
    degs = sorted(set(f_frfs) & set(v_frfs), key=abs)
    if not degs:
        raise TuningInputError("the F and the actuator chirps share no deflection")
    w, g = [], []
    for d in degs:
        f_frf, v_frf = f_frfs[d], v_frfs[d]
        w.append(omega_par_from_response(f_frf.freq_hz, f_frf.response("z1", "F")))
        g.append(
            frd_gain_margin(v_frf.freq_hz, v_frf.response(sensor, actuator), "ppf", w[-1]).value
        )
    return ScheduleTable(
        tuple(abs(d) for d in degs),
        tuple(w),
        {"ppf": tuple(g)},
        leafspring=leafspring,
        source=source,
    )


def table_from_bags(bags: Sequence[str | Path], *, leafspring: str = "a") -> ScheduleTable:
    """A schedule from identification bags (F and V1a / V2a chirps, any order).

    Parameters
    ----------
    bags : sequence of path
        Identification bags; together they must hold an F chirp and a chirp on the leafspring's
        actuator at each deflection.
    leafspring : {'a', 'b'}
        Whose loop.

    Returns
    -------
    ScheduleTable
        ``omega_par`` and the PPF ``gm`` at each deflection found in the bags.
    """
    from flexhinge_bringup.experiment import frf_at_each_deflection, read_ident_bag
    from flexhinge_tuning.errors import TuningInputError

    actuator = LOOP_CHANNELS[leafspring][3]
    by_input: dict[str, dict[float, Any]] = {}
    for bag in bags:
        record = read_ident_bag(bag)
        fs = float(record.definitions[0]["sample_rate_hz"]) if record.definitions else 2000.0
        for deg, frf in frf_at_each_deflection(record, fs).items():
            by_input.setdefault(frf.input_names[0], {})[deg] = frf
    for needed in ("F", actuator):
        if needed not in by_input:
            raise TuningInputError(
                f"the bags hold no chirp on {needed} (they hold: {', '.join(sorted(by_input))}); "
                f"a schedule of leafspring {leafspring.upper()} needs F and {actuator}"
            )
    return table_from_frfs(
        by_input["F"],
        by_input[actuator],
        leafspring=leafspring,
        source="bags:" + ",".join(str(b) for b in bags),
    )


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``flexhinge-schedule``."""
    from flexhinge_tuning.errors import TuningInputError

    parser = argparse.ArgumentParser(
        prog="flexhinge-schedule", description=__doc__.split("\n\n")[0]
    )
    source = parser.add_mutually_exclusive_group(required=True)
    source.add_argument("--model", help="calibration: model, rig, or a .toml / .npz / .mat file")
    source.add_argument("--bags", nargs="+", help="identification bags (F and V1a / V2a chirps)")
    parser.add_argument("--leafspring", choices=("a", "b"), default="a")
    parser.add_argument(
        "--law", nargs="+", choices=MODEL_LAWS, default=list(MODEL_LAWS), help="(--model only)"
    )
    parser.add_argument(
        "--deflections", help="comma-separated table points, deg (--model only; default 0.25 deg)"
    )
    parser.add_argument("-o", "--out", type=Path, required=True, help="table file (.json)")
    args = parser.parse_args(argv)
    try:
        if args.model:
            degs = None
            if args.deflections:
                try:
                    degs = [float(v) for v in args.deflections.split(",")]
                except ValueError:
                    parser.error(f"--deflections: not a list of numbers: {args.deflections!r}")
            table = table_from_model(
                args.model, leafspring=args.leafspring, laws=args.law, deflections_deg=degs
            )
        else:
            table = table_from_bags(args.bags, leafspring=args.leafspring)
    except (ScheduleError, TuningInputError, ValueError, OSError) as err:
        print(f"flexhinge-schedule: {err}", file=sys.stderr)
        return 2
    try:
        write_schedule(args.out, table)
    except OSError as err:
        print(f"flexhinge-schedule: cannot write {args.out}: {err.strerror}", file=sys.stderr)
        return 2
    print(
        f"{args.out}: {len(table.deflection_deg)} deflections "
        f"{table.deflection_deg[0]:g}..{table.deflection_deg[-1]:g} deg, omega_par "
        f"{min(table.omega_par_hz):.2f}..{max(table.omega_par_hz):.2f} Hz, gm for "
        f"{', '.join(table.laws())} (leafspring {table.leafspring.upper()}, {table.source})"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
