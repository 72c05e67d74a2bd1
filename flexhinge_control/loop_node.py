"""Base of the nodes that close a loop around the plant: one sensor sample in, one command out.

A loop node subscribes to the plant's sensor samples and answers every sample ``k`` with exactly
one command stamped ``step = k``.  In lockstep mode the plant waits for these answers, so the node
also answers a re-sent sample (same ``k``) with the command it already computed, without stepping
its controller again: a sample or command lost during discovery never stalls or corrupts the loop.

In real-time mode the newest sample is all a node receives (keep-last 1), so a busy node may miss
samples.  Its discrete controller is designed for the rig's sample rate, so it still steps once per
rig sample: the missed samples are stepped with the last input it saw (held, as a real-time target
holds a missed converter read) before the new sample.  Without that, a node that sees every second
sample runs its filters at half their design rate, which moves their poles and can drive the loop
unstable.  At most `MAX_CATCH_UP` samples are caught up (a longer gap is a stall; the plant counts
the late commands either way).

Loop messages travel as raw CDR bytes packed by `msg_schemas.codec` (several times cheaper than
rclpy's generic serialisation, which dominates the loop otherwise).
"""

from __future__ import annotations

from typing import Any

from flexhinge_msgs.msg import SensorSample
from rclpy.context import Context
from rclpy.node import Node

from flexhinge_runtime.node_runtime import raw_publisher
from flexhinge_runtime.params import ParameterError, ParamSpec, spec_table
from flexhinge_runtime.ros_params import ParameterBinding
from msg_schemas import topics
from msg_schemas.codec import LoopCodec

LOOP_SPECS: tuple[ParamSpec, ...] = (
    ParamSpec(
        "sample_rate_hz",
        float,
        2000.0,
        "Hz",
        "sample rate of the rig; must equal the plant's",
        low=1.0,
        high=100_000.0,
    ),
    ParamSpec(
        "time_mode",
        str,
        "lockstep",
        "",
        "lockstep (the plant waits for every command) or realtime (wall-clock paced)",
        choices=("lockstep", "realtime"),
    ),
    ParamSpec(
        "state_publish_every",
        int,
        200,
        "samples",
        "publish the node's state every this many samples",
        low=1,
        high=1_000_000,
    ),
)
LOOP_READ_ONLY = ("sample_rate_hz", "time_mode")
_FAULT = SensorSample.STATUS_FAULT
MAX_CATCH_UP = 100  # samples (50 ms at 2 kHz)


class LoopControllerNode(Node):
    """A node that turns sensor samples into commands for one actuator channel.

    Parameters
    ----------
    node_name : str
        Default node name (``-r __node:=...`` overrides it).
    command_topic : msg_schemas.topics.Topic
        Where the commands go.
    specs : tuple of ParamSpec
        The controller's own parameter declarations (the loop ones are added).
    read_only : tuple of str
        Controller parameters that may only be set at start-up.
    context : rclpy.context.Context, optional
        Context (composed graphs share one).

    Notes
    -----
    Subclasses implement `validate_settings`, `apply_settings`, `compute` and `on_fault`, and may
    override `publish_state`.
    """

    def __init__(
        self,
        node_name: str,
        command_topic: topics.Topic,
        specs: tuple[ParamSpec, ...],
        read_only: tuple[str, ...] = (),
        context: Context | None = None,
    ) -> None:
        super().__init__(node_name, context=context, allow_undeclared_parameters=True)
        self._specs = spec_table(LOOP_SPECS + specs)
        self._own_names = tuple(s.name for s in specs)
        self.params = ParameterBinding(
            self,
            self._specs.values(),
            self._validate_all,
            self._apply_all,
            read_only=LOOP_READ_ONLY + read_only,
        )
        mode = self.params.values["time_mode"]
        self._sensor_codec = LoopCodec(SensorSample)
        self._command_codec = LoopCodec(command_topic.message_type())
        self._publisher = self.create_publisher(
            command_topic.message_type(), command_topic.name, command_topic.qos(mode)
        )
        self._publish_command = raw_publisher(self._publisher)
        self.create_subscription(
            SensorSample, topics.SENSORS.name, self._on_sample, topics.SENSORS.qos(mode), raw=True
        )
        self._last_step = -1
        self._last_signals: list[float] | None = None
        self._last_command = b""
        self._in_fault = False
        self.samples = 0
        self.missed_samples = 0

    # -- parameters --------------------------------------------------------------------------

    @property
    def sample_rate_hz(self) -> float:
        """The rig's sample rate (read-only parameter)."""
        return self.params.values["sample_rate_hz"]

    def _validate_all(self, values: dict[str, Any]) -> Any:
        for name, spec in self._specs.items():
            if name in LOOP_READ_ONLY or name == "state_publish_every":
                values[name] = spec.check(values[name])
        own = {name: values[name] for name in self._own_names}
        return values["state_publish_every"], self.validate_settings(own, values["sample_rate_hz"])

    def _apply_all(self, settings: Any) -> None:
        self._state_every, own = settings
        self.apply_settings(own)

    def validate_settings(self, values: dict[str, Any], sample_rate_hz: float) -> Any:
        """Validate the controller's own parameters (complete set); raise `ParameterError`."""
        raise NotImplementedError

    def apply_settings(self, settings: Any) -> None:
        """Apply validated settings (called between two samples)."""
        raise NotImplementedError

    # -- loop --------------------------------------------------------------------------------

    def compute(self, sample: tuple) -> float:
        """The command for one sample ``(theta_rad, z1_m, z2_m, v1b_v, v2b_v)``."""
        raise NotImplementedError

    def on_fault(self) -> None:
        """The plant reported a fault: reset the controller (its output is zero meanwhile)."""
        raise NotImplementedError

    def publish_state(self, step: int, sec: int, nanosec: int) -> None:
        """Publish the node's state (every ``state_publish_every`` samples)."""

    def _on_sample(self, data: bytes) -> None:
        sec, nanosec, step, status, *signals = self._sensor_codec.decode(data)
        if step == self._last_step:
            self._publish_command(self._last_command)  # the plant re-sent: answer again
            return
        if status & _FAULT:
            if not self._in_fault:
                self._in_fault = True
                self._last_signals = None  # restart from rest, not from a held pre-fault input
                self.on_fault()
            command = 0.0
        else:
            self._in_fault = False
            self._catch_up(step)
            command = self.compute(signals)
            self._last_signals = signals
        self._last_step = step
        self._last_command = command_bytes = self._command_codec.encode(sec, nanosec, step, command)
        self._publish_command(command_bytes)
        self.samples += 1
        if self.samples % self._state_every == 0:
            self.publish_state(step, sec, nanosec)

    def _catch_up(self, step: int) -> None:
        """Step the controller over the samples missed before ``step`` with the held input."""
        missed = step - self._last_step - 1
        if missed <= 0 or self._last_signals is None:
            return
        self.missed_samples += missed
        for _ in range(min(missed, MAX_CATCH_UP)):
            self.compute(self._last_signals)


__all__ = ["LOOP_SPECS", "LoopControllerNode", "ParameterError"]
