"""Parameters from every entry point, as people type them, against a damper node in its own process.

The client side is rclpy's own: `AsyncParameterClient` (set, describe) and values typed by
`rclpy.parameter.get_parameter_value`, exactly as ``ros2 param set`` types them; ``ros2 param
dump`` is reproduced with rclpy's list/get services and ``yaml.dump`` (as ros2param's dump verb
writes it) and loaded back with `AsyncParameterClient.load_parameter_file`, which ``ros2 param
load`` calls.
"""

from __future__ import annotations

import math
import subprocess
import sys
import time
from collections.abc import Iterator

import pytest
import rclpy
import yaml
from rcl_interfaces.msg import Parameter as ParameterMsg
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import get_parameter_value, parameter_value_to_python
from rclpy.parameter_client import AsyncParameterClient

from flexhinge_bringup.bringup import node_command
from flexhinge_runtime.param_cli import first_contact

NODE = "/damper_a"
# read-only: the rate and time mode of the loop, and rclpy's own start_type_description_service
READ_ONLY = {"sample_rate_hz", "time_mode", "start_type_description_service"}


class Client:
    """rclpy's parameter client for one node, blocking."""

    def __init__(self, node_name: str = NODE) -> None:
        self.context = Context()
        rclpy.init(args=[], context=self.context)
        self.node = rclpy.create_node("test_param_client", context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.client = AsyncParameterClient(self.node, node_name)
        assert self.client.wait_for_services(timeout_sec=60.0), f"{node_name} not up"
        # services up is not responses deliverable (`first_contact` says why)
        assert first_contact(self.client, self._spin_until, 60.0), f"{node_name} not answering"

    def _spin_until(self, future, timeout_s: float) -> None:
        self.executor.spin_until_future_complete(future, timeout_sec=timeout_s)

    def wait(self, future):
        self.executor.spin_until_future_complete(future, timeout_sec=30.0)
        assert future.done()
        return future.result()

    def set_typed(self, name: str, text: str):
        """``ros2 param set NODE name text``."""
        msg = ParameterMsg(name=name, value=get_parameter_value(text))
        return self.wait(self.client.set_parameters([msg])).results[0]

    def get(self, *names: str) -> dict:
        values = self.wait(self.client.get_parameters(list(names))).values
        return {n: parameter_value_to_python(v) for n, v in zip(names, values, strict=True)}

    def describe(self, *names: str) -> dict:
        descriptors = self.wait(self.client.describe_parameters(list(names))).descriptors
        return {d.name: d for d in descriptors}

    def dump_yaml(self) -> str:
        """What ``ros2 param dump NODE`` prints."""
        names = sorted(self.wait(self.client.list_parameters()).result.names)
        return yaml.dump({NODE: {"ros__parameters": self.get(*names)}}, default_flow_style=False)

    def load(self, path: str) -> dict:
        """``ros2 param load NODE path``: one result per parameter of the file."""
        results = self.wait(self.client.load_parameter_file(path)).results
        names = [n for n in yaml.safe_load(open(path))[NODE]["ros__parameters"]]
        return dict(zip(names, results, strict=True))

    def close(self) -> None:
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)


def _start(*ros_args: str) -> subprocess.Popen:
    return subprocess.Popen(
        node_command("damper_a", list(ros_args)),
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )


def _stop(proc: subprocess.Popen) -> str:
    proc.send_signal(2)
    out, _ = proc.communicate(timeout=30)
    assert proc.returncode == 0, out
    for word in ("Traceback", "FATAL", "ERROR", "Exception"):
        assert word not in out, out
    return out


@pytest.fixture()
def damper(request) -> Iterator[Client]:
    proc = _start(*getattr(request, "param", ()))
    client = Client()
    try:
        yield client
    finally:
        client.close()
        _stop(proc)


@pytest.mark.parametrize("damper", [("-p", "law:=off", "-p", "gm:=1e3")], indirect=True)
def test_law_off_and_numbers_as_typed_at_start_up(damper: Client) -> None:
    """``-p law:=off`` (YAML: false) is the law 'off'; ``-p gm:=1e3`` is 1000.0."""
    assert damper.get("law", "gm") == {"law": "off", "gm": 1000.0}


def test_law_off_and_numbers_from_a_params_file(tmp_path) -> None:
    params = tmp_path / "damper.yaml"
    params.write_text("damper_a:\n  ros__parameters:\n    law: off\n    gm: 1e3\n    zeta_c: 1\n")
    proc = _start("--params-file", str(params))
    client = Client()
    try:
        values = client.get("law", "gm", "zeta_c")
        assert values == {"law": "off", "gm": 1000.0, "zeta_c": 1.0}
        assert [type(v) for v in values.values()] == [str, float, float]
    finally:
        client.close()
        _stop(proc)


def test_ros2_param_set_law_off_and_numbers_as_typed(damper: Client) -> None:
    """``ros2 param set /damper_a law ppf`` ... ``law off``, ``gm 1e3``: accepted, stored typed."""
    for name, text in (("gm", "48.4"), ("omega_par_hz", "41"), ("law", "ppf")):
        result = damper.set_typed(name, text)
        assert result.successful, result.reason
    assert damper.get("law") == {"law": "ppf"}
    result = damper.set_typed("law", "off")
    assert result.successful, result.reason
    assert damper.get("law", "gm", "omega_par_hz") == {
        "law": "off",
        "gm": 48.4,
        "omega_par_hz": 41.0,
    }
    assert damper.set_typed("gm", "1e3").successful
    assert damper.get("gm") == {"gm": 1000.0}
    wrong = damper.set_typed("law", "on")  # no law 'on': refused, naming the choices
    assert not wrong.successful and "'off', 'ppf', 'rfc'" in wrong.reason
    assert damper.get("law") == {"law": "off"}


def test_dump_then_load_round_trips(damper: Client, tmp_path) -> None:
    """A dump loads back unchanged; only read-only parameters are refused, as on any ROS node."""
    for name, text in (("gm", "48.4"), ("omega_par_hz", "41"), ("law", "ppf")):
        assert damper.set_typed(name, text).successful
    assert damper.set_typed("law", "off").successful
    dump = tmp_path / "damper_a.yaml"
    dump.write_text(damper.dump_yaml())
    assert "law: 'off'" in dump.read_text()
    assert damper.set_typed("law", "ppf").successful
    results = damper.load(str(dump))
    failed = {name: r.reason for name, r in results.items() if not r.successful}
    assert set(failed) == READ_ONLY, failed
    assert all("read-only" in reason for reason in failed.values())
    assert damper.dump_yaml() == dump.read_text()


def test_param_cli_sets_law_off(damper: Client) -> None:
    def cli(*args: str) -> subprocess.CompletedProcess:
        return subprocess.run(
            [sys.executable, "-m", "flexhinge_runtime.param_cli", *args],
            capture_output=True,
            text=True,
            timeout=60,
        )

    done = cli("set", NODE, "law:=ppf", "gm:=1e3", "omega_par_hz:=41")
    assert done.returncode == 0, done.stderr
    assert damper.get("law", "gm") == {"law": "ppf", "gm": 1000.0}
    done = cli("set", NODE, "law:=off")
    assert done.returncode == 0, done.stderr
    assert damper.get("law") == {"law": "off"}


def test_describe_shows_ranges_and_read_only(damper: Client) -> None:
    """floating_point_range / integer_range and read_only from the spec tables."""
    d = damper.describe("zeta_c", "freq_ratio", "gm", "state_publish_every", "sample_rate_hz")
    zeta = d["zeta_c"].floating_point_range[0]
    assert (zeta.from_value, zeta.to_value, zeta.step) == (0.0, 1.0, 0.0)
    assert "0 itself is excluded" in d["zeta_c"].description
    ratio = d["freq_ratio"].floating_point_range[0]
    assert (ratio.from_value, ratio.to_value) == (0.1, 10.0)
    assert "checked by the node" not in d["freq_ratio"].description  # closed: ROS says it all
    gm = d["gm"].floating_point_range[0]
    assert gm.from_value == 0.0 and gm.to_value == sys.float_info.max
    assert "open-ended" in d["gm"].description
    every = d["state_publish_every"].integer_range[0]
    assert (every.from_value, every.to_value, every.step) == (1, 1_000_000, 1)
    assert d["sample_rate_hz"].read_only and not d["zeta_c"].read_only
    assert not math.isinf(gm.to_value)


def _follows_clock(client: Client) -> bool:
    """Whether the damper subscribes to /clock (rclpy's time source does only with sim time).

    Its subscriptions are looked up once the graph knows the node and its loop subscription
    (discovery of a node's name and endpoints lags behind its services on a busy machine).
    """
    deadline = time.monotonic() + 30.0
    topics_seen: set[str] = set()
    while time.monotonic() < deadline and "/rig/sensors" not in topics_seen:
        if "damper_a" in client.node.get_node_names():
            names = client.node.get_subscriber_names_and_types_by_node("damper_a", "/")
            topics_seen = {topic for topic, _ in names}
        time.sleep(0.1)
    assert "/rig/sensors" in topics_seen, "damper_a's subscriptions were not discovered"
    settle = time.monotonic() + 2.0  # the rest of its endpoints arrive within this
    while time.monotonic() < settle and "/clock" not in topics_seen:
        names = client.node.get_subscriber_names_and_types_by_node("damper_a", "/")
        topics_seen = {topic for topic, _ in names}
        time.sleep(0.1)
    return "/clock" in topics_seen


def test_lockstep_follows_clock_without_a_params_file(damper: Client) -> None:
    """``use_sim_time`` defaults to true in lockstep; its description says so."""
    assert damper.get("time_mode", "use_sim_time") == {
        "time_mode": "lockstep",
        "use_sim_time": True,
    }
    assert _follows_clock(damper)
    description = damper.describe("use_sim_time")["use_sim_time"].description
    assert "true when time_mode is lockstep" in description


@pytest.mark.parametrize(
    ("ros_args", "expected"),
    [
        (("-p", "time_mode:=realtime"), False),
        (("-p", "use_sim_time:=false"), False),
        (("-p", "time_mode:=realtime", "-p", "use_sim_time:=true"), True),
    ],
)
def test_use_sim_time_follows_time_mode_unless_given(ros_args, expected) -> None:
    proc = _start(*ros_args)
    client = Client()
    try:
        assert client.get("use_sim_time") == {"use_sim_time": expected}
        assert _follows_clock(client) is expected
    finally:
        client.close()
        _stop(proc)
