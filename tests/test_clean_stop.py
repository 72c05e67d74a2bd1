"""Stopping a running lockstep graph with Ctrl-C (SIGINT to the process group) or SIGTERM is silent.

Each stop is repeated (``FLEXHINGE_STOP_REPEATS``, default 3): a shutdown race shows in a
fraction of the stops only.  A stop passes when the process exits 0 within 10 s and its output
has none of FATAL, ERROR, Exception, Traceback, "Failed to publish".
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
REPEATS = int(os.environ.get("FLEXHINGE_STOP_REPEATS", "3"))
#: words a clean stop never prints
NOISE = ("FATAL", "ERROR", "Exception", "Traceback", "Failed to publish")

GRAPHS = {
    "composed": [sys.executable, "-m", "flexhinge_bringup.bringup"],
    "multiprocess": [sys.executable, "-m", "flexhinge_bringup.bringup", "--mode", "multiprocess"],
    "plant_alone": [
        sys.executable,
        "-m",
        "flexhinge_plant.plant_node",
        "--ros-args",
        "--params-file",
        str(ROOT / "flexhinge_bringup" / "config" / "rig.yaml"),
    ],
}


def _env() -> dict[str, str]:
    return dict(
        os.environ, PYTHONPATH=os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")])
    )


class Running:
    """A graph process started in its own session, its output (stdout and stderr) collected."""

    def __init__(self, command: list[str]) -> None:
        self.proc = subprocess.Popen(
            command,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
            env=_env(),
            start_new_session=True,
            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
        )
        self.lines: list[str] = []
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        for line in self.proc.stdout:
            self.lines.append(line.rstrip("\n"))

    def wait_for(self, text: str, count: int = 1, timeout_s: float = 60.0) -> None:
        deadline = time.monotonic() + timeout_s
        while sum(text in line for line in self.lines) < count:
            assert self.proc.poll() is None, self.lines[-10:]
            assert time.monotonic() < deadline, f"no {text!r} in {self.lines[-10:]}"
            time.sleep(0.05)

    def stop(self, sig: int, timeout_s: float = 10.0) -> tuple[int, float]:
        started = time.monotonic()
        if sig == signal.SIGINT:
            os.killpg(self.proc.pid, sig)  # as Ctrl-C in a terminal: the whole process group
        else:
            self.proc.send_signal(sig)
        try:
            code = self.proc.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            os.killpg(self.proc.pid, signal.SIGKILL)
            self.proc.wait()
            pytest.fail(f"not stopped within {timeout_s:g} s of {signal.Signals(sig).name}")
        self._reader.join(timeout=5)
        return code, time.monotonic() - started


def assert_silent(lines: list[str]) -> None:
    """No FATAL, ERROR, Exception, Traceback or "Failed to publish" in a process's output."""
    noisy = [line for line in lines if any(word in line for word in NOISE)]
    assert not noisy, "\n".join(noisy[:10])


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
@pytest.mark.parametrize("graph", list(GRAPHS))
def test_stopping_a_running_lockstep_graph_is_silent(graph, sig):
    for attempt in range(REPEATS):
        running = Running(GRAPHS[graph])
        # the plant's start-up line: the loop runs (composed: the holders and dampers answer)
        running.wait_for("plant '")
        time.sleep(1.5)  # a running loop: callbacks in flight when the signal comes
        code, took_s = running.stop(sig)
        assert code == 0, (attempt, running.lines[-10:])
        assert_silent(running.lines)
        print(f"{graph} {signal.Signals(sig).name} #{attempt}: stopped in {took_s:.2f} s")
