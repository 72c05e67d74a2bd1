"""Recording the lockstep rig from another process; stopping it with SIGTERM, SIGINT, SIGKILL.

The rig graph runs in this process (`ComposedRig`, its own subscriber sees every message the
graph publishes); ``flexhinge-bag record`` runs as a child process, as a user would start it.
What the bag holds is compared, step by step and value by value, with what the graph published,
through ``rosbags`` (an independent reader) and the ``mcap`` library.
"""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap.stream_reader import StreamReader
from rig_harness import ComposedRig
from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_typestore

from flexhinge_ident.bag_reader import BagReader
from msg_schemas import topics

ROOT = Path(__file__).resolve().parent.parent
LOOP = [t.name for t in topics.ALL_TOPICS if t.kind == "loop" and t.name != "/clock"]


class Child:
    """A ``flexhinge-bag`` child process whose stderr lines are collected."""

    def __init__(self, args: list[str], sigint: bool = False) -> None:
        env = dict(
            os.environ, PYTHONPATH=os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")])
        )
        extra = {}
        if sigint:
            # A new session and the default SIGINT disposition: Ctrl-C reaches rclpy's handler.
            extra = dict(
                start_new_session=True,
                preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
            )
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "flexhinge_ident.bag_cli", *args],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            env=env,
            **extra,
        )
        self.lines: list[str] = []
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        for line in self.proc.stderr:
            self.lines.append(line.rstrip("\n"))

    def recorded(self) -> int:
        """Messages the recorder reported last."""
        for line in reversed(self.lines):
            match = re.search(r"record: (?:\S+: )?([\d,]+) messages", line)
            if match:
                return int(match.group(1).replace(",", ""))
        return 0

    def wait_stable(self, quiet_s: float = 1.0, timeout_s: float = 60.0) -> int:
        """Wait until the reported count stops growing (the recorder has drained its queues)."""
        deadline = time.monotonic() + timeout_s
        last, since = -1, time.monotonic()
        while time.monotonic() < deadline:
            now = self.recorded()
            if now != last:
                last, since = now, time.monotonic()
            elif now > 0 and time.monotonic() - since > quiet_s:
                return now
            time.sleep(0.05)
        raise TimeoutError(f"recorder count never settled; stderr: {self.lines[-5:]}")

    def finish(self, timeout_s: float = 30.0) -> int:
        code = self.proc.wait(timeout=timeout_s)
        self._reader.join(timeout=5)
        return code

    def kill(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait(timeout=10)


@pytest.fixture
def rig():
    graph = ComposedRig()
    yield graph
    graph.close()


def _start_recorder(rig: ComposedRig, bag: Path, *options: str, sigint: bool = False) -> Child:
    before = {name: rig.recorder.count_subscribers(name) for name in LOOP}
    child = Child(["record", "-o", str(bag), "--progress", "0.2", *options], sigint=sigint)
    deadline = time.monotonic() + 30.0
    while any(rig.recorder.count_subscribers(n) <= before[n] for n in LOOP):
        if child.proc.poll() is not None or time.monotonic() > deadline:
            child.kill()
            pytest.fail(f"the recorder never subscribed: {child.lines[-5:]}")
        rig.executor.spin_once(timeout_sec=0.05)
    time.sleep(1.0)  # matching completes on both sides
    return child


def _published(rig: ComposedRig) -> dict[str, dict[int, tuple]]:
    """What the graph published on the stepped topics, by step (harness subscriber)."""
    end = time.monotonic() + 0.5  # the answers to the last sample are still on their way
    while time.monotonic() < end:
        rig.executor.spin_once(timeout_sec=0.05)
    rec = rig.recorder
    channels = {
        topics.TORQUE_COMMAND.name: "torque",
        topics.FORCE_COMMAND.name: "force",
        topics.VOLTAGE_COMMAND_A.name: "v1a",
        topics.VOLTAGE_COMMAND_B.name: "v2a",
        topics.APPLIED.name: "applied",
    }
    out = {
        topics.SENSORS.name: {int(r[0]): tuple(r[1:]) for r in rec.sample_array()},
        topics.TRUTH.name: {int(r[0]): tuple(r[1:]) for r in rec.truth_array()},
    }
    for name, channel in channels.items():
        out[name] = {int(r[0]): tuple(r[1:]) for r in rec.command_array(channel)}
    return out


_VALUES = {
    "flexhinge_msgs/msg/SensorSample": ("status", "theta_rad", "z1_m", "z2_m", "v1b_v", "v2b_v"),
    "flexhinge_msgs/msg/TorqueCommand": ("torque_nm",),
    "flexhinge_msgs/msg/ForceCommand": ("force_n",),
    "flexhinge_msgs/msg/VoltageCommand": ("voltage_v",),
    "flexhinge_msgs/msg/ActuatorSample": ("torque_nm", "force_n", "v1a_v", "v2a_v", "saturated"),
}


def _read_with_rosbags(path: Path) -> tuple[dict[str, int], dict[str, dict[int, tuple]]]:
    counts: dict[str, int] = {}
    by_step: dict[str, dict[int, tuple]] = {}
    with AnyReader([path], default_typestore=get_typestore(Stores.EMPTY)) as reader:
        for connection in reader.connections:
            counts[connection.topic] = connection.msgcount
        for connection, _, data in reader.messages():
            fields = _VALUES.get(connection.msgtype)
            if fields is None:
                continue
            msg = reader.deserialize(data, connection.msgtype)
            row = tuple(float(getattr(msg, f)) for f in fields)
            by_step.setdefault(connection.topic, {}).setdefault(int(msg.step), row)
    return counts, by_step


def _assert_contiguous_and_equal(by_step, published, last_step: int | None = None) -> None:
    for name, rows in by_step.items():
        steps = sorted(rows)
        assert steps == list(range(steps[0], steps[-1] + 1)), f"{name}: gap in the steps"
        if last_step is not None:
            expected_last = max(published[name])
            assert steps[-1] == expected_last, f"{name}: ends at {steps[-1]}"
        for step in steps:
            assert np.allclose(rows[step], published[name][step], rtol=0, atol=0), (name, step)


def _assert_clock_recorded(bag: Path, first_step: int, last_step: int) -> None:
    """/clock is in the bag: one message per ``clock_publish_every`` (10) steps, in order."""
    with AnyReader([bag], default_typestore=get_typestore(Stores.EMPTY)) as reader:
        clock = [c for c in reader.connections if c.topic == "/clock"]
        assert clock, "no /clock connection in the bag"
        stamps_ns = [
            (lambda m: m.clock.sec * 1_000_000_000 + m.clock.nanosec)(
                reader.deserialize(d, c.msgtype)
            )
            for c, _, d in reader.messages(connections=clock)
        ]
    steps = [ns * 2000 // 1_000_000_000 for ns in stamps_ns]
    expected = [k for k in range(first_step, last_step + 1) if k % 10 == 0]
    assert steps == expected, (steps[:3], steps[-3:], expected[:3], expected[-3:])


def test_sigterm_leaves_a_complete_bag_with_every_message_the_graph_published(rig, tmp_path):
    bag = tmp_path / "sigterm"
    child = _start_recorder(rig, bag, "--flush-period", "0.2")
    rig.run_to(4000)
    reported = child.wait_stable()
    child.proc.send_signal(signal.SIGTERM)
    assert child.finish() == 0, child.lines[-5:]
    assert (bag / "metadata.yaml").is_file()

    counts, by_step = _read_with_rosbags(bag)
    published = _published(rig)
    assert set(by_step) == set(published)
    _assert_contiguous_and_equal(by_step, published, last_step=4000)
    first = min(by_step[topics.SENSORS.name])
    assert first <= 3  # recording began before the graph moved on from step 1
    assert counts[topics.SENSORS.name] == 4000 - first + 1
    assert sum(counts.values()) == reported
    _assert_clock_recorded(bag, first, 4000)
    # the mcap library agrees on the counts and the file validates
    (mcap_file,) = bag.glob("*.mcap")
    with open(mcap_file, "rb") as f:
        summary = make_reader(f, validate_crcs=True).get_summary()
        mcap_counts = {
            summary.channels[cid].topic: n
            for cid, n in summary.statistics.channel_message_counts.items()
        }
    assert mcap_counts == counts
    with BagReader(bag) as reader:
        info = reader.info()
        assert info.custom_data["recorder_dropped"] == "0"
        assert info.message_count == sum(counts.values())
    print(
        f"SIGTERM: {sum(counts.values())} messages on {len(counts)} topics, /rig/sensors steps "
        f"{first}..4000 complete, {info.size_bytes / 1e6:.2f} MB"
    )


def test_sigint_leaves_a_complete_readable_bag(rig, tmp_path):
    bag = tmp_path / "sigint"
    child = _start_recorder(rig, bag, sigint=True)
    rig.run_to(1500)
    child.wait_stable()
    os.killpg(child.proc.pid, signal.SIGINT)
    assert child.finish() == 0, child.lines[-5:]
    counts, by_step = _read_with_rosbags(bag)
    _assert_contiguous_and_equal(by_step, _published(rig), last_step=1500)
    assert counts[topics.SENSORS.name] >= 1498


def test_after_sigkill_recover_keeps_every_message_that_reached_the_disk(rig, tmp_path):
    bag = tmp_path / "killed"
    child = _start_recorder(rig, bag, "--flush-period", "0.3")
    rig.run_to(3000)
    child.wait_stable()
    time.sleep(0.8)  # > flush period: everything up to step 3000 is on disk now
    runner = threading.Thread(target=rig.run_to, args=(9000,), daemon=True)
    runner.start()
    time.sleep(1.0)
    child.kill()  # SIGKILL while the graph is publishing
    runner.join(timeout=120)
    assert not (bag / "metadata.yaml").exists()
    (killed,) = bag.glob("*.mcap")

    # what a non-seeking reader finds on disk (it stops at the cut-off end)
    on_disk = 0
    with open(killed, "rb") as f:
        try:
            for record in StreamReader(f, validate_crcs=True).records:
                on_disk += type(record).__name__ == "Message"
        except Exception:  # noqa: BLE001 - the unfinished end
            pass

    info = subprocess.run(
        [sys.executable, "-m", "flexhinge_ident.bag_cli", "info", str(bag)],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert info.returncode == 1
    assert "recover" in info.stderr and str(bag) in info.stderr
    assert "Traceback" not in info.stderr

    out = tmp_path / "recovered"
    done = subprocess.run(
        [sys.executable, "-m", "flexhinge_ident.bag_cli", "recover", str(bag), "-o", str(out)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert done.returncode == 0, done.stderr
    recovered = int(re.search(r"recovered (\d+) messages", done.stdout).group(1))
    assert recovered >= on_disk > 0

    counts, by_step = _read_with_rosbags(out)
    assert sum(counts.values()) == recovered
    published = _published(rig)
    _assert_contiguous_and_equal(by_step, published)
    # everything flushed before the kill is there: at least up to step 3000 on every loop topic
    for name, rows in by_step.items():
        assert max(rows) >= 3000 - 1, name
        assert min(rows) <= 3, name
    sent = max(published[topics.SENSORS.name])
    print(
        f"SIGKILL mid-run (the graph went on to step {sent}): {on_disk} messages in complete "
        "chunks on disk, "
        f"{recovered} recovered, /rig/sensors steps {min(by_step[topics.SENSORS.name])}.."
        f"{max(by_step[topics.SENSORS.name])} contiguous and equal to what was published"
    )


def test_a_plain_recorder_of_chosen_topics_takes_types_and_qos_from_the_graph(rig, tmp_path):
    from std_msgs.msg import String

    bag = tmp_path / "chosen"
    talker = rig.recorder.create_publisher(String, "/chatter", 50)
    before = rig.recorder.count_subscribers("/chatter")
    child = Child(
        ["record", "-o", str(bag), "--progress", "0.2", "/chatter", "/rig/sensors", "/clock"]
    )
    deadline = time.monotonic() + 30.0
    while rig.recorder.count_subscribers("/chatter") <= before:  # found /chatter in the graph
        assert time.monotonic() < deadline, child.lines[-5:]
        rig.executor.spin_once(timeout_sec=0.05)
    time.sleep(1.0)
    for k in range(40):
        talker.publish(String(data=f"hello {k}"))
    rig.run_to(300)
    child.wait_stable()
    child.proc.send_signal(signal.SIGTERM)
    assert child.finish() == 0, child.lines[-5:]
    with AnyReader([bag], default_typestore=get_typestore(Stores.EMPTY)) as reader:
        assert {c.topic: c.msgtype for c in reader.connections} == {
            "/chatter": "std_msgs/msg/String",
            "/rig/sensors": "flexhinge_msgs/msg/SensorSample",
            "/clock": "rosgraph_msgs/msg/Clock",
        }
        chatter = [
            reader.deserialize(d, c.msgtype).data
            for c, _, d in reader.messages()
            if c.topic == "/chatter"
        ]
        (qos,) = next(
            c for c in reader.connections if c.topic == "/chatter"
        ).ext.offered_qos_profiles
        # as rosbag2 records it: what discovery tells (no history / depth over the wire)
        assert (qos.reliability.name, qos.durability.name) == ("RELIABLE", "VOLATILE")
    assert chatter == [f"hello {k}" for k in range(40)]
    with AnyReader([bag], default_typestore=get_typestore(Stores.EMPTY)) as reader:
        sensors = [c for c in reader.connections if c.topic == "/rig/sensors"]
        first = min(reader.deserialize(d, c.msgtype).step for c, _, d in reader.messages(sensors))
    _assert_clock_recorded(bag, first, 300)
