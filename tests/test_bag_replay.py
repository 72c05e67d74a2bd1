"""Replaying a bag reproduces its messages on the live topics: count, order, content, timing.

``flexhinge-bag replay`` runs as a child process against the example bag; a subscriber in this
process takes every topic raw and the received bytes are compared with the bag's, topic by topic.
"""

from __future__ import annotations

import io
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import rclpy
from mcap.data_stream import ReadDataStream
from mcap.reader import make_reader
from mcap.records import Chunk, Message
from mcap.stream_reader import breakup_chunk
from rclpy.experimental import EventsExecutor
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from flexhinge_ident.bag_reader import BagReader
from msg_schemas.topics import message_class

ROOT = Path(__file__).resolve().parent.parent
EXAMPLE = ROOT / "bags" / "example_ident"


def _cdr(data: bytes) -> bytes:
    """Serialised bytes up to the 4-byte alignment padding DDS may add at the end.

    A raw republish hands the middleware the recorded bytes; Fast DDS pads a payload to a
    multiple of 4 bytes, so a message can arrive with up to 3 more zero bytes than recorded (the
    padding is not content: the encapsulation options say how much there is).
    """
    return data + b"\0" * (-len(data) % 4)


def _bag_messages(topics: list[str] | None = None) -> dict[str, list[tuple[int, bytes]]]:
    out: dict[str, list[tuple[int, bytes]]] = {}
    with BagReader(EXAMPLE) as reader:
        for message in reader.messages(topics):
            out.setdefault(message.topic, []).append((message.log_time_ns, message.data))
    return out


class Listener:
    """Raw subscriptions on the bag's topics (optionally renamed), with arrival times."""

    def __init__(self, rename: dict[str, str] | None = None) -> None:
        self.context = rclpy.Context()
        rclpy.init(context=self.context)
        self.node = rclpy.create_node("replay_listener", context=self.context)
        self.executor = EventsExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.received: dict[str, list[tuple[float, bytes]]] = {}
        with BagReader(EXAMPLE) as reader:
            for topic in reader.info().topics:
                qos = topic.offered_qos_profiles[0]
                profile = QoSProfile(
                    history=HistoryPolicy.KEEP_LAST,
                    depth=100_000,
                    reliability=ReliabilityPolicy.RELIABLE
                    if qos["reliability"] == "reliable"
                    else ReliabilityPolicy.BEST_EFFORT,
                    durability=DurabilityPolicy.TRANSIENT_LOCAL
                    if qos["durability"] == "transient_local"
                    else DurabilityPolicy.VOLATILE,
                )
                name = (rename or {}).get(topic.name, topic.name)
                rows = self.received.setdefault(topic.name, [])
                self.node.create_subscription(
                    message_class(topic.type_name),
                    name,
                    lambda data, rows=rows: rows.append((time.monotonic(), data)),
                    profile,
                    raw=True,
                )

    def spin_while(self, proc: subprocess.Popen, timeout_s: float = 90.0) -> None:
        deadline = time.monotonic() + timeout_s
        while proc.poll() is None and time.monotonic() < deadline:
            self.executor.spin_once(timeout_sec=0.01)
        # then take what is still queued, until nothing more arrives for a second
        count, quiet_since = -1, time.monotonic()
        while time.monotonic() - quiet_since < 1.0 and time.monotonic() < deadline + 30.0:
            self.executor.spin_once(timeout_sec=0.01)
            now = sum(len(rows) for rows in self.received.values())
            if now != count:
                count, quiet_since = now, time.monotonic()

    def close(self) -> None:
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)


def _replay(*args: str, bag: Path = EXAMPLE) -> subprocess.Popen:
    env = dict(
        os.environ, PYTHONPATH=os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")])
    )
    return subprocess.Popen(
        [
            sys.executable,
            "-m",
            "flexhinge_ident.bag_cli",
            "replay",
            str(bag),
            "--wait-for-subscribers",
            "1",
            "--wait-timeout",
            "30",
            *args,
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
    )


@pytest.fixture
def listener():
    made: list[Listener] = []

    def make(rename=None) -> Listener:
        made.append(Listener(rename))
        return made[-1]

    yield make
    for item in made:
        item.close()


def _best_effort() -> set[str]:
    with BagReader(EXAMPLE) as reader:
        return {
            t.name
            for t in reader.info().topics
            if t.offered_qos_profiles[0]["reliability"] == "best_effort"
        }


def _is_ordered_subsequence(part: list[bytes], whole: list[bytes]) -> bool:
    it = iter(whole)
    return all(any(x == y for y in it) for x in part)


def test_fast_replay_reproduces_every_message_in_order(listener):
    """Reliable topics arrive complete; best-effort ones (/clock) may lose some, never reorder."""
    expected = _bag_messages()
    best_effort = _best_effort()
    assert best_effort == {"/clock"}
    live = listener()
    proc = _replay("--fast")
    live.spin_while(proc)
    _, err = proc.communicate(timeout=30)
    assert proc.returncode == 0, err
    total = sum(len(v) for v in expected.values())
    assert f"published {total} of {total} messages" in err
    got = {name: [_cdr(data) for _, data in rows] for name, rows in live.received.items()}
    lost = 0
    for name, rows in expected.items():
        want = [_cdr(data) for _, data in rows]
        if name in best_effort:
            assert _is_ordered_subsequence(got[name], want), name
            lost += len(want) - len(got[name])
        else:
            assert got[name] == want, name  # count, order and bytes
    reliable = sum(len(v) for k, v in expected.items() if k not in best_effort)
    print(
        f"fast replay: {total} messages on {len(expected)} topics; all {reliable} reliable ones "
        f"received in order; best effort /clock lost {lost} of {len(expected['/clock'])}"
    )


def test_replay_keeps_the_recorded_timing_and_remaps_topics(listener):
    selected = ["/rig/sensors", "/clock"]
    expected = _bag_messages(selected)
    live = listener(rename={"/rig/sensors": "/replayed/sensors"})
    proc = _replay(
        "--rate", "2.0", "--topics", *selected, "--remap", "/rig/sensors:=/replayed/sensors"
    )
    live.spin_while(proc)
    _, err = proc.communicate(timeout=30)
    assert proc.returncode == 0, err
    rows = live.received["/rig/sensors"]  # subscribed under its remapped name
    assert [_cdr(d) for _, d in rows] == [_cdr(d) for _, d in expected["/rig/sensors"]]
    clock = [_cdr(d) for _, d in live.received["/clock"]]
    assert _is_ordered_subsequence(clock, [_cdr(d) for _, d in expected["/clock"]])
    assert len(clock) >= 0.8 * len(expected["/clock"])  # best effort: a few may drop
    assert not live.received.get("/rig/truth")  # not selected: not replayed
    # arrival times follow the log times at twice the speed
    log_s = np.array([t for t, _ in expected["/rig/sensors"]]) / 1e9
    wall_s = np.array([t for t, _ in rows])
    slope = np.polyfit(log_s - log_s[0], wall_s - wall_s[0], 1)[0]
    span = wall_s[-1] - wall_s[0]
    assert slope == pytest.approx(0.5, abs=0.02)
    assert span == pytest.approx((log_s[-1] - log_s[0]) / 2.0, rel=0.05)
    lateness = (wall_s - wall_s[0]) - (log_s - log_s[0]) / 2.0
    print(
        f"timed replay x2: {len(rows)} samples, /clock {len(clock)} of "
        f"{len(expected['/clock'])}, over {span:.3f} s wall "
        f"(bag {log_s[-1] - log_s[0]:.3f} s), slope {slope:.4f}, "
        f"lateness p99 {1e3 * np.percentile(np.abs(lateness - np.median(lateness)), 99):.2f} ms"
    )


def _damage_one_chunk(tmp_path: Path) -> tuple[Path, int, int]:
    """A copy of the example bag with the compressed data of its middle chunk overwritten.

    Returns the copy, the chunk's number (1-based) and how many messages it held, both found
    with the mcap library on the intact file.
    """
    bag = tmp_path / "damaged"
    shutil.copytree(EXAMPLE, bag)
    (mcap_file,) = bag.glob("*.mcap")
    data = bytearray(mcap_file.read_bytes())
    with open(mcap_file, "rb") as f:
        summary = make_reader(f).get_summary()
    indexes = sorted(summary.chunk_indexes, key=lambda i: i.chunk_start_offset)
    assert len(indexes) >= 3 and indexes[0].compression == "zstd"
    number = len(indexes) // 2 + 1
    index = indexes[number - 1]
    stream = io.BytesIO(bytes(data))
    stream.seek(index.chunk_start_offset + 1 + 8)  # past the opcode and the record length
    held = sum(isinstance(r, Message) for r in breakup_chunk(Chunk.read(ReadDataStream(stream))))
    middle = index.chunk_start_offset + index.chunk_length // 2  # inside the compressed records
    data[middle : middle + 64] = bytes(64)
    mcap_file.write_bytes(bytes(data))
    return bag, number, held


def test_replay_of_a_bag_with_a_damaged_chunk_names_it_skips_it_and_goes_on(tmp_path, listener):
    bag, number, held = _damage_one_chunk(tmp_path)
    total = sum(len(v) for v in _bag_messages().values())
    live = listener()
    proc = _replay("--fast", bag=bag)
    live.spin_while(proc, timeout_s=60.0)
    _, err = proc.communicate(timeout=30)
    assert proc.returncode == 1, err  # not replayed whole
    assert "Traceback" not in err and "Exception" not in err, err
    damaged = [line for line in err.splitlines() if "is damaged" in line]
    assert len(damaged) == 1, err
    assert f"chunk {number} of" in damaged[0] and "skipped" in damaged[0]
    assert f"published {total - held} of {total} messages" in err, err
    reliable = sum(len(v) for k, v in live.received.items() if k != "/clock")
    expected_reliable = sum(len(v) for k, v in _bag_messages().items() if k != "/clock")
    assert expected_reliable - held <= reliable < expected_reliable
    print(f"damaged chunk {number}: {held} messages skipped, {total - held} replayed")


def test_replay_into_a_live_graph_is_refused_unless_remapped(listener):
    from flexhinge_msgs.msg import SensorSample

    from msg_schemas import topics

    live = listener()
    plant_like = live.node.create_publisher(SensorSample, topics.SENSORS.name, topics.LOCKSTEP)
    proc = _replay("--fast", "--topics", "/rig/sensors")
    live.spin_while(proc, timeout_s=60.0)
    _, err = proc.communicate(timeout=30)
    assert proc.returncode == 2, err
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1 and "/rig/sensors already published" in lines[0], err
    assert "remap" in lines[0] and "force" in lines[0]
    assert not live.received.get("/rig/sensors")  # nothing mixed into the live topic
    # remapped, it goes elsewhere and runs
    proc = _replay("--fast", "--topics", "/rig/sensors", "--remap", "/rig/sensors:=/old/sensors")
    live.spin_while(proc, timeout_s=60.0)
    _, err = proc.communicate(timeout=30)
    assert proc.returncode == 0, err
    assert not live.received.get("/rig/sensors")
    live.node.destroy_publisher(plant_like)
