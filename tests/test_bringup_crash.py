"""``flexhinge-bringup --mode multiprocess`` outlives a node killed with SIGKILL, and respawns it.

The graph runs as the user starts it; ``damper_a``'s process is found among the bring-up's
children and killed with ``kill -9``.  The plant is watched from this process over /rig/truth.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from test_clean_stop import Running, assert_silent
from test_rig_processes import TruthObserver

ROOT = Path(__file__).resolve().parent.parent
BRINGUP = [sys.executable, "-m", "flexhinge_bringup.bringup", "--mode", "multiprocess"]


def _children(pid: int) -> dict[int, str]:
    """pid -> command line of the direct children of ``pid``."""
    out = subprocess.run(["ps", "--ppid", str(pid), "-o", "pid="], capture_output=True, text=True)
    found = {}
    for child in (int(p) for p in out.stdout.split()):
        try:
            found[child] = Path(f"/proc/{child}/cmdline").read_bytes().replace(b"\0", b" ").decode()
        except OSError:
            continue  # ended meanwhile
    return found


def _damper_a(pid: int) -> int | None:
    found = [p for p, args in _children(pid).items() if "main_a" in args]
    return found[0] if found else None


def _wait(condition, timeout_s: float, what: str) -> None:
    deadline = time.monotonic() + timeout_s
    while not condition():
        assert time.monotonic() < deadline, what
        time.sleep(0.1)


@pytest.mark.parametrize("respawn", [False, True], ids=["report", "respawn"])
def test_a_killed_damper_leaves_the_others_running(respawn):
    running = Running(BRINGUP + (["--respawn"] if respawn else []))
    observer = TruthObserver()
    try:
        observer.wait_for_step(2000, timeout_s=120.0)
        victim = _damper_a(running.proc.pid)
        assert victim is not None, _children(running.proc.pid)
        os.kill(victim, signal.SIGKILL)
        _wait(lambda: any("damper_a" in line for line in running.lines), 10.0, running.lines)
        # the plant's watchdog drops v1a; the loop goes on with the other nodes
        step = observer.step()
        observer.wait_for_step(step + 4000, timeout_s=60.0)
        assert running.proc.poll() is None, running.lines[-10:]
        crash = [line for line in running.lines if "damper_a" in line and "SIGKILL" in line]
        assert len(crash) == 1, running.lines
        assert "the other nodes go on" in crash[0]
        others = {args for args in _children(running.proc.pid).values()}
        for entry in ("main_nominal", "main_shaker", "main_b", "plant_node"):
            assert any(entry in args for args in others), (entry, others)
        if respawn:
            _wait(lambda: _damper_a(running.proc.pid) not in (None, victim), 10.0, "no respawn")
            assert any("damper_a respawned" in line for line in running.lines)
        else:
            assert _damper_a(running.proc.pid) is None
        code, _ = running.stop(signal.SIGTERM)
        assert code == 1  # a node ended before the stop
        # besides the crash line and the plant's watchdog (v1a lost, zeroed), nothing
        # complains: no node logged an error on its way out
        expected = [line for line in running.lines if "command channel v1a lost" in line]
        assert_silent([line for line in running.lines if line not in crash + expected])
    finally:
        observer.close()
        if running.proc.poll() is None:
            os.killpg(running.proc.pid, signal.SIGKILL)
            running.proc.wait()
