"""The rig as separate processes: multi-process bring-up, a killed damper, clean shutdown."""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import threading
import time

import numpy as np
import pytest
import rclpy
from flexhinge_msgs.msg import SensorSample
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rig_harness import ComposedRig

from flexhinge_bringup.bringup import default_params_file, node_command
from flexhinge_runtime.param_cli import ParamClient
from msg_schemas import topics
from msg_schemas.codec import LoopCodec

FS = 2000.0


class TruthObserver:
    """Listens to /rig/truth from another process: (step, theta) of every sample."""

    def __init__(self) -> None:
        self.context = Context()
        rclpy.init(context=self.context)
        self.node = rclpy.create_node("truth_observer", context=self.context)
        self.rows: list[tuple[int, float]] = []
        codec = LoopCodec(SensorSample)
        self.node.create_subscription(
            SensorSample,
            topics.TRUTH.name,
            lambda data: self.rows.append(codec.decode(data)[2::2][:2]),
            topics.TRUTH.qos(),
            raw=True,
        )
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.thread = threading.Thread(target=self.executor.spin, daemon=True)
        self.thread.start()

    def step(self) -> int:
        return self.rows[-1][0] if self.rows else -1

    def wait_for_step(self, step: int, timeout_s: float = 120.0) -> None:
        deadline = time.monotonic() + timeout_s
        while self.step() < step:
            assert time.monotonic() < deadline, f"plant at step {self.step()}, wanted {step}"
            time.sleep(0.05)

    def contiguous_theta_deg(self, after_step: int, n: int, timeout_s: float = 120.0) -> np.ndarray:
        """theta of the first ``n`` consecutive steps received after ``after_step``, in deg.

        An observer outside the lockstep is not waited for: a free-running plant's publisher
        keeps `topics.LOCKSTEP_DEPTH` samples for it, and a reader stalled behind a sample lost
        in transport (until the writer's next heartbeat) misses those it overwrote.  The window
        is therefore taken where the observer has every sample.
        """
        deadline = time.monotonic() + timeout_s
        while True:
            rows = [r for r in list(self.rows) if r[0] > after_step]
            start = 0
            for i in range(1, len(rows)):
                if rows[i][0] != rows[i - 1][0] + 1:
                    start = i  # a gap: the run starts afresh
                elif i - start + 1 == n:
                    return np.degrees([theta for _, theta in rows[start : i + 1]])
            assert time.monotonic() < deadline, f"no {n} consecutive steps after {after_step}"
            time.sleep(0.05)

    def close(self) -> None:
        """Stop listening and leave the graph (a node not destroyed stays discoverable)."""
        self.executor.shutdown(timeout_sec=5)
        self.thread.join(timeout=5)
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)


def test_multiprocess_bring_up_holds_deflections_and_stops_cleanly():
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "flexhinge_bringup.bringup",
            "--mode",
            "multiprocess",
            "--ros-args",
            "-p",
            "nominal_holder:deflection_deg:=5.7",
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        start_new_session=True,
    )
    observer = TruthObserver()
    try:
        window = observer.contiguous_theta_deg(int(2.0 * FS), int(0.5 * FS))
        assert abs(window.mean() - 5.7) < 0.005, window.mean()
        client = ParamClient("/nominal_holder", timeout_s=30)
        try:
            assert client.set([("deflection_deg", 8.5)])[0]
        finally:
            client.close()
        window = observer.contiguous_theta_deg(observer.step() + int(2.0 * FS), int(0.5 * FS))
        assert abs(window.mean() - 8.5) < 0.005, window.mean()
    finally:
        observer.close()
        proc.send_signal(signal.SIGTERM)
        try:
            output = proc.communicate(timeout=60)[0]
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            raise
    assert proc.returncode == 0, output
    assert "Traceback" not in output, output


def test_a_killed_damper_is_detected_and_its_actuator_zeroed_while_the_rest_runs():
    """Damper A in its own process; plant, holders and damper B composed here."""
    timeout_s = 0.5
    with ComposedRig(
        [
            "plant:required_commands:=torque,force,v1a,v2a",
            f"plant:command_timeout_s:={timeout_s}",
            "nominal_holder:deflection_deg:=2.8",
        ],
        nodes=("plant", "nominal_holder", "shaker_holder", "damper_b"),
    ) as rig:
        ppf = ["-p", "damper_a:law:=ppf", "-p", "gm:=48.2", "-p", "omega_par_hz:=74.0"]
        damper = subprocess.Popen(
            node_command("damper_a", ["--params-file", str(default_params_file()), *ppf]),
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
        rig.set("plant", max_steps=0)
        rig.spin_in_background()
        try:
            deadline = time.monotonic() + 60
            while rig.plant.step < 3000:
                assert time.monotonic() < deadline, "the loop did not run with damper A"
                time.sleep(0.05)
            assert "v1a" in rig.plant.gate.armed and not rig.plant.gate.lost
            assert any(row[1] != 0.0 for row in rig.recorder.commands["v1a"][-500:])
            damper.send_signal(signal.SIGKILL)
            damper.wait(timeout=10)
            killed_at = time.monotonic()
            while "v1a" not in rig.plant.gate.lost:
                assert time.monotonic() - killed_at < 10 * timeout_s + 5, "loss never detected"
                time.sleep(0.01)
            # The rest of the graph keeps running: 500 more steps arrive (how fast is the
            # business of benchmarks/loop_rate.py, not of this test).
            steps_after = rig.plant.step
            deadline = time.monotonic() + 60
            while rig.plant.step <= steps_after + 500:
                assert time.monotonic() < deadline, f"the loop stopped at step {rig.plant.step}"
                time.sleep(0.05)
        finally:
            rig.stop_background()
            if damper.poll() is None:
                damper.kill()
                damper.wait(timeout=10)
        events = " | ".join(
            kv.value
            for a in rig.recorder.diagnostics
            for s in a.status
            for kv in s.values
            if kv.key == "events"
        )
        found = re.search(r"command channel v1a lost at step (\d+)", events)
        assert found, events
        step_lost = int(found.group(1))
        last_command = max(row[0] for row in rig.recorder.commands["v1a"])
        assert step_lost == last_command + 1  # the first step damper A did not answer
        applied = rig.recorder.command_array("applied")
        # V1a is zero from the step after the loss is declared (1 sample of computation delay)
        assert np.all(applied[applied[:, 0] > step_lost, 3] == 0.0)
        assert np.any(applied[applied[:, 0] < step_lost, 3] != 0.0)
        assert not rig.plant.fault
        messages = [s.message for a in rig.recorder.diagnostics for s in a.status]
        assert any("command lost: v1a" in m for m in messages), messages[-3:]


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_a_node_process_stops_cleanly_on_a_signal(sig):
    proc = subprocess.Popen(
        node_command("nominal_holder", ["--params-file", str(default_params_file())]),
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        start_new_session=True,
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )
    lines: list[str] = []
    designed = threading.Event()

    def read_output() -> None:
        for line in proc.stdout:
            lines.append(line)
            if "PID designed" in line:
                designed.set()

    reader = threading.Thread(target=read_output, daemon=True)
    reader.start()
    try:
        # Signal once the node is designed and spinning (a loaded machine takes a while to
        # import numpy/scipy; a signal during the imports would test the interpreter, not us).
        assert designed.wait(timeout=120), "".join(lines)
        time.sleep(0.5)
        os.killpg(proc.pid, sig) if sig == signal.SIGINT else proc.send_signal(sig)
        proc.wait(timeout=30)
        reader.join(timeout=10)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    output = "".join(lines)
    assert proc.returncode == 0, output
    assert "PID designed" in output and "Traceback" not in output


def test_bad_start_up_parameters_stop_a_node_with_one_clear_line():
    proc = subprocess.run(
        node_command(
            "damper_a", ["--params-file", str(default_params_file()), "-p", "damper_a:zeta_c:=2.0"]
        ),
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode == 2
    assert "zeta_c must be in (0, 1], got 2" in proc.stderr
    assert "Traceback" not in proc.stderr
    typo = subprocess.run(
        node_command("damper_a", ["-p", "zeta:=0.1"]),
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert typo.returncode == 2 and "unknown parameter(s) zeta" in typo.stderr


def test_nodes_stay_on_this_host_by_default(monkeypatch):
    monkeypatch.delenv("ROS_AUTOMATIC_DISCOVERY_RANGE", raising=False)
    code = (
        "import os\nfrom flexhinge_runtime.node_runtime import spin_nodes\n"
        "def make(context):\n"
        "    print(os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'], context.ok())\n"
        "    raise ValueError('stop here')\n"
        "raise SystemExit(spin_nodes(make, ['x']))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert out.stdout.strip() == "LOCALHOST True"
    assert out.returncode == 2 and "stop here" in out.stderr
