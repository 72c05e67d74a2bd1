"""A loop node that misses samples still steps its controller once per rig sample.

In real-time mode a busy node receives only the newest sample (keep-last 1).  Its filters are
designed for the rig's sample rate, so the node steps them over the missed samples with the last
input it saw.  Checked over rclpy on a real damper node: fed every second sample, it answers the
same commands as a damper fed every sample with each odd sample holding the even one before it.
"""

from __future__ import annotations

import math

from flexhinge_msgs.msg import SensorSample, VoltageCommand
from rclpy.context import Context
from rclpy.node import Node
from rclpy.task import Future

from flexhinge_bringup.rig_session import RigSession
from msg_schemas import topics
from msg_schemas.codec import LoopCodec

SAMPLE_RATE_HZ = 2000.0
STEPS = 400
THETA_RAD = math.radians(2.8)


def _sensor_v(step: int) -> float:
    """A 30 Hz piezo sensor voltage near the first leafspring mode (V)."""
    return 0.5 * math.sin(2 * math.pi * 30.0 * step / SAMPLE_RATE_HZ)


class Feeder(Node):
    """Publishes chosen sensor samples one at a time and waits for each v1a answer."""

    def __init__(self, context: Context) -> None:
        super().__init__("catch_up_feeder", context=context)
        self.sensors = LoopCodec(SensorSample)
        self.commands_codec = LoopCodec(VoltageCommand)
        self.answers: dict[int, float] = {}
        self.waiting: tuple[int, Future] | None = None
        self.pub = self.create_publisher(SensorSample, topics.SENSORS.name, topics.LOCKSTEP)
        self.create_subscription(
            VoltageCommand,
            topics.VOLTAGE_COMMAND_A.name,
            self._on_command,
            topics.LOCKSTEP,
            raw=True,
        )

    def _on_command(self, data: bytes) -> None:
        _, _, step, volts = self.commands_codec.decode(data)
        self.answers[step] = volts
        if self.waiting is not None and self.waiting[0] == step:
            self.waiting[1].set_result(step)

    def send(self, step: int, sensor_v: float) -> Future:
        self.waiting = (step, Future())
        msg = SensorSample()
        msg.step, msg.theta_rad, msg.v1b_v = step, THETA_RAD, sensor_v
        self.pub.publish(msg)
        return self.waiting[1]


def _damper_answers(samples: list[tuple[int, float]]) -> tuple[dict[int, float], int]:
    """Feed ``(step, sensor_v)`` samples to a real PPF damper_a; its commands and missed count."""
    feeder: list[Feeder] = []

    def extra(context: Context) -> list[Node]:
        feeder.append(Feeder(context))
        return feeder

    ros_args = [
        "-p",
        "damper_a:law:=ppf",
        "-p",
        "damper_a:gm:=48.2",
        "-p",
        "damper_a:omega_par_hz:=74.0",
    ]
    with RigSession(ros_args, nodes=("damper_a",), extra=extra, program="catch_up_test") as rig:
        for step, sensor_v in samples:
            for _ in range(50):  # re-send until the damper (after discovery) answers
                future = feeder[0].send(step, sensor_v)
                rig.executor.spin_until_future_complete(future, timeout_sec=0.2)
                if future.done():
                    break
            assert future.done(), f"damper_a did not answer sample {step}"
        missed = rig.node("damper_a").missed_samples
        return dict(feeder[0].answers), missed


def test_a_damper_fed_every_second_sample_steps_over_the_missed_ones():
    every = [(k, _sensor_v(k - k % 2)) for k in range(STEPS)]  # odd samples hold the even ones
    second = [(k, _sensor_v(k)) for k in range(0, STEPS, 2)]
    full, missed_full = _damper_answers(every)
    sparse, missed_sparse = _damper_answers(second)
    assert (missed_full, missed_sparse) == (0, STEPS // 2 - 1)
    assert max(abs(v) for v in full.values()) > 0.1  # the damper did act
    for step, volts in sparse.items():
        assert math.isclose(volts, full[step], rel_tol=1e-12, abs_tol=1e-12), step
