"""Live parameter changes over rclpy's parameter services, while the loop runs."""

from __future__ import annotations

import random
import subprocess
import sys
import time

import pytest
import yaml
from rig_harness import ComposedRig

from flexhinge_control.damper_params import DAMPER_SPECS
from flexhinge_runtime.param_cli import ParamClient

NODE = "/damper_a"


@pytest.fixture(scope="module")
def running_rig():
    """The composed graph, spinning in the background, with the plant stepping freely."""
    rig = ComposedRig(["nominal_holder:deflection_deg:=2.8"])
    rig.set("plant", max_steps=0)
    rig.spin_in_background()
    client = ParamClient(NODE, timeout_s=30.0)
    yield rig, client
    client.close()
    rig.close()


def _steps_advance(rig: ComposedRig, seconds: float = 0.3) -> int:
    start = rig.plant.step
    time.sleep(seconds)
    return rig.plant.step - start


@pytest.mark.parametrize(
    ("assignments", "reason"),
    [
        # outside the declared range: refused by rclpy from the descriptor's floating_point_range
        ([("zeta_c", 1.5)], "zeta_c out of range Min: 0.0, Max: 1.0, value: 1.5"),
        # on the excluded end of (0, 1]: the declared range holds it, the node's validator does not
        ([("zeta_c", 0.0)], "zeta_c must be in (0, 1], got 0"),
        ([("law", 3)], "law must be a string"),
        ([("law", "lqr")], "law must be one of 'off', 'ppf', 'rfc'"),
        ([("no_such_parameter", 1.0)], "unknown parameter 'no_such_parameter'"),
        ([("gain_ratio", True)], "gain_ratio must be a number"),
        ([("law", "ppf"), ("gm", 0.0)], "gm must be set (> 0)"),  # inconsistent combination
        (
            [("law", "ppf"), ("gm", 48.0), ("omega_par_hz", 41.0), ("freq_ratio", 30.0)],
            "freq_ratio out of range Min: 0.1, Max: 10.0",
        ),
        ([("sample_rate_hz", 1000.0)], "read-only parameter: sample_rate_hz"),
    ],
)
def test_a_rejected_request_names_the_parameter_and_changes_nothing(
    running_rig, assignments, reason
):
    rig, client = running_rig
    before = client.dump()
    accepted, why = client.set(assignments)
    assert not accepted
    assert reason in why
    assert client.dump() == before
    assert _steps_advance(rig) > 0  # the loop keeps running


def test_an_integer_is_accepted_for_a_double_and_stored_as_one(running_rig):
    rig, client = running_rig
    accepted, why = client.set([("zeta_c", 1)])
    assert accepted, why
    assert client.get(["zeta_c"]) == {"zeta_c": 1.0}
    assert isinstance(client.get(["zeta_c"])["zeta_c"], float)
    assert rig.node("damper_a").damper.settings.zeta_c == 1.0
    assert client.set([("zeta_c", 0.12)])[0]


def test_parameters_that_change_together_change_in_one_atomic_request(running_rig):
    rig, client = running_rig
    damper = rig.node("damper_a")
    generation = damper.generation
    accepted, why = client.set(
        [
            ("law", "ppf"),
            ("gm", 48.4),
            ("omega_par_hz", 41.0),
            ("gain_ratio", 0.51),
            ("zeta_c", 0.12),
            ("freq_ratio", 1.3),
        ]
    )
    assert accepted, why
    assert damper.generation == generation + 1  # one switch, not six
    s = damper.damper.settings
    assert (s.law, s.effective_gain, s.effective_omega_c_hz) == ("ppf", 0.51 * 48.4, 1.3 * 41.0)
    assert client.set([("law", "off")])[0]


def test_hundreds_of_random_requests_leave_the_graph_running_and_consistent(running_rig):
    rig, client = running_rig
    rng = random.Random(11)
    names = list(DAMPER_SPECS) + ["bogus", "sample_rate_hz", "time_mode"]
    values = [
        0,
        1,
        -1,
        0.5,
        1e9,
        -1e9,
        float("nan"),
        float("inf"),
        True,
        "ppf",
        "rfc",
        "off",
        "normalised",
        "absolute",
        "",
        [1.0, 2.0],
        41.0,
        48.0,
        0.12,
        1.3,
        2500.0,
    ]
    accepted = 0
    all_names = client.list()
    current = client.get(all_names)
    for _ in range(300):
        request = [(rng.choice(names), rng.choice(values)) for _ in range(rng.randint(1, 3))]
        request = list(dict(request).items())
        ok, why = client.set(request)
        after = client.get(all_names)
        if ok:
            accepted += 1
            for name, value in request:
                assert after[name] == value or (value == 1 and after[name] == 1.0)
                current[name] = after[name]
        else:
            assert why, request
        assert after == current, (request, why)  # a rejection changed nothing
    assert 0 < accepted < 300
    assert _steps_advance(rig) > 0
    assert not rig.plant.fault
    # the damper still runs the law its parameters say
    assert rig.node("damper_a").damper.settings.law == current["law"]
    client.set([("law", "off")])


def test_the_param_command_line(running_rig, tmp_path):
    def cli(*args: str) -> subprocess.CompletedProcess:
        return subprocess.run(
            [sys.executable, "-m", "flexhinge_runtime.param_cli", *args],
            capture_output=True,
            text=True,
            timeout=60,
        )

    done = cli("set", "/nominal_holder", "deflection_deg:=5.7")
    assert done.returncode == 0, done.stderr
    assert cli("get", "/nominal_holder", "deflection_deg").stdout.strip() == "deflection_deg: 5.7"
    rejected = cli("set", "/nominal_holder", "deflection_deg:=20")
    assert rejected.returncode == 1
    assert "deflection_deg out of range Min: -10.0, Max: 10.0, value: 20.0" in rejected.stderr
    assert "crossover_hz" in cli("list", "/nominal_holder").stdout.split()
    dump = tmp_path / "holder.yaml"
    assert cli("dump", "/nominal_holder", "--output", str(dump)).returncode == 0
    params = yaml.safe_load(dump.read_text())["/nominal_holder"]["ros__parameters"]
    assert params["deflection_deg"] == 5.7 and params["crossover_hz"] == 5.0
    params["deflection_deg"] = 2.8  # a dump, edited, loads back (read-only values unchanged)
    dump.write_text(yaml.safe_dump({"/nominal_holder": {"ros__parameters": params}}))
    assert cli("load", "/nominal_holder", str(dump)).returncode == 0
    assert cli("get", "/nominal_holder", "deflection_deg").stdout.strip() == "deflection_deg: 2.8"
    params["calibration"], params["deflection_deg"] = "rig", 8.5
    dump.write_text(yaml.safe_dump({"/nominal_holder": {"ros__parameters": params}}))
    loaded = cli("load", "/nominal_holder", str(dump))
    assert loaded.returncode == 1 and "read-only parameter: calibration" in loaded.stderr
    assert cli("get", "/nominal_holder", "deflection_deg").stdout.strip() == "deflection_deg: 2.8"
    missing = cli("--timeout", "1", "get", "/no_such_node", "x")
    assert missing.returncode == 2 and "did not offer its parameter services" in missing.stderr
