"""Identification runs in lockstep, unattended, with everything an estimator needs in the bag.

The first test is the real thing: the rig graph (``flexhinge-bringup``) and ``flexhinge-ident``
each in their own process, four deflections, partially open loop, the thesis' 100 mA chirp on F.
The bag is read back with ``rosbags`` only.  The second runs in closed loop with damper A on,
composed in this process, and checks that the damper stays as it was.
"""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from flexhinge_msgs.msg import SensorSample
from rig_harness import ComposedRig
from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_typestore

from flexhinge_ident.chirp import ChirpSpec, kept_periods
from flexhinge_ident.ident_node import IdentNode
from flexhinge_runtime.param_cli import ParamClient

ROOT = Path(__file__).resolve().parent.parent
DEFLECTIONS = (0.0, 2.8, 5.7, 8.5)
# parasitic mode of the 'model' calibration (thesis simulation; 0 deg extrapolated)
PARASITIC_HZ = {0.0: (84.0, 96.0), 2.8: (72.0, 77.0), 5.7: (52.0, 57.0), 8.5: (39.0, 44.0)}


def _env() -> dict[str, str]:
    return dict(
        os.environ, PYTHONPATH=os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")])
    )


def _read(bag: Path) -> dict:
    """Everything the checks need, decoded by rosbags from the bag's own schemas."""
    out: dict = {"definitions": [], "parameters": [], "counts": {}, "damper_laws": set()}
    series: dict[str, dict[int, tuple]] = {}
    fields = {
        "/rig/excitation": ("torque_nm", "force_n", "v1a_v", "v2a_v"),
        "/rig/command/force": ("force_n",),
        "/rig/applied": ("torque_nm", "force_n", "v1a_v", "v2a_v"),
        "/rig/sensors": ("theta_rad", "z1_m", "z2_m", "v1b_v", "v2b_v"),
        "/rig/truth": ("theta_rad", "z1_m", "z2_m", "v1b_v", "v2b_v"),
    }
    with AnyReader([bag], default_typestore=get_typestore(Stores.EMPTY)) as reader:
        out["counts"] = {c.topic: c.msgcount for c in reader.connections}
        out["custom"] = dict(reader.readers[0].storage.metadata.custom or {})
        for connection, _, data in reader.messages():
            msg = reader.deserialize(data, connection.msgtype)
            if connection.topic == "/ident/excitation_definition":
                out["definitions"].append(json.loads(msg.data))
            elif connection.topic == "/ident/parameters":
                out["parameters"].append(json.loads(msg.data))
            elif connection.topic == "/damper_a/state":
                out["damper_laws"].add(msg.law)
            elif connection.topic in fields:
                row = tuple(float(getattr(msg, f)) for f in fields[connection.topic])
                series.setdefault(connection.topic, {}).setdefault(int(msg.step), row)
    out["series"] = series
    return out


def _response_over_noise(segments: list[tuple[int, int]], series: dict, column: int) -> float:
    """RMS of the period-averaged measured response over the RMS of the measurement noise.

    The noise is what the sensors add to the plant's exact outputs (``/rig/sensors`` minus
    ``/rig/truth``: noise and quantisation), over the same samples.
    """
    sensors, truth = series["/rig/sensors"], series["/rig/truth"]
    records = np.array([[sensors[k][column] for k in range(a, b)] for a, b in segments])
    response = (records - records.mean(axis=1, keepdims=True)).mean(axis=0)
    noise = np.array(
        [sensors[k][column] - truth[k][column] for a, b in segments for k in range(a, b)]
    )
    return float(np.sqrt(np.mean(response**2)) / max(np.sqrt(np.mean(noise**2)), 1e-30))


def test_four_deflection_run_in_lockstep_completes_unattended_with_a_complete_bag(tmp_path):
    bag = tmp_path / "ident_F"
    graph = subprocess.Popen(
        [sys.executable, "-m", "flexhinge_bringup.bringup"],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        env=_env(),
        start_new_session=True,
    )
    try:
        started = time.monotonic()
        ident = subprocess.run(
            [
                sys.executable,
                "-m",
                "flexhinge_ident.ident_cli",
                "--deflections",
                ",".join(f"{d:g}" for d in DEFLECTIONS),
                "--period",
                "0.5",
                "--periods",
                "3",
                "--settle",
                "0.5",
                "--tolerance",
                "0.05",
                "--progress",
                "0.5",
                "-o",
                str(bag),
            ],
            capture_output=True,
            text=True,
            timeout=240,
            env=_env(),
        )
        wall_s = time.monotonic() - started
        assert ident.returncode == 0, ident.stderr[-3000:]
        assert "flexhinge-ident: done" in ident.stderr
        assert "%" in ident.stderr and "deflection 4/4" in ident.stderr  # the progress display
        # the graph is back as it was
        plant = ParamClient("/plant", timeout_s=20.0)
        holder = ParamClient("/nominal_holder", timeout_s=20.0)
        try:
            assert plant.get(["required_commands"])["required_commands"] == ("torque,force,v1a,v2a")
            assert holder.get(["deflection_deg"])["deflection_deg"] == 0.0
        finally:
            plant.close()
            holder.close()
    finally:
        graph.send_signal(signal.SIGTERM)
        try:
            graph.wait(timeout=30)
        except subprocess.TimeoutExpired:
            graph.kill()
            graph.wait()

    data = _read(bag)
    definitions = data["definitions"]
    assert [d["deflection_deg"] for d in definitions] == list(DEFLECTIONS)
    assert all(d["settled"] for d in definitions)
    assert json.loads(data["custom"]["excitation_definitions"]) == definitions
    assert data["custom"]["recorder_dropped"] == "0"
    (snapshot,) = data["parameters"]
    for node in ("/plant", "/nominal_holder", "/shaker_holder", "/damper_a", "/damper_b"):
        assert "use_sim_time" in snapshot[node], node
    assert snapshot["/plant"]["required_commands"] == "torque,force,v1a,v2a"

    spec = ChirpSpec.from_definition(definitions[0])
    assert spec.input == "F" and spec.amplitude == pytest.approx(0.463)
    chirp = spec.signal()
    series = data["series"]
    excitation = series["/rig/excitation"]
    steps = sorted(series["/rig/sensors"])
    assert steps == list(range(steps[0], steps[-1] + 1))  # every sample, no gap
    # /clock is recorded too: every 10th step (clock_publish_every) of the recorded span.  The
    # plant publishes the /clock of step k just before sample k, and the recording starts and
    # stops with a sample: the /clock of the first recorded step may or may not precede the
    # start, and that of the step after the last may or may not precede the stop.
    clock_steps = [k for k in steps[1:] if k % 10 == 0]
    first_too = int(steps[0] % 10 == 0)
    next_too = int((steps[-1] + 1) % 10 == 0)
    allowed = tuple(range(len(clock_steps), len(clock_steps) + first_too + next_too + 1))
    assert data["counts"].get("/clock") in allowed, (data["counts"], allowed)
    in_chirp = set()
    peaks: list[float] = []
    ratios: dict[str, list[float]] = {}
    for d in definitions:
        start = d["start_step"]
        window = range(start, start + spec.total_samples)
        in_chirp.update(window)
        # the chirp on the chosen input (F), nothing on the others
        got = np.array([excitation[k] for k in window])
        assert np.array_equal(got[:, 1], chirp)
        assert not got[:, [0, 2, 3]].any()
        # it reached the plant: applied F = holder command + excitation, one sample later
        applied = np.array([series["/rig/applied"][k + 1][1] for k in window])
        command = np.array([series["/rig/command/force"][k][0] for k in window])
        assert np.allclose(applied, command + chirp, atol=1e-12)
        # responses on every output at every step of the kept periods
        segments = kept_periods(d)
        sensors = series["/rig/sensors"]
        for k in window:  # all five outputs, measured and exact, at every step
            assert len(sensors[k]) == 5 and len(series["/rig/truth"][k]) == 5
        for column, name in ((1, "z1"), (2, "z2"), (3, "v1b"), (4, "v2b")):
            ratio = _response_over_noise(segments, series, column)
            assert ratio > 5.0, (d["deflection_deg"], name, ratio)
            ratios.setdefault(name, []).append(round(ratio, 1))
        theta = np.array([sensors[k][0] for k in window])
        assert np.all(np.abs(np.degrees(theta) - d["deflection_deg"]) < 0.2)
        # the parasitic mode shows where the model has it
        n = spec.period_samples
        u = np.mean([np.fft.rfft([excitation[k][1] for k in range(a, b)]) for a, b in segments], 0)
        y = np.mean([np.fft.rfft([sensors[k][1] for k in range(a, b)]) for a, b in segments], 0)
        f = np.fft.rfftfreq(n, 1.0 / spec.sample_rate_hz)
        band = (f >= 20.0) & (f <= 200.0)
        peak = float(f[band][np.argmax(np.abs(y[band] / u[band]))])
        low, high = PARASITIC_HZ[d["deflection_deg"]]
        assert low <= peak <= high, (d["deflection_deg"], peak)
        peaks.append(peak)
    outside = [excitation[k] for k in excitation if k not in in_chirp]
    assert not np.any(outside)
    print(
        f"ident run: {len(steps)} steps in {wall_s:.1f} s wall, {sum(data['counts'].values())} "
        f"messages, bag {sum(p.stat().st_size for p in bag.iterdir()) / 1e6:.2f} MB, "
        f"F->z1 peaks {peaks} Hz, periodic response / sensor noise {ratios}"
    )


def test_samples_flag_the_steps_that_wait_for_the_excitation():
    """What the identification node synchronises its recording on (no backlog in the bag)."""
    waits = SensorSample.STATUS_WAITS_FOR_EXCITATION
    with ComposedRig(excitation=lambda k: (0.0, 0.0, 0.0, 0.0)) as rig:
        rig.run_to(100)
        rig.set("plant", required_commands="torque,force,v1a,v2a")
        rig.run_to(200)
        rig.set("plant", required_commands="torque,force,v1a,v2a,excitation")
        rig.run_to(300)
        samples = rig.recorder.sample_array()
    steps, flagged = samples[:, 0].astype(int), (samples[:, 1].astype(int) & waits) != 0
    assert list(steps) == list(range(steps[0], 301))
    assert np.array_equal(flagged, (steps <= 100) | (steps > 200))
    assert not np.any(samples[:, 1].astype(int) & SensorSample.STATUS_FAULT)


def test_closed_loop_run_leaves_the_dampers_as_they_are(tmp_path):
    bag = tmp_path / "ident_V1a_closed"
    overrides = [
        "damper_a:law:=ppf",
        "damper_a:gm:=48.2",
        "damper_a:omega_par_hz:=74.0",
        f"ident:output:={bag}",
        "ident:input:=V1a",
        "ident:voltage_amplitude_v:=10.0",
        "ident:loop:=closed",
        'ident:deflections_deg:="2.8"',  # a string: one number alone would parse as a double
        "ident:period_s:=0.5",
        "ident:n_periods:=3",
        "ident:settle_s:=0.5",
        "ident:settle_tolerance_deg:=0.05",
        "ident:progress_period_s:=0.0",
        "ident:exit_when_done:=false",
    ]
    with ComposedRig(overrides=overrides) as rig:
        ident = IdentNode(rig.context)
        rig.executor.add_node(ident)
        rig.nodes["ident"] = ident
        rig.set("plant", max_steps=0)
        deadline = time.monotonic() + 120
        while ident.state not in ("done", "failed") and time.monotonic() < deadline:
            rig.executor.spin_once(timeout_sec=0.05)
        assert ident.state == "done", ident.failure
        assert rig.node("damper_a").get_parameter("law").value == "ppf"
        assert rig.plant.settings.required_commands == ("torque", "force", "v1a", "v2a")
    data = _read(bag)
    assert data["damper_laws"] == {"ppf"}
    (d,) = data["definitions"]
    assert d["loop"] == "closed" and d["input"] == "V1a" and d["amplitude_unit"] == "V"
    spec = ChirpSpec.from_definition(d)
    excitation = data["series"]["/rig/excitation"]
    window = range(d["start_step"], d["start_step"] + spec.total_samples)
    assert np.array_equal([excitation[k][2] for k in window], spec.signal())
    assert _response_over_noise(kept_periods(d), data["series"], 3) > 5.0  # V1a -> V1b


def _start_ident(bag: Path, deflections: str = "2.8,8.5") -> subprocess.Popen:
    return subprocess.Popen(
        [
            sys.executable,
            "-m",
            "flexhinge_ident.ident_cli",
            "--deflections",
            deflections,
            "--period",
            "1.0",
            "--periods",
            "6",
            "--settle",
            "0.2",
            "--tolerance",
            "0",
            "--progress",
            "0.2",
            "-o",
            str(bag),
        ],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
        env=_env(),
    )


def _read_until(ident: subprocess.Popen, text: str, timeout_s: float = 90.0) -> list[str]:
    lines: list[str] = []
    deadline = time.monotonic() + timeout_s
    for line in ident.stderr:
        lines.append(line)
        if text in line or time.monotonic() > deadline:
            break
    return lines


#: the graph as the interrupted run found it
_FOUND = [f"damper_{d}:{p}" for d in "ab" for p in ("law:=ppf", "gm:=5.0", "omega_par_hz:=50.0")]


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_an_interrupted_run_leaves_a_complete_bag_and_the_graph_as_it_was_found(tmp_path, sig):
    bag = tmp_path / "interrupted"
    with ComposedRig(overrides=_FOUND) as rig:
        rig.set("plant", max_steps=0)
        rig.spin_in_background()
        ident = _start_ident(bag)
        lines = _read_until(ident, "exciting F, period 2/6")
        during = (
            rig.plant.settings.required_commands,
            rig.node("damper_a").get_parameter("law").value,
            rig.node("nominal_holder").get_parameter("deflection_deg").value,
        )
        ident.send_signal(sig)
        rest = ident.stderr.read()
        ident.stderr.close()
        code = ident.wait(timeout=30)
        after = (
            rig.plant.settings.required_commands,
            rig.node("damper_a").get_parameter("law").value,
            rig.node("damper_b").get_parameter("law").value,
            rig.node("nominal_holder").get_parameter("deflection_deg").value,
        )
        step = rig.plant.step
        time.sleep(0.5)
        moving = rig.plant.step > step  # the lockstep does not wait for the excitation
        rig.stop_background()  # before the executor goes (ComposedRig.close)
    assert during == (("torque", "force", "v1a", "v2a", "excitation"), "off", 2.8)
    assert code == 1, "".join(lines[-3:]) + rest  # interrupted: not a completed run
    assert "interrupted" in rest and "not restored" not in rest, rest
    assert after == (("torque", "force", "v1a", "v2a"), "ppf", "ppf", 0.0)
    assert moving
    data = _read(bag)  # rosbags opens it: summary, footer and metadata.yaml are there
    assert data["custom"]["failure"].startswith("interrupted")
    (d,) = data["definitions"]
    assert d["deflection_deg"] == 2.8
    sensors = sorted(data["series"]["/rig/sensors"])
    assert sensors == list(range(sensors[0], sensors[-1] + 1))
    assert sensors[-1] > d["start_step"] + d["period_samples"]


def test_after_sigkill_the_plant_drops_the_lost_participant_and_its_diagnostic_clears(tmp_path):
    with ComposedRig() as rig:
        rig.set("plant", max_steps=0)
        rig.spin_in_background()
        ident = _start_ident(tmp_path / "killed")
        _read_until(ident, "exciting F, period 2/6")
        assert "excitation" in rig.plant.settings.required_commands
        ident.kill()
        ident.wait(timeout=30)
        ident.stderr.close()
        killed_at = time.monotonic()
        timeout_s = rig.plant.settings.command_timeout_s
        while "excitation" in rig.plant.settings.required_commands:
            assert time.monotonic() - killed_at < timeout_s + 5.0, "excitation never dropped"
            time.sleep(0.05)
        dropped_after_s = time.monotonic() - killed_at
        step, dropped_at = rig.plant.step, time.monotonic()
        # the lockstep goes on without it: 100 more steps (how fast is for benchmarks), and a
        # fresh diagnostic is out (> statistics_period_s after the drop)
        while rig.plant.step <= step + 100 or time.monotonic() - dropped_at < 1.0:
            assert time.monotonic() - dropped_at < 60.0, f"the loop stopped at {rig.plant.step}"
            time.sleep(0.05)
        (last,) = rig.recorder.diagnostics[-1].status
        rig.stop_background()
    assert rig.plant.settings.required_commands == ("torque", "force", "v1a", "v2a")
    # the command timeout runs from when the plant published the unanswered sample, which may
    # be a little before the kill: not at once, and within the timeout (checked above)
    assert dropped_after_s > 0.5 * timeout_s
    assert (last.level, last.message) == (b"\x00", "running"), (last.level, last.message)
    print(f"SIGKILL: excitation dropped from the lockstep {dropped_after_s:.2f} s after the kill")


def test_a_run_the_plant_dropped_from_its_lockstep_fails_there_and_restores_the_graph(tmp_path):
    """A run whose answers stop (the process frozen by SIGSTOP past the plant's command
    timeout) is dropped by the plant; once it runs again it sees unflagged samples and fails,
    instead of recording a chirp the plant no longer applies."""
    bag = tmp_path / "frozen"
    with ComposedRig() as rig:
        rig.set("plant", max_steps=0)
        rig.spin_in_background()
        ident = _start_ident(bag)
        _read_until(ident, "exciting F, period 2/6")
        ident.send_signal(signal.SIGSTOP)
        stopped_at = time.monotonic()
        while "excitation" in rig.plant.settings.required_commands:
            assert time.monotonic() - stopped_at < 30.0, "the plant never dropped the run"
            time.sleep(0.05)
        ident.send_signal(signal.SIGCONT)
        rest = ident.stderr.read()
        code = ident.wait(timeout=60)
        rig.stop_background()
    assert code == 1, rest
    assert "the plant stopped waiting for this node at sample" in rest, rest
    assert not re.search(r"Traceback|Exception|FATAL", rest), rest
    data = _read(bag)  # a complete bag that says why it ends early
    assert data["custom"]["failure"].startswith("the plant stopped waiting"), data["custom"]
    assert rig.plant.settings.required_commands == ("torque", "force", "v1a", "v2a")
    assert rig.node("nominal_holder").get_parameter("deflection_deg").value == 0.0


def _composed_run(bag: Path) -> None:
    overrides = [
        f"ident:output:={bag}",
        'ident:deflections_deg:="0,2.8"',
        "ident:period_s:=0.25",
        "ident:n_periods:=2",
        "ident:settle_s:=0.3",
        "ident:settle_tolerance_deg:=0.0",
        "ident:progress_period_s:=0.0",
        "ident:exit_when_done:=false",
    ]
    with ComposedRig(overrides=overrides) as rig:  # the plant holds at step 1
        ident = IdentNode(rig.context)
        rig.executor.add_node(ident)
        rig.nodes["ident"] = ident
        deadline = time.monotonic() + 60
        while ident.state not in ("sync", "run") and time.monotonic() < deadline:
            rig.executor.spin_once(timeout_sec=0.05)
        rig.set("plant", max_steps=0)  # the run starts at the same step every time
        while ident.state not in ("done", "failed") and time.monotonic() < deadline + 60:
            rig.executor.spin_once(timeout_sec=0.05)
        assert ident.state == "done", ident.failure


def test_an_identification_run_in_lockstep_is_repeatable_bit_for_bit(tmp_path):
    runs = []
    for name in ("first", "second"):
        _composed_run(tmp_path / name)
        runs.append(_read(tmp_path / name))
    first, second = runs
    assert [d["start_step"] for d in first["definitions"]] == [
        d["start_step"] for d in second["definitions"]
    ]
    for topic in ("/rig/excitation", "/rig/sensors", "/rig/truth", "/rig/applied"):
        a, b = first["series"][topic], second["series"][topic]
        common = sorted(set(a) & set(b))
        assert len(common) > 2000, topic
        assert [a[k] for k in common] == [b[k] for k in common], topic


def test_a_plant_that_trips_during_the_run_ends_it_and_the_bag_says_why(tmp_path):
    bag = tmp_path / "tripped"
    with ComposedRig() as rig:
        rig.set("plant", max_steps=0)
        rig.spin_in_background()
        ident = _start_ident(bag, deflections="0,2.8,5.7")
        _read_until(ident, "exciting F, period 2/6")
        plant = ParamClient("/plant", timeout_s=20.0)
        try:  # the hinge now "exceeds" the piezo trip limit: the plant trips at once
            assert plant.set([("piezo_trip_v", 1e-6)]) == (True, "")
            tripped_at = time.monotonic()
            rest = ident.stderr.read()
            ident.stderr.close()
            code = ident.wait(timeout=60)
            ended_s = time.monotonic() - tripped_at
            assert plant.set([("piezo_trip_v", 100.0)]) == (True, "")
            required = plant.get(["required_commands"])["required_commands"]
        finally:
            plant.close()
        cause = rig.plant.fault
        rig.stop_background()
    assert "beyond the trip limit" in cause
    assert code == 1, rest
    assert "the plant tripped" in rest and "V1b" in rest, rest
    assert ended_s < 10.0  # not the remaining 15 s of rig time of chirps into a tripped rig
    assert required == "torque,force,v1a,v2a"  # restored as after any run
    data = _read(bag)
    recorded = data["custom"]["plant_fault"]
    assert recorded.startswith(cause.split(" (step")[0]), (recorded, cause)
    (d,) = data["definitions"]  # the chirp at 0 deg only
    assert d["deflection_deg"] == 0.0
    trip_step = int(cause.rsplit("(step ", 1)[1].rstrip(")"))
    excitation = data["series"]["/rig/excitation"]
    after = [excitation[k] for k in excitation if k > trip_step + 1]
    assert after and not np.any(after)  # nothing played into the tripped rig
    print(f"tripped: '{recorded}', run ended {ended_s:.2f} s after the trip")
