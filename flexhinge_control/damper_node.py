"""Damper node: the PPF / RFC / off law on one leafspring (A: V1b -> V1a, B: V2b -> V2a).

One node per leafspring, each with its own parameters, so the two leafsprings can be damped
differently.  Parameters (law, gain, damping, frequency, ...) are declared once in
`flexhinge_control.damper_params`; changes are validated as a whole and applied bumplessly
between two samples.  Start with ``flexhinge-damper-a`` / ``flexhinge-damper-b`` here, or
``ros2 run flexhinge_control damper_a`` on a ROS install.
"""

from __future__ import annotations

import math
import sys
from typing import Any

from flexhinge_msgs.msg import DamperState
from rclpy.context import Context

from flexhinge_control import damper_params
from flexhinge_control.damper import Damper
from flexhinge_control.loop_node import LoopControllerNode
from flexhinge_runtime.node_runtime import spin_nodes
from msg_schemas import topics

LEAFSPRINGS = {
    # leafspring: (sensor index in (theta, z1, z2, v1b, v2b), command topic, state topic)
    "a": (3, topics.VOLTAGE_COMMAND_A, topics.DAMPER_STATE_A),
    "b": (4, topics.VOLTAGE_COMMAND_B, topics.DAMPER_STATE_B),
}


class DamperNode(LoopControllerNode):
    """The damping controller of one leafspring.

    Parameters
    ----------
    leafspring : {"a", "b"}
        Which piezo pair the node closes the loop on.
    context : rclpy.context.Context, optional
        Context (composed graphs share one).
    """

    def __init__(self, leafspring: str, context: Context | None = None) -> None:
        if leafspring not in LEAFSPRINGS:
            raise ValueError(f"leafspring must be one of {sorted(LEAFSPRINGS)}, got {leafspring!r}")
        self.leafspring = leafspring
        self._sensor_index, command_topic, state_topic = LEAFSPRINGS[leafspring]
        self.damper: Damper | None = None
        self.generation = 0
        super().__init__(
            f"damper_{leafspring}",
            command_topic,
            tuple(damper_params.DAMPER_SPECS.values()),
            context=context,
        )
        self._state_publisher = self.create_publisher(
            DamperState, state_topic.name, state_topic.qos()
        )
        self._last_sensor_v = 0.0

    def validate_settings(self, values: dict[str, Any], sample_rate_hz: float):
        """Validate a complete damper parameter set (see `damper_params.validate`)."""
        return damper_params.validate(values, sample_rate_hz)

    def apply_settings(self, settings: damper_params.DamperSettings) -> None:
        """Switch to new settings bumplessly."""
        if self.damper is None:
            self.damper = Damper(settings)
        else:
            self.damper.configure(settings)
        self.generation += 1

    def compute(self, signals) -> float:
        """Actuator voltage for this sample."""
        self._last_sensor_v = signals[self._sensor_index]
        return self.damper.step(self._last_sensor_v)

    def on_fault(self) -> None:
        """Plant fault: forget the filter state, so that it restarts from rest."""
        self.damper.reset()

    def publish_state(self, step: int, sec: int, nanosec: int) -> None:
        """Publish law, parameters and last in/out voltages on the damper's state topic."""
        s = self.damper.settings
        msg = DamperState(
            step=step,
            leafspring=self.leafspring,
            law=s.law,
            gain=s.effective_gain,
            zeta_c=s.zeta_c,
            omega_c_hz=s.effective_omega_c_hz,
            gain_ratio=s.effective_gain / s.gm if s.gm > 0 else math.nan,
            freq_ratio=s.effective_omega_c_hz / s.omega_par_hz if s.omega_par_hz > 0 else math.nan,
            sensor_v=self._last_sensor_v,
            actuator_v=self.damper.last_output_v,
            saturated=self.damper.clipped,
            saturation_count=self.damper.clip_count,
            parameter_generation=self.generation,
        )
        msg.header.stamp.sec, msg.header.stamp.nanosec = sec, nanosec
        self._state_publisher.publish(msg)


def main_a(args: list[str] | None = None) -> int:
    """Entry point: damper of leafspring A."""
    return spin_nodes(lambda context: [DamperNode("a", context)], args)


def main_b(args: list[str] | None = None) -> int:
    """Entry point: damper of leafspring B."""
    return spin_nodes(lambda context: [DamperNode("b", context)], args)


if __name__ == "__main__":
    sys.exit(main_a())
