"""``flexhinge-bringup --foxglove``: the bridge starts with the graph and stops with it.

In a file of its own: no other graph of the suite runs while it does, so the samples the viewer
gets are the bring-up's own.
"""

from __future__ import annotations

import subprocess
import sys
import threading

from helpers.foxglove_client import FoxgloveClient
from test_foxglove_bridge import Bridge, _run


def test_bringup_with_foxglove_starts_the_bridge_and_stops_it_with_the_graph():
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "flexhinge_bringup.bringup",
            "--foxglove",
            "--ros-args",
            "-p",
            "foxglove_bridge:port:=0",
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        start_new_session=True,
    )
    bridge = Bridge.__new__(Bridge)  # the reader and checks of a Bridge, on bringup's output
    bridge.proc, bridge.lines, bridge._port = proc, [], None
    bridge._reader = threading.Thread(target=bridge._read, daemon=True)
    bridge._reader.start()

    async def scenario():
        client = await FoxgloveClient.connect(bridge.port())
        try:
            messages = await client.received_on_topic("/rig/sensors", 3, timeout_s=60)
            return [client.decode("/rig/sensors", p).step for _, p in messages]
        finally:
            await client.close()

    try:
        # the graph of the bring-up is built (its plant runs) before the viewer looks at it
        assert bridge.wait_for_output("[plant]: plant '", timeout_s=120.0), bridge.output
        try:
            steps = _run(scenario())
        except TimeoutError as error:  # what the bring-up printed, not only that it was quiet
            raise AssertionError(f"{error}; the bring-up printed:\n{bridge.output}") from error
    finally:
        output = bridge.stop()
    assert steps == sorted(steps) and steps[-1] > 0
    assert "Foxglove bridge on ws://127.0.0.1:" in output
