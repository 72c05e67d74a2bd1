"""Regenerate ``bags/example_ident``: a short identification run of the emulated rig.

The whole graph (``flexhinge-bringup``, composed, default params) runs in a child process, and
``flexhinge-ident`` excites the shaker (input F, the thesis' 100 mA log chirp, 10-200 Hz) at
8.5 deg in partially open loop, with a short chirp (3 periods of 0.5 s, the first dropped), and
records every rig topic.  Run from the repository root after ``source tools/env.sh``::

    python bags/make_example.py [output]

The bag is small (~1.5 MB, ~50,000 messages, ~3.5 s of rig time) and deterministic in what it
excites; the rig time before the chirp starts depends on discovery and settling.
"""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent


def main(argv: list[str]) -> int:
    out = Path(argv[0]) if argv else HERE / "example_ident"
    if out.exists():
        shutil.rmtree(out)
    env = dict(
        os.environ, PYTHONPATH=os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")])
    )
    graph = subprocess.Popen(
        [sys.executable, "-m", "flexhinge_bringup.bringup"], env=env, start_new_session=True
    )
    try:
        time.sleep(2.0)
        ident = subprocess.run(
            [
                sys.executable,
                "-m",
                "flexhinge_ident.ident_cli",
                "--input",
                "F",
                "--deflections",
                "8.5",
                "--period",
                "0.5",
                "--periods",
                "3",
                "--settle",
                "0.5",
                "--tolerance",
                "0.05",
                "--progress",
                "1",
                "-o",
                str(out),
            ],
            env=env,
            timeout=300,
        )
        return ident.returncode
    finally:
        graph.send_signal(signal.SIGTERM)
        try:
            graph.wait(timeout=20)
        except subprocess.TimeoutExpired:
            graph.kill()
            graph.wait()


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
