"""Stage-holder nodes: PID loops that hold the nominal stage's angle and the shaker's position.

The PID is designed by loop shaping on the plant model (`flexhinge_control.pid.design_pid`) for
the crossover of the thesis (5 Hz nominal stage, 15 Hz shaker), accounting for the loop's
computation delay and ZOH.  The setpoint (``deflection_deg`` / ``position_m``) changes live; a
step of the setpoint goes through the controller's prefilter, so the stage moves smoothly.

Start with ``flexhinge-nominal-holder`` / ``flexhinge-shaker-holder`` here, or
``ros2 run flexhinge_control nominal_holder`` / ``shaker_holder`` on a ROS install.
"""

from __future__ import annotations

import math
import sys
from dataclasses import dataclass
from functools import lru_cache
from typing import Any

from rclpy.context import Context

from flexhinge_control import pid_params
from flexhinge_control.holder_params import (
    NOMINAL_HOLDER_SPECS,
    SHAKER_HOLDER_SPECS,
    HolderDesignRequest,
)
from flexhinge_control.loop_node import LoopControllerNode
from flexhinge_control.pid import PidController, PidDesign, design_pid
from flexhinge_runtime.node_runtime import spin_nodes
from flexhinge_runtime.params import ParameterError
from msg_schemas import topics

COMPUTATION_DELAY_SAMPLES = 1  # the rig's default: command of sample k applied from k + 1


@lru_cache(maxsize=8)
def _model(calibration: str):
    from flexhinge_plant.plant_model import load_model

    return load_model(calibration)


@dataclass(frozen=True)
class HolderSettings:
    """A validated holder configuration: the setpoint (SI) and the designed PID."""

    setpoint: float
    request: HolderDesignRequest
    design: PidDesign
    pid: pid_params.PidSettings


class HolderNode(LoopControllerNode):
    """A PID stage holder.

    Parameters
    ----------
    node_name : str
        ``nominal_holder`` or ``shaker_holder``.
    context : rclpy.context.Context, optional
        Context (composed graphs share one).
    """

    #: per holder: parameter table, setpoint name, setpoint -> SI, (output, input) of the
    #: plant loop, index of the measurement in (theta, z1, z2, v1b, v2b), command topic
    KINDS = {
        "nominal_holder": (
            NOMINAL_HOLDER_SPECS,
            "deflection_deg",
            math.radians,
            ("theta", "M"),
            0,
            topics.TORQUE_COMMAND,
        ),
        "shaker_holder": (
            SHAKER_HOLDER_SPECS,
            "position_m",
            float,
            ("z2", "F"),
            2,
            topics.FORCE_COMMAND,
        ),
    }

    def __init__(self, node_name: str, context: Context | None = None) -> None:
        specs, self._setpoint_name, self._to_si, self._loop, self._index, topic = self.KINDS[
            node_name
        ]
        self.pid: PidController | None = None
        self.settings: HolderSettings | None = None
        super().__init__(
            node_name, topic, tuple(specs.values()), read_only=("calibration",), context=context
        )
        d = self.settings.design
        self.get_logger().info(
            f"PID designed on '{self.settings.request.calibration}' for "
            f"{self._loop[1]} -> {self._loop[0]}: crossover {d.crossover_hz:.2f} Hz, "
            f"phase margin {d.phase_margin_deg:.1f} deg, gain margin {d.gain_margin_db:.1f} dB, "
            f"1/Ms {d.modulus_margin:.2f}"
        )

    def validate_settings(self, values: dict[str, Any], sample_rate_hz: float) -> HolderSettings:
        """Check the setpoint and (re-)design the PID when a design input changed."""
        specs = self.KINDS[self.get_name()][0]
        values = {name: specs[name].check(value) for name, value in values.items()}
        request = HolderDesignRequest(
            values["calibration"],
            values["crossover_hz"],
            values["phase_margin_deg"],
            values["output_limit"],
            values["setpoint_filter_ratio"],
        )
        try:
            model = _model(request.calibration)
        except (OSError, ValueError) as err:
            raise ParameterError("calibration", f"calibration: {err}") from None
        setpoint = values[self._setpoint_name]
        if self._setpoint_name == "deflection_deg":
            lo, hi = model.deflection_range_deg
            if not lo <= setpoint <= hi:
                raise ParameterError(
                    "deflection_deg",
                    f"deflection_deg must be in [{lo:g}, {hi:g}] (the range of calibration "
                    f"'{request.calibration}'), got {setpoint:g}",
                )
        if self.settings is not None and self.settings.request == request:
            return HolderSettings(
                self._to_si(setpoint), request, self.settings.design, self.settings.pid
            )
        design = self._design(model, request, sample_rate_hz, setpoint)
        pid = pid_params.validate(
            design.to_params(
                setpoint_filter_ratio=request.setpoint_filter_ratio,
                output_min=-request.output_limit,
                output_max=request.output_limit,
            ),
            sample_rate_hz,
        )
        return HolderSettings(self._to_si(setpoint), request, design, pid)

    def _design(
        self, model, request: HolderDesignRequest, sample_rate_hz: float, setpoint: float
    ) -> PidDesign:
        deflection = setpoint if self._setpoint_name == "deflection_deg" else 0.0
        output, input_ = self._loop
        plant = model.state_space(deflection)[output, input_]
        nyquist = sample_rate_hz / 2
        if request.crossover_hz * 6 >= nyquist:
            raise ParameterError(
                "crossover_hz",
                f"crossover_hz must be below {nyquist / 6:g} Hz at {sample_rate_hz:g} Hz "
                f"sampling (its roll-off sits at 6x the crossover), got {request.crossover_hz:g}",
            )
        # Delay of the sampled loop: computation delay plus half a sample of ZOH.
        delay_s = (COMPUTATION_DELAY_SAMPLES + 0.5) / sample_rate_hz
        design = design_pid(
            plant,
            request.crossover_hz,
            phase_margin_deg=request.phase_margin_deg,
            delay_s=delay_s,
        )
        if not design.closed_loop_stable:
            raise ParameterError(
                "crossover_hz",
                f"no stable PID for crossover_hz={request.crossover_hz:g} and "
                f"phase_margin_deg={request.phase_margin_deg:g} on '{request.calibration}'",
            )
        return design

    def apply_settings(self, settings: HolderSettings) -> None:
        """Take the new setpoint; switch the PID bumplessly if it was re-designed."""
        if self.pid is None:
            self.pid = PidController(settings.pid)
        elif settings.pid is not self.settings.pid:
            self.pid.configure(settings.pid)
        self.settings = settings

    def compute(self, signals) -> float:
        """The PID command for this sample."""
        return self.pid.step(self.settings.setpoint, signals[self._index])

    def on_fault(self) -> None:
        """Plant fault: restart from rest (no integrator wind-up while the actuator is off)."""
        self.pid.reset()


def main_nominal(args: list[str] | None = None) -> int:
    """Entry point: nominal-stage holder."""
    return spin_nodes(lambda context: [HolderNode("nominal_holder", context)], args)


def main_shaker(args: list[str] | None = None) -> int:
    """Entry point: shaker holder."""
    return spin_nodes(lambda context: [HolderNode("shaker_holder", context)], args)


if __name__ == "__main__":
    sys.exit(main_nominal())
