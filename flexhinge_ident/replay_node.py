"""Replay node: republishes a bag's messages into a running graph.

Messages go out as the recorded serialised bytes (no deserialisation), in recording order, on
publishers with each topic's recorded QoS (keep-last depth raised to ``queue_depth`` so a fast
burst is not dropped by the publisher).  ``rate`` 1 reproduces the recorded timing (the log times:
sim time for lockstep recordings), ``rate`` 0 publishes as fast as possible.  Topics can be
selected and remapped; with ``wait_for_subscribers`` the replay starts once every replayed topic
has that many subscribers (a reliable subscriber that joins late misses what was sent before).
A damaged chunk (e.g. corrupt zstd data) is named in one line and skipped.  A rig loop topic that
a live graph publishes already (``/rig/sensors`` of a running plant) is refused unless remapped
or ``force`` is set: recorded and live samples would mix.

Start with ``flexhinge-bag replay`` (or ``ros2 run flexhinge_ident bag replay``).
"""

from __future__ import annotations

import queue
import sys
import threading
import time
from collections.abc import Sequence
from typing import Any

from rclpy.context import Context
from rclpy.duration import Duration
from rclpy.node import Node

from flexhinge_ident.bag_errors import BagError
from flexhinge_ident.bag_reader import BadChunk, BagReader
from flexhinge_ident.params import REPLAY_READ_ONLY, REPLAY_SPECS, ReplaySettings, validate_replay
from flexhinge_ident.ros_qos import qos_from_record
from flexhinge_runtime.node_runtime import spin_nodes
from flexhinge_runtime.params import ParameterError
from flexhinge_runtime.ros_params import ParameterBinding
from msg_schemas import topics

__all__ = ["ReplayNode", "main"]

PREFETCH = 200_000  # messages read ahead of the replay
#: wall time to look for live publishers of the replayed loop topics before refusing
LIVE_GRAPH_CHECK_S = 1.0
#: the rig's loop topics (a live graph publishes them)
LOOP_TOPIC_NAMES = frozenset(t.name for t in topics.ALL_TOPICS if t.kind == "loop")


class ReplayNode(Node):
    """Plays one bag back, then (by default) shuts its context down.

    Parameters
    ----------
    context : rclpy.context.Context, optional
        Context.
    node_name : str
        Node name, default ``replay``.

    Raises
    ------
    BagError
        The bag cannot be read (the message names the file and the problem).
    ParameterError
        A selected topic is not in the bag, or its type is not installed.
    """

    def __init__(self, context: Context | None = None, node_name: str = "replay") -> None:
        super().__init__(node_name, context=context)
        self.settings: ReplaySettings | None = None
        self.params = ParameterBinding(
            self, REPLAY_SPECS.values(), validate_replay, self._apply, read_only=REPLAY_READ_ONLY
        )
        s = self.settings
        self.reader = BagReader(s.bag)
        info = self.reader.info()
        in_bag = {t.name: t for t in info.topics}
        missing = [name for name in s.topics if name not in in_bag]
        if missing:
            raise ParameterError(
                "topics",
                f"{s.bag}: no topic {', '.join(missing)} in the bag; it has {', '.join(in_bag)}",
            )
        self.selected = [name for name in in_bag if not s.topics or name in s.topics]
        if not s.force:
            self._refuse_live_topics(s)
        self._replay_publishers: dict[str, Any] = {}
        for name in self.selected:
            topic = in_bag[name]
            try:
                msg_class = topics.message_class(topic.type_name)
            except (ImportError, AttributeError, ValueError):
                raise ParameterError(
                    "topics",
                    f"{s.bag}: topic {name} has type {topic.type_name}, which is not installed "
                    "here: install it or leave the topic out (topics:=...)",
                ) from None
            record = topic.offered_qos_profiles[0] if topic.offered_qos_profiles else {}
            qos = qos_from_record(record, min_depth=s.queue_depth)
            self._replay_publishers[name] = self.create_publisher(
                msg_class, s.remap.get(name, name), qos
            )
        self.total = sum(in_bag[name].message_count for name in self.selected)
        self.published = 0
        self.finished = threading.Event()
        self._stop = threading.Event()
        self.error = ""
        self.bad_chunks: list[BadChunk] = []
        self.refused = ""  # why the replay refused to start (a live graph), or ""
        self.max_late_s = 0.0  # worst lateness of a publication against its due time
        self._thread = threading.Thread(target=self._play, name="replay", daemon=True)
        self._thread.start()

    def _apply(self, settings: ReplaySettings) -> None:
        self.settings = settings

    def _refuse_live_topics(self, s: ReplaySettings) -> None:
        """Refuse to publish a rig loop topic that a live graph publishes already.

        Replayed samples would mix with the plant's own (two streams of ``/rig/sensors``, the
        controllers answering both).  Discovery takes a moment: the graph is looked at for up
        to `LIVE_GRAPH_CHECK_S`.
        """
        mine = [n for n in self.selected if n in LOOP_TOPIC_NAMES and s.remap.get(n, n) == n]
        if not mine:
            return
        deadline = time.monotonic() + LIVE_GRAPH_CHECK_S
        while True:
            live = [n for n in mine if self.count_publishers(n) > 0]
            if live or time.monotonic() > deadline:
                break
            time.sleep(0.05)
        if live:
            raise ParameterError("force", _refusal(live))

    def _live_now(self) -> list[str]:
        """Replayed, unremapped loop topics that another node publishes too (checked again
        once the subscribers are matched: by then discovery has seen their participants)."""
        s = self.settings
        if s.force:
            return []
        return [
            n
            for n in self.selected
            if n in LOOP_TOPIC_NAMES
            and s.remap.get(n, n) == n
            and self.count_publishers(n) > 1  # more than this node's own publisher
        ]

    def _wait_for_subscribers(self) -> None:
        s = self.settings
        if s.wait_for_subscribers <= 0:
            return
        deadline = time.monotonic() + s.wait_timeout_s
        while not self._stop.is_set():
            short = [
                name
                for name, pub in self._replay_publishers.items()
                if pub.get_subscription_count() < s.wait_for_subscribers
            ]
            if not short:
                # The publisher sees the subscribers before they see it; samples sent in
                # between are repaired only at the next heartbeat (~0.1 s late): let both
                # sides finish matching first.
                self._stop.wait(0.5)
                return
            if time.monotonic() > deadline:
                self.get_logger().warning(
                    f"replaying although {', '.join(short)} have fewer than "
                    f"{s.wait_for_subscribers} subscriber(s) after {s.wait_timeout_s:g} s"
                )
                return
            time.sleep(0.02)

    def _prefetched(self):
        """The bag's messages, read ahead in another thread.

        Reading decodes a whole MCAP chunk at once (~0.1 s of Python for 1 MiB); read ahead,
        that happens while the replay waits for the next due time instead of delaying it.
        """
        ahead: queue.Queue = queue.Queue(maxsize=PREFETCH)
        done = object()

        def skipped(bad: BadChunk) -> None:
            self.bad_chunks.append(bad)
            print(
                f"flexhinge-bag replay: {bad.file}: {bad.describe()}; skipped, replay goes on",
                file=sys.stderr,
                flush=True,
            )

        def read() -> None:
            try:
                for message in self.reader.messages(self.selected, on_bad_chunk=skipped):
                    while not self._stop.is_set():
                        try:
                            ahead.put(message, timeout=0.1)
                            break
                        except queue.Full:
                            continue
                    if self._stop.is_set():
                        return
            except BagError as err:
                ahead.put(err)
            except Exception as err:  # noqa: BLE001 - never leave the replay waiting forever
                ahead.put(BagError(self.reader.file, f"cannot read: {type(err).__name__}: {err}"))
            ahead.put(done)

        threading.Thread(target=read, name="replay-read", daemon=True).start()
        while True:
            item = ahead.get()
            if item is done:
                return
            if isinstance(item, BagError):
                raise item
            yield item

    def _play(self) -> None:
        s = self.settings
        try:
            self._wait_for_subscribers()
            live = self._live_now()
            if live:
                self.refused = _refusal(live)
                print(f"flexhinge-bag replay: {self.refused}", file=sys.stderr, flush=True)
                return
            if s.start_delay_s > 0:
                self._stop.wait(s.start_delay_s)
            start_wall = time.monotonic()
            start_log: int | None = None
            publishers = self._replay_publishers
            for message in self._prefetched():
                if self._stop.is_set():
                    break
                if s.rate > 0:
                    if start_log is None:  # the clock starts with the first message in hand
                        start_log, start_wall = message.log_time_ns, time.monotonic()
                    due = start_wall + (message.log_time_ns - start_log) / 1e9 / s.rate
                    delay = due - time.monotonic()
                    if delay > 0:
                        self._stop.wait(delay)
                    late = time.monotonic() - due
                    if late > self.max_late_s:
                        self.max_late_s = late
                publishers[message.topic].publish(message.data)
                self.published += 1
        except BagError as err:
            self.error = str(err)
        except Exception as err:  # noqa: BLE001 - e.g. the context went down under Ctrl-C
            if self.context.ok():
                self.error = f"replay stopped: {err}"
        finally:
            self.finished.set()
            if self.refused:
                if s.exit_when_done:
                    self.context.try_shutdown()
            elif not self._stop.is_set():
                print(
                    f"flexhinge-bag replay: published {self.published} of {self.total} messages "
                    f"from {s.bag}"
                    + (f", at most {1e3 * self.max_late_s:.1f} ms late" if s.rate > 0 else "")
                    + (
                        f", {len(self.bad_chunks)} damaged chunk(s) skipped"
                        if self.bad_chunks
                        else ""
                    )
                    + (f" ({self.error})" if self.error else ""),
                    file=sys.stderr,
                    flush=True,
                )
                if s.exit_when_done:
                    self._wait_acked(5.0)
                    self.context.try_shutdown()

    def _wait_acked(self, timeout_s: float) -> None:
        """Give reliable subscribers the time to acknowledge the last messages."""
        deadline = time.monotonic() + timeout_s
        for publisher in self._replay_publishers.values():
            left = max(0.0, deadline - time.monotonic())
            try:
                publisher.wait_for_all_acked(Duration(nanoseconds=int(left * 1e9)))
            except Exception:  # noqa: BLE001 - best effort at the very end
                return

    def close(self) -> None:
        """Stop the replay thread and release the bag."""
        self._stop.set()
        self._thread.join(timeout=5.0)
        self.reader.close()


def _refusal(live: list[str]) -> str:
    first = live[0]
    return (
        f"{', '.join(live)} already published in this graph (a running rig?): replaying would "
        f"mix recorded and live samples; remap (remap:={first}:=/replay{first}) or force:=true"
    )


def main(args: Sequence[str] | None = None) -> int:
    """Entry point of the replay node (``flexhinge-bag replay`` builds its arguments)."""
    made: list[ReplayNode] = []

    def make(context: Context) -> list[Node]:
        node = ReplayNode(context)
        made.append(node)
        return [node]

    code = spin_nodes(make, args)
    if code == 0 and made and made[0].refused:
        return 2  # as a refusal at start-up
    if code == 0 and made and (made[0].error or made[0].bad_chunks):
        return 1  # the bag was not replayed whole
    return code


if __name__ == "__main__":
    sys.exit(main())
