"""Plant protection without ROS: the range trip and the saturation window's quarter rule."""

from __future__ import annotations

import math

import numpy as np

from flexhinge_plant.plant_params import TripLimits
from flexhinge_plant.protection import LIMITED, Protection, range_cause

LIMITS = TripLimits(
    theta_rad=math.radians(12.0), z1_m=2e-3, z2_m=7.5e-3, piezo_v=100.0, saturation_window=100
)


def test_outputs_inside_the_limits_do_not_trip_and_each_limit_is_named():
    assert range_cause(np.array([0.1, 1e-3, -7e-3, 99.0, -99.0]), LIMITS, 5) == ""
    cause = range_cause(np.array([0.0, 0.0, 0.0, -100.5, 0.0]), LIMITS, 5)
    assert cause == "|V1b| = 100.5 V beyond the trip limit 100 V"
    cause = range_cause(np.array([math.radians(13.0), 0.0, 0.0, 0.0, 0.0]), LIMITS, 5)
    assert cause == "|theta| = 13 deg beyond the trip limit 12 deg"
    assert range_cause(np.array([0.0, np.nan, 0.0, 0.0, 0.0]), LIMITS, 7) == (
        "non-finite plant output at step 7"
    )


def _run(protection: Protection, pattern: list[bool], channel: int, window: int = 100):
    causes = []
    for step, hit in enumerate(pattern):
        flags = np.zeros(len(LIMITED), dtype=bool)
        flags[channel] = hit
        causes.append(protection.saturation_cause(step, window, hit, lambda f=flags: f))
    return causes


def test_a_channel_limited_in_a_quarter_of_the_window_trips_and_less_does_not():
    v1b_adc = LIMITED.index("V1b ADC")
    below = [k % 5 == 0 for k in range(1000)]  # 20 % of the samples: never trips
    assert not any(_run(Protection(), below, v1b_adc))
    at = [k % 4 == 0 for k in range(1000)]  # 25 %: trips once the window is full of it
    causes = _run(Protection(), at, v1b_adc)
    first = next(k for k, c in enumerate(causes) if c)
    assert first == 96  # the 25th hit (steps 0, 4, ..., 96)
    assert causes[first] == "V1b ADC over range in 25 of the last 100 samples"
    f = _run(Protection(), [True] * 30, LIMITED.index("F"))
    assert f[24] == "F saturated in 25 of the last 100 samples" and not f[23]


def test_clearing_starts_the_count_afresh_and_old_hits_leave_the_window():
    protection = Protection()
    _run(protection, [True] * 20, 0)
    protection.clear()
    assert not any(_run(protection, [True] * 24, 0))
    # hits older than the window are forgotten: 24 hits, 100 clean samples, 24 hits
    protection = Protection()
    assert not any(_run(protection, [True] * 24 + [False] * 100 + [True] * 24, 0))
