"""Recording rig topics into a rosbag2 bag: `BagRecorder` (attaches to any node) and `RecorderNode`.

`BagRecorder` subscribes to raw serialised messages (no deserialisation) and appends them to a
`BagWriter` in the executor thread.  Rig topics take their type and QoS from
`msg_schemas.topics` (reliable in lockstep), other topics from the graph.  The subscriptions are
deep (``queue_depth``), so a lockstep burst never overflows them; drops would show as gaps in the
``step`` of the loop messages, which are counted per topic.  When ``/clock`` is recorded, log
times are sim time: a rig loop message (sample, command, excitation, applied actuators) is logged
at the stamp of the sample it belongs to, any other message at the last ``/clock`` received.
Every ``flush_period_s`` of wall time the chunk in progress is written out, so a recorder killed
with SIGKILL loses at most that much;
SIGINT / SIGTERM end with a finished bag (`RecorderNode.close`).  When the plant runs in lockstep,
``flexhinge-bag record`` joins its loop (`LockstepMembership`), so it loses nothing.

Start with ``flexhinge-bag record`` (or ``ros2 run flexhinge_ident bag record``).
"""

from __future__ import annotations

import datetime
import struct
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

from rclpy.clock import Clock, ClockType
from rclpy.context import Context
from rclpy.node import Node
from rclpy.parameter import Parameter, parameter_value_to_python
from rclpy.parameter_client import AsyncParameterClient
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.task import Future

from flexhinge_ident import ident_topics
from flexhinge_ident.bag_writer import BagWriter
from flexhinge_ident.params import (
    RECORDER_READ_ONLY,
    RECORDER_SPECS,
    RecorderSettings,
    parse_list,
    validate_recorder,
)
from flexhinge_ident.ros_qos import qos_to_record
from flexhinge_runtime.node_runtime import spin_nodes
from flexhinge_runtime.ros_params import ParameterBinding
from msg_schemas import topics

__all__ = ["BagRecorder", "RecorderNode", "default_bag_name", "known_topics", "main"]

#: Rig topics published once per step (a gap in their ``step`` is a drop).
LOOP_TOPICS = frozenset(t.name for t in topics.ALL_TOPICS if t.kind == "loop")
HOLD_LIMIT = 100_000  # messages kept while waiting for the first /clock
HOLD_LIMIT_S = 2.0  # wall time to wait for it
_U32 = struct.Struct("<I")
_U64 = struct.Struct("<Q")
_TIME = struct.Struct("<iI")


def default_bag_name(prefix: str) -> str:
    """``<prefix>_<YYYYmmdd-HHMMSS>`` (local time)."""
    return f"{prefix}_{datetime.datetime.now().strftime('%Y%m%d-%H%M%S')}"


def known_topics(mode: str) -> dict[str, tuple[str, QoSProfile]]:
    """Rig and identification topics: name -> (type, QoS offered by their publishers)."""
    known = {t.name: (t.type_name, t.qos(mode)) for t in topics.ALL_TOPICS}
    for t in ident_topics.IDENT_TOPICS:
        known[t.name] = (t.type_name, ident_topics.LATCHED)
    return known


def is_stepped(msg_class: Any) -> bool:
    """Whether a message type starts with ``std_msgs/Header header`` then ``uint64 step``.

    On the rig's loop topics (`LOOP_TOPICS`) such messages come once per step, so a gap in
    ``step`` is a message the recorder did not get.
    """
    fields = list(msg_class.get_fields_and_field_types().items())[:2]
    return fields == [("header", "std_msgs/Header"), ("step", "uint64")]


def step_of(data: bytes) -> int:
    """The ``step`` of a serialised stepped message (header, then ``uint64 step``)."""
    frame_len = _U32.unpack_from(data, 12)[0]
    offset = (12 + frame_len + 7) & ~7
    return _U64.unpack_from(data, 4 + offset)[0]


@dataclass
class TopicStats:
    """Per-topic recording statistics."""

    name: str
    type_name: str
    count: int = 0
    dropped: int = 0
    duplicates: int = 0
    last_step: int = -1
    channel: int | None = None
    stepped: bool = False


class BagRecorder:
    """Records topics of the graph into a bag, attached to ``node``.

    Parameters
    ----------
    node : rclpy.node.Node
        The node that owns the subscriptions and timers.
    settings : RecorderSettings
        Topics, QoS family, queue depth, flush period, time source.
    """

    def __init__(self, node: Node, settings: RecorderSettings) -> None:
        self.node = node
        self.settings = settings
        self.known = known_topics(settings.time_mode)
        self.wanted: tuple[str, ...] = settings.topics or tuple(self.known)
        self.writer: BagWriter | None = None
        self.stats: dict[str, TopicStats] = {}
        self._subscriptions: dict[str, Any] = {}
        self._offered: dict[str, list[dict[str, Any]]] = {}
        self._clock_ns: int | None = None
        self._held: list[tuple[TopicStats, bytes]] = []
        self._held_since = 0.0
        self._from_step = 0
        recorded_clock = topics.CLOCK_TOPIC.name in self.wanted or settings.all_topics
        self._use_clock = settings.time_source == "clock" or (
            settings.time_source == "auto" and recorded_clock
        )
        self.bytes = 0
        self.started_wall = time.monotonic()
        #: called with the step of every sensor sample written (see `LockstepMembership`)
        self.on_sample_written: Callable[[int], None] | None = None
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self._discover()
        node.create_timer(0.5, self._discover, clock=steady)
        if settings.flush_period_s > 0:
            node.create_timer(settings.flush_period_s, self.flush, clock=steady)

    # -- subscriptions -----------------------------------------------------------------------

    def _graph_types(self) -> dict[str, list[str]]:
        return dict(self.node.get_topic_names_and_types())

    def _discover(self) -> None:
        graph = None
        names = list(self.wanted)
        if self.settings.all_topics:
            graph = self._graph_types()
            names += [n for n in graph if n not in names]
        for name in names:
            if name in self._subscriptions:
                continue
            infos = self.node.get_publishers_info_by_topic(name)
            if name in self.known:
                # declared in one place (msg_schemas.topics): complete, where the graph's
                # endpoint info has no history or depth
                type_name, qos = self.known[name]
                offered = [qos_to_record(qos)] * max(1, len(infos))
                reliable = qos.reliability == ReliabilityPolicy.RELIABLE
                latched = qos.durability == DurabilityPolicy.TRANSIENT_LOCAL
            else:
                if graph is None:
                    graph = self._graph_types()
                types = graph.get(name)
                if not types or not infos:
                    continue  # not in the graph yet: try again later
                type_name = types[0]
                offered = [qos_to_record(i.qos_profile) for i in infos]
                reliable = all(
                    i.qos_profile.reliability == ReliabilityPolicy.RELIABLE for i in infos
                )
                latched = all(
                    i.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL for i in infos
                )
            self._subscribe(name, type_name, offered, reliable, latched)

    def _subscribe(
        self,
        name: str,
        type_name: str,
        offered: list[dict[str, Any]],
        reliable: bool,
        latched: bool,
    ) -> None:
        try:
            msg_class = topics.message_class(type_name)
        except (ImportError, AttributeError, ValueError) as err:
            self.node.get_logger().warning(f"cannot record {name} ({type_name}): {err}")
            self._subscriptions[name] = None
            return
        qos = QoSProfile(
            history=HistoryPolicy.KEEP_LAST,
            depth=self.settings.queue_depth,
            reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
            durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE,
        )
        stepped = name in LOOP_TOPICS and is_stepped(msg_class)
        stats = self.stats.setdefault(name, TopicStats(name, type_name, stepped=stepped))
        self._offered[name] = offered
        self._subscriptions[name] = self.node.create_subscription(
            msg_class, name, self._callback(stats), qos, raw=True
        )

    def matched(self) -> dict[str, int]:
        """Publishers matched by each subscription (0 for topics not subscribed yet)."""
        out = {}
        for name in self.wanted:
            sub = self._subscriptions.get(name)
            out[name] = sub.get_publisher_count() if sub is not None else 0
        return out

    # -- recording ---------------------------------------------------------------------------

    def _now_ns(self) -> int:
        if self._use_clock:
            return self._clock_ns or 0
        return self.node.get_clock().now().nanoseconds

    def _callback(self, stats: TopicStats):
        is_clock = stats.name == topics.CLOCK_TOPIC.name
        is_sample = stats.name == topics.SENSORS.name

        def on_message(data: bytes) -> None:
            if self.writer is None:
                return
            if is_clock:  # recorded at its own time, and the sim time of what follows
                sec, nanosec = _TIME.unpack_from(data, 4)
                self._clock_ns = sec * 1_000_000_000 + nanosec
                if self._held:
                    self._release_held()
                self._record(stats, data, self._now_ns())
            elif stats.stepped:  # a rig sample or command
                step = step_of(data)
                if step < self._from_step:
                    return  # from before the recording's first step (a backlog)
                if self._use_clock:  # logged at the sim time of its sample
                    sec, nanosec = _TIME.unpack_from(data, 4)
                    self._record(stats, data, sec * 1_000_000_000 + nanosec, step)
                else:
                    self._record(stats, data, self._now_ns(), step)
                if is_sample and self.on_sample_written is not None:
                    self.on_sample_written(step)
            elif self._use_clock and self._clock_ns is None:
                self._hold(stats, data)  # no sim time yet: wait for the first /clock
            else:
                self._record(stats, data, self._now_ns())

        return on_message

    def _record(
        self, stats: TopicStats, data: bytes, log_time_ns: int, step: int | None = None
    ) -> None:
        writer = self.writer
        channel = stats.channel
        if channel is None:
            channel = stats.channel = writer.add_topic(
                stats.name, stats.type_name, self._offered.get(stats.name, [])
            )
        writer.write(channel, data, log_time_ns)
        stats.count += 1
        self.bytes += len(data)
        if stats.stepped:
            if step is None:
                step = step_of(data)
            last = stats.last_step
            if step > last:
                if last >= 0:
                    stats.dropped += step - last - 1
                stats.last_step = step
            else:
                stats.duplicates += 1

    def _hold(self, stats: TopicStats, data: bytes) -> None:
        """Keep a message that came before the first /clock (it gets that clock's time).

        /clock may come only every few steps; a recording that starts mid-run would otherwise
        log its first messages at time 0.  If no /clock comes at all (nobody publishes it),
        the node's clock takes over after `HOLD_LIMIT_S` or `HOLD_LIMIT` messages.
        """
        if not self._held:
            self._held_since = time.monotonic()
        self._held.append((stats, data))
        if len(self._held) > HOLD_LIMIT or time.monotonic() - self._held_since > HOLD_LIMIT_S:
            self.node.get_logger().warning(
                "no /clock received: logging messages with the node's clock instead"
            )
            self._use_clock = False
            self._release_held()

    def _release_held(self) -> None:
        held, self._held = self._held, []
        now = self._now_ns()
        for stats, data in held:
            self._record(stats, data, now)

    def start(self, writer: BagWriter, from_step: int = 0) -> None:
        """Start writing received messages to ``writer``.

        Parameters
        ----------
        writer : BagWriter
            The open bag.
        from_step : int
            First plant step recorded on the stepped loop topics: older samples and commands
            still queued (a backlog from before the recording) are skipped, not counted as
            drops.
        """
        self._from_step = from_step
        self.writer = writer
        self.started_wall = time.monotonic()

    def flush(self) -> None:
        """Write the chunk in progress to disk."""
        if self.writer is not None and not self.writer.closed:
            self.writer.flush()

    def stop(self) -> dict[str, Any]:
        """Stop recording and finish the bag; returns its metadata (``{}`` if never started)."""
        if self.writer is not None and self._held:
            self._use_clock = self._clock_ns is not None
            self._release_held()
        writer, self.writer = self.writer, None
        if writer is None:
            return {}
        writer.set_custom_data("recorder_dropped", str(self.dropped))
        return writer.close()

    @property
    def message_count(self) -> int:
        """Messages recorded."""
        return sum(s.count for s in self.stats.values())

    @property
    def dropped(self) -> int:
        """Messages missing from the stepped topics (gaps in ``step``)."""
        return sum(s.dropped for s in self.stats.values())

    def status_line(self) -> str:
        """One line: counts, size, drops, rate."""
        elapsed = max(1e-9, time.monotonic() - self.started_wall)
        writer = self.writer
        size = writer.bytes_written if writer is not None else 0
        active = sum(1 for s in self.stats.values() if s.count)
        return (
            f"{self.message_count:,} messages on {active} topics, {size / 1e6:.2f} MB, "
            f"{self.dropped} dropped, {self.message_count / elapsed:,.0f} msg/s"
        )


class LockstepMembership:
    """The recorder as a participant of the plant's lockstep (channel ``recorder``).

    A recorder in another process takes the messages slower than a composed lockstep loop makes
    them, and the publishers keep only `topics.LOCKSTEP_DEPTH` samples for it: measured, 365 of
    4,028 samples lost after a 3 s stall.  Joined, the recorder answers every sensor sample it
    has written on `topics.RECORDER_ACK` and the plant waits for that answer as for a command, so
    the loop runs at the recorder's pace and nothing is lost.  Joining adds ``recorder`` to the
    plant's ``required_commands`` (when the plant runs in lockstep); `leave` takes it out again.
    A recorder killed with SIGKILL is dropped by the plant after its ``command_timeout_s``.

    A plant not found within ``find_timeout_s`` (none running yet, or its services not yet
    discovered on a loaded host) does not end the search: the recorder records alongside
    meanwhile, says so, and joins when the plant appears.

    Parameters
    ----------
    node : rclpy.node.Node
        The recorder's node.
    plant_node : str
        Name of the plant node.
    on_settled : callable
        Called once the recorder has joined, or knows that it records alongside (no plant
        within ``find_timeout_s``, a plant in real time, a refusal); called again when a
        recorder that was recording alongside joins (it must then acknowledge its samples).
    find_timeout_s : float
        Wall time to wait for the plant's parameter services before recording alongside.
    """

    CHANNEL = "recorder"

    def __init__(
        self,
        node: Node,
        plant_node: str,
        on_settled: Callable[[], None],
        find_timeout_s: float = 3.0,
    ) -> None:
        self.node = node
        self.on_settled = on_settled
        self._find_timeout_s = find_timeout_s
        self._find_deadline = time.monotonic() + find_timeout_s
        self._alongside = False
        self.plant_node = plant_node if plant_node.startswith("/") else "/" + plant_node
        self.client = AsyncParameterClient(node, self.plant_node)
        ack = topics.RECORDER_ACK
        self._ack = ack.message_type()()
        self._publisher = node.create_publisher(ack.message_type(), ack.name, ack.qos("lockstep"))
        self.joined = False
        self.left = Future()
        self._leaving = False
        self._timer = node.create_timer(
            0.2, self._try_join, clock=Clock(clock_type=ClockType.STEADY_TIME)
        )

    def acknowledge(self, step: int) -> None:
        """Tell the plant that sample ``step`` is written."""
        if self._alongside:  # the first sample acknowledged after recording alongside
            self._alongside = False
            self.node.get_logger().info(
                f"acknowledging from sample {step} on: from there the bag has every sample"
            )
        self._ack.data = step
        self._publisher.publish(self._ack)

    def _settle(self) -> None:
        if self._timer is not None:
            self.node.destroy_timer(self._timer)
            self._timer = None
        self.on_settled()

    def _try_join(self) -> None:
        if self._leaving:
            return
        if not self.client.services_are_ready():
            if not self._alongside and time.monotonic() > self._find_deadline:
                # no plant yet: record alongside whatever publishes, and go on looking
                self._alongside = True
                self.node.get_logger().info(
                    f"no {self.plant_node} found within {self._find_timeout_s:g} s: recording "
                    "what is published, and joining its lockstep when it appears"
                )
                self.on_settled()
            return
        self.node.destroy_timer(self._timer)
        self._timer = None
        future = self.client.get_parameters(["required_commands", "time_mode"])
        future.add_done_callback(self._got_plant)

    def _got_plant(self, future: Future) -> None:
        try:
            required, mode = (parameter_value_to_python(v) for v in future.result().values)
        except Exception as err:  # noqa: BLE001 - the plant went away: record alongside
            self.node.get_logger().warning(f"cannot join the lockstep of {self.plant_node}: {err}")
            self._settle()
            return
        channels = parse_list(str(required))
        if self._leaving or mode != "lockstep":
            self._settle()  # real time: drops are counted and reported instead
            return
        if self.CHANNEL in channels:
            self.node.get_logger().warning(
                f"{self.plant_node} already waits for a recorder: recording alongside it"
            )
            self._settle()
            return
        self._set(",".join((*channels, self.CHANNEL)), self._joined)

    def _joined(self, ok: bool, reason: str) -> None:
        if ok:
            self.joined = True
            self.node.get_logger().info(
                f"joined the lockstep of {self.plant_node}: it waits for every sample to be written"
            )
        else:
            self.node.get_logger().warning(f"{self.plant_node} refused the recorder: {reason}")
        self._settle()

    def _set(self, required: str, then: Callable[[bool, str], None]) -> None:
        future = self.client.set_parameters([Parameter("required_commands", value=required)])

        def done(f: Future) -> None:
            try:
                result = f.result().results[0]
                then(result.successful, result.reason)
            except Exception as err:  # noqa: BLE001 - the plant went away
                then(False, str(err))

        future.add_done_callback(done)

    def leave(self) -> Future | None:
        """Take ``recorder`` out of the plant's ``required_commands``; a future, or None."""
        self._leaving = True
        if not self.joined:
            return None
        future = self.client.get_parameters(["required_commands"])

        def got(f: Future) -> None:
            try:
                (value,) = (parameter_value_to_python(v) for v in f.result().values)
            except Exception:  # noqa: BLE001 - the plant went away: nothing to leave
                self.left.set_result(False)
                return
            kept = ",".join(c for c in parse_list(str(value)) if c != self.CHANNEL)
            self._set(kept, lambda ok, reason: self.left.set_result(ok))

        future.add_done_callback(got)
        return self.left


class RecorderNode(Node):
    """A node that records rig topics into one bag until it is stopped.

    Parameters
    ----------
    context : rclpy.context.Context, optional
        Context (composed graphs share one).
    node_name : str
        Node name, default ``recorder``.
    """

    def __init__(self, context: Context | None = None, node_name: str = "recorder") -> None:
        super().__init__(node_name, context=context)
        self.params = ParameterBinding(
            self,
            RECORDER_SPECS.values(),
            validate_recorder,
            self._apply,
            read_only=RECORDER_READ_ONLY,
        )
        s: RecorderSettings = self.params.settings
        output = s.output or default_bag_name("rig")
        self.recorder: BagRecorder | None = None
        self.writer = BagWriter(
            output, compression=s.compression, chunk_size_bytes=s.chunk_size_bytes
        )
        self._closed = False
        self._progress_timer = None
        self._apply(s)
        self.membership: LockstepMembership | None = None
        if s.join_lockstep and s.time_mode == "lockstep":
            # joined first, subscribed then: the first sample received is the one the plant
            # waits on, and every later one is paced, so the bag has no gap from its start
            self.membership = LockstepMembership(self, s.plant_node, self._start)
        else:
            self._start()

    def _start(self) -> None:
        if self._closed:
            return
        joined = self.membership is not None and self.membership.joined
        if self.recorder is not None:  # recording alongside until now, joined since
            if joined:
                self.recorder.on_sample_written = self.membership.acknowledge
            return
        self.recorder = BagRecorder(self, self.params.settings)
        if joined:
            self.recorder.on_sample_written = self.membership.acknowledge
        self.recorder.start(self.writer)
        self.get_logger().info(
            f"recording {', '.join(self.recorder.wanted)} into {self.writer.path}"
        )

    def _apply(self, settings: RecorderSettings) -> None:
        if not hasattr(self, "writer"):
            return
        if self._progress_timer is not None:
            self.destroy_timer(self._progress_timer)
            self._progress_timer = None
        if settings.progress_period_s > 0:
            self._progress_timer = self.create_timer(
                settings.progress_period_s,
                self._progress,
                clock=Clock(clock_type=ClockType.STEADY_TIME),
            )

    def _status_line(self) -> str:
        if self.recorder is None:
            return f"0 messages (joining the lockstep of {self.params.settings.plant_node})"
        return self.recorder.status_line()

    def _progress(self) -> None:
        print(f"flexhinge-bag record: {self._status_line()}", file=sys.stderr, flush=True)

    def stop_requested(self) -> Future | None:
        """SIGINT / SIGTERM: finish the bag at once, then leave the plant's lockstep."""
        self._finish()
        return self.membership.leave() if self.membership is not None else None

    def _finish(self) -> None:
        if self._closed:
            return
        self._closed = True
        line = self._status_line()
        if self.recorder is not None:
            self.recorder.stop()
        else:
            self.writer.close()
        print(f"flexhinge-bag record: {self.writer.path}: {line}", file=sys.stderr, flush=True)

    def close(self) -> None:
        """Finish the bag (called on shutdown: Ctrl-C, SIGTERM)."""
        self._finish()


def main(args: Sequence[str] | None = None) -> int:
    """Entry point of the recorder node (``flexhinge-bag record`` builds its arguments)."""
    return spin_nodes(lambda context: [RecorderNode(context)], args)


if __name__ == "__main__":
    sys.exit(main())
