"""Lockstep bookkeeping: when a step may advance, and the watchdog."""

from __future__ import annotations

import pytest

from flexhinge_plant.lockstep import GateEvent, LockstepGate
from flexhinge_plant.plant_node import _off_step


def test_a_step_advances_only_when_every_required_channel_answered_it():
    gate = LockstepGate(("torque", "v1a"), timeout_s=1.0)
    gate.open_step(5, now_s=0.0)
    assert not gate.ready() and gate.waiting_for() == ["torque", "v1a"]
    gate.record("torque", 4, 9.0)  # stale: ignored
    gate.record("torque", 5, 1.5)
    assert not gate.ready()
    gate.record("v1a", 5, -2.0)
    assert gate.ready() and gate.value("torque") == 1.5 and gate.value("v1a") == -2.0
    gate.open_step(6, now_s=0.001)
    assert not gate.ready()


def test_the_watchdog_zeroes_an_armed_silent_channel_and_readmits_it():
    gate = LockstepGate(("torque", "v1a"), timeout_s=0.5)
    gate.open_step(0, now_s=0.0)
    assert gate.expire(10.0) == []  # never heard: the graph is still coming up, keep waiting
    gate.record("torque", 0, 1.0)
    gate.record("v1a", 0, 3.0)
    gate.open_step(1, now_s=10.0)
    gate.record("torque", 1, 1.0)
    assert gate.expire(10.4) == []
    events = gate.expire(10.6)
    assert [(e.channel, e.lost, e.step) for e in events] == [("v1a", True, 1)]
    assert gate.ready() and gate.value("v1a") == 0.0  # zeroed, and the loop goes on
    gate.open_step(2, now_s=10.6)
    gate.record("torque", 2, 1.0)
    back = gate.record("v1a", 2, 4.0)
    assert back is not None and not back.lost and gate.value("v1a") == 4.0


def test_a_lost_channel_says_what_it_sent_for_other_steps():
    """A channel that answers, but for the wrong step (a backlog), is told apart from a silent
    one: the event counts its off-step answers and names the last stamp."""
    gate = LockstepGate(("torque", "v1a"), timeout_s=0.5)
    gate.open_step(0, now_s=0.0)
    gate.record("torque", 0, 1.0)
    gate.record("v1a", 0, 1.0)
    gate.open_step(1, now_s=1.0)
    gate.record("torque", 1, 1.0)
    for stale in (0, 0, 0):
        gate.record("v1a", stale, 2.0)
    [event] = gate.expire(1.6)
    assert (event.channel, event.off_step) == ("v1a", (3, 0))
    gate.open_step(2, now_s=1.6)  # a new step forgets them
    assert gate.off_step == {}
    # the plant's diagnostic names them, and says nothing for a channel that sent nothing
    assert _off_step(event) == " (3 answers for other steps meanwhile, the last for step 0)"
    assert _off_step(GateEvent("v1a", True, 2, 0.6)) == ""


def test_a_stall_of_the_plant_itself_is_nobodys_silence():
    """Commands queued while the plant was starved are read after its watchdog check: the
    stretch between two checks far apart does not count towards a channel's timeout."""
    gate = LockstepGate(("torque", "force"), timeout_s=1.0, stall_after_s=0.25)
    gate.open_step(0, now_s=0.0)
    gate.record("torque", 0, 1.0)
    gate.record("force", 0, 2.0)
    gate.open_step(1, now_s=0.0)
    gate.record("torque", 1, 1.0)
    checks = [0.02 * i for i in range(1, 26)]  # force silent for 0.5 s, checked every 20 ms
    assert all(gate.expire(t) == [] for t in checks)
    assert gate.expire(1.7) == []  # the plant slept 1.2 s: 0.5 s of silence counted so far
    assert all(gate.expire(1.7 + 0.02 * i) == [] for i in range(1, 25))  # 0.98 s counted
    (event,) = gate.expire(1.7 + 0.02 * 26)  # 1.02 s of the plant's own running time
    assert (event.channel, event.lost, event.step) == ("force", True, 1)
    # without stall detection the same sequence declares force lost right after the stall
    plain = LockstepGate(("torque", "force"), timeout_s=1.0)
    plain.open_step(0, 0.0)
    plain.record("force", 0, 2.0)
    plain.open_step(1, 0.0)
    assert all(plain.expire(t) == [] for t in checks)
    assert [e.channel for e in plain.expire(1.7)] == ["force"]


def test_bad_gate_settings_are_rejected_by_name():
    with pytest.raises(ValueError, match="required_commands"):
        LockstepGate(("torque", "thrust"), timeout_s=1.0)
    with pytest.raises(ValueError, match="command_timeout_s"):
        LockstepGate(("torque",), timeout_s=0.0)


def test_a_channel_no_longer_required_is_forgotten_lost_armed_and_value():
    gate = LockstepGate(("torque", "excitation"), timeout_s=1.0)
    gate.open_step(0, 0.0)
    gate.record("torque", 0, 0.5)
    gate.record("excitation", 0, (1.0, 0.0, 0.0, 0.0))
    gate.open_step(1, 10.0)
    gate.record("torque", 1, 0.5)
    (event,) = gate.expire(11.5)  # the excitation's participant went silent
    assert (event.channel, event.lost) == ("excitation", True)
    assert gate.lost == {"excitation"}
    gate.require(("torque",))
    assert gate.lost == set() and "excitation" not in gate.armed
    assert gate.value("excitation", None) is None
    # required again (the next run): waited for without a timeout until it answers once
    gate.require(("torque", "excitation"))
    gate.open_step(2, 20.0)
    gate.record("torque", 2, 0.5)
    assert gate.expire(100.0) == [] and not gate.ready()
    gate.record("excitation", 2, (0.0, 0.0, 0.0, 0.0))
    assert gate.ready()


def test_an_answer_given_before_a_channel_is_required_does_not_start_its_watchdog():
    """An identification answering before it joins must not be timed from its join on: its first
    answer after joining may wait in a reader behind a sample the transport dropped."""
    gate = LockstepGate(("torque",), timeout_s=1.0)
    gate.open_step(0, 0.0)
    gate.record("excitation", 0, (0.0, 0.0, 0.0, 0.0))  # not required: nobody waits for it
    gate.record("torque", 0, 0.5)
    assert "excitation" not in gate.armed
    gate.require(("torque", "excitation"))
    gate.open_step(1, 1.0)
    gate.record("torque", 1, 0.5)
    assert gate.expire(100.0) == [] and gate.waiting_for() == ["excitation"]
    gate.record("excitation", 1, (0.0, 0.0, 0.0, 0.0))
    assert gate.ready() and "excitation" in gate.armed


def test_a_joining_participant_has_the_join_timeout_of_running_time_for_its_first_answer():
    gate = LockstepGate(("torque",), timeout_s=1.0, stall_after_s=0.25, join_timeout_s=5.0)
    gate.open_step(0, 0.0)
    gate.record("torque", 0, 0.5)
    gate.require(("torque", "recorder"))
    gate.open_step(1, 0.0)
    gate.record("torque", 1, 0.5)
    checks = [0.02 * i for i in range(1, 150)]  # 2.96 s of running time after the first
    assert all(gate.expire(t) == [] for t in checks)  # far past the command timeout
    assert gate.expire(10.0) == []  # the plant itself stalled 7 s: not counted
    more = [10.0 + 0.02 * i for i in range(1, 101)]  # 2 s more: 4.96 s in all
    assert all(gate.expire(t) == [] for t in more)
    (event,) = gate.expire(12.1)
    assert (event.channel, event.lost, event.step) == ("recorder", True, 1)
    assert abs(event.silent_s - 5.06) < 1e-9
    assert gate.ready()  # the loop goes on; the plant drops the participant


def test_a_command_channel_not_yet_heard_is_waited_for_without_the_join_timeout():
    """Only participants time out on joining: a controller that has not answered yet is a graph
    still coming up."""
    gate = LockstepGate(("torque", "v1a"), timeout_s=1.0, join_timeout_s=5.0)
    gate.open_step(0, 0.0)
    gate.record("torque", 0, 0.5)
    assert all(gate.expire(0.5 * i) == [] for i in range(1, 100))
    assert gate.waiting_for() == ["v1a"]
