"""Start-up cost of the node processes: a fresh interpreter importing each node's module.

    python benchmarks/node_start.py [--repeat 7]

For every node module the wall time of ``python -c "import MODULE"`` (median of ``--repeat``
runs, each a new process, as ``ros2 run`` or a multiprocess bring-up starts one) is set against
the baseline of the same import after ``import control, scipy.signal``: what the process paid
while those were imported at module level.  The plant and the bag recorder no longer import
either; the holders design their PID with python-control at start, and the dampers warm-start a
changed law with ``scipy.signal.lfilter``, so those two keep their imports.  The last line is
``key=value``.
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent

MODULES = (
    "flexhinge_plant.plant_node",
    "flexhinge_control.holder_node",
    "flexhinge_control.damper_node",
    "flexhinge_ident.ident_node",
    "flexhinge_ident.recorder_node",
)


def _start_s(code: str) -> float:
    env = dict(
        os.environ, PYTHONPATH=os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")])
    )
    started = time.perf_counter()
    subprocess.run([sys.executable, "-c", code], check=True, env=env)
    return time.perf_counter() - started


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--repeat", type=int, default=7)
    args = parser.parse_args()
    ratios = {}
    print(f"{'module':34s} {'now [s]':>8s} {'baseline [s]':>13s} {'ratio':>6s}")
    for module in MODULES:
        now, base = [], []
        for _ in range(args.repeat):  # interleaved: the machine's load drifts alike for both
            now.append(_start_s(f"import {module}"))
            base.append(_start_s(f"import control, scipy.signal, {module}"))
        now_s, base_s = statistics.median(now), statistics.median(base)
        ratios[module.rsplit(".", 1)[1]] = now_s / base_s
        print(f"{module:34s} {now_s:8.2f} {base_s:13.2f} {now_s / base_s:6.2f}")
    print(" ".join(f"{name}_start_ratio={ratio:.2f}" for name, ratio in ratios.items()))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
