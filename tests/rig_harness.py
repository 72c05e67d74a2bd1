"""Test harness: the real rig graph over rclpy, composed in this process, stepped in lockstep.

`ComposedRig` builds the same nodes the bring-up builds (plant, holders, dampers) in one context
under one EventsExecutor, plus a recorder node that decodes every loop message, and an optional
exciter node that answers every sample with an `Excitation` (a lockstep participant, so the run
stays deterministic).  `run_to(step)` lets the plant advance to a step and returns when the
recorder has seen that sample; between runs the executor is idle, so parameter changes made with
`set` land exactly between two samples.
"""

from __future__ import annotations

import threading
from collections.abc import Callable, Sequence

import numpy as np
import rclpy
from flexhinge_msgs.msg import Excitation, SensorSample
from rclpy.context import Context
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.task import Future

from flexhinge_bringup.bringup import NODES, default_params_file, make_nodes
from flexhinge_runtime.node_runtime import make_executor, spin_until_shutdown
from msg_schemas import topics
from msg_schemas.codec import LoopCodec

RECORD_DEPTH = 10_000


class Recorder(Node):
    """Decodes sensor samples, true outputs and commands into lists of tuples."""

    def __init__(self, context: Context, mode: str = "lockstep") -> None:
        super().__init__("test_recorder", context=context)
        qos = topics.LOCKSTEP if mode == "lockstep" else topics.REALTIME
        qos = type(qos)(history=qos.history, depth=RECORD_DEPTH, reliability=qos.reliability)
        self.samples: list[tuple] = []
        self.truth: list[tuple] = []
        self.commands: dict[str, list[tuple]] = {}
        self.waiters: list[tuple[int, Future]] = []
        self.diagnostics: list = []
        self.create_subscription(
            topics.DIAGNOSTICS.message_type(),
            topics.DIAGNOSTICS.name,
            self.diagnostics.append,
            topics.DIAGNOSTICS.qos(),
        )
        codec = LoopCodec(SensorSample)

        def on_truth(data: bytes) -> None:
            row = codec.decode(data)[2:]
            self.truth.append(row)
            for step, future in list(self.waiters):
                if row[0] >= step:
                    future.set_result(row[0])
                    self.waiters.remove((step, future))

        self.create_subscription(SensorSample, topics.TRUTH.name, on_truth, qos, raw=True)
        self.create_subscription(
            SensorSample,
            topics.SENSORS.name,
            lambda data: self.samples.append(codec.decode(data)[2:]),
            qos,
            raw=True,
        )
        for channel, topic in (
            ("torque", topics.TORQUE_COMMAND),
            ("force", topics.FORCE_COMMAND),
            ("v1a", topics.VOLTAGE_COMMAND_A),
            ("v2a", topics.VOLTAGE_COMMAND_B),
            ("excitation", topics.EXCITATION),
            ("applied", topics.APPLIED),
        ):
            rows = self.commands.setdefault(channel, [])
            c = LoopCodec(topic.message_type())
            self.create_subscription(
                topic.message_type(),
                topic.name,
                lambda data, rows=rows, c=c: rows.append(c.decode(data)[2:]),
                qos,
                raw=True,
            )

    def truth_array(self) -> np.ndarray:
        """(n, 6) [step, status, theta, z1, z2, v1b, v2b] ... without duplicates, by step."""
        return _by_step(self.truth)

    def sample_array(self) -> np.ndarray:
        """Sensor samples as an array, one row per step."""
        return _by_step(self.samples)

    def command_array(self, channel: str) -> np.ndarray:
        """Commands of one channel, one row per step: [step, value...]."""
        return _by_step(self.commands[channel])


def _by_step(rows: list[tuple]) -> np.ndarray:
    seen: dict[int, tuple] = {}
    for row in rows:
        seen.setdefault(row[0], row)  # a re-sent sample carries the same values
    return np.array([seen[k] for k in sorted(seen)], dtype=float)


class Exciter(Node):
    """Answers every sample k with the excitation ``signal(k) -> (torque, force, v1a, v2a)``."""

    def __init__(self, context: Context, signal: Callable[[int], Sequence[float]]) -> None:
        super().__init__("test_exciter", context=context)
        self.signal = signal
        sensors = LoopCodec(SensorSample)
        out = LoopCodec(Excitation)
        pub = self.create_publisher(Excitation, topics.EXCITATION.name, topics.EXCITATION.qos())

        def answer(data: bytes) -> None:
            sec, nanosec, step, *_ = sensors.decode(data)
            pub.publish(out.encode(sec, nanosec, step, *self.signal(step)))

        self.create_subscription(
            SensorSample, topics.SENSORS.name, answer, topics.SENSORS.qos(), raw=True
        )


class ComposedRig:
    """The rig graph in this process.

    Parameters
    ----------
    overrides : sequence of str
        ``node:name:=value`` or ``name:=value`` parameter overrides (``-p``) on top of the
        shipped params file.
    nodes : sequence of str
        Which rig nodes to build (default all five).
    excitation : callable, optional
        If given, an exciter node joins the lockstep loop (the plant waits for it too).
    """

    def __init__(
        self,
        overrides: Sequence[str] = (),
        nodes: Sequence[str] = tuple(NODES),
        excitation: Callable[[int], Sequence[float]] | None = None,
    ) -> None:
        self.context = Context()
        args = ["rig_test", "--ros-args", "--params-file", str(default_params_file())]
        required = [
            c
            for c, n in (
                ("torque", "nominal_holder"),
                ("force", "shaker_holder"),
                ("v1a", "damper_a"),
                ("v2a", "damper_b"),
            )
            if n in nodes
        ]
        if excitation is not None:
            required.append("excitation")
        args += ["-p", f"plant:required_commands:={','.join(required) or 'excitation'}"]
        args += ["-p", "plant:max_steps:=1"]
        for item in overrides:
            args += ["-p", item]
        rclpy.init(args=args, context=self.context)
        mode = "realtime" if any("time_mode:=realtime" in o for o in overrides) else "lockstep"
        self.recorder = Recorder(self.context, mode)
        extra: list[Node] = [self.recorder]
        if excitation is not None:
            extra.append(Exciter(self.context, excitation))
        self.nodes = {n.get_name(): n for n in extra + make_nodes(self.context, list(nodes))}
        self.plant = self.nodes.get("plant")
        self.executor = make_executor("events", self.context)
        for node in self.nodes.values():
            self.executor.add_node(node)
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.sample_rate_hz = self.plant.settings.rig.sample_rate_hz if self.plant else 2000.0

    def __enter__(self) -> ComposedRig:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def node(self, name: str) -> Node:
        """A node of the graph by name."""
        return self.nodes[name]

    def set(self, node: str, **values) -> None:
        """Set parameters of a node atomically (between two samples); raise if rejected."""
        params = [Parameter(k, value=v) for k, v in values.items()]
        result = self.nodes[node].set_parameters_atomically(params)
        if not result.successful:
            raise ValueError(result.reason)

    def run_to(self, step: int, timeout_s: float = 120.0) -> None:
        """Let the plant step up to ``step`` (inclusive) and wait until it got there."""
        future = Future()
        self.recorder.waiters.append((step, future))
        self.set("plant", max_steps=step)
        self.executor.spin_until_future_complete(future, timeout_sec=timeout_s)
        if not future.done():
            raise TimeoutError(f"plant at step {self.plant.step}, wanted {step}")

    def run_for(self, seconds: float) -> None:
        """Advance by ``seconds`` of rig time."""
        self.run_to(self.plant.step + round(seconds * self.sample_rate_hz))

    def spin_in_background(self) -> threading.Thread:
        """Spin the executor in a thread (for tests that talk to the graph over services)."""
        self._thread = threading.Thread(
            target=spin_until_shutdown,
            args=(self.executor, self.context, self._stop),
            daemon=True,
        )
        self._thread.start()
        return self._thread

    def stop_background(self) -> None:
        """Stop a background spin (between two callbacks) and wait for it."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=10)
            self._thread = None

    def close(self) -> None:
        """Tear the graph down (the executor stops before the context goes)."""
        self.stop_background()
        for node in self.nodes.values():
            if hasattr(node, "close"):
                node.close()  # e.g. the real-time plant thread, before its publishers go
        self.executor.shutdown(timeout_sec=5.0)
        rclpy.try_shutdown(context=self.context)
        for node in self.nodes.values():
            node.destroy_node()
