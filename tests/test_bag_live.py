"""``flexhinge-bag record`` next to a free-running ``flexhinge-bringup``, as a user runs them.

The composed lockstep graph runs as fast as it can in one process, the recorder in another,
stalled for 3 s on the way (SIGSTOP / SIGCONT: longer than the writers' history of
``topics.LOCKSTEP_DEPTH`` samples lasts).  The plant paces itself to its slowest subscriber, so
the recorder loses nothing; SIGINT / SIGTERM finish the bag within seconds, ``metadata.yaml``
included.  The bag is read with rosbags.
"""

from __future__ import annotations

import os
import re
import signal
import time

import pytest
from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_typestore
from test_bag_record import Child
from test_clean_stop import GRAPHS, Running, assert_silent

from msg_schemas import topics

STEPPED = tuple(
    t.name for t in (topics.SENSORS, topics.TRUTH, topics.TORQUE_COMMAND, topics.VOLTAGE_COMMAND_A)
)


def _steps(bag) -> dict[str, list[int]]:
    out: dict[str, list[int]] = {}
    with AnyReader([bag], default_typestore=get_typestore(Stores.EMPTY)) as reader:
        wanted = [c for c in reader.connections if c.topic in STEPPED]
        for connection, _, data in reader.messages(connections=wanted):
            step = reader.deserialize(data, connection.msgtype).step
            out.setdefault(connection.topic, []).append(int(step))
    return out


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_recording_a_running_lockstep_graph_loses_nothing_and_stops_promptly(tmp_path, sig):
    # a stalled participant is dropped after command_timeout_s: here longer than the stall
    graph = Running([*GRAPHS["composed"], "--ros-args", "-p", "plant:command_timeout_s:=10.0"])
    try:
        graph.wait_for("plant '")
        bag = tmp_path / "live"
        recorder = Child(["record", "-o", str(bag), "--progress", "0.2"], sigint=True)
        deadline = time.monotonic() + 60
        while recorder.recorded() < 1000:
            assert recorder.proc.poll() is None, recorder.lines[-5:]
            assert time.monotonic() < deadline, recorder.lines[-5:]
            time.sleep(0.1)
        time.sleep(2.0)  # recording a graph that runs flat out
        # a recorder that stalls (here: stopped) for longer than the writers' history lasts
        recorder.proc.send_signal(signal.SIGSTOP)
        time.sleep(3.0)
        recorder.proc.send_signal(signal.SIGCONT)
        time.sleep(3.0)
        stopped = time.monotonic()
        if sig == signal.SIGINT:
            os.killpg(recorder.proc.pid, sig)
        else:
            recorder.proc.send_signal(sig)
        code = recorder.finish(timeout_s=10.0)
        took_s = time.monotonic() - stopped
    finally:
        graph.stop(signal.SIGTERM)
    assert code == 0, recorder.lines[-5:]
    assert took_s < 5.0
    assert (bag / "metadata.yaml").is_file()
    assert_silent(recorder.lines)
    steps = _steps(bag)
    assert set(steps) == set(STEPPED), steps.keys()
    for topic, recorded in steps.items():
        unique = sorted(set(recorded))
        missing = (unique[-1] - unique[0] + 1) - len(unique)
        gaps = [(a, b) for a, b in zip(unique, unique[1:], strict=False) if b != a + 1]
        assert missing == 0, (
            f"{topic}: {missing} of {unique[-1] - unique[0] + 1} steps missing, gaps {gaps[:5]} "
            f"in {unique[0]}..{unique[-1]}; {recorder.lines[-5:]}"
        )
    final = [line for line in recorder.lines if str(bag) in line]
    assert final and " 0 dropped" in final[-1], recorder.lines[-3:]
    n = len(set(steps["/rig/sensors"]))
    print(f"{signal.Signals(sig).name}: {n} consecutive samples, stopped in {took_s:.2f} s")


def test_a_recorder_started_before_the_graph_joins_its_lockstep_when_the_plant_appears(tmp_path):
    """Started with no plant (or one not yet discovered on a loaded host), the recorder records
    alongside, then joins: from then on a stall loses nothing."""
    bag = tmp_path / "early"
    recorder = Child(["record", "-o", str(bag), "--progress", "0.2"], sigint=True)
    graph = None
    try:
        _wait_line(recorder, "found within 3 s: recording what is published", 30.0)
        graph = Running([*GRAPHS["composed"], "--ros-args", "-p", "plant:command_timeout_s:=10.0"])
        _wait_line(recorder, "acknowledging from sample", 60.0)
        time.sleep(2.0)
        recorder.proc.send_signal(signal.SIGSTOP)
        time.sleep(3.0)
        recorder.proc.send_signal(signal.SIGCONT)
        time.sleep(2.0)
        os.killpg(recorder.proc.pid, signal.SIGINT)
        code = recorder.finish(timeout_s=10.0)
    finally:
        if graph is not None:
            graph.stop(signal.SIGTERM)
        if recorder.proc.poll() is None:
            recorder.proc.kill()
    assert code == 0, recorder.lines[-5:]
    assert_silent(recorder.lines)
    (line,) = [line for line in recorder.lines if "acknowledging from sample" in line]
    first = int(re.search(r"from sample (\d+)", line).group(1))
    steps = _steps(bag)
    assert set(steps) == set(STEPPED), steps.keys()
    for topic, recorded in steps.items():
        unique = sorted({s for s in recorded if s >= first})
        gaps = [(a, b) for a, b in zip(unique, unique[1:], strict=False) if b != a + 1]
        assert len(unique) > 1000 and not gaps, (topic, len(unique), gaps[:5])


def _wait_line(child: Child, text: str, timeout_s: float) -> None:
    deadline = time.monotonic() + timeout_s
    while not any(text in line for line in child.lines):
        assert child.proc.poll() is None, child.lines[-5:]
        assert time.monotonic() < deadline, (text, child.lines[-5:])
        time.sleep(0.1)
