"""``flexhinge-ident``: one identification run against the running rig graph, recorded in a bag.

Examples (the graph runs, e.g. ``flexhinge-bringup``)::

    flexhinge-ident -o ident_F                                   # thesis chirp: 100 mA on F
    flexhinge-ident --input V1a --voltage 20 --loop closed -o ident_V1a_closed
    flexhinge-ident --deflections 8.5 --period 2 --periods 5 --sweep linear -o one_deflection
    flexhinge-ident --coherence 0.95 --sweep-margin 0.1 --max-amplitude 4 -o measured_F

Every option is a parameter of the node (see ``flexhinge_ident.params.IDENT_SPECS``); anything
after ``--ros-args`` goes to the node as is.  Exit codes: 0 the run completed, 1 it failed or was
interrupted (the bag is complete either way), 2 bad parameters.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

from flexhinge_ident.chirp import INPUTS, SWEEPS
from flexhinge_runtime.ros_args import ros_param, split_ros_args

PROG = "flexhinge-ident"

#: option dest -> node parameter
_OPTIONS = {
    "input": "input",
    "sweep": "sweep",
    "f0": "f0_hz",
    "f1": "f1_hz",
    "period": "period_s",
    "periods": "n_periods",
    "drop": "drop_periods",
    "sweep_margin": "sweep_margin",
    "coherence": "coherence_target",
    "kept": "kept_periods",
    "max_amplitude": "max_amplitude_factor",
    "current": "coil_current_a",
    "force_constant": "force_constant_n_per_a",
    "torque": "torque_amplitude_nm",
    "voltage": "voltage_amplitude_v",
    "deflections": "deflections_deg",
    "loop": "loop",
    "settle": "settle_s",
    "tolerance": "settle_tolerance_deg",
    "settle_timeout": "settle_timeout_s",
    "output": "output",
    "topics": "topics",
    "compression": "compression",
    "progress": "progress_period_s",
    "graph_timeout": "graph_timeout_s",
}


def build_parser() -> argparse.ArgumentParser:
    """The command-line interface."""
    p = argparse.ArgumentParser(
        prog=PROG,
        description=__doc__.split("\n\n")[0],
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--input", choices=INPUTS, help="plant input to excite (default F)")
    p.add_argument("--sweep", choices=SWEEPS, help="sweep law (default log)")
    p.add_argument("--f0", type=float, help="start frequency, Hz (default 10)")
    p.add_argument("--f1", type=float, help="end frequency, Hz (default 200)")
    p.add_argument("--period", type=float, help="sweep period, s (default 1)")
    p.add_argument("--periods", type=int, help="periods per deflection (default 4)")
    p.add_argument("--drop", type=int, help="leading transient periods (default 1)")
    p.add_argument(
        "--sweep-margin", type=float, help="sweep f0/(1+m) .. f1*(1+m), claim [f0, f1] (default 0)"
    )
    p.add_argument(
        "--coherence",
        type=float,
        help="measured mode: settle, keep periods and raise the amplitude until the claimed "
        "outputs' coherence reaches this over [f0, f1] (default 0: fixed --periods)",
    )
    p.add_argument("--kept", type=int, help="measured mode: periods averaged (default 4, >= 3)")
    p.add_argument(
        "--max-amplitude",
        type=float,
        metavar="FACTOR",
        help="measured mode: largest amplitude as a multiple of the nominal one (default 1)",
    )
    p.add_argument("--current", type=float, help="F: coil current amplitude, A (default 0.1)")
    p.add_argument("--force-constant", type=float, help="F: coil force constant, N/A")
    p.add_argument("--torque", type=float, help="M: torque amplitude, N m")
    p.add_argument("--voltage", type=float, help="V1a/V2a: voltage amplitude, V")
    p.add_argument("--deflections", help="comma-separated deflections, deg (default 0,2.8,5.7,8.5)")
    p.add_argument("--loop", choices=("partially_open", "closed"), help="default partially_open")
    p.add_argument("--settle", type=float, help="settling time, s of rig time (default 2)")
    p.add_argument("--tolerance", type=float, help="settling tolerance, deg (0 = time only)")
    p.add_argument("--settle-timeout", type=float, help="start the chirp anyway after, s")
    p.add_argument("-o", "--output", help="bag directory (default ident_<input>_<date>-<time>)")
    p.add_argument("--topics", help="comma-separated topics to record (default every rig topic)")
    p.add_argument("--compression", choices=("zstd", "lz4", "none"))
    p.add_argument("--progress", type=float, help="seconds between progress lines (0 = none)")
    p.add_argument("--graph-timeout", type=float, help="seconds to wait for the graph")
    p.add_argument("--params-file", type=Path, help="ROS params file for the node")
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``flexhinge-ident``."""
    from flexhinge_ident.ident_node import main as node_main

    argv, ros_args = split_ros_args(list(sys.argv[1:] if argv is None else argv))
    args = build_parser().parse_args(argv)
    if args.output:
        out = Path(args.output)
        if out.exists() and (not out.is_dir() or any(out.iterdir())):
            print(f"{PROG}: {out}: already exists: choose a new bag directory", file=sys.stderr)
            return 2
    params: list[str] = []
    for dest, name in _OPTIONS.items():
        value = getattr(args, dest)
        if value is not None:
            params += ros_param(name, value)
    files = ["--params-file", str(args.params_file)] if args.params_file else []
    return node_main([PROG, "--ros-args", *files, *params, *ros_args])


if __name__ == "__main__":
    sys.exit(main())
