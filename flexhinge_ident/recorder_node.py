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
SIGINT / SIGTERM end with a finished bag (`RecorderNode.close`).

Start with ``flexhinge-bag record`` (or ``ros2 run flexhinge_ident bag record``).
"""

from __future__ import annotations

import datetime
import struct
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from rclpy.clock import Clock, ClockType
from rclpy.context import Context
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from flexhinge_ident import ident_topics
from flexhinge_ident.bag_writer import BagWriter
from flexhinge_ident.params import (
    RECORDER_READ_ONLY,
    RECORDER_SPECS,
    RecorderSettings,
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
        self.recorder = BagRecorder(self, s)
        self.writer = BagWriter(
            output, compression=s.compression, chunk_size_bytes=s.chunk_size_bytes
        )
        self.recorder.start(self.writer)
        self._progress_timer = None
        self._apply(s)
        self.get_logger().info(f"recording {', '.join(self.recorder.wanted)} into {output}")
        self._closed = False

    def _apply(self, settings: RecorderSettings) -> None:
        if not hasattr(self, "recorder"):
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

    def _progress(self) -> None:
        print(f"flexhinge-bag record: {self.recorder.status_line()}", file=sys.stderr, flush=True)

    def close(self) -> None:
        """Finish the bag (called on shutdown: Ctrl-C, SIGTERM)."""
        if self._closed:
            return
        self._closed = True
        line = self.recorder.status_line()
        self.recorder.stop()
        print(f"flexhinge-bag record: {self.writer.path}: {line}", file=sys.stderr, flush=True)


def main(args: Sequence[str] | None = None) -> int:
    """Entry point of the recorder node (``flexhinge-bag record`` builds its arguments)."""
    return spin_nodes(lambda context: [RecorderNode(context)], args)


if __name__ == "__main__":
    sys.exit(main())
