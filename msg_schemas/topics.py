"""Topics of the emulated rig: name, message type and QoS, defined once.

Nodes, the recorder, replay and the tests all take topic names and QoS from here, so a bag always
carries the same QoS metadata as the live graph.

Two QoS families are used:

- ``LOCKSTEP``: reliable, keep-last with a deep history.  In lockstep mode a lost sample or command
  would stall the loop, so nothing may be dropped.
- ``REALTIME``: best-effort, keep-last 1.  In real-time mode only the newest sample matters; a late
  command is held by the plant and counted, never queued.

Messages are imported lazily (`message_type`) so that this module can be read without a built
interface package, e.g. by the bag tools.
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass
from typing import Any

from rclpy.qos import (
    DurabilityPolicy,
    HistoryPolicy,
    QoSProfile,
    ReliabilityPolicy,
)

LOCKSTEP_DEPTH = 1000  # recorders in other processes may lag by up to this many samples

LOCKSTEP = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=LOCKSTEP_DEPTH,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
)
#: what a participant that paces the lockstep takes its samples with (the identification): best
#: effort.  The plant re-sends a sample whose answer is late, so a lost sample costs time, never a
#: step; a reliable reader, in contrast, holds every later sample behind one it missed until the
#: writer's history has moved past it.  A reader that joins a free-running plant and misses a
#: sample just as the plant stops to wait for it would wait until the plant writes about
#: ``LOCKSTEP_DEPTH`` more samples, which it does not while it waits: measured as an 8 s stall
#: and a dropped identification in 4 of 13 end-to-end experiments, with a 50 ms writer heartbeat
#: as with Fast DDS's 3 s.
PACING = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=LOCKSTEP_DEPTH,
    reliability=ReliabilityPolicy.BEST_EFFORT,
    durability=DurabilityPolicy.VOLATILE,
)
REALTIME = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=1,
    reliability=ReliabilityPolicy.BEST_EFFORT,
    durability=DurabilityPolicy.VOLATILE,
)
# Slow status topics (diagnostics, damper state, loop statistics): reliable, shallow.
STATUS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=10,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
)
# /clock as rclpy's time source subscribes to it.
CLOCK = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=1,
    reliability=ReliabilityPolicy.BEST_EFFORT,
    durability=DurabilityPolicy.VOLATILE,
)


@dataclass(frozen=True)
class Topic:
    """A topic of the rig.

    Attributes
    ----------
    name : str
        Absolute topic name.
    type_name : str
        ROS type name ``pkg/msg/Type``.
    kind : str
        ``"loop"`` (sensor samples, commands: QoS depends on the time mode) or ``"status"``.
    description : str
        What the topic carries.
    """

    name: str
    type_name: str
    kind: str
    description: str

    def qos(self, mode: str = "lockstep") -> QoSProfile:
        """QoS profile for the time mode (``"lockstep"`` or ``"realtime"``)."""
        if self.name == CLOCK_TOPIC.name:
            return CLOCK
        if self.kind == "status":
            return STATUS
        if mode == "lockstep":
            return LOCKSTEP
        if mode == "realtime":
            return REALTIME
        raise ValueError(f"time mode must be 'lockstep' or 'realtime', got {mode!r}")

    def message_type(self) -> Any:
        """The Python message class of this topic."""
        return message_class(self.type_name)


def message_class(type_name: str) -> Any:
    """Import the Python class of a ROS message type ``pkg/msg/Type``.

    Parameters
    ----------
    type_name : str
        ROS type name, e.g. ``"flexhinge_msgs/msg/SensorSample"``.

    Returns
    -------
    type
        The generated message class.
    """
    package, _, name = type_name.partition("/msg/")
    if not package or not name:
        raise ValueError(f"message type must look like 'pkg/msg/Type', got {type_name!r}")
    return getattr(importlib.import_module(f"{package}.msg"), name)


CLOCK_TOPIC = Topic("/clock", "rosgraph_msgs/msg/Clock", "loop", "simulation time (lockstep)")
SENSORS = Topic(
    "/rig/sensors",
    "flexhinge_msgs/msg/SensorSample",
    "loop",
    "sampled, quantised, noisy sensors: theta, z1, z2, V1b, V2b",
)
TRUTH = Topic(
    "/rig/truth",
    "flexhinge_msgs/msg/SensorSample",
    "loop",
    "the plant's exact outputs at the same instants (no noise, no quantisation)",
)
TORQUE_COMMAND = Topic(
    "/rig/command/torque",
    "flexhinge_msgs/msg/TorqueCommand",
    "loop",
    "M: nominal-stage holder -> plant",
)
FORCE_COMMAND = Topic(
    "/rig/command/force", "flexhinge_msgs/msg/ForceCommand", "loop", "F: shaker holder -> plant"
)
VOLTAGE_COMMAND_A = Topic(
    "/rig/command/v1a", "flexhinge_msgs/msg/VoltageCommand", "loop", "V1a: damper A -> plant"
)
VOLTAGE_COMMAND_B = Topic(
    "/rig/command/v2a", "flexhinge_msgs/msg/VoltageCommand", "loop", "V2a: damper B -> plant"
)
APPLIED = Topic(
    "/rig/applied",
    "flexhinge_msgs/msg/ActuatorSample",
    "loop",
    "actuator values applied over each step (after delay, excitation and saturation)",
)
EXCITATION = Topic(
    "/rig/excitation",
    "flexhinge_msgs/msg/Excitation",
    "loop",
    "additive identification excitation on M, F, V1a, V2a",
)
DAMPER_STATE_A = Topic(
    "/damper_a/state", "flexhinge_msgs/msg/DamperState", "status", "damper A law and state"
)
DAMPER_STATE_B = Topic(
    "/damper_b/state", "flexhinge_msgs/msg/DamperState", "status", "damper B law and state"
)
LOOP_STATISTICS = Topic(
    "/rig/loop_statistics",
    "flexhinge_msgs/msg/LoopStatistics",
    "status",
    "plant loop timing: rate, jitter, overruns, late commands",
)
DIAGNOSTICS = Topic(
    "/diagnostics",
    "diagnostic_msgs/msg/DiagnosticArray",
    "status",
    "faults (plant trip, watchdog) and node health",
)

#: A recorder in another process that joins the lockstep (``flexhinge-bag record``) answers every
#: sensor sample it has written with its step here; the plant waits for it as for a command
#: (channel ``recorder``), so the recording cannot fall behind.  Not a rig topic: not recorded.
RECORDER_ACK = Topic(
    "/rig/recorder_ack", "std_msgs/msg/UInt64", "loop", "step of the last sample a recorder wrote"
)

ALL_TOPICS: tuple[Topic, ...] = (
    CLOCK_TOPIC,
    SENSORS,
    TRUTH,
    APPLIED,
    TORQUE_COMMAND,
    FORCE_COMMAND,
    VOLTAGE_COMMAND_A,
    VOLTAGE_COMMAND_B,
    EXCITATION,
    DAMPER_STATE_A,
    DAMPER_STATE_B,
    LOOP_STATISTICS,
    DIAGNOSTICS,
)


def topic_by_name(name: str) -> Topic:
    """Look a topic up by its name; raises KeyError naming the known topics."""
    for topic in ALL_TOPICS:
        if topic.name == name:
            return topic
    known = ", ".join(t.name for t in ALL_TOPICS)
    raise KeyError(f"unknown topic {name!r}; the rig's topics are: {known}")
