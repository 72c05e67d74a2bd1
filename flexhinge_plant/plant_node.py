"""Plant node: the emulated hinge rig as a ROS node.

It integrates the sampled-data rig (`flexhinge_plant.sampled_rig.SampledRig`) around the
deflection-dependent model, publishes the sensor samples (``/rig/sensors``), the exact outputs
(``/rig/truth``), ``/clock``, loop statistics and diagnostics, and takes the four actuator
commands plus an optional additive excitation.

Time modes
----------
lockstep (default)
    The plant owns time.  After publishing sample ``k`` it waits until every required command
    stamped ``step = k`` is in, then advances one exact ZOH step and publishes sample ``k + 1``.
    Results are bit-for-bit repeatable for a seed.  A sample whose answers are late is re-sent
    (controllers answer a re-sent sample with the command they already computed), and a command
    channel that was heard once while required and then stays silent for ``command_timeout_s``
    is declared lost (watchdog): its actuator is zeroed, a diagnostic names it, and the loop goes
    on without it.  A silent participant that joined the lockstep (``excitation``: the
    identification; ``recorder``: ``flexhinge-bag record``, which answers each sample it has
    written on ``/rig/recorder_ack``, so a recording in another process loses nothing) is dropped
    from ``required_commands`` instead: the samples stop waiting for it and the diagnostic
    clears.  Its first answer after joining may take up to `JOIN_TIMEOUT_S`.
realtime
    A thread paces the plant on the wall clock.  Each period it applies the latest command of
    every channel; a command that has not answered the previous sample is late: its last value
    is held and counted.  Period jitter, overruns and late commands are published on
    ``/rig/loop_statistics``.

Safety
------
If a true output leaves its physical range (``*_trip_*`` parameters) or anything becomes
non-finite, or a limit is hit too often (`flexhinge_plant.protection`), the plant trips:
actuators are zeroed, samples carry ``STATUS_FAULT``, a diagnostic names the cause, and no
non-finite value is ever published.  ``~/reset_fault`` (std_srvs/Trigger) clears the fault.
"""

from __future__ import annotations

import math
import sys
import threading
import time

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from flexhinge_msgs.msg import ActuatorSample, LoopStatistics, SensorSample
from rclpy.clock import Clock, ClockType
from rclpy.context import Context
from rclpy.node import Node
from rclpy.parameter import Parameter
from std_srvs.srv import Trigger

from flexhinge_plant import plant_params
from flexhinge_plant.lockstep import PARTICIPANTS, GateEvent, LockstepGate
from flexhinge_plant.loop_timing import window_stats
from flexhinge_plant.plant_model import load_model
from flexhinge_plant.protection import Protection, range_cause
from flexhinge_plant.sampled_rig import SampledRig
from flexhinge_runtime.node_runtime import raw_publisher, spin_nodes, subscription_counter
from flexhinge_runtime.ros_params import ParameterBinding
from msg_schemas import topics
from msg_schemas.codec import LoopCodec

# channel -> (topic, index of the first plant input it drives)
COMMAND_TOPICS = {
    "torque": (topics.TORQUE_COMMAND, 0),
    "force": (topics.FORCE_COMMAND, 1),
    "v1a": (topics.VOLTAGE_COMMAND_A, 2),
    "v2a": (topics.VOLTAGE_COMMAND_B, 3),
}
_NS_PER_S = 1_000_000_000
WATCHDOG_PERIOD_S = 0.02  # lockstep: how often the watchdog checks for silent channels
WATCHDOG_STALL_S = 0.25  # a check this late means the plant itself was starved (not counted)
#: lockstep: running time a joining participant may take for its first answer: above two of the
#: 3 s periods in which a reliable Fast DDS writer's heartbeat repairs a sample lost in transport
JOIN_TIMEOUT_S = 8.0
_SWITCH_PERIODS = 0.1  # real time: GIL switch interval, in sample periods


class PlantNode(Node):
    """The emulated rig.

    Parameters
    ----------
    context : rclpy.context.Context, optional
        Context (composed graphs share one).
    node_name : str
        Node name, default ``plant``.
    """

    def __init__(self, context: Context | None = None, node_name: str = "plant") -> None:
        super().__init__(node_name, context=context, allow_undeclared_parameters=True)
        self.settings: plant_params.PlantSettings | None = None
        self.gate: LockstepGate | None = None
        self.params = ParameterBinding(
            self,
            plant_params.PLANT_SPECS.values(),
            plant_params.validate,
            self._apply,
            read_only=plant_params.PLANT_READ_ONLY,
        )
        s = self.settings
        self.model = load_model(s.model)
        self.rig = SampledRig(self.model, s.rig)
        self.rig.precompute()
        self.mode = s.time_mode
        self._lockstep = self.mode == "lockstep"
        rate = s.rig.sample_rate_hz  # read-only: the stamp arithmetic is fixed at start-up
        self._rate_int = int(rate) if float(rate).is_integer() else 0
        self.step = 0
        self.fault = ""  # cause of the current fault, "" when healthy
        self.trip_count = 0
        self._u = np.zeros(4)
        self._excitation = np.zeros(4)
        self._meas = np.zeros(5)
        self._latest: dict[str, tuple[int, object]] = {}  # realtime: channel -> (step, value)
        self._late = dict.fromkeys(COMMAND_TOPICS, 0)
        self._step_times: list[float] = []
        self._deadlines: list[float] = []
        self._last_sent_s = time.monotonic()
        self._events: list[str] = []
        self.protection = Protection()  # the saturation trip's window

        mode = self.mode
        self._sensor_codec = LoopCodec(SensorSample)
        self._clock_codec = LoopCodec(topics.CLOCK_TOPIC.message_type())
        self._sensors = self.create_publisher(
            SensorSample, topics.SENSORS.name, topics.SENSORS.qos(mode)
        )
        self._applied_codec = LoopCodec(ActuatorSample)
        self._applied = self.create_publisher(
            ActuatorSample, topics.APPLIED.name, topics.APPLIED.qos(mode)
        )
        self._truth = self.create_publisher(SensorSample, topics.TRUTH.name, topics.TRUTH.qos(mode))
        self._clock_publisher = self.create_publisher(
            topics.CLOCK_TOPIC.message_type(), topics.CLOCK_TOPIC.name, topics.CLOCK_TOPIC.qos()
        )
        self._statistics = self.create_publisher(
            LoopStatistics, topics.LOOP_STATISTICS.name, topics.LOOP_STATISTICS.qos()
        )
        self._diagnostics = self.create_publisher(
            DiagnosticArray, topics.DIAGNOSTICS.name, topics.DIAGNOSTICS.qos()
        )
        self._publish_sensors = raw_publisher(self._sensors)
        self._publish_truth = raw_publisher(self._truth)
        self._publish_applied_raw = raw_publisher(self._applied)
        # /rig/truth and /rig/applied are built only while someone listens (checked per step)
        self._truth_listeners = subscription_counter(self._truth)
        self._applied_listeners = subscription_counter(self._applied)
        self._publish_clock = raw_publisher(self._clock_publisher)
        for channel, (topic, _) in COMMAND_TOPICS.items():
            codec = LoopCodec(topic.message_type())
            self.create_subscription(
                topic.message_type(),
                topic.name,
                self._command_callback(channel, codec),
                topic.qos(mode),
                raw=True,
            )
        excitation_codec = LoopCodec(topics.EXCITATION.message_type())
        self.create_subscription(
            topics.EXCITATION.message_type(),
            topics.EXCITATION.name,
            self._command_callback("excitation", excitation_codec, vector=True),
            topics.EXCITATION.qos(mode),
            raw=True,
        )
        if self._lockstep:
            ack = topics.RECORDER_ACK
            self.create_subscription(
                ack.message_type(), ack.name, self._on_recorder_ack, ack.qos(mode)
            )
        self.create_service(Trigger, "~/reset_fault", self._reset_fault)

        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.create_timer(s.statistics_period_s, self._publish_status, clock=steady)
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        if mode == "lockstep":
            self.create_timer(WATCHDOG_PERIOD_S, self._lockstep_watchdog, clock=steady)
            self.gate.open_step(0, time.monotonic())
            self._publish_sample()
        else:
            # The pacing thread shares the GIL with the executor's callbacks: a thread that wants
            # it waits up to the switch interval (5 ms by default, ten periods at 2 kHz).
            sys.setswitchinterval(
                min(sys.getswitchinterval(), _SWITCH_PERIODS / s.rig.sample_rate_hz)
            )
            self._thread = threading.Thread(
                target=self._realtime_loop, name="plant-rt", daemon=True
            )
            self._thread.start()
        self.get_logger().info(
            f"plant '{s.model}' ({self.model.n_states} states) at {s.rig.sample_rate_hz:g} Hz, "
            f"{mode}, delay {s.rig.computation_delay_samples} sample(s), "
            f"waiting for {', '.join(s.required_commands) or 'nothing'}"
        )

    # -- parameters --------------------------------------------------------------------------

    def _apply(self, settings: plant_params.PlantSettings) -> None:
        self.settings = settings
        if self.gate is None:
            self.gate = LockstepGate(
                settings.required_commands,
                settings.command_timeout_s,
                stall_after_s=WATCHDOG_STALL_S,
                join_timeout_s=JOIN_TIMEOUT_S,
            )
        else:
            self.gate.require(settings.required_commands)
            self.gate.timeout_s = settings.command_timeout_s
            if self.mode == "lockstep" and self.gate.ready():
                self._maybe_advance()

    # -- commands ----------------------------------------------------------------------------

    def _command_callback(self, channel: str, codec: LoopCodec, vector: bool = False):
        def on_command(data: bytes) -> None:
            _, _, step, *values = codec.decode(data)
            value = tuple(values) if vector else values[0]
            if not all(map(math.isfinite, values)):
                self._trip(f"non-finite command on {channel} at step {step}")
                value = (0.0,) * 4 if vector else 0.0
            if self.mode == "realtime":
                self._latest[channel] = (step, value)
                return
            event = self.gate.record(channel, step, value)
            if event is not None:
                self._gate_event(event)
            self._maybe_advance()

        return on_command

    def _on_recorder_ack(self, msg) -> None:
        """A recorder has written sample ``msg.data`` (channel ``recorder``)."""
        event = self.gate.record("recorder", msg.data, 0.0)
        if event is not None:
            self._gate_event(event)
        self._maybe_advance()

    def _gate_event(self, event: GateEvent) -> None:
        if event.lost and event.channel in PARTICIPANTS:
            self._drop_participant(event)
            return
        if event.lost:
            text = (
                f"command channel {event.channel} lost at step {event.step}{_off_step(event)}: "
                "actuator zeroed"
            )
            self.get_logger().error(text)
        else:
            text = f"command channel {event.channel} back at step {event.step}"
            self.get_logger().info(text)
        self._events.append(text)
        self._publish_status()

    def _drop_participant(self, event: GateEvent) -> None:
        """A participant (identification, recorder) went silent, e.g. killed: go on without it.

        Its channel leaves ``required_commands`` (the parameter says so too), so the samples no
        longer wait for it and the diagnostic is "running" again.
        """
        kept = ",".join(c for c in self.settings.required_commands if c != event.channel)
        result = self.set_parameters([Parameter("required_commands", value=kept)])[0]
        text = (
            f"{event.channel} silent for {event.silent_s:.2f} s at step {event.step}"
            f"{_off_step(event)}: dropped from the lockstep (required_commands {kept!r})"
        )
        if not result.successful:  # cannot happen for a subset of valid channels
            text += f"; not applied: {result.reason}"
        self.get_logger().warning(text)
        self._events.append(text)
        self._publish_status()

    # -- lockstep ----------------------------------------------------------------------------

    def _maybe_advance(self) -> None:
        s = self.settings
        if not self.gate.ready() or s.paused or (s.max_steps and self.step >= s.max_steps):
            return
        gate = self.gate
        u = self._u
        for channel, (_, index) in COMMAND_TOPICS.items():
            u[index] = gate.value(channel)
        if "excitation" in gate.required:
            u += gate.value("excitation", (0.0, 0.0, 0.0, 0.0))
        self._advance(u)
        gate.open_step(self.step, time.monotonic())
        self._publish_sample()

    def _lockstep_watchdog(self) -> None:
        now = time.monotonic()
        for event in self.gate.expire(now):
            self._gate_event(event)
        self._maybe_advance()
        waiting = self.gate.waiting_for()
        if waiting and now - self._last_sent_s > self.settings.resend_after_s:
            self._publish_sample()  # answers lost in discovery: ask again

    # -- the step ----------------------------------------------------------------------------

    def _advance(self, u: np.ndarray) -> None:
        """One sample period with commands ``u`` ([M, F, V1a, V2a]); checks the trip limits."""
        if self.fault:
            u[:] = 0.0
        self._step_times.append(time.monotonic())
        try:
            self.rig.step(u, out=self._meas)
        except ValueError as err:  # a non-finite command reached the rig
            self._trip(str(err))
            self.rig.reset()
            self.rig.step(np.zeros(4), out=self._meas)
        if self.settings.publish_applied and self._applied_listeners():
            self._publish_applied()
        self.step += 1
        if not self.fault:
            cause = (
                range_cause(self.rig.true_output, self.settings.trip, self.step)
                or self._saturation_cause()
            )
            if cause:
                self._trip(cause)
        if not np.all(np.isfinite(self._meas)):
            self.rig.reset()  # never publish a non-finite value: the emulated rig stops dead
            self._meas[:] = self.rig.true_output

    def _saturation_cause(self) -> str:
        rig = self.rig
        return self.protection.saturation_cause(
            self.step,
            self.settings.trip.saturation_window,
            rig.limited,
            lambda: np.concatenate([rig.last_saturated, rig.last_adc_clipped]),
        )

    def _trip(self, cause: str) -> None:
        if self.fault:
            return
        self.fault = f"{cause} (step {self.step})"
        self.trip_count += 1
        self.get_logger().error(f"plant tripped: {self.fault}; actuators zeroed")
        self._events.append(f"tripped: {self.fault}")
        # Zero the actuators at once, including the commands already in the delay line.
        self.rig.reset(x0=self.rig.state) if np.all(
            np.isfinite(self.rig.state)
        ) else self.rig.reset()
        self._publish_status()

    def _reset_fault(self, request: Trigger.Request, response: Trigger.Response):
        if not self.fault:
            response.success, response.message = True, "no fault"
            return response
        cause = range_cause(self.rig.true_output, self.settings.trip, self.step)
        if cause:
            response.success = False
            response.message = f"cannot reset yet: {cause}"
            return response
        response.success, response.message = True, f"fault cleared (was: {self.fault})"
        self.protection.clear()  # the saturation trip starts counting afresh
        self._events.append(response.message)
        self.fault = ""
        self._publish_status()
        return response

    # -- publishing --------------------------------------------------------------------------

    def _stamp(self, step: int) -> tuple[int, int]:
        """Sample time of a step as (sec, nanosec), exact in integers for an integer rate."""
        fs = self._rate_int
        ns = step * _NS_PER_S // fs if fs else round(step * 1e9 / self.settings.rig.sample_rate_hz)
        return ns // _NS_PER_S, ns % _NS_PER_S

    def _publish_sample(self) -> None:
        k = self.step
        sec, nanosec = self._stamp(k)
        status = SensorSample.STATUS_FAULT if self.fault else SensorSample.STATUS_OK
        gate = self.gate
        if self._lockstep and "excitation" in gate.required and "excitation" not in gate.lost:
            status |= SensorSample.STATUS_WAITS_FOR_EXCITATION
        if k % self.settings.clock_publish_every == 0:
            self._publish_clock(self._clock_codec.encode(sec, nanosec))
        self._publish_sensors(
            self._sensor_codec.encode(sec, nanosec, k, status, *self._meas.tolist())
        )
        if self.settings.publish_truth and self._truth_listeners():
            truth = self.rig.true_output.tolist()
            self._publish_truth(self._sensor_codec.encode(sec, nanosec, k, status, *truth))
        self._last_sent_s = time.monotonic()

    def _publish_applied(self) -> None:
        mask = 0
        if self.rig.limited:
            mask = sum(1 << i for i, hit in enumerate(self.rig.last_saturated.tolist()) if hit)
        sec, nanosec = self._stamp(self.step)
        applied = self.rig.applied_input.tolist()
        self._publish_applied_raw(
            self._applied_codec.encode(sec, nanosec, self.step, *applied, mask)
        )

    def _publish_status(self) -> None:
        s = self.settings
        times = np.array(self._step_times)
        deadlines = np.array(self._deadlines) if self.mode == "realtime" else None
        if deadlines is not None and deadlines.size != times.size:
            deadlines = None
        stats = window_stats(times, deadlines, 1.0 / s.rig.sample_rate_hz)
        self._step_times = self._step_times[-1:]
        self._deadlines = self._deadlines[-1:]
        sec, nanosec = self._stamp(self.step)
        msg = LoopStatistics(
            mode=self.mode,
            sample_rate_hz=s.rig.sample_rate_hz,
            steps=self.step,
            steps_per_s=stats.steps_per_s,
            period_mean_s=stats.period_mean_s,
            period_jitter_p99_s=stats.period_jitter_p99_s,
            period_max_s=stats.period_max_s,
            overruns=self._overruns_total(stats.overruns),
            late_commands=sum(self._late.values()),
            miss_fraction=stats.miss_fraction,
        )
        msg.header.stamp.sec, msg.header.stamp.nanosec = sec, nanosec
        self._statistics.publish(msg)
        self._diagnostics.publish(self._diagnostic_array(sec, nanosec))

    def _overruns_total(self, window_overruns: int) -> int:
        self._overruns = getattr(self, "_overruns", 0) + window_overruns
        return self._overruns

    def _diagnostic_array(self, sec: int, nanosec: int) -> DiagnosticArray:
        lost = sorted(self.gate.lost) if self.gate else []
        if self.fault:
            level, message = DiagnosticStatus.ERROR, f"FAULT: {self.fault}"
        elif lost:
            level, message = DiagnosticStatus.ERROR, f"command lost: {', '.join(lost)} (zeroed)"
        else:
            level, message = DiagnosticStatus.OK, "running"
        values = {
            "step": str(self.step),
            "time_mode": self.mode,
            "fault": self.fault,
            "trips": str(self.trip_count),
            "lost_commands": ",".join(lost),
            "waiting_for": ",".join(self.gate.waiting_for()) if self.mode == "lockstep" else "",
            "deflection_deg": f"{self.rig.deflection_deg:.4f}",
            "model_deflection_deg": f"{self.rig.model_deflection_deg:.3f}",
            "saturation_count": ",".join(str(int(c)) for c in self.rig.saturation_count),
            "late_commands": ",".join(f"{c}={n}" for c, n in self._late.items()),
            "events": " | ".join(self._events[-5:]),
        }
        array = DiagnosticArray()
        array.header.stamp.sec, array.header.stamp.nanosec = sec, nanosec
        array.status.append(
            DiagnosticStatus(
                level=level,
                name=f"{self.get_name()}: emulated rig",
                message=message,
                hardware_id="flexhinge-emulator",
                values=[KeyValue(key=k, value=v) for k, v in values.items()],
            )
        )
        self._events = self._events[-5:]
        return array

    # -- real time ---------------------------------------------------------------------------

    def _realtime_loop(self) -> None:
        try:
            self._realtime_steps()
        except Exception:
            if self.context.ok() and not self._stop.is_set():
                raise
            # shutting down (Ctrl-C / SIGTERM) while a step was being published: not an error

    def _realtime_steps(self) -> None:
        period = 1.0 / self.settings.rig.sample_rate_hz
        _reduce_timer_slack()
        start = time.monotonic()
        k0 = 0
        self._publish_sample()
        while not self._stop.is_set():
            s = self.settings
            deadline = start + (self.step - k0 + 1) * period
            if s.realtime_pacing == "spin":
                while time.monotonic() < deadline:
                    time.sleep(0)  # yields the GIL to the executor, never lets the core idle
            else:
                delay = deadline - time.monotonic()
                if delay > 0:
                    time.sleep(delay)
            now = time.monotonic()
            if now - deadline > 100 * period:  # hopelessly behind (e.g. suspended): resync
                start, k0 = now - period, self.step
                deadline = now
            if s.paused or (s.max_steps and self.step >= s.max_steps):
                start, k0 = now, self.step
                continue
            self._deadlines.append(deadline)
            self._apply_latest_commands(now)
            self._advance(self._u)
            self._publish_sample()

    def _apply_latest_commands(self, now: float) -> None:
        u = self._u
        required = self.settings.required_commands
        for channel, (_, index) in COMMAND_TOPICS.items():
            latest = self._latest.get(channel)
            if latest is None:
                if channel in required:
                    self._late[channel] += 1  # never heard: zero, and counted
                u[index] = 0.0
                continue
            step, value = latest
            if channel in required and step < self.step:
                self._late[channel] += 1  # held: the controller has not answered this sample
            if (
                self.step - step
            ) / self.settings.rig.sample_rate_hz > self.settings.command_timeout_s:
                u[index] = 0.0  # watchdog
            else:
                u[index] = value
        excitation = self._latest.get("excitation")
        if excitation is not None:
            u += excitation[1]

    def close(self) -> None:
        """Stop the real-time thread (called before the node is destroyed)."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)


def _off_step(event: GateEvent) -> str:
    """What a lost channel did send meanwhile, for its diagnostic ("" if nothing)."""
    count, last = event.off_step
    if not count:
        return ""
    return f" ({count} answers for other steps meanwhile, the last for step {last})"


def _reduce_timer_slack() -> None:
    """Ask Linux for 1 us timer slack on this thread (default 50 us), for tighter sleeps."""
    try:
        import ctypes

        libc = ctypes.CDLL(None, use_errno=True)
        pr_set_timerslack = 29
        libc.prctl(pr_set_timerslack, 1000, 0, 0, 0)
    except (OSError, AttributeError):
        pass


def main(args: list[str] | None = None) -> int:
    """Entry point: ``flexhinge-plant`` / ``ros2 run flexhinge_plant plant``."""
    return spin_nodes(lambda context: [PlantNode(context)], args)


if __name__ == "__main__":
    sys.exit(main())
