"""``flexhinge-service``: list the graph's services and call one, as ``ros2 service`` does.

ros2cli is not installable on every machine that runs the emulator; this small command calls the
rig's services, e.g. the plant's fault reset::

    flexhinge-service list
    flexhinge-service call /plant/reset_fault                 # std_srvs/srv/Trigger
    flexhinge-service call /some/switch data:=true            # std_srvs/srv/SetBool
    flexhinge-service call /x std_srvs/srv/Trigger --timeout 5

The service type is looked up in the graph unless given (``pkg/srv/Name``).  Request fields are
given as ``name:=value`` (typed as YAML, like ``ros2 param set``); a field the request does not
have is refused with the list of its fields.  The response is printed one field per line.

Exit codes: 0 the call succeeded (and, for a response with a ``success`` field, it is true),
1 the service answered ``success: false`` (its ``message`` is printed), 2 usage error, unknown
type or field, or the service did not answer.
"""

from __future__ import annotations

import argparse
import importlib
import sys
import time
from collections.abc import Sequence
from typing import Any

import yaml

EXIT_OK, EXIT_REFUSED, EXIT_UNREACHABLE = 0, 1, 2


class ServiceCliError(Exception):
    """A call that could not be made (usage, unknown type, unreachable service)."""


def service_class(type_name: str) -> type:
    """The Python class of a service type ``pkg/srv/Name``.

    Raises
    ------
    ServiceCliError
        If the name is not of that form or no such type is installed.
    """
    parts = type_name.split("/")
    if len(parts) != 3 or parts[1] != "srv" or not all(parts):
        raise ServiceCliError(f"service type must be pkg/srv/Name, got {type_name!r}")
    package, _, name = parts
    try:
        cls = getattr(importlib.import_module(f"{package}.srv"), name)
    except (ImportError, AttributeError):
        raise ServiceCliError(f"service type {type_name} is not installed here") from None
    return cls


def fill_request(cls: type, assignments: Sequence[str]) -> Any:
    """A request of service class ``cls`` with the fields ``name:=value`` set."""
    request = cls.Request()
    fields = request.get_fields_and_field_types()
    for text in assignments:
        name, found, raw = text.partition(":=")
        if not found:
            raise ServiceCliError(f"expected field:=value, got {text!r}")
        if name not in fields:
            known = ", ".join(fields) or "none"
            raise ServiceCliError(f"the request has no field {name!r}; its fields: {known}")
        try:
            value = yaml.safe_load(raw) if raw.strip() else raw
        except yaml.YAMLError:
            value = raw
        try:
            setattr(request, name, value)
        except (AssertionError, TypeError, ValueError):
            raise ServiceCliError(
                f"field {name} is {fields[name]}, got {type(value).__name__} {raw!r}"
            ) from None
    return request


def response_lines(response: Any) -> list[str]:
    """The response, one ``field: value`` line per field."""
    return [f"{n}: {getattr(response, n)}" for n in response.get_fields_and_field_types()]


class ServiceCaller:
    """A client node of its own context that finds and calls services of the graph."""

    def __init__(self, timeout_s: float = 10.0) -> None:
        import rclpy
        from rclpy.context import Context
        from rclpy.executors import SingleThreadedExecutor

        self.timeout_s = timeout_s
        self._context = Context()
        rclpy.init(args=[], context=self._context)
        self._node = rclpy.create_node(
            "flexhinge_service_cli",
            context=self._context,
            start_parameter_services=False,
            enable_rosout=False,
        )
        self._executor = SingleThreadedExecutor(context=self._context)
        self._executor.add_node(self._node)

    def services(self, settle_s: float = 3.5) -> list[tuple[str, list[str]]]:
        """Services of the graph with their types, once discovery has settled.

        Discovery of a graph's endpoints comes in bursts; an announcement lost on a busy
        machine is repaired at the reliable writers' heartbeat period (3 s by default in Fast
        DDS).  The list is taken when it has not changed for ``settle_s`` (a heartbeat and a
        margin), or at the timeout; with a 1 s window a service announced last
        (``/plant/reset_fault``) was missing from about one listing in a full test run.
        """
        deadline = time.monotonic() + self.timeout_s
        seen = sorted(self._node.get_service_names_and_types())
        stable_since = time.monotonic()
        while time.monotonic() < deadline and time.monotonic() - stable_since < settle_s:
            time.sleep(0.1)
            now = sorted(self._node.get_service_names_and_types())
            if now != seen:
                seen, stable_since = now, time.monotonic()
        return seen

    def type_of(self, service: str) -> str:
        """The type of ``service`` as the graph announces it, waiting up to the timeout."""
        deadline = time.monotonic() + self.timeout_s
        while True:
            for name, types in self._node.get_service_names_and_types():
                if name == service and types:
                    return types[0]
            if time.monotonic() > deadline:
                raise ServiceCliError(
                    f"no service {service} in the graph within {self.timeout_s} s"
                )
            time.sleep(0.1)

    def call(self, service: str, cls: type, request: Any) -> Any:
        """Call ``service`` and return its response."""
        client = self._node.create_client(cls, service)
        if not client.wait_for_service(timeout_sec=self.timeout_s):
            raise ServiceCliError(f"service {service} did not come up within {self.timeout_s} s")
        future = client.call_async(request)
        self._executor.spin_until_future_complete(future, timeout_sec=self.timeout_s)
        if not future.done():
            raise ServiceCliError(f"service {service} did not answer within {self.timeout_s} s")
        return future.result()

    def close(self) -> None:
        """Release the client node and its context."""
        import rclpy

        self._executor.shutdown()
        self._node.destroy_node()
        rclpy.try_shutdown(context=self._context)


def build_parser() -> argparse.ArgumentParser:
    """The command-line interface."""
    parser = argparse.ArgumentParser(prog="flexhinge-service", description=__doc__.split("\n\n")[0])
    parser.add_argument(
        "--timeout", type=float, default=10.0, help="seconds to wait for the service (> 0)"
    )
    sub = parser.add_subparsers(dest="command", required=True)
    sub.add_parser("list", help="list the graph's services and their types")
    p = sub.add_parser("call", help="call a service: SERVICE [pkg/srv/Type] [field:=value ...]")
    p.add_argument("service", help="service name, e.g. /plant/reset_fault")
    p.add_argument("arguments", nargs="*", help="optional type pkg/srv/Name, then field:=value")
    return parser


def _call(caller: ServiceCaller, service: str, arguments: list[str]) -> int:
    type_name = arguments.pop(0) if arguments and ":=" not in arguments[0] else None
    cls = service_class(type_name or caller.type_of(service))
    response = caller.call(service, cls, fill_request(cls, arguments))
    print("\n".join(response_lines(response)))
    if getattr(response, "success", True) is False:
        return EXIT_REFUSED
    return EXIT_OK


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``flexhinge-service``."""
    parser = build_parser()
    args = parser.parse_args(argv)
    if not args.timeout > 0:
        parser.error(f"--timeout must be > 0 s, got {args.timeout:g}")
    caller = None
    try:
        if args.command == "call":
            service = args.service if args.service.startswith("/") else "/" + args.service
            if args.arguments and ":=" not in args.arguments[0]:
                service_class(args.arguments[0])  # a bad type is refused before any ROS start
        caller = ServiceCaller(timeout_s=args.timeout)
        if args.command == "list":
            for name, types in caller.services():
                print(f"{name} [{', '.join(types)}]")
            return EXIT_OK
        return _call(caller, service, list(args.arguments))
    except ServiceCliError as err:
        print(f"flexhinge-service: {err}", file=sys.stderr)
        return EXIT_UNREACHABLE
    finally:
        if caller is not None:
            caller.close()


if __name__ == "__main__":
    sys.exit(main())
