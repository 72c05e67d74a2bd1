"""The one declaration of the stage-holder parameters (nominal stage and shaker).

A holder is a PID designed by loop shaping from the plant model at start-up and whenever a design
parameter changes (`flexhinge_control.pid.design_pid`: integrator, lead centred on the crossover,
second-order roll-off, gain set for the exact crossover).  Users change the setpoint live; the
design parameters may be changed live too (the new controller takes over bumplessly).
"""

from __future__ import annotations

from dataclasses import dataclass

from flexhinge_runtime.params import ParamSpec, spec_table

# Thesis: the holders were designed for 5 Hz (nominal stage) and 15 Hz (shaker) crossover.
# Limits: the shaker's AVM30-15 voice coil gives 4.63 N continuous (thesis appendix A) and has a
# 15 mm stroke; the nominal stage's limit is the plant's torque limit (flexhinge_plant.sampled_rig).


def _design_specs(crossover_hz: float, limit: float, limit_unit: str) -> tuple[ParamSpec, ...]:
    return (
        ParamSpec(
            "calibration",
            str,
            "model",
            "",
            "plant model the PID is designed on: model, rig, or a .toml / .npz / .mat file",
        ),
        ParamSpec(
            "crossover_hz",
            float,
            crossover_hz,
            "Hz",
            "loop-shaping target crossover frequency",
            low=0.1,
            high=200.0,
        ),
        ParamSpec(
            "phase_margin_deg",
            float,
            35.0,
            "deg",
            "phase margin the lead is sized for",
            low=10.0,
            high=70.0,
        ),
        ParamSpec(
            "output_limit",
            float,
            limit,
            limit_unit,
            "symmetric command limit (actuator saturation)",
            low=0.0,
            low_open=True,
        ),
        ParamSpec(
            "setpoint_filter_ratio",
            float,
            0.5,
            "",
            "setpoint prefilter corner as a fraction of the crossover (no kick on a step)",
            low=0.05,
            high=2.0,
        ),
    )


NOMINAL_HOLDER_SPECS: dict[str, ParamSpec] = spec_table(
    (
        ParamSpec(
            "deflection_deg",
            float,
            0.0,
            "deg",
            "nominal-stage angle setpoint",
            low=-10.0,
            high=10.0,
            note="the setpoint must also lie inside the calibration's deflection range",
        ),
        *_design_specs(5.0, 2.0, "N m"),
    )
)
SHAKER_HOLDER_SPECS: dict[str, ParamSpec] = spec_table(
    (
        ParamSpec(
            "position_m",
            float,
            0.0,
            "m",
            "shaker-mass position setpoint (z2)",
            low=-7.5e-3,
            high=7.5e-3,
            note="the AVM30-15 voice coil has a 15 mm stroke",
        ),
        *_design_specs(15.0, 4.63, "N"),
    )
)


@dataclass(frozen=True)
class HolderDesignRequest:
    """The design inputs of a holder (what triggers a re-design when it changes)."""

    calibration: str
    crossover_hz: float
    phase_margin_deg: float
    output_limit: float
    setpoint_filter_ratio: float
