"""``flexhinge-param``: get, set, list and dump node parameters over rclpy's parameter services.

ros2cli is not installable on every machine that runs the emulator, so this small command does
what ``ros2 param`` does for the rig's nodes::

    flexhinge-param list /damper_a
    flexhinge-param get /damper_a law gain_ratio
    flexhinge-param set /damper_a law:=ppf gain_ratio:=0.51 zeta_c:=0.12 freq_ratio:=1.3
    flexhinge-param dump /damper_a --output damper_a.yaml
    flexhinge-param load /damper_a damper_a.yaml    # read-only values equal to the live ones
                                                    # (as in a dump) are left out

Values are typed by rclpy exactly as ``ros2 param set`` types them (YAML 1.1): ``1`` is an
integer, ``1.0`` a double, ``true`` (and ``off``) a bool, ``[1.0, 2.0]`` a double array, anything
else a string; the node converts them to the declared type (``law:=off``, ``gm:=1e3``).  Several
``name:=value`` pairs are set in ONE atomic request: either all are accepted or none is.

Exit codes: 0 success, 1 the node rejected the request (the reason is printed), 2 usage error or
the node did not answer.
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Callable, Sequence
from typing import Any

import yaml

EXIT_OK, EXIT_REJECTED, EXIT_UNREACHABLE = 0, 1, 2


class ParamCliError(Exception):
    """A request that could not be made (usage, unreachable node)."""


def parse_assignment(text: str) -> tuple[str, Any]:
    """Split ``name:=value`` (or ``name=value``) and type the value as ``ros2 param set`` does.

    The value is typed by rclpy's own `rclpy.parameter.get_parameter_value` (YAML 1.1, the reading
    ``ros2 param set`` uses): ``off`` is a bool there and ``1e3`` a string; the node's parameter
    mechanism converts such values to the declared type (``law:=off`` is the law ``'off'``).

    Parameters
    ----------
    text : str
        The assignment as typed on the command line.

    Returns
    -------
    tuple
        ``(name, value)`` with value an int, float, bool, str or a homogeneous list of those.
    """
    from rclpy.parameter import get_parameter_value, parameter_value_to_python

    sep = ":=" if ":=" in text else "="
    name, found, raw = text.partition(sep)
    if not found or not name.strip():
        raise ParamCliError(f"expected name:=value, got {text!r}")
    try:
        value = parameter_value_to_python(get_parameter_value(raw))
    except yaml.YAMLError:
        value = raw
    return name.strip(), value


#: seconds after which a first-contact request with no answer is sent again (`first_contact`)
FIRST_CONTACT_RETRY_S = 1.0


def first_contact(client: Any, spin_until: Callable[[Any, float], None], timeout_s: float) -> bool:
    """One answered round trip on each parameter service of ``client``'s node.

    ``wait_for_services`` tells that the node's services are there, not that the node has
    matched this client's response readers: rmw_fastrtps waits 100 ms for that, then drops the
    response (the node logs "failed to send response (timeout)"), and the request is never
    answered.  Requests without effect (empty lists) are sent again every
    `FIRST_CONTACT_RETRY_S` until each service has answered once; later requests are answered.

    Parameters
    ----------
    client : rclpy.parameter_client.AsyncParameterClient
        Client of one node.
    spin_until : callable
        ``spin_until(future, timeout_s)``: spins the client's executor until ``future`` is done
        or ``timeout_s`` has passed.
    timeout_s : float
        Time for all four round trips.

    Returns
    -------
    bool
        Whether every service answered within ``timeout_s``.
    """
    deadline = time.monotonic() + timeout_s
    requests = (
        client.list_parameters,
        lambda: client.get_parameters([]),
        lambda: client.describe_parameters([]),
        lambda: client.set_parameters([]),
    )
    for request in requests:
        future = request()
        while True:
            left_s = deadline - time.monotonic()
            if left_s <= 0:
                return False
            spin_until(future, min(FIRST_CONTACT_RETRY_S, left_s))
            if future.done():
                break
            future = request()
    return True


def _to_parameter(name: str, value: Any):
    from rclpy.parameter import Parameter

    return Parameter(name, value=value)


class ParamClient:
    """Blocking wrapper around `rclpy.parameter_client.AsyncParameterClient` for one node."""

    def __init__(self, node_name: str, timeout_s: float = 10.0) -> None:
        import rclpy
        from rclpy.context import Context
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.parameter_client import AsyncParameterClient

        self.node_name = node_name if node_name.startswith("/") else "/" + node_name
        self.timeout_s = timeout_s
        self._context = Context()
        rclpy.init(args=[], context=self._context)
        self._node = rclpy.create_node(
            "flexhinge_param_cli",
            context=self._context,
            start_parameter_services=False,
            enable_rosout=False,
        )
        self._executor = SingleThreadedExecutor(context=self._context)
        self._executor.add_node(self._node)
        self._client = AsyncParameterClient(self._node, self.node_name)
        if not self._client.wait_for_services(timeout_sec=timeout_s):
            self.close()
            raise ParamCliError(
                f"node {self.node_name} did not offer its parameter services within {timeout_s} s"
            )
        if not first_contact(self._client, self._spin_until, timeout_s):
            self.close()
            raise ParamCliError(f"node {self.node_name} did not answer within {timeout_s} s")

    def _spin_until(self, future, timeout_s: float) -> None:
        self._executor.spin_until_future_complete(future, timeout_sec=timeout_s)

    def _wait(self, future):
        self._spin_until(future, self.timeout_s)
        if not future.done():
            raise ParamCliError(f"node {self.node_name} did not answer within {self.timeout_s} s")
        return future.result()

    def list(self) -> list[str]:
        """Names of the node's parameters, sorted."""
        return sorted(self._wait(self._client.list_parameters()).result.names)

    def get(self, names: Sequence[str]) -> dict[str, Any]:
        """Current values; raises ParamCliError for names the node does not have."""
        from rcl_interfaces.msg import ParameterType
        from rclpy.parameter import parameter_value_to_python

        values = self._wait(self._client.get_parameters(list(names))).values
        result = {}
        for name, value in zip(names, values, strict=True):
            if value.type == ParameterType.PARAMETER_NOT_SET:
                raise ParamCliError(f"node {self.node_name} has no parameter {name!r}")
            result[name] = parameter_value_to_python(value)
        return result

    def read_only(self, names: Sequence[str]) -> set[str]:
        """Which of ``names`` the node declares read-only (settable only at start-up)."""
        descriptors = self._wait(self._client.describe_parameters(list(names))).descriptors
        return {d.name for d in descriptors if d.read_only}

    def set(self, assignments: Sequence[tuple[str, Any]]) -> tuple[bool, str]:
        """Set all parameters in one atomic request; returns ``(accepted, reason)``."""
        params = [_to_parameter(n, v) for n, v in assignments]
        result = self._wait(self._client.set_parameters_atomically(params)).result
        return bool(result.successful), result.reason

    def dump(self) -> dict[str, Any]:
        """All parameters as ``{node: {ros__parameters: {...}}}`` (the ``--params-file`` form)."""
        names = self.list()
        values = self.get(names) if names else {}
        tree: dict[str, Any] = {}
        for name, value in values.items():
            level = tree
            *parents, leaf = name.split(".")
            for part in parents:
                level = level.setdefault(part, {})
            level[leaf] = value
        return {self.node_name: {"ros__parameters": tree}}

    def close(self) -> None:
        """Release the client node and its context."""
        import rclpy

        self._executor.shutdown()
        self._node.destroy_node()
        rclpy.try_shutdown(context=self._context)


def load_params_file(path: str, node_name: str) -> list[tuple[str, Any]]:
    """Parameters for ``node_name`` from a ``--params-file`` style YAML (``/**`` applies too).

    Read with rclpy's `rclpy.parameter.parameter_dict_from_yaml_file` (as ``ros2 param load``
    does), wildcard section first so that the node's own section overrides it.
    """
    from rclpy.parameter import parameter_dict_from_yaml_file, parameter_value_to_python

    bare = node_name.strip("/")
    found = None
    try:
        for section in ("/" + bare, bare, "/**"):
            try:
                found = parameter_dict_from_yaml_file(
                    path, use_wildcard=True, target_nodes=[section]
                )
                break
            except RuntimeError as err:
                if "does not contain parameters for" not in str(err):
                    raise ParamCliError(f"{path}: {err}") from None
    except OSError as err:
        raise ParamCliError(f"{path}: cannot read: {err.strerror}") from None
    except yaml.YAMLError as err:
        first = str(err).splitlines()[0] if str(err) else type(err).__name__
        raise ParamCliError(f"{path}: not valid YAML: {first}") from None
    except (TypeError, AttributeError):
        raise ParamCliError(
            f"{path}: expected a mapping of node names to ros__parameters"
        ) from None
    if not found:
        raise ParamCliError(f"{path}: no ros__parameters for node {node_name}")
    return [(name, parameter_value_to_python(msg.value)) for name, msg in found.items()]


def _drop_unchanged_read_only(
    client: ParamClient, assignments: list[tuple[str, Any]]
) -> list[tuple[str, Any]]:
    """Leave out read-only parameters a file sets to their current value (e.g. a dump)."""
    names = [n for n, _ in assignments]
    fixed = client.read_only(names)
    current = client.get(sorted(fixed)) if fixed else {}
    return [(n, v) for n, v in assignments if n not in fixed or current[n] != v]


def build_parser() -> argparse.ArgumentParser:
    """The command-line interface."""
    parser = argparse.ArgumentParser(prog="flexhinge-param", description=__doc__.split("\n\n")[0])
    parser.add_argument("--timeout", type=float, default=10.0, help="seconds to wait for the node")
    sub = parser.add_subparsers(dest="command", required=True)
    p = sub.add_parser("list", help="list parameter names")
    p.add_argument("node")
    p = sub.add_parser("get", help="print parameter values")
    p.add_argument("node")
    p.add_argument("names", nargs="+")
    p = sub.add_parser("set", help="set parameters atomically: name:=value ...")
    p.add_argument("node")
    p.add_argument("assignments", nargs="+")
    p = sub.add_parser("dump", help="all parameters as --params-file YAML")
    p.add_argument("node")
    p.add_argument("--output", "-o", help="write to this file instead of stdout")
    p = sub.add_parser(
        "load", help="set the node's parameters from a --params-file YAML, atomically"
    )
    p.add_argument("node")
    p.add_argument("file")
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``flexhinge-param``."""
    args = build_parser().parse_args(argv)
    client = None
    try:
        assignments = None
        if args.command == "set":
            assignments = [parse_assignment(a) for a in args.assignments]
        elif args.command == "load":
            assignments = load_params_file(args.file, args.node)
        client = ParamClient(args.node, timeout_s=args.timeout)
        if args.command == "list":
            print("\n".join(client.list()))
        elif args.command == "get":
            for name, value in client.get(args.names).items():
                print(f"{name}: {value!r}")
        elif assignments is not None:
            if args.command == "load":
                assignments = _drop_unchanged_read_only(client, assignments)
            accepted, reason = client.set(assignments)
            if not accepted:
                print(f"rejected by {client.node_name}: {reason}", file=sys.stderr)
                return EXIT_REJECTED
            print(f"set {', '.join(n for n, _ in assignments)} on {client.node_name}")
        elif args.command == "dump":
            text = yaml.safe_dump(client.dump(), sort_keys=True)
            if args.output:
                with open(args.output, "w") as f:
                    f.write(text)
            else:
                print(text, end="")
    except ParamCliError as err:
        print(f"flexhinge-param: {err}", file=sys.stderr)
        return EXIT_UNREACHABLE
    finally:
        if client is not None:
            client.close()
    return EXIT_OK


if __name__ == "__main__":
    sys.exit(main())
