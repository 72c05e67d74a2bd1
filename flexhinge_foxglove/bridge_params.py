"""The one declaration of the Foxglove bridge node's parameters.

Pure Python (no rclpy): a `flexhinge_runtime.params.ParamSpec` list and its validator, which
`flexhinge_runtime.ros_params.ParameterBinding` declares on the node.
"""

from __future__ import annotations

import ipaddress
from dataclasses import dataclass
from typing import Any

from flexhinge_runtime.params import ParameterError, ParamSpec, spec_table

__all__ = ["BRIDGE_READ_ONLY", "BRIDGE_SPECS", "BridgeSettings", "validate_bridge"]

#: the addresses that keep the server on this host (the default, like the graph's discovery)
LOCAL_HOSTS = ("127.0.0.1", "::1", "localhost")

BRIDGE_SPECS: dict[str, ParamSpec] = spec_table(
    (
        ParamSpec(
            "host",
            str,
            "127.0.0.1",
            "",
            "address the WebSocket server listens on: 127.0.0.1 keeps it on this host; another "
            "address (e.g. 0.0.0.0 for every interface) opens it to the network",
        ),
        ParamSpec("port", int, 8765, "", "TCP port (0 = any free port)", low=0, high=65535),
        ParamSpec(
            "max_rate_hz",
            float,
            100.0,
            "Hz",
            "highest rate at which one topic is forwarded to the viewer (a 2 kHz loop topic is "
            "decimated to this, in wall time); 0 = every message",
            low=0.0,
            high=1_000_000.0,
        ),
        ParamSpec(
            "graph_period_s",
            float,
            1.0,
            "s",
            "wall time between two scans of the graph for new or vanished topics and services",
            low=0.05,
            high=3600.0,
        ),
        ParamSpec(
            "request_timeout_s",
            float,
            5.0,
            "s",
            "wall time to wait for a node's parameter or service answer",
            low=0.1,
            high=600.0,
        ),
        ParamSpec(
            "queue_depth",
            int,
            100,
            "messages",
            "depth of the bridge's best-effort subscriptions",
            low=1,
            high=100_000,
        ),
        ParamSpec(
            "exclude_topics",
            str,
            "",
            "",
            "comma-separated topics never advertised to the viewer",
        ),
        # Every node of the graph gets the shared /** section of the params file.
        ParamSpec(
            "sample_rate_hz",
            float,
            2000.0,
            "Hz",
            "sample rate of the rig (the shared params file's; the bridge does not use it)",
            low=1.0,
            high=100_000.0,
        ),
        ParamSpec(
            "time_mode",
            str,
            "lockstep",
            "",
            "time mode of the graph (the shared params file's; the bridge subscribes best "
            "effort in both)",
            choices=("lockstep", "realtime"),
        ),
    )
)
#: the server's address, and what it subscribes, are fixed for the process; the rate is live
BRIDGE_READ_ONLY = ("host", "port", "queue_depth", "sample_rate_hz", "time_mode")


@dataclass(frozen=True)
class BridgeSettings:
    """A validated bridge configuration."""

    host: str
    port: int
    min_period_ns: int  # 0 = every message
    graph_period_s: float
    request_timeout_s: float
    queue_depth: int
    exclude_topics: frozenset[str]

    @property
    def local_only(self) -> bool:
        """Whether the server stays on this host."""
        return self.host in LOCAL_HOSTS or _is_loopback(self.host)


def _is_loopback(host: str) -> bool:
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def _check_host(host: str) -> str:
    text = host.strip()
    if text == "localhost":
        return "127.0.0.1"
    try:
        ipaddress.ip_address(text)
    except ValueError:
        raise ParameterError(
            "host", f"host must be an IP address (127.0.0.1, ::1, 0.0.0.0, ...), got {host!r:.60}"
        ) from None
    return text


def validate_bridge(values: dict[str, Any]) -> BridgeSettings:
    """Validate a complete bridge parameter set.

    Raises
    ------
    ParameterError
        Naming the parameter and its allowed values.
    """
    v = {name: spec.check(values[name]) for name, spec in BRIDGE_SPECS.items()}
    exclude = frozenset(t.strip() for t in v["exclude_topics"].split(",") if t.strip())
    for name in exclude:
        if not name.startswith("/"):
            raise ParameterError(
                "exclude_topics", f"exclude_topics must be absolute names (/...), got {name!r}"
            )
    rate = v["max_rate_hz"]
    return BridgeSettings(
        host=_check_host(v["host"]),
        port=v["port"],
        min_period_ns=round(1e9 / rate) if rate > 0 else 0,
        graph_period_s=v["graph_period_s"],
        request_timeout_s=v["request_timeout_s"],
        queue_depth=v["queue_depth"],
        exclude_topics=exclude,
    )
