"""Rebuilds a readable bag from an MCAP file whose writer was killed (pure Python, no rclpy).

A writer killed before ``finish()`` leaves an MCAP file without summary and footer (and a bag
directory without ``metadata.yaml``): the standard readers refuse it.  Everything that reached the
disk is still there, record after record.  `scan` walks the records from the start, without
seeking and without trusting any index, and stops at the first record that is cut off:

- complete chunks are decompressed and their schemas, channels and messages kept (a chunk whose
  CRC does not match is reported and skipped);
- a chunk cut off by the end of the file is decompressed as far as its bytes go (zstd and lz4
  frames decode a prefix) and every message record that is complete in it is kept too;
- metadata records (e.g. the identification's ``flexhinge`` record, written at the start) are
  kept.

`recover_bag` writes what `scan` found into a new, complete bag (`BagWriter`): same topics, types,
schemas, QoS metadata, messages and times, in the original order.  The source is never modified.
"""

from __future__ import annotations

import io
import mmap
import struct
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml
from mcap.data_stream import ReadDataStream
from mcap.opcode import Opcode
from mcap.records import Channel, Chunk, Message, Metadata, Schema
from mcap.stream_reader import breakup_chunk

from flexhinge_ident import metadata as meta
from flexhinge_ident.bag_errors import BagError
from flexhinge_ident.bag_reader import CHUNK_ERRORS as _CHUNK_ERRORS
from flexhinge_ident.bag_reader import MCAP_MAGIC, check_mcap_file
from flexhinge_ident.bag_writer import BagWriter

__all__ = ["RecoveryReport", "Salvage", "default_output", "recover_bag", "scan", "source_file"]


@dataclass
class Salvage:
    """What a scan of an MCAP file found (filled while `scan` iterates)."""

    path: Path
    size_bytes: int = 0
    schemas: dict[int, Schema] = field(default_factory=dict)
    channels: dict[int, Channel] = field(default_factory=dict)
    metadata: list[tuple[str, dict[str, str]]] = field(default_factory=list)
    complete_chunks: int = 0
    partial_chunk_messages: int = 0
    skipped_chunks: int = 0
    messages: int = 0
    bytes_used: int = 0
    finished: bool = False
    stop_reason: str = ""


@dataclass
class RecoveryReport:
    """Result of `recover_bag`."""

    source: Path
    output: Path
    messages: int
    topic_counts: dict[str, int]
    complete_chunks: int
    partial_chunk_messages: int
    skipped_chunks: int
    bytes_used: int
    size_bytes: int
    source_was_finished: bool
    stop_reason: str
    orphan_messages: int = 0

    def summary(self) -> str:
        """One paragraph for the user."""
        state = "was complete" if self.source_was_finished else "was not finished"
        lines = [
            f"recovered {self.messages} messages on {len(self.topic_counts)} topics from "
            f"{self.source} ({state}; {self.complete_chunks} complete chunks"
            + (
                f", {self.partial_chunk_messages} messages from a cut-off chunk"
                if self.partial_chunk_messages
                else ""
            )
            + f"; {self.bytes_used} of {self.size_bytes} bytes used)",
            f"stopped at: {self.stop_reason}",
            f"written: {self.output}",
        ]
        if self.skipped_chunks:
            lines.append(f"skipped {self.skipped_chunks} chunk(s) with a bad CRC")
        if self.orphan_messages:
            lines.append(f"dropped {self.orphan_messages} message(s) of unknown channels")
        return "\n".join(lines)


def _u32(buf: bytes | mmap.mmap, pos: int) -> int:
    return struct.unpack_from("<I", buf, pos)[0]


def _u64(buf: bytes | mmap.mmap, pos: int) -> int:
    return struct.unpack_from("<Q", buf, pos)[0]


def _stream(body: bytes) -> ReadDataStream:
    return ReadDataStream(io.BytesIO(body))


def _decompress_prefix(compression: str, data: bytes) -> bytes:
    """As much of a cut-off compressed chunk as decodes.

    Only for the chunk that the end of an unfinished file cuts off: the mcap library reads
    complete chunks only (it decompresses to the size the chunk header announces), so the
    streaming decompressors are used directly here.
    """
    if compression == "":
        return data
    try:
        if compression == "zstd":
            import zstandard

            return zstandard.ZstdDecompressor().decompressobj().decompress(data)
        if compression == "lz4":
            import lz4.frame

            return lz4.frame.LZ4FrameDecompressor().decompress(data)
    except Exception:  # noqa: BLE001 - a damaged tail decodes to nothing, not an error
        return b""
    return b""


def _inner_records(data: bytes, partial: bool) -> Iterator[Any]:
    """Schema, channel and message records of the decodable part of a cut-off chunk, or of
    records outside chunks (the mcap library's `breakup_chunk` takes whole chunks only)."""
    pos, size = 0, len(data)
    while pos + 9 <= size:
        opcode = data[pos]
        length = _u64(data, pos + 1)
        start, end = pos + 9, pos + 9 + length
        if end > size:
            if partial:
                return
            raise ValueError("chunk record runs past the chunk")
        body = data[start:end]
        if opcode == Opcode.SCHEMA:
            yield Schema.read(_stream(body))
        elif opcode == Opcode.CHANNEL:
            yield Channel.read(_stream(body))
        elif opcode == Opcode.MESSAGE:
            yield Message.read(_stream(body), length)
        pos = end


def _partial_chunk(body: bytes) -> bytes:
    """The decodable records of a chunk record cut off by the end of the file."""
    # message_start_time, message_end_time, uncompressed_size (u64), uncompressed_crc (u32),
    # compression (string), records (u64-prefixed bytes)
    fixed = 8 + 8 + 8 + 4
    if len(body) < fixed + 4:
        return b""
    n = _u32(body, fixed)
    pos = fixed + 4 + n
    if len(body) < pos + 8:
        return b""
    compression = bytes(body[fixed + 4 : pos]).decode("utf-8", "replace")
    return _decompress_prefix(compression, bytes(body[pos + 8 :]))


def scan(path: str | Path, salvage: Salvage | None = None) -> Iterator[tuple[Channel, Message]]:
    """Walk an MCAP file record by record; yield ``(channel, message)`` in file order.

    Parameters
    ----------
    path : str or Path
        The ``.mcap`` file (finished or not).
    salvage : Salvage, optional
        Filled with what was found (schemas, channels, metadata, counts, where it stopped).

    Raises
    ------
    BagError
        Not an MCAP file, or not the ``ros2`` profile.
    """
    path = Path(path)
    found = salvage if salvage is not None else Salvage(path)
    check_mcap_file(path, require_footer=False)
    with open(path, "rb") as f:
        size = f.seek(0, 2)
        found.size_bytes = size
        data = mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ)
        try:
            yield from _walk(data, size, found)
        finally:
            data.close()


def _walk(data: mmap.mmap, size: int, found: Salvage) -> Iterator[tuple[Channel, Message]]:
    pos = len(MCAP_MAGIC)
    while True:
        found.bytes_used = pos
        if pos + 9 > size:
            found.stop_reason = f"end of file at byte {size} (a record header is cut off)"
            return
        opcode = data[pos]
        length = _u64(data, pos + 1)
        start, end = pos + 9, pos + 9 + length
        if end > size:
            if opcode == Opcode.CHUNK:
                records = _partial_chunk(data[start:size])
                for record in _inner_records(records, partial=True):
                    for item in _take(record, found):
                        found.partial_chunk_messages += 1
                        yield item
                found.bytes_used = size if found.partial_chunk_messages else pos
                found.stop_reason = (
                    f"a chunk cut off at byte {size} (its complete messages were kept)"
                )
            else:
                found.stop_reason = f"a record cut off at byte {size} (opcode {opcode:#04x})"
            return
        body = data[start:end]
        if opcode == Opcode.CHUNK:
            try:  # a complete chunk: the mcap library decompresses and CRC-checks it
                records = breakup_chunk(Chunk.read(_stream(body)), validate_crc=True)
            except _CHUNK_ERRORS:
                found.skipped_chunks += 1
            else:
                found.complete_chunks += 1
                for record in records:
                    yield from _take(record, found)
        elif opcode in (Opcode.SCHEMA, Opcode.CHANNEL, Opcode.MESSAGE):
            for record in _inner_records(data[pos:end], partial=False):
                yield from _take(record, found)
        elif opcode == Opcode.METADATA:
            record = Metadata.read(_stream(body))
            found.metadata.append((record.name, dict(record.metadata)))
        elif opcode == Opcode.DATA_END:
            found.bytes_used = end
            found.finished = size >= end + 9 and data[size - 8 : size] == MCAP_MAGIC
            found.stop_reason = "the end of the data section (the file was finished)"
            return
        elif opcode == Opcode.FOOTER:
            found.finished = True
            found.stop_reason = "the footer"
            return
        pos = end


def _take(record: Any, found: Salvage) -> Iterator[tuple[Channel, Message]]:
    if isinstance(record, Schema):
        found.schemas.setdefault(record.id, record)
    elif isinstance(record, Channel):
        found.channels.setdefault(record.id, record)
    elif isinstance(record, Message):
        channel = found.channels.get(record.channel_id)
        found.messages += 1
        yield channel, record


def source_file(path: str | Path) -> Path:
    """The ``.mcap`` file of a bag directory (finished or not), or ``path`` itself.

    Raises
    ------
    BagError
        Missing path, or a directory without an ``.mcap`` file.
    """
    path = Path(path)
    if not path.exists():
        raise BagError(path, "does not exist")
    if path.is_dir():
        if (path / meta.METADATA_FILE).exists():
            try:
                info = meta.load_metadata(path)
                listed = [path / Path(p).name for p in info["relative_file_paths"]]
                existing = [p for p in listed if p.exists()]
                if existing:
                    return existing[0]
            except BagError:
                pass  # a damaged metadata.yaml: look for the file itself
        mcaps = sorted(path.glob("*.mcap"))
        if not mcaps:
            raise BagError(path, "no .mcap file in this directory: nothing to recover")
        if len(mcaps) > 1:
            names = ", ".join(p.name for p in mcaps)
            raise BagError(path, f"several .mcap files ({names}): give the one to recover")
        return mcaps[0]
    return path


def default_output(path: str | Path) -> Path:
    """``<bag>_recovered`` next to the source bag directory (or next to a bare ``.mcap``)."""
    path = Path(path)
    base = path if path.is_dir() else path.with_suffix("")
    if base.name.endswith("_0") and not path.is_dir():
        base = base.with_name(base.name[:-2])
    return base.with_name(base.name + "_recovered")


def _qos_list(text: str) -> list[dict[str, Any]]:
    if not text:
        return []
    try:
        value = yaml.safe_load(text)
    except yaml.YAMLError:
        return []
    return value if isinstance(value, list) else []


def recover_bag(
    source: str | Path, output: str | Path | None = None, compression: str = "zstd"
) -> RecoveryReport:
    """Write every message of ``source`` that reached the disk into a new, complete bag.

    Parameters
    ----------
    source : str or Path
        A bag directory (with or without ``metadata.yaml``) or an ``.mcap`` file.
    output : str or Path, optional
        New bag directory (default `default_output`); must not exist.
    compression : str
        Chunk compression of the new bag.

    Returns
    -------
    RecoveryReport

    Raises
    ------
    BagError
        The source is missing or not a ``ros2`` MCAP file, or the output exists.
    """
    src = source_file(source)
    out = Path(output) if output is not None else default_output(source)
    check_mcap_file(src, require_footer=False)
    if out.exists():
        raise BagError(out, "already exists: choose another output (-o)")
    salvage = Salvage(src)
    writer: BagWriter | None = None
    counts: dict[str, int] = {}
    orphans = 0
    channel_ids: dict[int, int] = {}
    try:
        writer = BagWriter(out, compression=compression)
        for channel, message in scan(src, salvage):
            if channel is None:
                orphans += 1
                continue
            target = channel_ids.get(channel.id)
            if target is None:
                schema = salvage.schemas.get(channel.schema_id)
                if schema is None:
                    orphans += 1
                    continue
                target = writer.add_topic(
                    channel.topic,
                    schema.name,
                    _qos_list(channel.metadata.get("offered_qos_profiles", "")),
                    definition=schema.data.decode("utf-8"),
                    type_description_hash=channel.metadata.get("topic_type_hash", ""),
                )
                channel_ids[channel.id] = target
            writer.write(target, bytes(message.data), message.log_time, message.publish_time)
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
        # topics that were announced but have no message on disk stay in the bag, empty
        for channel in salvage.channels.values():
            schema = salvage.schemas.get(channel.schema_id)
            if channel.id not in channel_ids and schema is not None:
                writer.add_topic(
                    channel.topic,
                    schema.name,
                    _qos_list(channel.metadata.get("offered_qos_profiles", "")),
                    definition=schema.data.decode("utf-8"),
                    type_description_hash=channel.metadata.get("topic_type_hash", ""),
                )
        for name, data in salvage.metadata:
            if name == "rosbag2":
                custom = (yaml.safe_load(data.get("serialized_metadata", "")) or {}).get(
                    "custom_data"
                )
                for key, value in (custom or {}).items():
                    writer.set_custom_data(key, value)
                continue
            writer.add_metadata(name, data)
            for key, value in data.items():
                writer.set_custom_data(key, value)
        writer.set_custom_data("recovered_from", str(src))
        writer.close()
    except BagError:
        if writer is not None and not writer.closed:
            writer.close()
        raise
    return RecoveryReport(
        source=src,
        output=out,
        messages=sum(counts.values()),
        topic_counts=counts,
        complete_chunks=salvage.complete_chunks,
        partial_chunk_messages=salvage.partial_chunk_messages,
        skipped_chunks=salvage.skipped_chunks,
        bytes_used=salvage.bytes_used,
        size_bytes=salvage.size_bytes,
        source_was_finished=salvage.finished,
        stop_reason=salvage.stop_reason,
        orphan_messages=orphans,
    )
