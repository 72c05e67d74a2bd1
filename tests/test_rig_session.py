"""`RigSession.call_in_loop` while the graph spins in its background thread, over rclpy.

The request runs from a zero-period timer that the executor thread may fire before
``create_timer`` has returned to the caller (seen under load: the request then failed on the
timer it had not yet been handed, and the background spin ended with it).  The host node here
makes that interleaving certain: its ``create_timer`` returns only after the executor has had
time to fire the timer.
"""

from __future__ import annotations

import time

from rclpy.node import Node

from flexhinge_bringup.rig_session import RigSession

FIRE_WAIT_S = 0.5


class SlowTimerHost(Node):
    """A node whose ``create_timer`` returns only ``FIRE_WAIT_S`` after the timer exists."""

    def create_timer(self, *args, **kwargs):
        timer = super().create_timer(*args, **kwargs)
        time.sleep(FIRE_WAIT_S)
        return timer


def test_a_request_fired_before_create_timer_returns_runs_once_and_the_spin_goes_on():
    def extra(context):
        return [SlowTimerHost("slow_timer_host", context=context)]

    with RigSession(nodes=("damper_a",), extra=extra, program="rig_session_test") as rig:
        spin = rig.spin_in_background()
        calls: list[int] = []
        for k in range(3):
            assert rig.call_in_loop(lambda k=k: calls.append(k) or 10 * k, timeout_s=5.0) == 10 * k
        assert calls == [0, 1, 2]  # each request ran exactly once
        assert spin.is_alive()  # and the background spin survived them
        assert rig.call_in_loop(lambda: rig.node("damper_a").get_parameter("law").value) == "off"


def test_the_background_spin_of_a_running_lockstep_graph_stops_when_asked():
    """A lockstep graph never idles; stopping its background spin ends the spin period in
    progress (it used to wait out the 10 s join timeout and return with the spin still on)."""
    with RigSession(["-p", "plant:max_steps:=0"], program="rig_session_test") as rig:
        for _ in range(2):  # and it can be started again
            spin = rig.spin_in_background()
            steps = rig.call_in_loop(lambda: rig.plant.step)
            rig.call_in_loop(lambda: None)  # a round trip: the loop runs meanwhile
            assert rig.call_in_loop(lambda: rig.plant.step) > steps
            rig.stop_background()
            assert not spin.is_alive()
