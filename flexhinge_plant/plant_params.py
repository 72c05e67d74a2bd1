"""The one declaration of the plant node's parameters.

The sampled-data settings (sample rate, delay, sensor resolutions and noise, actuator limits) are
the fields of `flexhinge_plant.sampled_rig.RigSettings`, declared here from its own limit table so
the ranges exist once; `RigSettings` validates them.  The rest configures the node: model, time
mode, the lockstep protocol, the watchdog and the fault trip.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

from flexhinge_plant.lockstep import CHANNELS
from flexhinge_plant.sampled_rig import RIG_SETTING_LIMITS, RigSettings, RigSettingsError
from flexhinge_runtime.params import ParameterError, ParamSpec, spec_table

_RIG_DEFAULTS = RigSettings()


def _rig_spec(field: dataclasses.Field) -> ParamSpec:
    lo, hi, lo_in, hi_in, unit, kind = RIG_SETTING_LIMITS[field.name]
    doc = _RIG_DESCRIPTIONS.get(field.name, field.name.replace("_", " "))
    return ParamSpec(
        field.name,
        kind,
        getattr(_RIG_DEFAULTS, field.name),
        unit,
        doc,
        low=lo,
        high=hi,
        low_open=not lo_in,
        high_open=not hi_in,
    )


_RIG_DESCRIPTIONS = {
    "sample_rate_hz": "sample rate of the rig",
    "computation_delay_samples": "samples from a sensor sample to its command being applied",
    "seed": "seed of the measurement noise (lockstep runs are bit-for-bit repeatable per seed)",
    "theta_resolution_rad": "angle encoder resolution (0 = no quantisation)",
    "theta_noise_rad": "white noise on the angle",
    "z1_resolution_m": "end-effector z resolution",
    "z1_noise_m": "white noise on z1",
    "z2_resolution_m": "shaker encoder resolution (RLS LM13: 1 um)",
    "z2_noise_m": "white noise on z2",
    "piezo_adc_bits": "piezo sensor ADC resolution",
    "piezo_adc_range_v": "piezo sensor ADC range (+/-)",
    "piezo_noise_v": "white noise on V1b, V2b",
    "torque_limit_nm": "|M| limit of the nominal-stage motor",
    "force_limit_n": "|F| limit of the shaker voice coil (AVM30-15: 4.63 N continuous)",
    "piezo_min_v": "lowest piezo actuator voltage (M5628-P1: -500 V)",
    "piezo_max_v": "highest piezo actuator voltage (M5628-P1: +1500 V)",
    "angle_grid_deg": "grid of the cached discretisations along the deflection",
}

RIG_FIELDS = tuple(f.name for f in dataclasses.fields(RigSettings))

PLANT_SPECS: dict[str, ParamSpec] = spec_table(
    (
        ParamSpec(
            "model",
            str,
            "model",
            "",
            "plant model: 'model' (thesis simulation), 'rig' (thesis measurements), or a "
            ".toml calibration / .npz / .mat matrices file",
        ),
        ParamSpec(
            "time_mode",
            str,
            "lockstep",
            "",
            "lockstep: a step advances when its commands are in (deterministic); realtime: "
            "paced on the wall clock, late commands are held and counted",
            choices=("lockstep", "realtime"),
        ),
        ParamSpec(
            "realtime_pacing",
            str,
            "sleep",
            "",
            "realtime: how the plant waits for the next period; sleep: the core idles (on VMs "
            "whose idle cores wake slowly, ~1 % of 2 kHz periods start late); spin: the pacing "
            "thread never sleeps (one core at 100 %, the GIL released at every turn)",
            choices=("sleep", "spin"),
        ),
        *(_rig_spec(f) for f in dataclasses.fields(RigSettings)),
        ParamSpec(
            "required_commands",
            str,
            "torque,force,v1a,v2a",
            "",
            "comma-separated command channels the plant waits for in lockstep, of: "
            + ", ".join(CHANNELS),
        ),
        ParamSpec(
            "command_timeout_s",
            float,
            1.0,
            "s",
            "watchdog: a required command silent this long (wall clock) is declared lost and "
            "its actuator zeroed",
            low=0.001,
            high=3600.0,
        ),
        ParamSpec(
            "resend_after_s",
            float,
            0.25,
            "s",
            "lockstep: re-send the current sample if an answer is this late (discovery races)",
            low=0.001,
            high=60.0,
        ),
        ParamSpec(
            "clock_publish_every",
            int,
            1,
            "steps",
            "publish /clock every this many steps",
            low=1,
            high=100_000,
        ),
        ParamSpec("publish_truth", bool, True, "", "also publish the exact outputs on /rig/truth"),
        ParamSpec(
            "publish_applied",
            bool,
            True,
            "",
            "also publish the applied actuator values on /rig/applied",
        ),
        ParamSpec(
            "statistics_period_s",
            float,
            1.0,
            "s",
            "wall-clock period of loop statistics and diagnostics",
            low=0.05,
            high=3600.0,
        ),
        ParamSpec(
            "theta_trip_deg",
            float,
            12.0,
            "deg",
            "trip the plant beyond this |angle|",
            low=0.1,
            high=90.0,
        ),
        ParamSpec(
            "z1_trip_m",
            float,
            2e-3,
            "m",
            "trip the plant beyond this |z1|",
            low=1e-9,
            high=1.0,
        ),
        ParamSpec(
            "z2_trip_m",
            float,
            7.5e-3,
            "m",
            "trip the plant beyond this |z2| (the AVM30-15 has a 15 mm stroke)",
            low=1e-9,
            high=1.0,
        ),
        ParamSpec(
            "piezo_trip_v",
            float,
            100.0,
            "V",
            "trip the plant beyond this |V1b|, |V2b| (true)",
            low=1e-6,
            high=1e4,
        ),
        ParamSpec(
            "saturation_trip_s",
            float,
            0.05,
            "s",
            "trip when an actuator is saturated, or a piezo sensor ADC over range, in a quarter "
            "or more of the samples of a window this long (an unstable loop ends in a limit "
            "cycle against the limits, not in infinity); 0 disables",
            low=0.0,
            high=60.0,
        ),
        ParamSpec(
            "max_steps",
            int,
            0,
            "steps",
            "stop stepping after this many steps (0 = no limit)",
            low=0,
            high=2**62,
        ),
        ParamSpec("paused", bool, False, "", "hold the loop (lockstep) / the clock (realtime)"),
    )
)
PLANT_READ_ONLY = ("model", "time_mode", *RIG_FIELDS)


@dataclass(frozen=True)
class TripLimits:
    """Limits beyond which the plant trips into its fault state (true values, SI)."""

    theta_rad: float
    z1_m: float
    z2_m: float
    piezo_v: float
    saturation_window: int  # samples; 0 = no saturation trip


@dataclass(frozen=True)
class PlantSettings:
    """A validated plant node configuration."""

    model: str
    time_mode: str
    realtime_pacing: str
    rig: RigSettings
    required_commands: tuple[str, ...]
    command_timeout_s: float
    resend_after_s: float
    clock_publish_every: int
    publish_truth: bool
    publish_applied: bool
    statistics_period_s: float
    trip: TripLimits
    max_steps: int
    paused: bool


def validate(values: dict[str, Any]) -> PlantSettings:
    """Validate a complete plant parameter set.

    Parameters
    ----------
    values : dict
        Every name of `PLANT_SPECS`.

    Returns
    -------
    PlantSettings

    Raises
    ------
    ParameterError
        Naming the parameter and its allowed range.
    """
    v = {name: spec.check(values[name]) for name, spec in PLANT_SPECS.items()}
    try:
        rig = RigSettings(**{name: v[name] for name in RIG_FIELDS})
    except RigSettingsError as err:
        raise ParameterError(err.field, str(err).removeprefix("RigSettings.")) from None
    channels = tuple(c.strip() for c in v["required_commands"].split(",") if c.strip())
    unknown = [c for c in channels if c not in CHANNELS]
    if unknown or len(set(channels)) != len(channels):
        raise ParameterError(
            "required_commands",
            f"required_commands must be distinct names of {', '.join(CHANNELS)} separated by "
            f"commas, got {v['required_commands']!r}",
        )
    return PlantSettings(
        model=v["model"],
        time_mode=v["time_mode"],
        realtime_pacing=v["realtime_pacing"],
        rig=rig,
        required_commands=channels,
        command_timeout_s=v["command_timeout_s"],
        resend_after_s=v["resend_after_s"],
        clock_publish_every=v["clock_publish_every"],
        publish_truth=v["publish_truth"],
        publish_applied=v["publish_applied"],
        statistics_period_s=v["statistics_period_s"],
        trip=TripLimits(
            math.radians(v["theta_trip_deg"]),
            v["z1_trip_m"],
            v["z2_trip_m"],
            v["piezo_trip_v"],
            round(v["saturation_trip_s"] * rig.sample_rate_hz),
        ),
        max_steps=v["max_steps"],
        paused=v["paused"],
    )
