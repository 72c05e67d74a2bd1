"""Test harness: the real rig graph over rclpy, composed in this process, stepped in lockstep.

`ComposedRig` is the experiment's `flexhinge_bringup.rig_session.RigSession` (the bring-up's
nodes in one context under one EventsExecutor) plus a recorder node that decodes every loop
message, and an optional exciter node that answers every sample with an `Excitation` (a lockstep
participant, so the run stays deterministic).  `run_to(step)` lets the plant advance to a step
and returns when the recorder has seen that sample; between runs the executor is idle, so
parameter changes made with `set` land exactly between two samples.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np
from flexhinge_msgs.msg import Excitation, SensorSample
from rclpy.context import Context
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.task import Future

from flexhinge_bringup.bringup import NODES
from flexhinge_bringup.rig_session import RigSession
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


class ComposedRig(RigSession):
    """The rig graph in this process (`RigSession`) with the tests' recorder, held at step 1.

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
        args = ["-p", f"plant:required_commands:={','.join(required) or 'excitation'}"]
        args += ["-p", "plant:max_steps:=1"]
        for item in overrides:
            args += ["-p", item]
        mode = "realtime" if any("time_mode:=realtime" in o for o in overrides) else "lockstep"

        def test_nodes(context: Context) -> list[Node]:
            self.recorder = Recorder(context, mode)
            made: list[Node] = [self.recorder]
            if excitation is not None:
                made.append(Exciter(context, excitation))
            return made

        super().__init__(args, nodes=nodes, extra=test_nodes, program="rig_test")
        self.sample_rate_hz = self.plant.settings.rig.sample_rate_hz if self.plant else 2000.0

    def __enter__(self) -> ComposedRig:
        return self

    def set(self, node: str, **values) -> None:
        """Set parameters of a node atomically (between two samples); raise if rejected."""
        params = [Parameter(k, value=v) for k, v in values.items()]
        result = self.call_in_loop(lambda: self.nodes[node].set_parameters_atomically(params))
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
