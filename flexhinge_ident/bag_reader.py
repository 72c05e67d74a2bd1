"""Reads and checks rosbag2 MCAP bags (pure Python over ``mcap`` / ``mcap_ros2``, no rclpy).

`BagReader` accepts a bag directory (with ``metadata.yaml``), the ``metadata.yaml`` itself, or a
bare ``.mcap`` file, and checks what a rosbag2 reader relies on before anything is read: the MCAP
magic at both ends (a file without its footer was not finished: `flexhinge_ident.recover`
rebuilds it), the ``ros2`` profile, ``ros2msg`` schemas and ``cdr`` messages.  Every problem is a
`BagError` naming the file and the problem; nothing else escapes.
"""

from __future__ import annotations

import struct
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from mcap.exceptions import McapError
from mcap.reader import SeekingReader
from mcap.records import ChunkIndex
from mcap.writer import MCAP0_MAGIC

from flexhinge_ident import metadata as meta
from flexhinge_ident.bag_errors import BagError
from msg_schemas.bag_scan import SCAN_ERRORS, chunk_messages, may_hold

__all__ = [
    "MCAP_MAGIC",
    "BadChunk",
    "BagInfo",
    "BagMessage",
    "BagReader",
    "TopicInfo",
    "check_mcap_file",
]

#: the 8 bytes that open and close an MCAP file (the mcap library's own constant)
MCAP_MAGIC = MCAP0_MAGIC
_READ_ERRORS = (McapError, struct.error, ValueError, EOFError, KeyError, IndexError, OSError)
#: what a damaged chunk raises (`msg_schemas.bag_scan.SCAN_ERRORS`), or a file cut short
CHUNK_ERRORS = (*_READ_ERRORS, *SCAN_ERRORS)


@dataclass(frozen=True)
class TopicInfo:
    """One topic of a bag."""

    name: str
    type_name: str
    message_count: int
    serialization_format: str = "cdr"
    offered_qos_profiles: tuple = ()
    type_description_hash: str = ""


@dataclass
class BagInfo:
    """What ``flexhinge-bag info`` shows."""

    path: Path
    files: list[Path]
    size_bytes: int
    storage_identifier: str
    ros_distro: str
    compression: str
    start_ns: int
    end_ns: int
    message_count: int
    topics: list[TopicInfo]
    custom_data: dict[str, str] = field(default_factory=dict)
    library: str = ""
    has_metadata_yaml: bool = True

    @property
    def duration_ns(self) -> int:
        """Span from the first to the last message."""
        return max(0, self.end_ns - self.start_ns) if self.message_count else 0


@dataclass(frozen=True)
class BadChunk:
    """A chunk of an MCAP file that cannot be read (its messages are lost to the reader)."""

    file: Path
    number: int  # 1-based, in file order
    of: int
    index: ChunkIndex
    reason: str

    def describe(self) -> str:
        """One line: which chunk, where, what is wrong with it, what it held."""
        i = self.index
        return (
            f"chunk {self.number} of {self.of} (bytes {i.chunk_start_offset}.."
            f"{i.chunk_start_offset + i.chunk_length}, log times {i.message_start_time}.."
            f"{i.message_end_time} ns, {i.compression or 'uncompressed'}) is damaged: "
            f"{self.reason}"
        )


@dataclass(frozen=True)
class BagMessage:
    """One recorded message, still serialised."""

    topic: str
    type_name: str
    log_time_ns: int
    publish_time_ns: int
    data: bytes
    sequence: int = 0


def _header_profile(head: bytes, path: Path) -> tuple[str, str]:
    """Profile and library of the MCAP header record that follows the magic."""
    if len(head) < 9 + 8 or head[8] != 0x01:
        raise BagError(path, "corrupt MCAP: the file does not start with a header record")
    (length,) = struct.unpack_from("<Q", head, 9)
    body = head[17 : 17 + length]
    if len(body) < length or length < 8:
        raise BagError(path, "truncated: the MCAP header record is incomplete")
    (n,) = struct.unpack_from("<I", body, 0)
    profile = body[4 : 4 + n].decode("utf-8", "replace")
    rest = body[4 + n :]
    library = ""
    if len(rest) >= 4:
        (m,) = struct.unpack_from("<I", rest, 0)
        library = rest[4 : 4 + m].decode("utf-8", "replace")
    return profile, library


def check_mcap_file(path: Path, require_footer: bool = True) -> tuple[str, str]:
    """Check that ``path`` is a ``ros2``-profile MCAP file; return ``(profile, library)``.

    Parameters
    ----------
    path : Path
        The file.
    require_footer : bool
        Also require the closing magic (a finished file).

    Raises
    ------
    BagError
        Missing, not MCAP, not the ``ros2`` profile, or (``require_footer``) unfinished.
    """
    try:
        with open(path, "rb") as f:
            head = f.read(4096)
            f.seek(0, 2)
            size = f.tell()
            tail = b""
            if size >= 16:
                f.seek(size - 8)
                tail = f.read(8)
    except FileNotFoundError:
        raise BagError(path, "does not exist") from None
    except IsADirectoryError:
        raise BagError(path, "is a directory, not an MCAP file") from None
    except OSError as err:
        raise BagError(path, f"cannot read: {err.strerror}") from None
    if size == 0:
        raise BagError(path, "is empty (0 bytes): not an MCAP file")
    if not head.startswith(MCAP_MAGIC):
        if MCAP_MAGIC.startswith(head[: len(MCAP_MAGIC)]):
            raise BagError(path, f"truncated: only {size} bytes, not even an MCAP header")
        raise BagError(path, "not an MCAP file (no MCAP magic at its start)")
    profile, library = _header_profile(head, path)
    if profile != "ros2":
        shown = repr(profile) if profile else "empty"
        raise BagError(
            path, f"MCAP profile is {shown}, not 'ros2': not a rosbag2 (ROS 2) recording"
        )
    if require_footer and tail != MCAP_MAGIC:
        raise BagError(
            path,
            f"truncated: the MCAP file ends at byte {size} without its footer (the writer did not "
            "finish, e.g. it was killed); `flexhinge-bag recover` rebuilds a readable bag from it",
        )
    return profile, library


class BagReader:
    """A rosbag2 MCAP bag opened for reading.

    Parameters
    ----------
    path : str or Path
        Bag directory, its ``metadata.yaml``, or a bare ``.mcap`` file.

    Raises
    ------
    BagError
        Whatever makes it unreadable, naming the file and the problem.
    """

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self.metadata: dict[str, Any] | None = None
        if not self.path.exists():
            raise BagError(self.path, "does not exist")
        if self.path.is_dir():
            bag_dir = self.path
        elif self.path.name == meta.METADATA_FILE:
            bag_dir = self.path.parent
        else:
            bag_dir = None
        if bag_dir is not None:
            if not (bag_dir / meta.METADATA_FILE).exists():
                mcaps = sorted(bag_dir.glob("*.mcap"))
                if mcaps:
                    raise BagError(
                        bag_dir,
                        "no metadata.yaml: the recording was not finished (writer stopped or "
                        "killed?); `flexhinge-bag recover` rebuilds a readable bag from "
                        f"{mcaps[0].name}",
                    )
                raise BagError(bag_dir, "not a rosbag2 bag directory (no metadata.yaml)")
            self.metadata = meta.load_metadata(bag_dir)
            files = [bag_dir / Path(p).name for p in self.metadata["relative_file_paths"]]
            if len(files) != 1:
                raise BagError(bag_dir, f"{len(files)} storage files: only one-file bags are read")
            self.bag_dir = bag_dir
        else:
            files = [self.path]
            self.bag_dir = self.path.parent
        self.file = files[0]
        self.profile, self.library = check_mcap_file(self.file)
        try:
            self._stream = open(self.file, "rb")  # closed in close()
            self._reader = SeekingReader(self._stream)
            self._summary = self._reader.get_summary()
            self._mcap_metadata = {m.name: dict(m.metadata) for m in self._reader.iter_metadata()}
        except _READ_ERRORS as err:
            self.close()
            raise BagError(self.file, f"corrupt MCAP: {err}") from None
        try:
            if self._summary is None:
                raise BagError(self.file, "the MCAP file has no summary section (not indexed)")
            if self.metadata is None:
                self.metadata = self._serialized_metadata()
            self._check_channels()
        except BagError:
            self.close()
            raise

    def _serialized_metadata(self) -> dict[str, Any] | None:
        record = self._mcap_metadata.get("rosbag2", {})
        text = record.get("serialized_metadata")
        if not text:
            return None
        try:
            info = meta.parse_metadata(
                meta.dump_metadata({"rosbag2_bagfile_information": _yaml_load(text)}), self.file
            )
        except BagError:
            return None
        return info

    def _check_channels(self) -> None:
        summary = self._summary
        for channel in summary.channels.values():
            if channel.message_encoding != "cdr":
                raise BagError(
                    self.file,
                    f"topic {channel.topic}: message encoding {channel.message_encoding!r} is "
                    "not 'cdr'",
                )
            schema = summary.schemas.get(channel.schema_id)
            if schema is None or schema.encoding != "ros2msg":
                found = "no schema" if schema is None else f"schema encoding {schema.encoding!r}"
                raise BagError(
                    self.file, f"topic {channel.topic}: {found}, expected a 'ros2msg' schema"
                )

    # -- description -------------------------------------------------------------------------

    def info(self) -> BagInfo:
        """Topics, types, counts, time span, size of the bag (from the MCAP summary)."""
        summary = self._summary
        stats = summary.statistics
        counts = dict(stats.channel_message_counts) if stats is not None else {}
        by_topic = {}
        if self.metadata is not None:
            for entry in self.metadata["topics_with_message_count"]:
                by_topic[entry["topic_metadata"]["name"]] = entry["topic_metadata"]
        topics = []
        for channel_id, channel in sorted(summary.channels.items(), key=lambda c: c[1].topic):
            schema = summary.schemas[channel.schema_id]
            extra = by_topic.get(channel.topic, {})
            topics.append(
                TopicInfo(
                    channel.topic,
                    schema.name,
                    int(counts.get(channel_id, 0)),
                    channel.message_encoding,
                    tuple(extra.get("offered_qos_profiles") or ()),
                    extra.get("type_description_hash", "")
                    or channel.metadata.get("topic_type_hash", ""),
                )
            )
        compressions = sorted({c.compression or "none" for c in summary.chunk_indexes})
        custom = {}
        if self.metadata is not None:
            custom = dict(self.metadata.get("custom_data") or {})
        return BagInfo(
            path=self.bag_dir if self.file != self.path else self.file,
            files=[self.file],
            size_bytes=self.file.stat().st_size,
            storage_identifier="mcap",
            ros_distro=str((self.metadata or {}).get("ros_distro", "") or ""),
            compression=", ".join(compressions) if compressions else "none",
            start_ns=int(stats.message_start_time) if stats else 0,
            end_ns=int(stats.message_end_time) if stats else 0,
            message_count=int(stats.message_count) if stats else 0,
            topics=topics,
            custom_data=custom,
            library=self.library,
            has_metadata_yaml=self.file != self.path,
        )

    def mcap_metadata(self, name: str) -> dict[str, str]:
        """An MCAP metadata record by name (``{}`` if absent)."""
        return dict(self._mcap_metadata.get(name, {}))

    def definitions(self) -> dict[str, str]:
        """``type name -> ros2msg schema text`` of the bag."""
        return {s.name: s.data.decode("utf-8") for s in self._summary.schemas.values()}

    # -- messages ----------------------------------------------------------------------------

    def messages(
        self,
        topics: Iterable[str] | None = None,
        on_bad_chunk: Callable[[BadChunk], None] | None = None,
    ) -> Iterator[BagMessage]:
        """The messages in file (= recording) order, optionally of some topics only.

        Parameters
        ----------
        topics : iterable of str, optional
            Topics to read (default all).
        on_bad_chunk : callable, optional
            Called with a `BadChunk` for each chunk that cannot be read (corrupt compressed
            data, a CRC mismatch); its messages are skipped and reading goes on.  Without it a
            bad chunk raises `BagError`.
        """
        summary = self._summary
        wanted = None if topics is None else set(topics)
        channels = {
            cid: (c.topic, summary.schemas[c.schema_id].name if c.schema_id else "")
            for cid, c in summary.channels.items()
            if wanted is None or c.topic in wanted
        }
        indexes = sorted(summary.chunk_indexes, key=lambda ci: ci.chunk_start_offset)
        for number, index in enumerate(indexes, 1):
            if not may_hold(index, channels):
                continue
            try:  # the whole chunk first: a bad chunk yields none of its messages
                records = list(chunk_messages(self._stream, index, channels))
            except CHUNK_ERRORS as err:
                bad = BadChunk(
                    self.file, number, len(indexes), index, f"{type(err).__name__}: {err}"
                )
                if on_bad_chunk is None:
                    raise BagError(self.file, bad.describe()) from None
                on_bad_chunk(bad)
                continue
            for record in records:
                topic, type_name = channels[record.channel_id]
                yield BagMessage(
                    topic,
                    type_name,
                    record.log_time_ns,
                    record.publish_time_ns,
                    record.data,
                    record.sequence,
                )

    def decoded_messages(
        self, topics: Iterable[str] | None = None
    ) -> Iterator[tuple[BagMessage, Any]]:
        """Messages with their decoded form (``mcap_ros2`` dynamic decoder, from the schemas)."""
        from mcap_ros2.decoder import DecoderFactory

        factory = DecoderFactory()
        summary = self._summary
        decoders: dict[str, Any] = {}
        schemas = {s.name: s for s in summary.schemas.values()}
        for message in self.messages(topics):
            decode = decoders.get(message.type_name)
            if decode is None:
                decode = factory.decoder_for("cdr", schemas[message.type_name])
                decoders[message.type_name] = decode
            yield message, decode(message.data)

    def close(self) -> None:
        """Release the file."""
        stream = getattr(self, "_stream", None)
        if stream is not None:
            stream.close()

    def __enter__(self) -> BagReader:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _yaml_load(text: str) -> Any:
    import yaml

    try:
        return yaml.safe_load(text)
    except yaml.YAMLError:
        return None
