"""What a Foxglove viewer costs the lockstep loop, run on demand.

One composed graph (``flexhinge-bringup``, lockstep, EventsExecutor) and one bridge
(``flexhinge-foxglove`` with ``max_rate_hz:=0``, i.e. every message forwarded) run for the whole
benchmark.  Windows alternate: without a viewer, then with one WebSocket client subscribed to
every advertised topic at full rate (it receives and counts every frame).  The loop rate of each
window comes from the plant's own ``/rig/loop_statistics`` (cumulative steps), read by a listener
that subscribes to nothing else.  The viewer only counts what it receives, so the figure is the
bridge's cost (and the cost of delivering every message to one more process), not a decoder's.
The figure is the ratio of the medians, with a viewer over without, of ``--repeat`` rounds
(alternating cancels slow drifts of a shared machine).  Each round also measures a window with a
plain rclpy subscriber to every rig topic instead of the viewer (no bridge involved): what
delivering every message to one more process costs the loop by itself.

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

import rclpy
from loop_rate import Listener
from rclpy.context import Context
from rclpy.experimental import EventsExecutor
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy

from flexhinge_runtime.node_runtime import spin_until_shutdown
from msg_schemas.topics import ALL_TOPICS, message_class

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
        client = await FoxgloveClient.connect(self.port, keep_messages=False)
        try:
            await asyncio.sleep(1.0)  # the advertisements of the whole graph
            for topic in sorted(client.channels):
                await client.subscribe(topic)
            self._attached.set()
            while not self._detach.is_set():
                await asyncio.sleep(0.1)
            self.frames = client.frames
        finally:
            await client.close()
            self._done.set()

    def close(self) -> int:
        """Detach; the frames received."""
        self._detach.set()
        self._done.wait(30)
        self._thread.join(timeout=30)
        return self.frames


class PlainSubscriber:
    """The reference: an rclpy node subscribed raw (best effort) to every topic, counting.

    What delivering every message to one more process costs the loop, bridge or not.
    """

    def __init__(self, names_and_types: list[tuple[str, str]]) -> None:
        self.context = Context()
        rclpy.init(context=self.context)
        self.node = rclpy.create_node("plain_subscriber", context=self.context)
        self.count = 0
        qos = QoSProfile(
            history=HistoryPolicy.KEEP_LAST, depth=100, reliability=ReliabilityPolicy.BEST_EFFORT
        )
        for name, type_name in names_and_types:
            self.node.create_subscription(
                message_class(type_name), name, self._received, qos, raw=True
            )
        self.executor = EventsExecutor(context=self.context)
        self.executor.add_node(self.node)
        self._stop = threading.Event()
        self.thread = threading.Thread(
            target=spin_until_shutdown, args=(self.executor, self.context, self._stop), daemon=True
        )
        self.thread.start()

    def _received(self, data: bytes) -> None:
        self.count += 1

    def close(self) -> int:
        self._stop.set()
        self.thread.join(timeout=5)
        self.executor.shutdown(timeout_sec=5)
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)
        return self.count


def cpu_s(pid: int) -> float:
    """User + system CPU seconds of a process so far (Linux ``/proc``)."""
    fields = Path(f"/proc/{pid}/stat").read_text().rpartition(")")[2].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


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
        without, with_viewer, with_plain, forwarded = [], [], [], []
        rig_topics = [(t.name, t.type_name) for t in ALL_TOPICS]
        for _ in range(args.repeat):
            without.append(steps_per_s(listener, args.seconds))
            viewer = Viewer(port)
            time.sleep(1.0)  # subscriptions matched
            bridge_cpu, own_cpu = cpu_s(bridge.pid), sum(os.times()[:2])
            rate = steps_per_s(listener, args.seconds)
            bridge_cpu, own_cpu = cpu_s(bridge.pid) - bridge_cpu, sum(os.times()[:2]) - own_cpu
            frames = viewer.close()
            with_viewer.append(rate)
            forwarded.append(frames / (args.seconds + 1.0))
            plain = PlainSubscriber(rig_topics)
            time.sleep(1.0)
            with_plain.append(steps_per_s(listener, args.seconds))
            plain.close()
            print(
                f"without viewer {without[-1]:6.0f} steps/s, with viewer {rate:6.0f}, with a "
                f"plain subscriber {with_plain[-1]:6.0f}"
                f"   ({frames} frames to the viewer; CPU while viewed: bridge "
                f"{bridge_cpu / args.seconds:.0%}, viewer {own_cpu / args.seconds:.0%} of a core)",
                flush=True,
            )
    finally:
        stop(bridge)
        stop(graph)
        listener.close()
    base, loaded = statistics.median(without), statistics.median(with_viewer)
    reference = statistics.median(with_plain)
    print(
        f"steps_per_s_without_client={base:.0f} steps_per_s_with_client={loaded:.0f} "
        f"steps_per_s_with_plain_subscriber={reference:.0f} "
        f"frames_per_s_to_client={statistics.median(forwarded):.0f} "
        f"rate_ratio_with_plain_subscriber={reference / base:.2f} "
        f"rate_ratio_with_client={loaded / base:.2f}"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
