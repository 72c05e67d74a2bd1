"""Identification node: chirps on one plant input at a list of deflections, recorded in one bag.

The node is a lockstep participant for its excitation: while it runs, it has the plant wait for it
(``excitation`` is added to the plant's ``required_commands`` through its parameter service) and
answers every sensor sample ``k`` with an ``Excitation`` stamped ``step = k`` (zero except during a
chirp), a re-sent sample with the answer it already gave.  So a run in lockstep is
deterministic: the chirp, the setpoint moves and the recording are tied to plant steps.  It takes
the samples it answers best effort (`msg_schemas.topics.PACING`): a sample lost on the way is
re-sent by the plant, where a reliable reader would hold every later one behind it.

One run:

1. wait for the graph (the plant's, holder's and dampers' parameter services; the recorder's
   subscriptions matched);
2. snapshot the parameters of every node of the graph; open the bag; store the snapshot and the
   plan (``/ident/parameters``, bag custom data and an early MCAP metadata record);
3. partially open loop: switch the dampers off (closed loop: leave them); add ``excitation`` to the
   plant's ``required_commands``; the recording starts with the first sample flagged
   ``STATUS_WAITS_FOR_EXCITATION``: from that step on the plant advances only on this node's
   answers, so no recorded topic can run ahead of the recorder.  A backlog from the time the
   plant ran free (faster than a recorder in another process takes it) is neither recorded nor
   counted as drops;
4. per deflection (`flexhinge_ident.ident_sequence`): set the holder's ``deflection_deg`` before
   answering sample ``k``, wait until settled, play the periodic chirp (fixed periods, or measured:
   until the coherence target is met) and publish its definition on
   ``/ident/excitation_definition`` (measured: once judged, with what it claimed and achieved);
5. record a short tail, finish the bag, restore ``required_commands``, the dampers and the setpoint,
   and shut down (exit code 0, or 1 with the reason if the run failed).  A sample flagged
   ``STATUS_FAULT`` (the plant tripped, e.g. an unstable closed loop) ends the run there: no chirp
   is played into a tripped rig, and the bag's custom data ``plant_fault`` says why (the cause
   from the plant's diagnostics).  A sample no longer flagged ``STATUS_WAITS_FOR_EXCITATION``
   once the run has started means the plant has dropped this node from its lockstep (an answer
   came later than its ``command_timeout_s``): the run fails there, rather than record a chirp
   the plant no longer applies.

A progress line on stderr shows the phase, the deflection, the chirp period and the bag.  SIGINT /
SIGTERM finish the bag at once and restore the graph as in step 5 (`IdentNode.stop_requested`);
a second signal, or a SIGKILL, leaves it unrestored: the plant then drops the excitation from its
lockstep after its ``command_timeout_s`` and goes on.

Start with ``flexhinge-ident`` (or ``ros2 run flexhinge_ident ident``).
"""

from __future__ import annotations

import dataclasses
import json
import sys
import time
from collections.abc import Callable, Sequence
from typing import Any

import scipy.signal  # noqa: F401  (loaded now, not by the first coherence judged mid-run)
from diagnostic_msgs.msg import DiagnosticArray
from flexhinge_msgs.msg import Excitation, SensorSample
from rclpy.clock import Clock, ClockType
from rclpy.context import Context
from rclpy.node import Node
from rclpy.parameter import Parameter, parameter_value_to_python
from rclpy.parameter_client import AsyncParameterClient
from rclpy.task import Future
from std_msgs.msg import String

from flexhinge_ident import ident_topics
from flexhinge_ident.bag_writer import BagWriter
from flexhinge_ident.chirp import EXCITATION_FIELDS, ChirpError
from flexhinge_ident.ident_phases import ACTIVE, ANSWERING, Phase, check_transition
from flexhinge_ident.ident_sequence import IdentSequence
from flexhinge_ident.params import (
    IDENT_READ_ONLY,
    IDENT_SPECS,
    IdentSettings,
    parse_list,
    validate_ident,
)
from flexhinge_ident.recorder_node import BagRecorder, default_bag_name
from flexhinge_runtime.node_runtime import raw_publisher, spin_nodes
from flexhinge_runtime.ros_params import ParameterBinding
from msg_schemas import topics
from msg_schemas.codec import LoopCodec

__all__ = ["IdentNode", "main"]

_FIELD_ORDER = ("torque_nm", "force_n", "v1a_v", "v2a_v")
_REQUEST_TIMEOUT_S = 10.0
_SNAPSHOT_TIMEOUT_S = 5.0
_TAIL_S = 0.05
#: wall time the tail of a tripped run waits for the plant's diagnostic naming the cause (it
#: travels on /diagnostics, not with the flagged sample, and may arrive after the tail's samples)
_TRIP_CAUSE_WAIT_S = 2.0


class IdentError(RuntimeError):
    """The run cannot go on (the message says why)."""


class IdentNode(Node):
    """Runs one identification and exits.

    Parameters
    ----------
    context : rclpy.context.Context, optional
        Context (composed graphs share one).
    node_name : str
        Node name, default ``ident``.
    **node_options
        Passed to `rclpy.node.Node` (e.g. ``parameter_overrides`` for one run of several in
        one process).
    """

    def __init__(
        self, context: Context | None = None, node_name: str = "ident", **node_options: Any
    ) -> None:
        super().__init__(node_name, context=context, **node_options)
        self.settings: IdentSettings | None = None
        self.params = ParameterBinding(
            self, IDENT_SPECS.values(), validate_ident, self._apply, read_only=IDENT_READ_ONLY
        )
        s = self.settings
        mode = s.record.time_mode
        self.chirp = s.chirp
        self.failure = ""
        self.state = Phase.WAIT_GRAPH
        self.sequence: IdentSequence | None = None
        self.definitions: list[dict[str, Any]] = []
        self.parameters: dict[str, dict[str, Any]] = {}
        self.original: dict[str, dict[str, Any]] = {}
        self.writer: BagWriter | None = None
        self.output = s.output or default_bag_name(f"ident_{s.chirp.input}")
        self._sensor_codec = LoopCodec(SensorSample)
        self._excitation_codec = LoopCodec(Excitation)
        self._channel_index = _FIELD_ORDER.index(EXCITATION_FIELDS[s.chirp.input])
        self._publisher = self.create_publisher(
            Excitation, topics.EXCITATION.name, topics.EXCITATION.qos(mode)
        )
        self._publish_excitation = raw_publisher(self._publisher)
        self._definition_publisher = self.create_publisher(
            String, ident_topics.EXCITATION_DEFINITION.name, ident_topics.LATCHED
        )
        self._parameters_publisher = self.create_publisher(
            String, ident_topics.PARAMETERS.name, ident_topics.LATCHED
        )
        pacing_qos = topics.PACING if mode == "lockstep" else topics.SENSORS.qos(mode)
        self.create_subscription(
            SensorSample, topics.SENSORS.name, self._on_sample, pacing_qos, raw=True
        )
        #: why the plant tripped during the run ("" while it has not)
        self.trip = ""
        self._trip_wall = 0.0
        self._plant_fault = ""  # the plant's last reported fault (its diagnostics)
        self.create_subscription(
            DiagnosticArray,
            topics.DIAGNOSTICS.name,
            self._on_diagnostics,
            topics.DIAGNOSTICS.qos(),
        )
        self.recorder = BagRecorder(self, s.record)
        self._param_clients: dict[str, AsyncParameterClient] = {}
        for name in (s.plant_node, s.holder_node, *s.damper_nodes):
            self._client(name)
        self._pending: list[tuple[Any, float, str]] = []  # (future, deadline, what)
        self._last_step = -1
        self._last_answer = b""
        self._paced = False  # the plant waits for this node's answers (lockstep, run started)
        #: the run failed because the plant did not hear this node in time (a join that timed
        #: out, or a drop from its lockstep): the graph is fine, the run may be repeated
        self.unheard = False
        self._held: tuple[int, int, int] | None = None  # sample waiting for a setpoint move
        self._seen: tuple[int, int, int] | None = None  # last sample before answering began
        # samples received in SYNC: (count, flagged count, last step), for the failure message
        self._sync_seen = (0, 0, -1)
        self._tail_left = -1
        self._started_wall = time.monotonic()
        self._run_wall = 0.0
        self._run_step0 = 0
        self._sync_deadline = 0.0
        self._closed = False
        self._restored = Future()  # done once the graph is restored
        self._progress_tty = sys.stderr.isatty()
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.create_timer(0.1, self._tick, clock=steady)
        if s.record.progress_period_s > 0:
            self.create_timer(s.record.progress_period_s, self._progress, clock=steady)
        c = s.chirp
        self.get_logger().info(
            f"identification on {c.input}: {c.sweep} chirp {c.f0_hz:g}-{c.f1_hz:g} Hz, "
            f"{c.n_periods} x {c.period_s:g} s, amplitude {c.amplitude:g} {c.unit}, "
            f"at {list(s.deflections_deg)} deg, "
            f"{s.loop.replace('_', ' ')} loop -> {self.output}"
        )

    def _apply(self, settings: IdentSettings) -> None:
        self.settings = settings

    # -- helpers -----------------------------------------------------------------------------

    def _client(self, name: str) -> AsyncParameterClient:
        name = name if name.startswith("/") else "/" + name
        client = self._param_clients.get(name)
        if client is None:
            client = self._param_clients[name] = AsyncParameterClient(self, name)
        return client

    def _call(self, future: Any, what: str, on_done: Callable[[Any], None]) -> None:
        """Track a service future; ``on_done(result)`` runs in the executor when it completes."""
        entry = (future, time.monotonic() + _REQUEST_TIMEOUT_S, what)
        self._pending.append(entry)

        def done(f: Any) -> None:
            if entry in self._pending:
                self._pending.remove(entry)
            try:
                result = f.result()
                on_done(result)
            except IdentError as err:
                self._fail(str(err))
            except Exception as err:  # noqa: BLE001 - any service error ends the run cleanly
                self._fail(f"{what}: {err}")

        future.add_done_callback(done)

    def _set(self, node: str, values: dict[str, Any], then: Callable[[], None]) -> None:
        params = [Parameter(k, value=v) for k, v in values.items()]

        def check(result: Any) -> None:
            if not result.result.successful:
                raise IdentError(f"{node} rejected {values}: {result.result.reason}")
            then()

        what = f"setting {', '.join(f'{k}={v!r}' for k, v in values.items())} on {node}"
        self._call(self._client(node).set_parameters_atomically(params), what, check)

    def _get(self, node: str, names: list[str], then: Callable[[dict[str, Any]], None]) -> None:
        def unpack(result: Any) -> None:
            then(
                {n: parameter_value_to_python(v) for n, v in zip(names, result.values, strict=True)}
            )

        self._call(self._client(node).get_parameters(names), f"reading {names} of {node}", unpack)

    def _fail(self, reason: str) -> None:
        if self.failure:
            if self.state == Phase.RESTORE:
                self._shutdown()  # restoring failed too: stop trying
            return
        self.failure = reason
        self.get_logger().error(f"identification failed: {reason}")
        self._finish_recording()
        if self.state == Phase.RESTORE:
            self._shutdown()
        else:
            self._restore()

    # -- state machine (wall-clock side) -----------------------------------------------------

    def _enter(self, phase: Phase) -> None:
        """Go to ``phase`` (`flexhinge_ident.ident_phases` holds the sequence and checks it)."""
        self.state = check_transition(self.state, phase)

    def _tick(self) -> None:
        now = time.monotonic()
        for future, deadline, what in list(self._pending):
            if now > deadline and not future.done():
                self._pending.remove((future, deadline, what))
                self._fail(f"{what}: no answer within {_REQUEST_TIMEOUT_S:g} s")
        if self.state == Phase.WAIT_GRAPH:
            missing = self._graph_missing()
            if not missing:
                self._enter(Phase.SNAPSHOT)
                self._snapshot()
            elif now - self._started_wall > self.settings.graph_timeout_s:
                self._enter(Phase.FAILED)
                self.failure = (
                    f"the graph is not complete after {self.settings.graph_timeout_s:g} s: "
                    f"{'; '.join(missing)}"
                )
                self.get_logger().error(self.failure)
                self._shutdown()
        elif self.state == Phase.SNAPSHOT and now > self._snapshot_deadline:
            self._snapshot_done(timed_out=True)
        elif self.state == Phase.SYNC and now > self._sync_deadline:
            n, flagged, last = self._sync_seen
            self.unheard = True
            self._fail(
                f"no sample flagged STATUS_WAITS_FOR_EXCITATION within {_REQUEST_TIMEOUT_S:g} s "
                "of adding 'excitation' to the plant's required_commands (is the plant paused?); "
                f"{n} samples received meanwhile, {flagged} flagged, the last of step {last}"
            )

    def _graph_missing(self) -> list[str]:
        s = self.settings
        missing = []
        needed = [s.plant_node, s.holder_node]
        if s.loop == "partially_open":
            needed += list(s.damper_nodes)
        listed = set(self._graph_nodes())
        for name in needed:
            full = self._client(name).remote_node_name
            if not self._client(name).services_are_ready():
                missing.append(f"no parameter services of {full}")
            elif full not in listed:  # node discovery is separate from endpoint discovery
                missing.append(f"{full} not in the graph's node list yet")
        if self._publisher.get_subscription_count() < 1:
            missing.append(f"nothing subscribes to {topics.EXCITATION.name} (no plant?)")
        for name, matched in self.recorder.matched().items():
            if name in (ident_topics.EXCITATION_DEFINITION.name, ident_topics.PARAMETERS.name):
                continue
            publishers = self.count_publishers(name)
            if matched < publishers:
                missing.append(f"recorder not matched on {name} ({matched}/{publishers})")
        if self.count_publishers(topics.SENSORS.name) < 1:
            missing.append(f"no publisher of {topics.SENSORS.name}")
        return missing

    def _graph_nodes(self) -> list[str]:
        """Fully qualified names of the graph's nodes (hidden ones left out)."""
        return [
            ns.rstrip("/") + "/" + name
            for name, ns in self.get_node_names_and_namespaces()
            if not name.startswith("_")
        ]

    def _snapshot(self) -> None:
        s = self.settings
        self._snapshot_deadline = time.monotonic() + _SNAPSHOT_TIMEOUT_S
        self._snapshot_left = 0
        me = self.get_fully_qualified_name()
        nodes = sorted(set(self._graph_nodes()))
        for full in nodes:
            if full == me:
                continue
            client = self._client(full)
            if not client.services_are_ready():
                self.parameters[full] = {"_unavailable": "no parameter services"}
                continue
            self._snapshot_left += 1
            client.list_parameters(callback=self._listed(full))
        originals = {
            s.plant_node: ["required_commands", "sample_rate_hz", "time_mode"],
            s.holder_node: ["deflection_deg"],
        }
        if s.loop == "partially_open":
            for damper in s.damper_nodes:
                originals[damper] = ["law"]
        self._originals_left = len(originals)
        for node, names in originals.items():
            self._get(node, names, self._original(node))
        self._snapshot_done()

    def _listed(self, node: str) -> Callable[[Any], None]:
        def on_list(future: Any) -> None:
            try:
                names = sorted(future.result().result.names)
            except Exception as err:  # noqa: BLE001 - a node that vanished is noted, not fatal
                self.parameters[node] = {"_unavailable": str(err)}
                self._snapshot_one_done()
                return

            def on_values(values_future: Any) -> None:
                try:
                    values = values_future.result().values
                    self.parameters[node] = {
                        n: parameter_value_to_python(v) for n, v in zip(names, values, strict=True)
                    }
                except Exception as err:  # noqa: BLE001
                    self.parameters[node] = {"_unavailable": str(err)}
                self._snapshot_one_done()

            self._client(node).get_parameters(names, callback=on_values)

        return on_list

    def _snapshot_one_done(self) -> None:
        self._snapshot_left -= 1
        self._snapshot_done()

    def _original(self, node: str) -> Callable[[dict[str, Any]], None]:
        def keep(values: dict[str, Any]) -> None:
            self.original[self._client(node).remote_node_name] = values
            self._originals_left -= 1
            self._snapshot_done()

        return keep

    def _snapshot_done(self, timed_out: bool = False) -> None:
        if self.state != Phase.SNAPSHOT:
            return
        if not timed_out and (self._originals_left > 0 or self._snapshot_left > 0):
            return
        if self._originals_left > 0:
            self._fail("the plant, holder or dampers did not answer a parameter request")
            return
        self._enter(Phase.CONFIGURE)
        try:
            self._configure()
        except (IdentError, ChirpError, ValueError) as err:
            self._fail(str(err))

    # -- configure and record ----------------------------------------------------------------

    def _configure(self) -> None:
        s = self.settings
        plant = self.original[self._client(s.plant_node).remote_node_name]
        fs = float(plant["sample_rate_hz"])
        if fs != self.chirp.sample_rate_hz:
            self.chirp = dataclasses.replace(self.chirp, sample_rate_hz=fs)
        if plant.get("time_mode") != "lockstep":
            self.get_logger().warning(
                "the plant runs in real time: the run is not deterministic (lockstep is)"
            )
        self.sequence = IdentSequence(
            self.chirp,
            s.deflections_deg,
            s.settle_s,
            s.settle_tolerance_deg,
            s.settle_timeout_s,
            quality=s.quality,
        )
        plan = self._plan()
        self.writer = BagWriter(
            self.output,
            compression=s.record.compression,
            chunk_size_bytes=s.record.chunk_size_bytes,
            custom_data={
                "ident_plan": json.dumps(plan, sort_keys=True),
                "parameters": json.dumps(self.parameters, sort_keys=True, default=str),
            },
        )
        self.writer.add_metadata(
            "flexhinge",
            {
                "ident_plan": json.dumps(plan, sort_keys=True),
                "parameters": json.dumps(self.parameters, sort_keys=True, default=str),
            },
        )
        required = parse_list(str(plant["required_commands"]))
        steps: list[tuple[str, dict[str, Any]]] = []
        if s.loop == "partially_open":
            for damper in s.damper_nodes:
                law = self.original[self._client(damper).remote_node_name]["law"]
                if law != "off":
                    steps.append((damper, {"law": "off"}))
        if "excitation" not in required:
            steps.append((s.plant_node, {"required_commands": ",".join((*required, "excitation"))}))
        self._chain(steps, self._sync)

    def _sync(self) -> None:
        """Wait for the first sample the plant cannot pass without this node (lockstep)."""
        if self.failure:
            return
        plant = self.original[self._client(self.settings.plant_node).remote_node_name]
        if plant.get("time_mode") != "lockstep":
            self._start_recording(from_step=0)
            self._run()
            return
        self._enter(Phase.SYNC)
        self._sync_deadline = time.monotonic() + _REQUEST_TIMEOUT_S
        if self._seen is not None:
            self._answer(*self._seen, 0.0)  # the plant may be waiting at that sample already

    def _start_recording(self, from_step: int) -> None:
        self.recorder.start(self.writer, from_step=from_step)
        self._parameters_publisher.publish(
            String(data=json.dumps(self.parameters, sort_keys=True, default=str))
        )

    def _chain(self, steps: list[tuple[str, dict[str, Any]]], then: Callable[[], None]) -> None:
        if not steps:
            then()
            return
        node, values = steps[0]
        self._set(node, values, lambda: self._chain(steps[1:], then))

    def _plan(self) -> dict[str, Any]:
        s = self.settings
        return {
            "chirp": self.chirp.definition(**s.chirp_extra),
            "deflections_deg": list(s.deflections_deg),
            "loop": s.loop,
            "settle_s": s.settle_s,
            "settle_tolerance_deg": s.settle_tolerance_deg,
            "settle_timeout_s": s.settle_timeout_s,
            "quality_target": dataclasses.asdict(s.quality) if s.quality else None,
            "plant_node": s.plant_node,
            "holder_node": s.holder_node,
            "damper_nodes": list(s.damper_nodes),
            "original": self.original,
        }

    def _run(self) -> None:
        if self.failure:
            return
        self._enter(Phase.RUN)
        self._run_wall = time.monotonic()
        self._run_step0 = max(self._last_step, 0)
        self.get_logger().info(f"running ({self.sequence.expected_steps()} steps expected)")

    # -- the loop ----------------------------------------------------------------------------

    def _answer(self, sec: int, nanosec: int, step: int, value: float) -> None:
        values = [0.0, 0.0, 0.0, 0.0]
        values[self._channel_index] = value
        self._last_step = step
        self._last_answer = self._excitation_codec.encode(sec, nanosec, step, *values)
        self._publish_excitation(self._last_answer)

    def _on_diagnostics(self, msg: DiagnosticArray) -> None:
        plant = self._client(self.settings.plant_node).remote_node_name.lstrip("/")
        for status in msg.status:
            if status.name.startswith(f"{plant}:"):
                values = {kv.key: kv.value for kv in status.values}
                self._plant_fault = values.get("fault", "")
                if self.trip and self._plant_fault and self.trip.startswith("unknown"):
                    self.trip = self._plant_fault

    def _awaiting_trip_cause(self) -> bool:
        """The run tripped and the plant's diagnostic has not named the cause yet (for a while)."""
        unknown = self.trip.startswith("unknown")
        return unknown and time.monotonic() - self._trip_wall < _TRIP_CAUSE_WAIT_S

    def _tripped(self, step: int) -> None:
        """The plant is in fault: no chirp into a tripped rig; record why, end the run."""
        self.trip = self._plant_fault or "unknown (the plant's diagnostics did not say yet)"
        self._trip_wall = time.monotonic()
        self.get_logger().warning(
            f"the plant tripped at step {step}: {self.trip}; ending the run (the bag keeps why)"
        )
        self._enter(Phase.TAIL)
        self._tail_left = max(1, round(_TAIL_S * self.chirp.sample_rate_hz))

    def _on_sample(self, data: bytes) -> None:
        sec, nanosec, step, status, *outputs = self._sensor_codec.decode(data)
        theta = outputs[0]
        flagged = bool(status & SensorSample.STATUS_WAITS_FOR_EXCITATION)
        if self.state == Phase.SYNC:
            self._sync_seen = (self._sync_seen[0] + 1, self._sync_seen[1] + flagged, step)
        # a re-sent sample gets the same answer; but one answered in SYNC and now flagged means
        # the plant still waits there (that answer did not count): the run starts at it
        if step == self._last_step and not (self.state == Phase.SYNC and flagged):
            self._publish_excitation(self._last_answer)
            return
        if self._paced and not flagged and self.state in (Phase.RUN, Phase.TAIL):
            self._paced = False
            self.unheard = True
            self._fail(
                f"the plant stopped waiting for this node at sample {step}: it dropped "
                "'excitation' from its lockstep (an answer not heard within its "
                "command_timeout_s; its log says how long); the bag ends there"
            )
            return
        if self._held is not None:
            return  # waiting for a setpoint move to be applied before answering
        if self.state not in ANSWERING:
            self._seen = (sec, nanosec, step)
            return
        if self.state == Phase.SYNC and flagged:
            self._start_recording(from_step=step)  # the plant is paced by this node from here
            self._paced = True
            self._run()
        if self.state == Phase.RUN and status & SensorSample.STATUS_FAULT:
            self._tripped(step)
        if self.state != Phase.RUN or self.sequence is None:
            if self.state == Phase.TAIL:
                self._tail_left -= 1
                if self._tail_left <= 0 and not self._awaiting_trip_cause():
                    self._enter(Phase.RESTORE)
                    self._finish_recording()
                    self._restore()
            self._answer(sec, nanosec, step, 0.0)
            return
        decision = self.sequence.on_sample(step, theta, tuple(outputs))
        if decision.defined is not None:
            self._publish_definition(decision.defined)
        if decision.finished:
            self._enter(Phase.TAIL)
            self._tail_left = max(1, round(_TAIL_S * self.chirp.sample_rate_hz))
            self._answer(sec, nanosec, step, 0.0)
            return
        if decision.move_to_deg is not None:
            self._held = (sec, nanosec, step)

            def moved() -> None:
                held, self._held = self._held, None
                if held is not None:
                    self._answer(*held, decision.excitation)

            self._set(self.settings.holder_node, {"deflection_deg": decision.move_to_deg}, moved)
            return
        self._answer(sec, nanosec, step, decision.excitation)

    def _publish_definition(self, segment: Any) -> None:
        s = self.settings
        played = dataclasses.replace(
            self.chirp,
            amplitude=segment.amplitude,
            n_periods=segment.n_periods,
            drop_periods=segment.drop_periods,
        )
        definition = played.definition(
            start_step=segment.start_step,
            deflection_deg=segment.deflection_deg,
            segment=segment.index,
            settled=segment.settled,
            settle_time_s=segment.settle_time_s,
            settle_error_deg=segment.settle_error_deg,
            move_step=segment.move_step,
            loop=s.loop,
            earlier=segment.earlier,
            quality=segment.quality,
            **_scaled_extra(s.chirp_extra, segment.amplitude / (self.chirp.amplitude or 1.0)),
        )
        self.definitions.append(definition)
        self._definition_publisher.publish(String(data=json.dumps(definition, sort_keys=True)))

    # -- the end -----------------------------------------------------------------------------

    def _finish_recording(self) -> None:
        if self.writer is None or self.writer.closed:
            return
        self.writer.set_custom_data(
            "excitation_definitions", json.dumps(self.definitions, sort_keys=True)
        )
        if self.sequence is not None:
            self.writer.set_custom_data(
                "segments", json.dumps([g.as_dict() for g in self.sequence.segments])
            )
        if self.failure:
            self.writer.set_custom_data("failure", self.failure)
        if self.trip:
            self.writer.set_custom_data("plant_fault", self.trip)
        line = self.recorder.status_line()
        self.recorder.stop()
        self._print(f"bag {self.writer.path}: {line}", final=True)

    def _restore(self) -> None:
        s = self.settings
        if not s.restore or not self.original:
            self._shutdown()
            return
        steps: list[tuple[str, dict[str, Any]]] = []
        plant = self.original.get(self._client(s.plant_node).remote_node_name)
        if plant is not None:
            steps.append((s.plant_node, {"required_commands": plant["required_commands"]}))
        if s.loop == "partially_open":
            for damper in s.damper_nodes:
                law = self.original.get(self._client(damper).remote_node_name, {}).get("law")
                if law is not None and law != "off":
                    steps.append((damper, {"law": law}))
        holder = self.original.get(self._client(s.holder_node).remote_node_name)
        if holder is not None:
            steps.append((s.holder_node, {"deflection_deg": holder["deflection_deg"]}))
        self._enter(Phase.RESTORE)
        self._chain(steps, self._shutdown)

    def _shutdown(self) -> None:
        if not self._restored.done():
            self._restored.set_result(self.state == Phase.RESTORE)
        if self.state != Phase.FAILED:
            self._enter(Phase.FAILED if self.failure else Phase.DONE)
        if self.state == Phase.DONE:
            self._print("done", final=True)
        if self.settings.exit_when_done:
            self.context.try_shutdown()

    # -- progress ----------------------------------------------------------------------------

    def _print(self, text: str, final: bool = False) -> None:
        end = "\n" if (final or not self._progress_tty) else ""
        prefix = "\r\033[K" if self._progress_tty else ""
        print(f"{prefix}flexhinge-ident: {text}", end=end, file=sys.stderr, flush=True)

    def _progress(self) -> None:
        if self.state in (Phase.RUN, Phase.TAIL) and self.sequence is not None:
            fraction, what = self.sequence.progress()
            steps = self._last_step - self._run_step0
            rate = steps / max(1e-9, time.monotonic() - self._run_wall)
            bar = "#" * round(20 * fraction)
            self._print(
                f"[{bar:<20}] {100 * fraction:3.0f}% | {what} | step {self._last_step} "
                f"({rate:,.0f} steps/s) | {self.recorder.status_line()}"
            )
        elif self.state == Phase.WAIT_GRAPH:
            missing = self._graph_missing()
            self._print(f"waiting for the graph: {'; '.join(missing) or 'ready'}")
        elif self.state in (Phase.SNAPSHOT, Phase.CONFIGURE):
            self._print(f"{self.state}: reading parameters, setting the graph up")
        elif self.state == Phase.SYNC:
            self._print("sync: waiting until the plant waits for the excitation")

    def stop_requested(self) -> Future | None:
        """SIGINT / SIGTERM: finish the bag, then put the graph back as it was found.

        Returns a future completed once ``required_commands``, the dampers and the setpoint are
        restored (`flexhinge_runtime.node_runtime.wind_down` spins until then); ``None`` when
        there is nothing to restore.  Meanwhile the node goes on answering the plant's samples
        (with zero), so the lockstep does not wait for it.
        """
        if self.state == Phase.RESTORE:
            return self._restored  # the run has ended and is restoring the graph already
        interrupted = self.state == Phase.WAIT_GRAPH or self.state in ACTIVE
        if not interrupted or not self.original:
            return None
        if not self.failure:
            self.failure = f"interrupted in state {self.state}"
            self.get_logger().warning(f"{self.failure}: finishing the bag, restoring the graph")
        self._finish_recording()
        self._restore()
        return self._restored

    def close(self) -> None:
        """Finish the bag (on shutdown, Ctrl-C or SIGTERM included)."""
        if self._closed:
            return
        self._closed = True
        interrupted = self.state not in (Phase.DONE, Phase.FAILED)
        if interrupted and not self.failure:
            self.failure = f"interrupted in state {self.state}"
        if self.writer is None:
            if interrupted:
                self._print("interrupted before the run started: no bag written", final=True)
            return
        self._finish_recording()
        if (
            interrupted
            and self.original
            and not self._restored.done()
            or (self._restored.done() and not self._restored.result())
        ):
            plant = self.original.get(self._client(self.settings.plant_node).remote_node_name, {})
            self._print(
                "interrupted: the graph was not restored; the plant drops the excitation from "
                "its lockstep after its command_timeout_s and goes on. Restore with: "
                "flexhinge-param set "
                f"{self.settings.plant_node} required_commands:="
                f"{plant.get('required_commands', '')!r}",
                final=True,
            )


def _scaled_extra(extra: dict[str, Any], factor: float) -> dict[str, Any]:
    """The chirp's extra keys at a raised amplitude (the coil current scales with the force)."""
    out = dict(extra)
    if "coil_current_a" in out and factor != 1.0:
        out["coil_current_a"] = out["coil_current_a"] * factor
    return out


def main(args: Sequence[str] | None = None) -> int:
    """Entry point of the node (``flexhinge-ident`` builds its arguments).

    Returns 0 after a completed run, 1 if the run failed, was interrupted or ended early
    because the plant tripped, 2 for bad parameters.
    """
    made: list[IdentNode] = []

    def make(context: Context) -> list[Node]:
        node = IdentNode(context)
        made.append(node)
        return [node]

    code = spin_nodes(make, args)
    if code == 0 and made and made[0].failure:
        print(f"flexhinge-ident: {made[0].failure}", file=sys.stderr)
        return 1
    if code == 0 and made and made[0].trip:
        print(
            f"flexhinge-ident: the plant tripped ({made[0].trip}): the run ended early; the bag "
            "is complete and says why (custom data plant_fault)",
            file=sys.stderr,
        )
        return 1
    return code


if __name__ == "__main__":
    sys.exit(main())
