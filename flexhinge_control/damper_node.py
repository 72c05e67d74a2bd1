"""Damper node: the PPF / RFC / off law on one leafspring (A: V1b -> V1a, B: V2b -> V2a).

One node per leafspring, each with its own parameters, so the two leafsprings can be damped
differently.  Parameters (law, gain, damping, frequency, ...) are declared once in
`flexhinge_control.damper_params`; changes are validated as a whole and applied bumplessly
between two samples.  With ``schedule:=table.json`` the damper follows the measured stage angle
(``omega_par_hz`` and ``gm`` from the table, see `flexhinge_control.schedule`).  Start with
``flexhinge-damper-a`` / ``flexhinge-damper-b`` here, or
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
from flexhinge_control.schedule import ScheduledDamper, ScheduledSettings, validate_scheduled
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
        self.scheduled: ScheduledDamper | None = None
        self.generation = 0
        self._last_theta_rad = 0.0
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

    @property
    def damper(self) -> Damper | None:
        """The running damper core."""
        return None if self.scheduled is None else self.scheduled.damper

    def validate_settings(self, values: dict[str, Any], sample_rate_hz: float):
        """Validate a complete damper parameter set, its schedule at the last measured angle
        included (see `flexhinge_control.schedule.validate_scheduled`)."""
        return validate_scheduled(values, sample_rate_hz, self._last_theta_rad)

    def apply_settings(self, settings: ScheduledSettings) -> None:
        """Switch to new settings bumplessly."""
        if self.scheduled is None:
            self.scheduled = ScheduledDamper(settings)
        else:
            self.scheduled.configure(settings)
        self.generation += 1

    def compute(self, signals) -> float:
        """Actuator voltage for this sample."""
        self._last_sensor_v = signals[self._sensor_index]
        self._last_theta_rad = signals[0]
        return self.scheduled.step(self._last_sensor_v, self._last_theta_rad)

    def on_fault(self) -> None:
        """Plant fault: forget the filter state, so that it restarts from rest."""
        self.scheduled.reset()

    def publish_state(self, step: int, sec: int, nanosec: int) -> None:
        """Publish law, parameters and last in/out voltages on the damper's state topic."""
        s = self.scheduled.settings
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
