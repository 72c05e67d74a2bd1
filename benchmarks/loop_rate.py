"""Loop-rate benchmark of the rig graph (plant + 2 holders + 2 dampers), run on demand.

Lockstep: steps per second, composed (one process, one EventsExecutor) and multi-process (one
process per node, EventsExecutor each), against the straightforward baseline measured in the same
run: one process per node, each driven by a plain ``SingleThreadedExecutor.spin_once`` loop.
Real time: deadline-miss fraction and p99 period jitter at 1 kHz and 2 kHz, composed and
multi-process, plus composed 2 kHz with ``realtime_pacing:=spin``; against a bare Python sleep
loop at 2 kHz in this process (no ROS at all), the floor this machine sets for any of them.
Each lockstep figure is the median of ``--repeat`` runs (the spread is printed).

Figures come from the plant's own ``/rig/loop_statistics`` (cumulative step count, overruns,
windowed jitter), read by a listener that subscribes to nothing else, so the measurement adds
no load to the loop.

Usage::

    source tools/env.sh
    python benchmarks/loop_rate.py                    # ~4 min: lockstep 10 s each, RT 30 s each
    python benchmarks/loop_rate.py --seconds 5 --realtime-seconds 10
    python benchmarks/loop_rate.py --fifo             # real-time runs under chrt -f 50 (root)

The last line is ``key=value`` figures.
"""

from __future__ import annotations

import argparse
import os
import random
import shutil
import signal
import statistics
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field

import rclpy
from flexhinge_msgs.msg import LoopStatistics
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor

from flexhinge_runtime.node_runtime import spin_until_shutdown
from msg_schemas import topics


@dataclass
class Run:
    """Statistics messages of one run, with their arrival times."""

    messages: list[tuple[float, LoopStatistics]] = field(default_factory=list)

    def rate(self, warmup_s: float) -> float:
        """Steps per wall-clock second after the warm-up."""
        t_first = self.messages[0][0]
        kept = [(t, m) for t, m in self.messages if t - t_first >= warmup_s]
        if len(kept) < 2:
            raise RuntimeError("too few statistics messages: the loop did not run")
        (t0, m0), (t1, m1) = kept[0], kept[-1]
        return (m1.steps - m0.steps) / (t1 - t0)

    def realtime(self, warmup_s: float) -> tuple[float, float, float]:
        """(miss fraction, median window p99 jitter, worst window p99 jitter) after warm-up."""
        t_first = self.messages[0][0]
        kept = [m for t, m in self.messages if t - t_first >= warmup_s]
        if len(kept) < 2:
            raise RuntimeError("too few statistics messages: the loop did not run")
        steps = kept[-1].steps - kept[0].steps
        misses = kept[-1].overruns - kept[0].overruns
        jitter = [m.period_jitter_p99_s for m in kept[1:]]
        return misses / max(steps, 1), statistics.median(jitter), max(jitter)


class Listener:
    """Collects /rig/loop_statistics in its own context and thread."""

    def __init__(self) -> None:
        self.context = Context()
        rclpy.init(context=self.context)
        self.node = rclpy.create_node("loop_rate_listener", context=self.context)
        self.run = Run()
        self.node.create_subscription(
            LoopStatistics,
            topics.LOOP_STATISTICS.name,
            lambda m: self.run.messages.append((time.monotonic(), m)),
            topics.STATUS,
        )
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self._stop = threading.Event()
        self.thread = threading.Thread(
            target=spin_until_shutdown, args=(self.executor, self.context, self._stop), daemon=True
        )
        self.thread.start()

    def close(self) -> None:
        self._stop.set()
        self.thread.join(timeout=5)
        self.executor.shutdown(timeout_sec=5)
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)


def measure(
    mode: str,
    executor: str,
    seconds: float,
    extra: list[str],
    fifo: bool = False,
    warmup_s: float = 3.0,
) -> Run:
    """Run the graph for warm-up + ``seconds`` and return its statistics."""
    executor, *flags = executor.split()
    cmd = [
        sys.executable,
        "-m",
        "flexhinge_bringup.bringup",
        "--mode",
        mode,
        "--executor",
        executor,
        *flags,
        "--ros-args",
        "-p",
        "plant:statistics_period_s:=0.5",
        *extra,
    ]
    if fifo and shutil.which("chrt"):
        cmd = ["chrt", "-f", "50", *cmd]
    listener = Listener()
    proc = subprocess.Popen(
        cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, start_new_session=True
    )
    try:
        deadline = time.monotonic() + 120
        while not listener.run.messages:
            if proc.poll() is not None or time.monotonic() > deadline:
                raise RuntimeError(f"graph did not start: {proc.stderr.read()[-2000:]}")
            time.sleep(0.1)
        time.sleep(warmup_s + seconds)
    finally:
        proc.send_signal(signal.SIGTERM)
        try:
            proc.wait(timeout=30)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
        listener.close()
    return listener.run


def bare_sleep_loop(rate_hz: float, seconds: float) -> float:
    """Miss fraction of a bare Python loop sleeping to each deadline (no ROS, no work)."""
    period = 1.0 / rate_hz
    n = int(rate_hz * seconds)
    start = time.monotonic()
    misses = 0
    for k in range(n):
        deadline = start + (k + 1) * period
        delay = deadline - time.monotonic()
        if delay > 0:
            time.sleep(delay)
        if time.monotonic() - deadline > period:
            misses += 1
    return misses / n


def main(argv: list[str] | None = None) -> int:
    """Run the benchmark and print the figures."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seconds", type=float, default=10.0, help="lockstep measuring time")
    parser.add_argument("--realtime-seconds", type=float, default=30.0)
    parser.add_argument("--skip-realtime", action="store_true")
    parser.add_argument("--repeat", type=int, default=3, help="lockstep runs per figure (median)")
    parser.add_argument("--fifo", action="store_true", help="real-time runs under chrt -f 50")
    args = parser.parse_args(argv)
    os.environ.setdefault("ROS_DOMAIN_ID", str(random.SystemRandom().randint(101, 200) % 101))
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    warmup = 3.0
    figures: dict[str, float] = {}

    print(f"lockstep, {args.seconds:g} s each after {warmup:g} s warm-up (2 kHz rig, 5 nodes)")
    runs = {
        "baseline_spin_once": ("multiprocess", "spin_once"),
        "baseline_composed_spin_once": ("composed", "spin_once"),
        "multiprocess": ("multiprocess", "events"),
        "composed": ("composed", "events"),
        "composed_busy": ("composed", "events --busy"),
    }
    for key, (mode, executor) in runs.items():
        rates = [
            measure(mode, executor, args.seconds, [], warmup_s=warmup).rate(warmup)
            for _ in range(max(1, args.repeat))
        ]
        rate = statistics.median(rates)
        figures[f"{key}_steps_per_s"] = rate
        print(
            f"  {key:28s} {mode:12s} {executor:9s} {rate:9.0f} steps/s "
            f"(runs: {', '.join(f'{r:.0f}' for r in rates)})"
        )
    base = figures["baseline_spin_once_steps_per_s"]
    figures["composed_vs_baseline"] = figures["composed_steps_per_s"] / base
    figures["multiprocess_vs_baseline"] = figures["multiprocess_steps_per_s"] / base
    print(
        f"  composed / baseline = {figures['composed_vs_baseline']:.1f}x, "
        f"multi-process / baseline = {figures['multiprocess_vs_baseline']:.1f}x"
    )

    if not args.skip_realtime:
        prio = "SCHED_FIFO 50" if args.fifo else "normal priority"
        print(f"real time, {args.realtime_seconds:g} s each, {prio}")
        bare = bare_sleep_loop(2000.0, min(args.realtime_seconds, 10.0))
        figures["bare_sleep_loop_2khz_miss_fraction"] = bare
        print(f"  bare Python sleep loop 2000 Hz (no ROS): misses {100 * bare:6.2f} %")
        cases = [
            ("composed", 1000, "sleep"),
            ("composed", 2000, "sleep"),
            ("composed", 2000, "spin"),
            ("multiprocess", 1000, "sleep"),
            ("multiprocess", 2000, "sleep"),
        ]
        for mode, rate_hz, pacing in cases:
            extra = ["-p", "time_mode:=realtime", "-p", f"sample_rate_hz:={rate_hz:.1f}"]
            extra += ["-p", f"plant:realtime_pacing:={pacing}"]
            run = measure(
                mode, "events", args.realtime_seconds, extra, fifo=args.fifo, warmup_s=warmup
            )
            miss, jitter, worst = run.realtime(warmup)
            tag = f"{mode}_{rate_hz // 1000}khz" + ("_spin" if pacing == "spin" else "")
            figures[f"{tag}_miss_fraction"] = miss
            figures[f"{tag}_p99_jitter_us"] = jitter * 1e6
            print(
                f"  {mode:12s} {rate_hz:5d} Hz, {pacing:5s}: misses {100 * miss:6.2f} %, "
                f"p99 jitter {jitter * 1e6:7.1f} us (worst window {worst * 1e6:.1f} us)"
            )
    print(" ".join(f"{k}={v:.4g}" for k, v in figures.items()))
    return 0


if __name__ == "__main__":
    sys.exit(main())
