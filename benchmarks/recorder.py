"""Recorder throughput against the composed rig graph in lockstep; bag size per minute.

Measured in one run, on this machine, so the ratios compare like with like:

1. baseline: the composed graph (plant, two holders, two dampers; one process, EventsExecutor)
   stepping in lockstep with nobody recording: steps/s, and from it the rate at which the graph
   publishes (messages per step x steps/s);
2. ``flexhinge-bag record`` in its own process while the graph runs at full speed: how many
   messages per second it records, how many it dropped (per loop topic, the recorded steps
   against the steps the plant made), and how long it needed to drain its queues;
3. the recorder composed into the graph's process (as the identification node records): the
   graph's steps/s with it, and drops;
4. the bag writer alone (no ROS): messages/s of this project's MCAP writer against the ``mcap``
   library's writer on the same messages;
5. bag size per minute of rig time and per minute of wall time.

Run on demand (not in the test suite)::

    source tools/env.sh
    python benchmarks/recorder.py [--steps 20000]

The last line holds the figures as ``key=value``.
"""

from __future__ import annotations

import argparse
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import rclpy
from rclpy.context import Context
from rclpy.parameter import Parameter

from flexhinge_bringup.bringup import NODES, default_params_file, make_nodes
from flexhinge_ident.bag_reader import BagReader
from flexhinge_ident.recorder_node import LOOP_TOPICS, RecorderNode, step_of
from flexhinge_runtime.node_runtime import make_executor

ROOT = Path(__file__).resolve().parent.parent


class Graph:
    """The composed rig graph, stepped in lockstep to a target step."""

    def __init__(self, extra_args: list[str] | None = None, with_recorder: bool = False) -> None:
        self.context = Context()
        args = ["bench", "--ros-args", "--params-file", str(default_params_file())]
        args += ["-p", "plant:max_steps:=1", *(extra_args or [])]
        rclpy.init(args=args, context=self.context)
        self.nodes = make_nodes(self.context, list(NODES))
        self.recorder = RecorderNode(self.context) if with_recorder else None
        if self.recorder is not None:
            self.nodes.insert(0, self.recorder)
        self.plant = next(n for n in self.nodes if n.get_name() == "plant")
        self.executor = make_executor("events", self.context)
        for node in self.nodes:
            self.executor.add_node(node)

    def run_to(self, step: int, timeout_s: float = 600.0) -> float:
        """Step the plant to ``step``; returns the wall time it took."""
        self.plant.set_parameters([Parameter("max_steps", value=step)])
        start = time.monotonic()
        while self.plant.step < step:
            self.executor.spin_once(timeout_sec=0.01)
            if time.monotonic() - start > timeout_s:
                raise TimeoutError(f"plant at {self.plant.step}, wanted {step}")
        return time.monotonic() - start

    def spin_for(self, seconds: float) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.executor.spin_once(timeout_sec=0.01)

    def close(self) -> None:
        self.executor.shutdown(timeout_sec=5.0)
        rclpy.try_shutdown(context=self.context)
        for node in self.nodes:
            if hasattr(node, "close"):
                node.close()
            node.destroy_node()


def _bag_figures(bag: Path, first_step: int, last_step: int) -> dict[str, float]:
    """Counts of a recorded bag and the loop messages missing between two plant steps."""
    per_topic: dict[str, set[int]] = {}
    count = 0
    with BagReader(bag) as reader:
        info = reader.info()
        for message in reader.messages():
            count += 1
            if message.topic in LOOP_TOPICS and message.topic != "/clock":
                per_topic.setdefault(message.topic, set()).add(step_of(message.data))
    dropped = 0
    for steps in per_topic.values():
        wanted = set(range(first_step, last_step))  # every loop topic answers every step
        dropped += len(wanted - steps)
    size = sum(p.stat().st_size for p in bag.iterdir())
    return {
        "messages": count,
        "dropped": dropped,
        "size_bytes": size,
        "rig_s": info.duration_ns / 1e9,
        "topics": len(info.topics),
    }


def baseline(steps: int) -> float:
    graph = Graph()
    try:
        graph.run_to(500)  # warm-up (discovery, first model evaluations)
        wall = graph.run_to(500 + steps)
        return steps / wall
    finally:
        graph.close()


def separate_process(steps: int, workdir: Path) -> dict[str, float]:
    bag = workdir / "separate"
    graph = Graph()
    env = dict(
        os.environ, PYTHONPATH=os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")])
    )
    child = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "flexhinge_ident.bag_cli",
            "record",
            "-o",
            str(bag),
            "--progress",
            "0.1",
        ],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
    )
    progress: list[tuple[float, int]] = []  # (wall time, messages) as the recorder reports them

    def read() -> None:
        for line in child.stderr:
            words = line.split("record: ", 1)[-1].split()
            if len(words) > 1 and words[1] == "messages":
                progress.append((time.monotonic(), int(words[0].replace(",", ""))))

    threading.Thread(target=read, daemon=True).start()
    try:
        probe = graph.nodes[0]
        before = probe.count_subscribers("/rig/command/v2a")
        deadline = time.monotonic() + 60
        while probe.count_subscribers("/rig/command/v2a") <= before:
            graph.spin_for(0.05)
            if time.monotonic() > deadline:
                raise TimeoutError("the recorder never subscribed")
        graph.spin_for(1.5)
        first = graph.plant.step + 1
        start = time.monotonic()
        graph_wall = graph.run_to(first + steps)
        # the recorder drains its queues: wait until its count stops growing (status topics
        # still trickle in at ~1 Hz each, so "stopped" is fewer than 10 new messages a second)
        while True:
            graph.spin_for(0.2)
            now = time.monotonic()
            if not progress or now - progress[0][0] < 1.0:
                continue
            recent = [c for t, c in progress if t >= now - 1.0]
            if recent and recent[-1] - recent[0] < 10 and now - start > 1.0:
                last = recent[0]
                break
        at_start = max((c for t, c in progress if t <= start), default=0)
        done_at = next(t for t, c in progress if c >= last)
        drained = done_at - start
        child.send_signal(signal.SIGTERM)
        child.wait(timeout=60)
        figures = _bag_figures(bag, first + 1, first + steps)
        figures.update(graph_wall_s=graph_wall, drain_wall_s=drained, during_run=last - at_start)
        return figures
    finally:
        if child.poll() is None:
            child.kill()
        graph.close()


def in_process(steps: int, workdir: Path) -> dict[str, float]:
    bag = workdir / "inproc"
    graph = Graph(["-p", f"recorder:output:={bag}", "-p", "recorder:progress_period_s:=0.0"], True)
    try:
        graph.run_to(500)
        first = graph.plant.step + 1
        wall = graph.run_to(first + steps)
        graph.spin_for(0.5)
        recorder = graph.recorder.recorder
        live_dropped = recorder.dropped
        graph.recorder.close()
        figures = _bag_figures(bag, first + 1, first + steps)
        figures.update(wall_s=wall, live_dropped=live_dropped)
        return figures
    finally:
        graph.close()


def writers(n: int, workdir: Path) -> tuple[float, float]:
    """Messages/s of this project's bag writer and of the mcap library's writer."""
    from mcap.writer import Writer as LibraryWriter

    from flexhinge_ident.bag_writer import BagWriter
    from flexhinge_ident.metadata import qos_profile

    data = bytes(range(72))
    with BagWriter(workdir / "writer") as writer:
        channel = writer.add_topic(
            "/rig/sensors", "flexhinge_msgs/msg/SensorSample", [qos_profile()]
        )
        start = time.perf_counter()
        for k in range(n):
            writer.write(channel, data, k * 500_000)
        ours = n / (time.perf_counter() - start)
    with open(workdir / "library.mcap", "wb") as f:
        writer = LibraryWriter(f)
        writer.start(profile="ros2", library="bench")
        schema = writer.register_schema("flexhinge_msgs/msg/SensorSample", "ros2msg", b"x")
        channel = writer.register_channel("/rig/sensors", "cdr", schema)
        start = time.perf_counter()
        for k in range(n):
            writer.add_message(channel, k * 500_000, data, k * 500_000)
        writer.finish()
        library = n / (time.perf_counter() - start)
    return ours, library


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--steps", type=int, default=20_000, help="plant steps per scenario")
    args = parser.parse_args(argv)
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    workdir = Path(tempfile.mkdtemp(prefix="flexhinge_bench_"))
    try:
        base_steps_per_s = baseline(args.steps)
        print(f"baseline: composed graph alone, {base_steps_per_s:,.0f} steps/s", flush=True)

        sep = separate_process(args.steps, workdir)
        msgs_per_step = sep["messages"] / args.steps
        graph_steps_per_s = args.steps / sep["graph_wall_s"]
        published_per_s = msgs_per_step * graph_steps_per_s
        recorded_per_s = sep["during_run"] / sep["drain_wall_s"]
        print(
            f"separate process: graph {graph_steps_per_s:,.0f} steps/s publishing "
            f"{published_per_s:,.0f} msg/s ({msgs_per_step:.2f} msg/step on {sep['topics']:.0f} "
            f"topics); recorder got {sep['messages']:,.0f} messages in {sep['drain_wall_s']:.2f} s "
            f"= {recorded_per_s:,.0f} msg/s, dropped {sep['dropped']:.0f}",
            flush=True,
        )

        inp = in_process(args.steps, workdir)
        inproc_steps_per_s = args.steps / inp["wall_s"]
        print(
            f"in process: graph with recorder {inproc_steps_per_s:,.0f} steps/s "
            f"({inproc_steps_per_s / base_steps_per_s:.2f} x baseline), recorded "
            f"{inp['messages'] / inp['wall_s']:,.0f} msg/s, dropped {inp['dropped']:.0f} "
            f"(live gap count {inp['live_dropped']:.0f})",
            flush=True,
        )

        ours, library = writers(200_000, workdir)
        print(
            f"bag writer alone: {ours:,.0f} msg/s; mcap library writer: {library:,.0f} msg/s "
            f"({ours / library:.1f} x)",
            flush=True,
        )
        mb_per_rig_minute = sep["size_bytes"] / 1e6 / max(sep["rig_s"], 1e-9) * 60.0
        mb_per_wall_minute = sep["size_bytes"] / 1e6 / sep["drain_wall_s"] * 60.0
        print(
            f"bag size: {sep['size_bytes'] / 1e6:.2f} MB for {sep['rig_s']:.1f} s of rig time = "
            f"{mb_per_rig_minute:.1f} MB per rig minute ({mb_per_wall_minute:.1f} MB per wall "
            "minute at the recorded pace)",
            flush=True,
        )
        figures = {
            "recorded_msgs_per_s": round(recorded_per_s),
            "published_msgs_per_s": round(published_per_s),
            "dropped": int(sep["dropped"]),
            "recorded_over_published": round(recorded_per_s / published_per_s, 3),
            "baseline_steps_per_s": round(base_steps_per_s),
            "graph_steps_per_s_with_separate_recorder": round(graph_steps_per_s),
            "inproc_steps_per_s": round(inproc_steps_per_s),
            "inproc_over_baseline": round(inproc_steps_per_s / base_steps_per_s, 3),
            "inproc_dropped": int(inp["dropped"]),
            "msgs_per_step": round(msgs_per_step, 2),
            "writer_msgs_per_s": round(ours),
            "mcap_library_writer_msgs_per_s": round(library),
            "bag_mb_per_rig_minute": round(mb_per_rig_minute, 2),
            "bag_mb_per_wall_minute": round(mb_per_wall_minute, 2),
        }
        print(" ".join(f"{k}={v}" for k, v in figures.items()))
        return 0
    finally:
        shutil.rmtree(workdir, ignore_errors=True)


if __name__ == "__main__":
    sys.exit(main())
