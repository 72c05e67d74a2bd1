"""``flexhinge-foxglove``: a Foxglove WebSocket bridge to the running graph.

The node starts a `foxglove-sdk <https://docs.foxglove.dev/docs/sdk>`_ WebSocket server (on
127.0.0.1:8765 by default) that a Foxglove or Lichtblick viewer connects to, and then

- advertises every topic of the graph with its ``ros2msg`` schema (the full concatenated
  definition a rosbag2 MCAP file carries, `msg_schemas.schema_text.message_definition`) and the
  ``cdr`` message encoding; topics that appear later are picked up by a periodic graph scan,
  vanished ones are unadvertised;
- subscribes to a topic only while a viewer subscribes to it (best effort, so a slow viewer never
  holds the loop up) and forwards the serialised CDR bytes as they arrive (``raw=True``: nothing
  is decoded or re-encoded), at most ``max_rate_hz`` messages per second and topic (0 = all);
- lists the parameters of every node of the graph and sets them through the node's own
  ``set_parameters_atomically`` service, i.e. through the node's validator exactly as
  ``flexhinge-param set`` / ``ros2 param set`` do: a rejected value changes nothing and its
  reason goes back to the viewer as a status message;
- offers the graph's services (``/plant/reset_fault`` and the like; parameter services excepted)
  to the viewer, a request going to the ROS service and its answer back.

ROS calls happen in the executor thread (subscriptions, clients); the server's callbacks, which
run in the SDK's own threads, hand subscription changes to it through a queue it empties every
20 ms, and wait for parameter and service answers on futures.
"""

from __future__ import annotations

import sys
import threading
import time
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from importlib import import_module
from typing import Any

import foxglove
from foxglove.websocket import Capability, StatusLevel
from rcl_interfaces.msg import ParameterEvent, ParameterType
from rclpy.clock import Clock, ClockType
from rclpy.context import Context
from rclpy.node import Node
from rclpy.parameter import Parameter, parameter_value_to_python
from rclpy.parameter_client import AsyncParameterClient
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message, serialize_message
from rclpy.task import Future

from flexhinge_foxglove.bridge_params import (
    BRIDGE_READ_ONLY,
    BRIDGE_SPECS,
    BridgeSettings,
    validate_bridge,
)
from flexhinge_runtime.node_runtime import spin_nodes
from flexhinge_runtime.params import ParameterError
from flexhinge_runtime.ros_params import ParameterBinding
from msg_schemas.schema_text import SchemaNotFoundError, message_definition, service_definitions

__all__ = ["FoxgloveBridge", "main"]

#: packages of services that are not offered to the viewer (parameters go their own way)
HIDDEN_SERVICE_PACKAGES = ("rcl_interfaces", "type_description_interfaces")
#: wall time between two runs of the work the SDK threads hand to the executor thread
HANDOVER_PERIOD_S = 0.02
_PYTHON_TO_ROS = {
    bool: Parameter.Type.BOOL,
    int: Parameter.Type.INTEGER,
    float: Parameter.Type.DOUBLE,
    str: Parameter.Type.STRING,
}


class RequestError(Exception):
    """A parameter or service request that could not be carried out (the reason is the text)."""


@dataclass
class _Topic:
    """One advertised topic: its channel, and the ROS subscription while viewers want it."""

    name: str
    type_name: str
    channel: foxglove.Channel
    clients: set[int] = field(default_factory=set)
    subscription: Any = None
    next_due_ns: int = 0


def _interface_class(type_name: str) -> Any:
    """The Python class of ``pkg/msg/Type`` or ``pkg/srv/Type``."""
    package, kind, name = type_name.split("/")
    return getattr(import_module(f"{package}.{kind}"), name)


def _wait(future: Future, timeout_s: float, what: str) -> Any:
    """Block (outside the executor thread) until ``future`` is done; its result."""
    done = threading.Event()
    future.add_done_callback(lambda _: done.set())
    if not future.done() and not done.wait(timeout_s):
        raise RequestError(f"{what} did not answer within {timeout_s:g} s")
    return future.result()


def _split_name(full_name: str) -> tuple[str, str]:
    """``/damper_a.zeta_c`` -> ``("/damper_a", "zeta_c")`` (node names contain no dot)."""
    node, sep, name = full_name.partition(".")
    if not sep or not node.startswith("/") or not name:
        raise RequestError(f"parameter names are /node.name, got {full_name!r:.80}")
    return node, name


def _to_ros(name: str, parameter: foxglove.Parameter) -> Parameter:
    """A viewer's parameter value as an rclpy parameter, typed as ``ros2 param set`` types it."""
    value = parameter.get_value()
    if value is None:
        raise RequestError(f"{name} cannot be deleted")
    if parameter.type == foxglove.ParameterType.Float64 and isinstance(value, int):
        value = float(value)
    if isinstance(value, list):
        return Parameter(name, value=value)
    ros_type = _PYTHON_TO_ROS.get(type(value))
    if ros_type is None:
        raise RequestError(f"{name}: values of type {type(value).__name__} are not supported")
    return Parameter(name, ros_type, value)


def _to_viewer(full_name: str, value_msg: Any) -> foxglove.Parameter | None:
    """A ROS parameter value as a viewer parameter (None for an unset one)."""
    if value_msg.type == ParameterType.PARAMETER_NOT_SET:
        return None
    value = parameter_value_to_python(value_msg)
    if value_msg.type == ParameterType.PARAMETER_BYTE_ARRAY:
        value = bytes(value)
    elif isinstance(value, (list, tuple)) or hasattr(value, "tolist"):
        value = list(value.tolist() if hasattr(value, "tolist") else value)
    return foxglove.Parameter(full_name, value=value)


class _Listener:
    """The server's callbacks (SDK threads): they never raise into the SDK."""

    def __init__(self, bridge: FoxgloveBridge) -> None:
        self.bridge = bridge

    def on_subscribe(self, client: Any, channel: Any) -> None:
        self.bridge.call_soon(lambda: self.bridge.viewer_subscribed(channel.topic, client.id))

    def on_unsubscribe(self, client: Any, channel: Any) -> None:
        self.bridge.call_soon(lambda: self.bridge.viewer_unsubscribed(channel.topic, client.id))

    def on_get_parameters(self, client: Any, param_names: list[str], request_id=None) -> list:
        return self.bridge.get_parameters(param_names)

    def on_set_parameters(self, client: Any, parameters: list, request_id=None) -> list:
        return self.bridge.set_parameters(parameters)

    def on_parameters_subscribe(self, param_names: list[str]) -> None:
        self.bridge.watched_parameters.update(param_names)

    def on_parameters_unsubscribe(self, param_names: list[str]) -> None:
        self.bridge.watched_parameters.difference_update(param_names)


class FoxgloveBridge(Node):
    """The bridge node (see the module docstring).

    Parameters
    ----------
    context : rclpy.context.Context, optional
        Context.
    node_name : str
        Node name, default ``foxglove_bridge``.

    Raises
    ------
    ParameterError
        A parameter is out of its range, or the server cannot listen on ``host:port``.
    """

    def __init__(self, context: Context | None = None, node_name: str = "foxglove_bridge") -> None:
        super().__init__(node_name, context=context, allow_undeclared_parameters=True)
        self.settings: BridgeSettings | None = None
        self.params = ParameterBinding(
            self, BRIDGE_SPECS.values(), validate_bridge, self._apply, read_only=BRIDGE_READ_ONLY
        )
        s = self.settings
        self.topics: dict[str, _Topic] = {}
        self.offered_services: dict[str, tuple[Any, Any]] = {}  # name -> (client, service class)
        self.watched_parameters: set[str] = set()
        self._unusable: set[tuple[str, str]] = set()  # (name, type) without an installed schema
        self._param_clients: dict[str, AsyncParameterClient] = {}
        self._lock = threading.Lock()
        self._soon: deque[Callable[[], None]] = deque()
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        # rclpy's EventsExecutor has no guard conditions: a short timer runs the hand-overs
        self._soon_timer = self.create_timer(
            HANDOVER_PERIOD_S, self._unless_stopping(self._run_soon), clock=steady
        )
        self._qos = QoSProfile(
            history=HistoryPolicy.KEEP_LAST,
            depth=s.queue_depth,
            reliability=ReliabilityPolicy.BEST_EFFORT,
            durability=DurabilityPolicy.VOLATILE,
        )
        self._sdk_context = foxglove.Context()
        try:
            self.server = foxglove.start_server(
                name="flexhinge",
                host=s.host,
                port=s.port,
                capabilities=[Capability.Parameters, Capability.Services],
                server_listener=_Listener(self),
                supported_encodings=["cdr"],
                context=self._sdk_context,
            )
        except RuntimeError as err:
            raise ParameterError("port", f"cannot listen on {s.host}:{s.port}: {err}") from None
        self.create_subscription(ParameterEvent, "/parameter_events", self._on_parameter_event, 100)
        self._scan_timer = self.create_timer(
            s.graph_period_s, self._unless_stopping(self.scan_graph), clock=steady
        )
        where = "this host only" if s.local_only else "REACHABLE FROM THE NETWORK"
        log = self.get_logger().info if s.local_only else self.get_logger().warning
        log(
            f"Foxglove bridge on ws://{s.host}:{self.server.port} ({where}); topics forwarded "
            f"at most at max_rate_hz={self.params.values['max_rate_hz']:g} Hz (0 = full rate)"
        )

    # -- parameters of the bridge itself ------------------------------------------------------

    def _apply(self, settings: BridgeSettings) -> None:
        previous = self.settings
        self.settings = settings
        if previous is not None and previous.graph_period_s != settings.graph_period_s:
            self._scan_timer.timer_period_ns = round(settings.graph_period_s * 1e9)
        if previous is not None and previous.exclude_topics != settings.exclude_topics:
            for name in sorted(settings.exclude_topics & set(self.topics)):
                self._remove_topic(name)

    @property
    def port(self) -> int:
        """The TCP port the server listens on (the chosen one when ``port`` is 0)."""
        return self.server.port

    def _unless_stopping(self, work: Callable[[], None]) -> Callable[[], None]:
        """``work`` for a timer: a graph query cut short by Ctrl-C / SIGTERM is no error."""

        def run() -> None:
            try:
                work()
            except Exception:
                if self.context.ok():
                    raise

        return run

    # -- hand-over from the SDK threads to the executor thread ---------------------------------

    def call_soon(self, work: Callable[[], None]) -> None:
        """Run ``work`` in the executor thread (callable from any thread)."""
        self._soon.append(work)

    def _run_soon(self) -> None:
        while self._soon:
            self._soon.popleft()()

    # -- topics ----------------------------------------------------------------------------------

    def scan_graph(self) -> None:
        """Advertise new topics and services of the graph, drop vanished ones."""
        graph = dict(self.get_topic_names_and_types())
        for name, types in graph.items():
            if name in self.settings.exclude_topics or len(types) != 1:
                continue
            known = self.topics.get(name)
            if known is not None and known.type_name != types[0]:
                self._remove_topic(name)
                known = None
            if known is None and (name, types[0]) not in self._unusable:
                self._add_topic(name, types[0])
        for name, topic in list(self.topics.items()):
            if name not in graph or self._vanished(topic):
                self._remove_topic(name)
        self._scan_services()
        self._scan_parameter_nodes()

    def _vanished(self, topic: _Topic) -> bool:
        """No publisher, and no subscriber but this bridge: the topic is gone from the graph."""
        ours = 1 if topic.subscription is not None else 0
        return self.count_publishers(topic.name) == 0 and self.count_subscribers(topic.name) <= ours

    def _add_topic(self, name: str, type_name: str) -> None:
        try:
            schema = message_definition(type_name)
            _interface_class(type_name)
        except (SchemaNotFoundError, ImportError, AttributeError, ValueError) as err:
            self._unusable.add((name, type_name))
            self.get_logger().warning(f"not forwarding {name} ({type_name}): {err}")
            return
        channel = foxglove.Channel(
            name,
            schema=foxglove.Schema(name=type_name, encoding="ros2msg", data=schema.encode()),
            message_encoding="cdr",
            context=self._sdk_context,
        )
        self.topics[name] = _Topic(name, type_name, channel)

    def _remove_topic(self, name: str) -> None:
        topic = self.topics.pop(name)
        if topic.subscription is not None:
            self.destroy_subscription(topic.subscription)
            topic.subscription = None
        topic.channel.close()

    def viewer_subscribed(self, name: str, client_id: int) -> None:
        """A viewer subscribed to a topic's channel: subscribe to the topic (executor thread)."""
        topic = self.topics.get(name)
        if topic is None:
            return
        topic.clients.add(client_id)
        if topic.subscription is None:
            topic.subscription = self.create_subscription(
                _interface_class(topic.type_name),
                name,
                self._forwarder(topic),
                self._qos,
                raw=True,
            )

    def viewer_unsubscribed(self, name: str, client_id: int) -> None:
        """A viewer left a topic's channel: drop the subscription with the last one."""
        topic = self.topics.get(name)
        if topic is None:
            return
        topic.clients.discard(client_id)
        if not topic.clients and topic.subscription is not None:
            self.destroy_subscription(topic.subscription)
            topic.subscription = None

    def _forwarder(self, topic: _Topic) -> Callable[[bytes], None]:
        log = topic.channel.base.log  # bytes as received: the CDR payload, untouched
        monotonic_ns = time.monotonic_ns
        if self.get_parameter("use_sim_time").value:
            now = self.get_clock().now  # log times on the graph's sim time (/clock)

            def forward(data: bytes) -> None:
                arrived = monotonic_ns()
                if arrived < topic.next_due_ns:
                    return
                topic.next_due_ns = arrived + self.settings.min_period_ns
                log(data, now().nanoseconds)

        else:  # log times on the system clock: the SDK stamps the message itself

            def forward(data: bytes) -> None:
                arrived = monotonic_ns()
                if arrived < topic.next_due_ns:
                    return
                topic.next_due_ns = arrived + self.settings.min_period_ns
                log(data)

        return forward

    # -- services ------------------------------------------------------------------------------

    def _scan_services(self) -> None:
        own = self.get_fully_qualified_name() + "/"
        graph = {
            name: types[0]
            for name, types in self.get_service_names_and_types()
            if len(types) == 1
            and not name.startswith(own)
            and types[0].split("/")[0] not in HIDDEN_SERVICE_PACKAGES
        }
        for name in [n for n in self.offered_services if n not in graph]:
            client, _ = self.offered_services.pop(name)
            self.server.remove_services([name])
            self.destroy_client(client)
        for name, type_name in graph.items():
            if name not in self.offered_services and (name, type_name) not in self._unusable:
                self._add_service(name, type_name)

    def _add_service(self, name: str, type_name: str) -> None:
        try:
            srv_class = _interface_class(type_name)
            request_text, response_text = service_definitions(type_name)
        except (SchemaNotFoundError, ImportError, AttributeError, ValueError) as err:
            self._unusable.add((name, type_name))
            self.get_logger().warning(f"not offering the service {name} ({type_name}): {err}")
            return

        def part(suffix: str, text: str) -> foxglove.MessageSchema:
            schema = foxglove.Schema(
                name=f"{type_name}{suffix}", encoding="ros2msg", data=text.encode()
            )
            return foxglove.MessageSchema(encoding="cdr", schema=schema)

        client = self.create_client(srv_class, name)
        self.offered_services[name] = (client, srv_class)
        schema = foxglove.ServiceSchema(
            type_name,
            request=part("_Request", request_text),
            response=part("_Response", response_text),
        )
        handler = self._service_handler(name, client, srv_class)
        self.server.add_services([foxglove.Service(name, schema=schema, handler=handler)])

    def _service_handler(self, name: str, client: Any, srv_class: Any) -> Callable:
        def handle(request: Any) -> bytes:
            # SDK thread; an exception becomes the viewer's serviceCallFailure with its text
            ros_request = deserialize_message(request.payload, srv_class.Request)
            if not client.service_is_ready():
                raise RequestError(f"the service {name} is not available")
            response = _wait(client.call_async(ros_request), self.settings.request_timeout_s, name)
            self.get_logger().info(f"viewer called {name}")
            return serialize_message(response)

        return handle

    # -- parameters of the graph's nodes -------------------------------------------------------

    def _scan_parameter_nodes(self) -> None:
        own = self.get_fully_qualified_name()
        for name, namespace in self.get_node_names_and_namespaces():
            full = f"{namespace.rstrip('/')}/{name}"
            if full != own and not name.startswith("_") and full not in self._param_clients:
                client = AsyncParameterClient(self, full)
                with self._lock:
                    self._param_clients[full] = client

    def _live_parameter_nodes(self) -> dict[str, AsyncParameterClient]:
        with self._lock:
            clients = dict(self._param_clients)
        return {n: c for n, c in clients.items() if c.services_are_ready()}

    def get_parameters(self, names: Sequence[str]) -> list[foxglove.Parameter]:
        """Current values of ``/node.name`` parameters; every parameter of every node if empty.

        Called in an SDK thread; never raises (a failure goes to the viewer as a status).
        """
        try:
            if names:
                wanted: dict[str, list[str]] = {}
                for full_name in names:
                    node, name = _split_name(full_name)
                    wanted.setdefault(node, []).append(name)
            else:
                wanted = {node: [] for node in self._live_parameter_nodes()}
            found = []
            for node, node_names in wanted.items():
                found += self._node_parameters(node, node_names)
            return found
        except RequestError as err:
            self._tell_viewer(f"get parameters: {err}")
            return []

    def _client(self, node: str) -> AsyncParameterClient:
        """The parameter client of a node; waits for it a while (a viewer may ask before the
        graph scan has seen the node, e.g. right after the bridge started)."""
        deadline = time.monotonic() + self.settings.request_timeout_s
        while True:
            client = self._param_clients.get(node)
            if client is not None and client.services_are_ready():
                return client
            if time.monotonic() > deadline or not self.context.ok():
                raise RequestError(f"no node {node} with parameter services in the graph")
            time.sleep(0.05)

    def _node_parameters(self, node: str, names: list[str]) -> list[foxglove.Parameter]:
        client = self._client(node)
        timeout = self.settings.request_timeout_s
        if not names:
            listed = _wait(client.list_parameters(), timeout, f"{node}/list_parameters")
            names = sorted(listed.result.names)
        values = _wait(client.get_parameters(names), timeout, f"{node}/get_parameters").values
        out = [_to_viewer(f"{node}.{n}", v) for n, v in zip(names, values, strict=True)]
        return [p for p in out if p is not None]

    def set_parameters(self, parameters: Sequence[foxglove.Parameter]) -> list[foxglove.Parameter]:
        """Set ``/node.name`` parameters, atomically per node, through the node's validator.

        Called in an SDK thread; never raises.  Returns the values in force afterwards (the old
        ones where a request was rejected; the reason goes to the viewer as a status).
        """
        by_node: dict[str, list[tuple[str, foxglove.Parameter]]] = {}
        try:
            for parameter in parameters:
                node, name = _split_name(parameter.name)
                by_node.setdefault(node, []).append((name, parameter))
        except RequestError as err:
            self._tell_viewer(f"set parameters: {err}")
            return []
        in_force = []
        for node, items in by_node.items():
            try:
                self._set_on_node(node, items)
            except RequestError as err:
                self._tell_viewer(f"{node}: {err}")
            try:
                in_force += self._node_parameters(node, [name for name, _ in items])
            except RequestError as err:
                self._tell_viewer(f"{node}: {err}")
        return in_force

    def _set_on_node(self, node: str, items: list[tuple[str, foxglove.Parameter]]) -> None:
        client = self._client(node)
        request = [_to_ros(name, parameter) for name, parameter in items]
        result = _wait(
            client.set_parameters_atomically(request),
            self.settings.request_timeout_s,
            f"{node}/set_parameters_atomically",
        ).result
        text = ", ".join(f"{p.name}={p.value!r}" for p in request)
        if not result.successful:
            raise RequestError(f"rejected {text}: {result.reason}")
        self.get_logger().info(f"viewer set {text} on {node}")

    def _on_parameter_event(self, event: ParameterEvent) -> None:
        if not self.watched_parameters:
            return
        changed = [
            _to_viewer(f"{event.node}.{p.name}", p.value)
            for p in list(event.new_parameters) + list(event.changed_parameters)
            if f"{event.node}.{p.name}" in self.watched_parameters
        ]
        changed = [p for p in changed if p is not None]
        if changed:
            self.server.publish_parameter_values(changed)

    def _tell_viewer(self, message: str) -> None:
        """A rejected or failed request: a warning in the viewer and in the bridge's log."""
        self.get_logger().warning(message)
        self.server.publish_status(message, StatusLevel.Warning)

    # -- stop ----------------------------------------------------------------------------------

    def close(self) -> None:
        """Stop the server (viewers are disconnected) and close every channel."""
        server = getattr(self, "server", None)
        if server is not None:
            server.stop()
        for topic in self.topics.values():
            topic.channel.close()
        self.topics.clear()


def main(args: Sequence[str] | None = None) -> int:
    """Entry point of ``flexhinge-foxglove`` (``ros2 run flexhinge_foxglove foxglove``)."""
    return spin_nodes(lambda context: [FoxgloveBridge(context)], args)


if __name__ == "__main__":
    sys.exit(main())
