"""The Foxglove bridge, spoken to by a WebSocket client that is not the project's own.

The rig graph runs composed in this process (lockstep, free-running); the bridge runs as its own
process (``python -m flexhinge_foxglove.bridge_node``), as a user starts it.  The client
(`helpers.foxglove_client`, on the ``websockets`` package) subscribes, decodes the forwarded
bytes with ``mcap_ros2``'s decoder from the advertised schema, and sets parameters and calls
services through the protocol.
"""

from __future__ import annotations

import asyncio
import re
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
from helpers.foxglove_client import FoxgloveClient, decoder_for
from rig_harness import ComposedRig

from flexhinge_ident.bag_reader import BagReader
from flexhinge_runtime.param_cli import ParamClient
from msg_schemas.schema_text import message_definition

ROOT = Path(__file__).resolve().parent.parent
EXAMPLE_BAG = ROOT / "bags" / "example_ident"
FS = 2000.0
REPLAYED = "/replayed/rig/sensors"  # the composed rig publishes /rig/sensors meanwhile
BAD_WORDS = re.compile(r"ERROR|FATAL|Exception|Traceback")


class Bridge:
    """``flexhinge_foxglove.bridge_node`` in a child process, its output collected."""

    def __init__(self, *params: str) -> None:
        args = ["-p", "port:=0", "-p", "graph_period_s:=0.2"]
        for item in params:
            args += ["-p", item]
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "flexhinge_foxglove.bridge_node", "--ros-args", *args],
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
        )
        self.lines: list[str] = []
        self._port: int | None = None
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        for line in self.proc.stdout:
            self.lines.append(line)

    @property
    def output(self) -> str:
        return "".join(self.lines)

    def wait_for_output(self, text: str, timeout_s: float = 10.0) -> bool:
        """Whether ``text`` shows in the output within ``timeout_s`` (it is read in a thread)."""
        deadline = time.monotonic() + timeout_s
        while text not in self.output:
            if time.monotonic() > deadline:
                return False
            time.sleep(0.05)
        return True

    def port(self, timeout_s: float = 60.0) -> int:
        deadline = time.monotonic() + timeout_s
        while self._port is None:
            found = re.search(r"ws://127\.0\.0\.1:(\d+)", self.output)
            if found:
                self._port = int(found.group(1))
                break
            assert self.proc.poll() is None, self.output
            assert time.monotonic() < deadline, f"bridge did not start: {self.output}"
            time.sleep(0.05)
        return self._port

    def stop(self) -> str:
        """Ctrl-C (SIGINT); the output, after checking the stop was clean."""
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
        try:
            self.proc.wait(timeout=30)
        finally:
            if self.proc.poll() is None:
                self.proc.kill()
                self.proc.wait()
        self._reader.join(timeout=5)
        assert self.proc.returncode == 0, self.output
        assert not BAD_WORDS.search(self.output), self.output
        return self.output


@pytest.fixture(scope="module")
def rig():
    with ComposedRig(["nominal_holder:deflection_deg:=2.8"]) as graph:
        graph.set("plant", max_steps=0)  # lockstep, free-running
        graph.spin_in_background()
        yield graph


@pytest.fixture
def bridge():
    process = Bridge()
    try:
        yield process
    finally:
        process.stop()


def _run(coroutine):
    return asyncio.run(asyncio.wait_for(coroutine, 240))


def test_sensors_are_forwarded_as_the_plant_published_them_decimated(rig, bridge):
    async def scenario():
        client = await FoxgloveClient.connect(bridge.port())
        try:
            channel = await client.channel("/rig/sensors")
            assert channel["schemaName"] == "flexhinge_msgs/msg/SensorSample"
            assert channel["schemaEncoding"] == "ros2msg" and channel["encoding"] == "cdr"
            # the full definition rosbag2 writes: the type's .msg, then its dependencies
            assert channel["schema"] == message_definition("flexhinge_msgs/msg/SensorSample")
            assert "MSG: builtin_interfaces/msg/Time" in channel["schema"]
            subscription = await client.subscribe("/rig/sensors")
            await client.received(subscription, 5)
            start, first = time.monotonic(), len(client.messages[subscription])
            await asyncio.sleep(2.0)
            window_s, count = time.monotonic() - start, len(client.messages[subscription]) - first
            return client.messages[subscription][:], window_s, count
        finally:
            await client.close()

    messages, window_s, count = _run(scenario())
    decode = decoder_for(
        "flexhinge_msgs/msg/SensorSample", message_definition("flexhinge_msgs/msg/SensorSample")
    )
    published = {row[0]: row for row in rig.recorder.samples}
    decoded = [decode(payload) for _, payload in messages]
    steps = [m.step for m in decoded]
    assert steps == sorted(steps) and len(set(steps)) == len(steps)
    for m in decoded:
        row = (m.step, m.status, m.theta_rad, m.z1_m, m.z2_m, m.v1b_v, m.v2b_v)
        assert row == tuple(published[m.step]), (row, published[m.step])
        assert m.header.stamp.sec * 10**9 + m.header.stamp.nanosec == round(m.step * 1e9 / FS)
    # the plant runs far above 100 steps/s; the default forwards at most 100 per second
    rate_steps = (steps[-1] - steps[0]) / max(len(steps) - 1, 1)
    assert rig.plant.step > 5 * len(steps) and rate_steps > 1.5, (rig.plant.step, rate_steps)
    assert count <= 100.0 * window_s * 1.05 + 2, (count, window_s)


def test_every_rig_topic_and_the_reset_service_are_advertised(rig, bridge):
    async def scenario():
        client = await FoxgloveClient.connect(bridge.port())
        try:
            for topic in ("/rig/truth", "/damper_a/state", "/diagnostics", "/clock"):
                await client.channel(topic)
            await client.until(lambda: "/plant/reset_fault" in client.services, 20, "service")
            service = client.services["/plant/reset_fault"]
            request_decoder = decoder_for(
                service["request"]["schemaName"], service["request"]["schema"]
            )
            response_decoder = decoder_for(
                service["response"]["schemaName"], service["response"]["schema"]
            )
            empty_request = b"\x00\x01\x00\x00\x00"  # CDR header + the one-byte empty struct
            request_decoder(empty_request)
            answer = await client.call_service("/plant/reset_fault", empty_request)
            return client.channels, service, response_decoder(answer)
        finally:
            await client.close()

    channels, service, answer = _run(scenario())
    assert channels["/damper_a/state"]["schemaName"] == "flexhinge_msgs/msg/DamperState"
    assert channels["/diagnostics"]["schema"] == message_definition(
        "diagnostic_msgs/msg/DiagnosticArray"
    )
    assert service["type"] == "std_srvs/srv/Trigger"
    assert service["response"]["schema"].startswith("bool success")
    assert (answer.success, answer.message) == (True, "no fault")
    assert bridge.wait_for_output("viewer called /plant/reset_fault"), bridge.output


def test_zeta_c_set_from_the_viewer_reaches_the_damper_and_a_bad_value_changes_nothing(rig, bridge):
    damper = rig.node("damper_a")

    async def scenario():
        client = await FoxgloveClient.connect(bridge.port())
        try:
            everything: dict = {}
            while "/plant.sample_rate_hz" not in everything:  # until the bridge saw every node
                everything = await client.get_parameters([])
                await asyncio.sleep(0.2)
            state = await client.subscribe("/damper_a/state")
            before = damper.generation
            accepted = await client.set_parameters({"/damper_a.zeta_c": 0.2})
            # the damper's own state topic, through the bridge, shows the new law in force
            await client.until(
                lambda: any(
                    client.decode("/damper_a/state", p).parameter_generation > before
                    for _, p in client.messages[state]
                ),
                30,
                f"damper state after the change (plant at {rig.plant.step}, "
                f"{len(client.messages[state])} states)",
            )
            latest = client.decode("/damper_a/state", client.messages[state][-1][1])
            statuses_before = len(client.statuses)
            rejected = await client.set_parameters({"/damper_a.zeta_c": 5.0})
            await client.until(lambda: len(client.statuses) > statuses_before, 10, "a status")
            return everything, accepted, latest, rejected, client.statuses[statuses_before:]
        finally:
            await client.close()

    everything, accepted, latest, rejected, statuses = _run(scenario())
    assert everything["/damper_a.zeta_c"] == pytest.approx(0.12)
    assert everything["/damper_a.law"] == "off"
    assert everything["/plant.sample_rate_hz"] == 2000.0
    assert accepted == {"/damper_a.zeta_c": 0.2}
    assert damper.get_parameter("zeta_c").value == 0.2
    assert damper.damper.settings.zeta_c == 0.2
    assert latest.zeta_c == 0.2
    # read back over rclpy's parameter services from another context, as ros2 param get does
    client = ParamClient("/damper_a", timeout_s=30)
    try:
        assert client.get(["zeta_c"]) == {"zeta_c": 0.2}
        # the same request as `flexhinge-param set`: the node's own reason, which the viewer got
        accepted_directly, reason = client.set([("zeta_c", 5.0)])
    finally:
        client.close()
    assert not accepted_directly and "zeta_c" in reason
    assert rejected == {"/damper_a.zeta_c": 0.2}
    assert damper.damper.settings.zeta_c == 0.2
    messages = [s["message"] for s in statuses]
    assert f"/damper_a: rejected zeta_c=5.0: {reason}" in messages, messages
    rig.set("damper_a", zeta_c=0.12)


def test_a_hundred_viewers_come_and_go_and_the_bridge_still_serves(rig, bridge):
    async def scenario():
        port = bridge.port()
        for cycle in range(100):
            client = await FoxgloveClient.connect(port)
            subscription = await client.subscribe("/rig/sensors")
            if cycle % 10 == 0:
                await client.received(subscription, 1)
            await client.close()
        client = await FoxgloveClient.connect(port)
        try:
            subscription = await client.subscribe("/rig/truth")
            messages = await client.received(subscription, 20)
            values = await client.get_parameters(["/nominal_holder.deflection_deg"])
            return [client.decode("/rig/truth", p).step for _, p in messages], values
        finally:
            await client.close()

    steps_before = rig.plant.step
    steps, values = _run(scenario())
    assert steps == sorted(steps) and steps[-1] > steps_before
    assert values == {"/nominal_holder.deflection_deg": 2.8}
    assert not rig.plant.fault
    assert not BAD_WORDS.search(bridge.output), bridge.output


def test_a_replayed_bag_is_forwarded_message_for_message(rig):
    process = Bridge("max_rate_hz:=0.0")
    replay = None
    try:

        async def scenario():
            client = await FoxgloveClient.connect(process.port())
            try:
                nonlocal replay
                replay = subprocess.Popen(
                    [
                        sys.executable,
                        "-m",
                        "flexhinge_ident.bag_cli",
                        "replay",
                        str(EXAMPLE_BAG),
                        "--rate",
                        "1",
                        "--topics",
                        "/rig/sensors",
                        "--wait-for-subscribers",
                        "1",
                        "--wait-timeout",
                        "60",
                        "--ros-args",  # (the command line's --remap a:=b is taken for ROS's)
                        "-p",
                        f"remap:=/rig/sensors:={REPLAYED}",
                    ],
                    stdout=subprocess.PIPE,
                    stderr=subprocess.STDOUT,
                    text=True,
                )
                subscription = await client.subscribe(REPLAYED, timeout_s=60)
                await client.received(subscription, 1, timeout_s=60)
                decode = client.decoder(REPLAYED)
                # the replay ends: its topic vanishes from the graph and is unadvertised
                await client.until(lambda: REPLAYED not in client.channels, 120, "the end")
                return [decode(p) for _, p in client.messages[subscription]]
            finally:
                await client.close()

        decoded = _run(scenario())
        output = replay.communicate(timeout=60)[0]
        assert replay.returncode == 0, output
    finally:
        if replay is not None and replay.poll() is None:
            replay.kill()
            replay.wait()
        process.stop()
    with BagReader(EXAMPLE_BAG) as reader:
        decode = decoder_for(
            "flexhinge_msgs/msg/SensorSample",
            message_definition("flexhinge_msgs/msg/SensorSample"),
        )
        in_bag = {}
        for message in reader.messages(["/rig/sensors"]):
            sample = decode(message.data)
            in_bag[sample.step] = sample
    steps = [m.step for m in decoded]
    assert steps == sorted(steps) and len(set(steps)) == len(steps)
    # best effort at full rate on a loaded machine: most, and every one exactly as recorded
    assert len(decoded) >= 0.5 * len(in_bag), (len(decoded), len(in_bag))
    for m in decoded:
        assert (m.theta_rad, m.z1_m, m.v1b_v) == (
            in_bag[m.step].theta_rad,
            in_bag[m.step].z1_m,
            in_bag[m.step].v1b_v,
        )


def test_the_server_stays_on_this_host_unless_told_otherwise():
    local = Bridge()
    try:
        assert local.port() > 0
        assert "this host only" in local.output
        taken = subprocess.run(
            [sys.executable, "-m", "flexhinge_foxglove.bridge_node", "--ros-args"]
            + ["-p", f"port:={local.port()}"],
            capture_output=True,
            text=True,
            timeout=60,
        )
        assert taken.returncode == 2
        (line,) = taken.stderr.strip().splitlines()
        assert f"cannot listen on 127.0.0.1:{local.port()}" in line and "in use" in line, line
    finally:
        local.stop()
    bad = subprocess.run(
        [sys.executable, "-m", "flexhinge_foxglove.bridge_node", "--ros-args", "-p", "host:=x"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert bad.returncode == 2
    assert bad.stderr.strip().splitlines() == [
        "bridge_node.py: host must be an IP address (127.0.0.1, ::1, 0.0.0.0, ...), got 'x'"
    ]
