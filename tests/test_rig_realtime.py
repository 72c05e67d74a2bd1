"""Real-time mode: the plant paces itself on the wall clock and reports its timing.

These tests check behaviour that does not depend on meeting deadlines (CI machines are shared);
deadline-miss figures are measured by benchmarks/loop_rate.py.
"""

from __future__ import annotations

import math
import time

import numpy as np
import pytest
from flexhinge_msgs.msg import LoopStatistics
from rig_harness import ComposedRig

from msg_schemas import topics


@pytest.mark.parametrize("pacing", ["sleep", "spin"])
def test_realtime_plant_paces_holds_and_counts_missing_commands(pacing):
    overrides = [
        f"plant:realtime_pacing:={pacing}",
        "time_mode:=realtime",
        "plant:time_mode:=realtime",
        "nominal_holder:time_mode:=realtime",
        "shaker_holder:time_mode:=realtime",
        "damper_a:time_mode:=realtime",
        "plant:required_commands:=torque,force,v1a,v2a",
        "plant:statistics_period_s:=0.25",
        "nominal_holder:deflection_deg:=2.8",
        "plant:max_steps:=0",
    ]
    # damper B is left out: its channel is required, so every step counts a late command
    created = time.monotonic()  # before the plant: its schedule starts later than this
    with ComposedRig(
        overrides, nodes=("plant", "nominal_holder", "shaker_holder", "damper_a")
    ) as rig:
        stats: list[LoopStatistics] = []
        rig.recorder.create_subscription(
            LoopStatistics, topics.LOOP_STATISTICS.name, stats.append, topics.STATUS
        )
        assert rig.plant.mode == "realtime"
        rig.spin_in_background()
        # the pacing thread runs from the plant's construction: one behind its schedule then
        # catches up in a burst, so the window starts once it has run for a while
        time.sleep(0.5)
        start_wall, start_step = time.monotonic(), rig.plant.step
        time.sleep(4.0)
        rig.stop_background()
        elapsed = time.monotonic() - start_wall
        steps = rig.plant.step - start_step
        total = rig.plant.step
        since_created = time.monotonic() - created
    # paced by the wall clock: never ahead of its schedule, and not stalled.  A window may hold
    # more than 2000 * elapsed steps: the pacing catches up (up to 100 periods) on a backlog it
    # had at the window's start, so "never ahead" is checked over the whole run
    assert total <= 2000 * since_created + 1
    assert 0.2 * 2000 * elapsed < steps
    assert stats and all(s.mode == "realtime" for s in stats)
    last = stats[-1]
    assert last.late_commands >= steps - 10  # v2a never answered
    assert math.isfinite(last.period_jitter_p99_s) and last.period_mean_s > 0
    assert 0.0 <= last.miss_fraction <= 1.0
    truth = rig.recorder.truth_array()
    theta = np.degrees(truth[truth[:, 0] > truth[-1, 0] - 1000, 2])
    assert abs(theta.mean() - 2.8) < 0.05  # holding, whatever the timing
