"""``flexhinge-service``: the plant's fault is reset from the command line, over its service."""

from __future__ import annotations

import subprocess
import sys
import time

import pytest
from rclpy.parameter import Parameter
from rig_harness import ComposedRig

from flexhinge_runtime.param_cli import ParamClient


def _cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "flexhinge_runtime.service_cli", *args],
        capture_output=True,
        text=True,
        timeout=120,
    )


@pytest.fixture(scope="module")
def running_rig():
    rig = ComposedRig(["nominal_holder:deflection_deg:=2.8"])
    rig.set("plant", max_steps=0)
    rig.spin_in_background()
    client = ParamClient("/plant", timeout_s=30.0)
    yield rig, client
    client.close()
    rig.close()


def _wait_for(condition, timeout_s: float = 60.0) -> None:
    deadline = time.monotonic() + timeout_s
    while not condition():
        assert time.monotonic() < deadline, "condition not reached"
        time.sleep(0.05)


def test_reset_fault_from_the_command_line(running_rig) -> None:
    rig, client = running_rig
    _wait_for(lambda: abs(rig.plant.rig.true_output[0]) > 0.01)  # the stage moves to 2.8 deg
    listed = _cli("list")
    assert listed.returncode == 0, listed.stderr
    assert "/plant/reset_fault [std_srvs/srv/Trigger]" in listed.stdout.splitlines()
    nothing = _cli("call", "/plant/reset_fault")
    assert nothing.returncode == 0, nothing.stderr
    assert nothing.stdout.splitlines() == ["success: True", "message: no fault"]

    # the angle is already beyond 0.1 deg: the next step trips, and the plant holds there, so
    # the cause persists (running on, the unheld stage would swing through 0 deg, where a reset
    # is rightly accepted)
    def trip_and_hold():
        plant = rig.plant
        limits = [
            Parameter("theta_trip_deg", value=0.1),
            Parameter("max_steps", value=plant.step + 1),
        ]
        return plant.set_parameters_atomically(limits)

    assert rig.call_in_loop(trip_and_hold).successful
    _wait_for(lambda: bool(rig.plant.fault))
    assert "theta" in rig.plant.fault
    refused = _cli("call", "/plant/reset_fault", "std_srvs/srv/Trigger")
    assert refused.returncode == 1
    assert refused.stdout.splitlines()[0] == "success: False"
    assert "cannot reset yet" in refused.stdout
    assert rig.plant.fault
    assert client.set([("theta_trip_deg", 12.0)])[0]
    cleared = _cli("call", "plant/reset_fault")
    assert cleared.returncode == 0, cleared.stdout + cleared.stderr
    assert cleared.stdout.splitlines()[0] == "success: True"
    assert "fault cleared (was: " in cleared.stdout
    assert rig.plant.fault == ""
    rig.set("plant", max_steps=0)  # running on for the next test


@pytest.mark.parametrize(
    ("args", "reason"),
    [
        (("call", "/plant/reset_fault", "std_srvs/srv/NoSuch"), "std_srvs/srv/NoSuch is not"),
        (("call", "/plant/reset_fault", "trigger"), "pkg/srv/Name"),
        (("call", "/plant/reset_fault", "bogus:=1"), "the request has no field 'bogus'"),
        (("--timeout", "1", "call", "/no/such_service"), "no service /no/such_service"),
        (
            ("--timeout", "1", "call", "/no/such", "std_srvs/srv/SetBool", "data:=true"),
            "did not come up",
        ),
        (("--timeout", "0", "list"), "--timeout must be > 0"),
    ],
)
def test_bad_calls_get_one_line(running_rig, args, reason) -> None:
    done = _cli(*args)
    assert done.returncode == 2
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 or lines[0].startswith("usage:"), done.stderr
    assert reason in done.stderr and "Traceback" not in done.stderr
