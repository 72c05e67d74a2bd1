"""A Foxglove WebSocket protocol client written on the `websockets` package, for the tests.

It speaks the protocol as a viewer does (JSON text frames for the control messages, binary frames
for message data and service calls) and shares no code with the bridge.  The subprotocol is
``foxglove.sdk.v1``, the name foxglove-sdk servers accept for the protocol published as
``foxglove.websocket.v1`` (the same messages under a new name).

Decoding uses ``mcap_ros2``'s dynamic CDR decoder built from the advertised schema text only.

A subscription the server refuses with "Unknown channel ID" although it advertised the channel is
sent again under the same id, as a careful viewer does: foxglove-sdk 0.30 queues a channel's
advertisement to a connected viewer before it records the channel as advertised to it, so a
viewer that subscribes at once can be refused (seen for the first viewer of a bridge still
creating its channels, in 2 of 63 fresh bridges on a loaded machine).  The channels advertised
on connection are recorded before the server reads anything from the viewer: never refused.
"""

from __future__ import annotations

import asyncio
import json
import re
import struct
from collections import defaultdict
from typing import Any

import websockets
from mcap.records import Schema
from mcap_ros2.decoder import DecoderFactory

SUBPROTOCOL = "foxglove.sdk.v1"
OP_MESSAGE_DATA = 1
OP_SERVICE_CALL_RESPONSE = 3
OP_SERVICE_CALL_REQUEST = 2


def decoder_for(schema_name: str, schema_text: str, schema_encoding: str = "ros2msg"):
    """A CDR decoder of one advertised schema (``bytes -> SimpleNamespace``)."""
    record = Schema(id=1, name=schema_name, encoding=schema_encoding, data=schema_text.encode())
    return DecoderFactory().decoder_for("cdr", record)


class FoxgloveClient:
    """One connection to a bridge; collects what the server sends in a background task."""

    def __init__(self, ws: Any, keep_messages: bool = True) -> None:
        self.ws = ws
        self.keep_messages = keep_messages  # False: only count message data (benchmarks)
        self.frames = 0
        self.server_info: dict | None = None
        self.channels: dict[str, dict] = {}  # topic -> advertised channel
        self.services: dict[str, dict] = {}  # name -> advertised service
        self.statuses: list[dict] = []
        self.parameter_updates: list[dict] = []
        self.messages: dict[int, list[tuple[int, bytes]]] = defaultdict(list)  # sub id -> data
        self.subscriptions: dict[int, int] = {}  # subscription id -> channel id
        self.resubscribed = 0  # subscriptions sent again after a refusal (see the module doc)
        self._sending: set[asyncio.Task] = set()
        self._pending: dict[str, asyncio.Future] = {}
        self._calls: dict[int, asyncio.Future] = {}
        self._next_id = 0
        self._changed = asyncio.Event()
        self._task = asyncio.create_task(self._receive())

    @classmethod
    async def connect(
        cls, port: int, host: str = "127.0.0.1", timeout_s: float = 10.0, keep_messages=True
    ):
        """Connect and wait for the server's ``serverInfo``."""
        ws = await websockets.connect(
            f"ws://{host}:{port}", subprotocols=[SUBPROTOCOL], max_size=None, open_timeout=timeout_s
        )
        client = cls(ws, keep_messages)
        await client.until(lambda: client.server_info is not None, timeout_s, "serverInfo")
        return client

    async def close(self) -> None:
        """Close the connection (the server sees the viewer leave)."""
        await self.ws.close()
        self._task.cancel()

    def _id(self) -> int:
        self._next_id += 1
        return self._next_id

    async def until(self, condition, timeout_s: float, what: str) -> None:
        """Wait until ``condition()`` holds (checked at every received frame)."""
        deadline = asyncio.get_running_loop().time() + timeout_s
        while not condition():
            left = deadline - asyncio.get_running_loop().time()
            if left <= 0:
                raise TimeoutError(f"no {what} within {timeout_s} s")
            self._changed.clear()
            try:
                await asyncio.wait_for(self._changed.wait(), min(left, 0.2))
            except TimeoutError:
                pass

    async def _receive(self) -> None:
        try:
            async for frame in self.ws:
                if not self.keep_messages and frame[0] == OP_MESSAGE_DATA:
                    self.frames += 1
                    continue
                if isinstance(frame, str):
                    self._on_text(json.loads(frame))
                else:
                    self._on_binary(frame)
                self._changed.set()
        except websockets.ConnectionClosed:
            pass

    def _on_text(self, message: dict) -> None:
        op = message["op"]
        if op == "serverInfo":
            self.server_info = message
        elif op == "advertise":
            for channel in message["channels"]:
                self.channels[channel["topic"]] = channel
        elif op == "unadvertise":
            gone = set(message["channelIds"])
            self.channels = {t: c for t, c in self.channels.items() if c["id"] not in gone}
        elif op == "advertiseServices":
            for service in message["services"]:
                self.services[service["name"]] = service
        elif op == "unadvertiseServices":
            gone = set(message["serviceIds"])
            self.services = {n: s for n, s in self.services.items() if s["id"] not in gone}
        elif op == "status":
            self.statuses.append(message)
            refused = re.fullmatch(r"Unknown channel ID: (\d+)", message.get("message", ""))
            if refused:
                self._subscribe_again(int(refused.group(1)))
        elif op == "parameterValues":
            future = self._pending.pop(message.get("id", ""), None)
            if future is not None:
                future.set_result(message["parameters"])
            else:
                self.parameter_updates.append(message)
        elif op == "serviceCallFailure":
            future = self._calls.pop(message["callId"], None)
            if future is not None:
                future.set_exception(RuntimeError(message["message"]))

    def _on_binary(self, frame: bytes) -> None:
        if frame[0] == OP_MESSAGE_DATA:
            subscription, log_time = struct.unpack_from("<IQ", frame, 1)
            self.messages[subscription].append((log_time, frame[13:]))
        elif frame[0] == OP_SERVICE_CALL_RESPONSE:
            _, call, n = struct.unpack_from("<III", frame, 1)
            future = self._calls.pop(call, None)
            if future is not None:
                future.set_result(frame[13 + n :])

    async def channel(self, topic: str, timeout_s: float = 20.0) -> dict:
        """The advertised channel of a topic (waits for its advertisement)."""
        await self.until(lambda: topic in self.channels, timeout_s, f"advertisement of {topic}")
        return self.channels[topic]

    async def subscribe(self, topic: str, timeout_s: float = 20.0) -> int:
        """Subscribe to a topic's channel; returns the subscription id."""
        channel = await self.channel(topic, timeout_s)
        return await self._subscribe_channel(channel["id"])

    async def _subscribe_channel(self, channel_id: int) -> int:
        subscription = self._id()
        self.subscriptions[subscription] = channel_id
        await self._send_subscribe(subscription, channel_id)
        return subscription

    async def _send_subscribe(self, subscription: int, channel_id: int) -> None:
        request = {"id": subscription, "channelId": channel_id}
        await self.ws.send(json.dumps({"op": "subscribe", "subscriptions": [request]}))

    def _subscribe_again(self, channel_id: int) -> None:
        """A subscription to ``channel_id`` was refused: send it again if the channel is still
        advertised (a refused id was never registered, so it is free)."""
        if all(c["id"] != channel_id for c in self.channels.values()):
            return
        refused = [s for s, c in self.subscriptions.items() if c == channel_id]
        if not refused:
            return
        self.resubscribed += 1
        task = asyncio.get_running_loop().create_task(self._send_subscribe(refused[-1], channel_id))
        self._sending.add(task)
        task.add_done_callback(self._sending.discard)

    async def received_on_topic(self, topic: str, count: int, timeout_s: float = 20.0) -> list:
        """The first ``count`` messages of ``topic``, following it as a viewer does.

        A topic that leaves the graph and comes back is unadvertised and advertised again under
        a new channel id; a viewer subscribes to each channel the topic gets, and so does this.
        """
        loop = asyncio.get_running_loop()
        deadline = loop.time() + timeout_s
        subscriptions: dict[int, int] = {}  # channel id -> subscription id

        def collected() -> list:
            return [m for s in subscriptions.values() for m in self.messages[s]]

        while True:
            channel = self.channels.get(topic)
            if channel is not None and channel["id"] not in subscriptions:
                subscriptions[channel["id"]] = await self._subscribe_channel(channel["id"])
            if len(collected()) >= count:
                return collected()
            left = deadline - loop.time()
            if left <= 0:
                raise TimeoutError(
                    f"no {count} messages on {topic} within {timeout_s} s (channels subscribed: "
                    f"{sorted(subscriptions)}, received {len(collected())})"
                )
            self._changed.clear()
            try:
                await asyncio.wait_for(self._changed.wait(), min(left, 0.2))
            except TimeoutError:
                pass

    async def unsubscribe(self, subscription: int) -> None:
        """End a subscription."""
        self.subscriptions.pop(subscription, None)
        await self.ws.send(json.dumps({"op": "unsubscribe", "subscriptionIds": [subscription]}))

    async def received(self, subscription: int, count: int, timeout_s: float = 20.0) -> list:
        """Wait until ``count`` messages arrived on a subscription; all of them."""
        await self.until(
            lambda: len(self.messages[subscription]) >= count,
            timeout_s,
            f"{count} messages on subscription {subscription}",
        )
        return list(self.messages[subscription])

    def decoder(self, topic: str):
        """The decoder of ``topic``'s advertised schema (not the project's codec)."""
        channel = self.channels[topic]
        assert channel["encoding"] == "cdr" and channel["schemaEncoding"] == "ros2msg", channel
        return decoder_for(channel["schemaName"], channel["schema"])

    def decode(self, topic: str, payload: bytes):
        """Decode one message of ``topic`` (see `decoder`)."""
        return self.decoder(topic)(payload)

    async def _request(self, message: dict, timeout_s: float) -> list[dict]:
        request_id = f"r{self._id()}"
        future = asyncio.get_running_loop().create_future()
        self._pending[request_id] = future
        await self.ws.send(json.dumps({**message, "id": request_id}))
        return await asyncio.wait_for(future, timeout_s)

    async def get_parameters(self, names: list[str], timeout_s: float = 20.0) -> dict[str, Any]:
        """``getParameters``: name -> value (every parameter when ``names`` is empty)."""
        reply = await self._request({"op": "getParameters", "parameterNames": names}, timeout_s)
        return {p["name"]: p.get("value") for p in reply}

    async def set_parameters(self, values: dict[str, Any], timeout_s: float = 20.0) -> dict:
        """``setParameters``; the values the server reports in force afterwards."""
        parameters = []
        for name, value in values.items():
            entry = {"name": name, "value": value}
            if isinstance(value, float):
                entry["type"] = "float64"
            parameters.append(entry)
        reply = await self._request({"op": "setParameters", "parameters": parameters}, timeout_s)
        return {p["name"]: p.get("value") for p in reply}

    async def call_service(self, name: str, payload: bytes, timeout_s: float = 20.0) -> bytes:
        """``serviceCallRequest`` with a CDR payload; the response payload."""
        service = self.services[name]
        call = self._id()
        future = asyncio.get_running_loop().create_future()
        self._calls[call] = future
        encoding = b"cdr"
        header = struct.pack("<BIII", OP_SERVICE_CALL_REQUEST, service["id"], call, len(encoding))
        await self.ws.send(header + encoding + payload)
        return await asyncio.wait_for(future, timeout_s)
