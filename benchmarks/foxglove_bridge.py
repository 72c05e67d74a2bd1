"""What a Foxglove viewer costs the lockstep loop, run on demand.

One composed graph (``flexhinge-bringup``, lockstep, EventsExecutor) and one bridge
(``flexhinge-foxglove`` with ``max_rate_hz:=0``, i.e. every message forwarded) run for the whole
benchmark.  Windows alternate: without a viewer, then with one WebSocket client subscribed to
every advertised topic at full rate (it receives and counts every frame).  The loop rate of each
window comes from the plant's own ``/rig/loop_statistics`` (cumulative steps), read by a listener
that subscribes to nothing else.  The figure is the ratio of the medians, with a viewer over
without, of ``--repeat`` window pairs (alternating cancels slow drifts of a shared machine).

Usage::

    source tools/env.sh
    python benchmarks/foxglove_bridge.py                  # ~2 min: 5 pairs of 8 s windows
    python benchmarks/foxglove_bridge.py --repeat 3 --seconds 5

The last line is ``key=value`` figures; the goal is ``rate_ratio_with_client >= 0.8``.
"""

from __future__ import annotations

import argparse
import asyncio
import os
import re
import signal
import statistics
import subprocess
import sys
import threading
import time
from pathlib import Path

from loop_rate import Listener

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "tests"))  # the protocol client of the tests (websockets)

from helpers.foxglove_client import FoxgloveClient  # noqa: E402


class Viewer:
    """A client in its own thread and event loop, subscribed to every topic while attached."""

    def __init__(self, port: int) -> None:
        self.port = port
        self.frames = 0
        self._attached = threading.Event()
        self._detach = threading.Event()
        self._done = threading.Event()
        self._thread = threading.Thread(target=lambda: asyncio.run(self._run()), daemon=True)
        self._thread.start()
        if not self._attached.wait(60):
            raise RuntimeError("the viewer could not subscribe")

    async def _run(self) -> None:
        client = await FoxgloveClient.connect(self.port)
        try:
            await asyncio.sleep(1.0)  # the advertisements of the whole graph
            for topic in sorted(client.channels):
                await client.subscribe(topic)
            self._attached.set()
            while not self._detach.is_set():
                await asyncio.sleep(0.1)
            self.frames = sum(len(m) for m in client.messages.values())
        finally:
            await client.close()
            self._done.set()

    def close(self) -> int:
        """Detach; the frames received."""
        self._detach.set()
        self._done.wait(30)
        self._thread.join(timeout=30)
        return self.frames


def steps_per_s(listener: Listener, seconds: float) -> float:
    """Loop rate over the next ``seconds`` (from the plant's cumulative step count)."""
    start = len(listener.run.messages)
    time.sleep(seconds)
    window = listener.run.messages[start:]
    if len(window) < 2:
        raise RuntimeError("too few loop statistics: the loop did not run")
    (t0, m0), (t1, m1) = window[0], window[-1]
    return (m1.steps - m0.steps) / (t1 - t0)


def start(cmd: list[str]) -> subprocess.Popen:
    return subprocess.Popen(
        cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, start_new_session=True
    )


def stop(proc: subprocess.Popen) -> None:
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(timeout=30)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()


def bridge_port(proc: subprocess.Popen, timeout_s: float = 60.0) -> int:
    deadline = time.monotonic() + timeout_s
    for line in proc.stdout:
        found = re.search(r"ws://127\.0\.0\.1:(\d+)", line)
        if found:
            threading.Thread(target=proc.stdout.read, daemon=True).start()  # drain the rest
            return int(found.group(1))
        if time.monotonic() > deadline:
            break
    raise RuntimeError("the bridge did not start")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--repeat", type=int, default=5, help="window pairs")
    parser.add_argument("--seconds", type=float, default=8.0, help="length of one window")
    args = parser.parse_args(argv)
    listener = Listener()
    graph = start(
        [
            sys.executable,
            "-m",
            "flexhinge_bringup.bringup",
            "--ros-args",
            "-p",
            "plant:statistics_period_s:=0.5",
        ]
    )
    threading.Thread(target=graph.stdout.read, daemon=True).start()
    bridge = start(
        [
            sys.executable,
            "-m",
            "flexhinge_foxglove.bridge_node",
            "--ros-args",
            "-p",
            "port:=0",
            "-p",
            "max_rate_hz:=0.0",
        ]
    )
    try:
        port = bridge_port(bridge)
        deadline = time.monotonic() + 120
        while not listener.run.messages:
            if graph.poll() is not None or time.monotonic() > deadline:
                raise RuntimeError("the graph did not start")
            time.sleep(0.1)
        time.sleep(3.0)  # warm-up
        without, with_viewer, forwarded = [], [], []
        for _ in range(args.repeat):
            without.append(steps_per_s(listener, args.seconds))
            viewer = Viewer(port)
            time.sleep(1.0)  # subscriptions matched
            rate = steps_per_s(listener, args.seconds)
            frames = viewer.close()
            with_viewer.append(rate)
            forwarded.append(frames / (args.seconds + 1.0))
            print(
                f"without viewer {without[-1]:8.0f} steps/s   with viewer {rate:8.0f} steps/s"
                f"   ({frames} frames to the viewer)",
                flush=True,
            )
    finally:
        stop(bridge)
        stop(graph)
        listener.close()
    base, loaded = statistics.median(without), statistics.median(with_viewer)
    print(
        f"steps_per_s_without_client={base:.0f} steps_per_s_with_client={loaded:.0f} "
        f"frames_per_s_to_client={statistics.median(forwarded):.0f} "
        f"rate_ratio_with_client={loaded / base:.2f}"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
