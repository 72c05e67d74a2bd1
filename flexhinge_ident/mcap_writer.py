"""A lean MCAP writer for high message rates (pure Python, no rclpy).

The ``mcap`` library's writer spends ~12 us per message in Python bookkeeping (a record object,
several small writes, statistics), which is as much as the whole lockstep loop step.  This writer
produces the same file structure -- chunked data section with message indexes, then a summary
section with schemas, channels, statistics, chunk and metadata indexes and summary offsets, then
the footer -- but packs a message record with one ``struct.pack`` into the chunk buffer and keeps
the message index as a flat integer array (~2 us per message).  The rare records (schema,
channel, metadata, indexes, statistics, footer) are written with the ``mcap`` library's own record
classes, so their layout is the library's.  Files are checked against ``mcap``'s seeking and
streaming readers (CRCs validated), ``mcap_ros2`` and ``rosbags`` in the tests.

Channel and schema records go into the chunk in progress (as the ``mcap`` library does), so a
streaming reader of a file whose writer was killed finds them before the first message using them.
"""

from __future__ import annotations

import struct
import zlib
from array import array
from collections import defaultdict
from typing import BinaryIO

from mcap.data_stream import RecordBuilder
from mcap.opcode import Opcode
from mcap.records import (
    Channel,
    ChunkIndex,
    DataEnd,
    Footer,
    Header,
    Metadata,
    MetadataIndex,
    Schema,
    Statistics,
    SummaryOffset,
)
from mcap.writer import MCAP0_MAGIC

__all__ = ["MAGIC", "LeanMcapWriter"]

MAGIC = MCAP0_MAGIC  # the mcap library's constant (the reader checks the same one)
_MESSAGE_HEAD = struct.Struct("<BQHIQQ")  # opcode, length, channel, sequence, log, publish
_CHUNK_HEAD = struct.Struct("<BQQQQI")  # opcode, length, start, end, uncompressed size, crc
_INDEX_HEAD = struct.Struct("<BQHI")  # opcode, length, channel, records length


def _compressor(compression: str):
    if compression == "zstd":
        import zstandard

        return zstandard.ZstdCompressor(level=3).compress
    if compression == "lz4":
        import lz4.frame

        return lz4.frame.compress
    if compression == "":
        return None
    raise ValueError(f"MCAP chunk compression must be 'zstd', 'lz4' or '', got {compression!r}")


def _record(record) -> bytes:
    builder = RecordBuilder()
    record.write(builder)
    return builder.end()


class LeanMcapWriter:
    """Writes an MCAP file to a binary stream.

    Parameters
    ----------
    stream : binary file
        Open for writing (positioned at its start).
    chunk_size : int
        Close a chunk when its uncompressed records exceed this many bytes.
    compression : {"zstd", "lz4", ""}
        Chunk compression.
    """

    def __init__(self, stream: BinaryIO, chunk_size: int = 1 << 20, compression: str = "zstd"):
        self._stream = stream
        self._chunk_size = int(chunk_size)
        self._compression = compression
        self._compress = _compressor(compression)
        self._pos = 0
        self._chunk = bytearray()
        self._chunk_messages = 0
        self._chunk_start = 0
        self._chunk_end = 0
        self._index: dict[int, array] = {}
        self._schemas: dict[int, Schema] = {}
        self._channels: dict[int, Channel] = {}
        self._chunk_indexes: list[ChunkIndex] = []
        self._metadata_indexes: list[MetadataIndex] = []
        self._counts: dict[int, int] = defaultdict(int)
        self._message_count = 0
        self._start_time: int | None = None
        self._end_time = 0
        self.finished = False

    def _write(self, data: bytes | bytearray) -> None:
        self._stream.write(data)
        self._pos += len(data)

    # -- records -----------------------------------------------------------------------------

    def start(self, profile: str, library: str) -> None:
        """Write the magic and the header record."""
        self._write(MAGIC)
        self._write(_record(Header(profile=profile, library=library)))

    def register_schema(self, name: str, encoding: str, data: bytes) -> int:
        """Add a schema; returns its id (1, 2, ...)."""
        schema = Schema(id=len(self._schemas) + 1, data=data, encoding=encoding, name=name)
        self._schemas[schema.id] = schema
        self._chunk += _record(schema)
        return schema.id

    def register_channel(
        self, topic: str, message_encoding: str, schema_id: int, metadata: dict[str, str]
    ) -> int:
        """Add a channel; returns its id (1, 2, ...)."""
        channel = Channel(
            id=len(self._channels) + 1,
            topic=topic,
            message_encoding=message_encoding,
            schema_id=schema_id,
            metadata=dict(metadata),
        )
        self._channels[channel.id] = channel
        self._chunk += _record(channel)
        return channel.id

    def add_message(
        self, channel_id: int, log_time: int, data: bytes, publish_time: int, sequence: int = 0
    ) -> None:
        """Append one message to the chunk in progress."""
        chunk = self._chunk
        index = self._index.get(channel_id)
        if index is None:
            index = self._index[channel_id] = array("Q")
        index.append(log_time)
        index.append(len(chunk))
        chunk += _MESSAGE_HEAD.pack(
            0x05, 22 + len(data), channel_id, sequence, log_time, publish_time
        )
        chunk += data
        if self._chunk_messages == 0:
            self._chunk_start = self._chunk_end = log_time
        elif log_time < self._chunk_start:
            self._chunk_start = log_time
        elif log_time > self._chunk_end:
            self._chunk_end = log_time
        self._chunk_messages += 1
        self._counts[channel_id] += 1
        if len(chunk) > self._chunk_size:
            self._finalize_chunk()

    def add_metadata(self, name: str, data: dict[str, str]) -> None:
        """Write a metadata record now (outside the chunk in progress)."""
        record = _record(Metadata(name=name, metadata=dict(data)))
        self._metadata_indexes.append(
            MetadataIndex(offset=self._pos, length=len(record), name=name)
        )
        self._write(record)

    def _finalize_chunk(self) -> None:
        if self._chunk_messages == 0:
            return
        records = bytes(self._chunk)
        payload = self._compress(records) if self._compress is not None else records
        compression = self._compression.encode()
        start = self._pos
        length = 8 + 8 + 8 + 4 + 4 + len(compression) + 8 + len(payload)
        head = _CHUNK_HEAD.pack(
            Opcode.CHUNK,
            length,
            self._chunk_start,
            self._chunk_end,
            len(records),
            zlib.crc32(records),
        )
        self._write(
            head
            + struct.pack("<I", len(compression))
            + compression
            + struct.pack("<Q", len(payload))
        )
        self._write(payload)
        chunk_length = self._pos - start
        index_start = self._pos
        offsets: dict[int, int] = {}
        parts = []
        for channel_id, entries in self._index.items():
            offsets[channel_id] = self._pos + sum(len(p) for p in parts)
            body = entries.tobytes() if entries.itemsize == 8 else bytes(entries)
            parts.append(
                _INDEX_HEAD.pack(Opcode.MESSAGE_INDEX, 6 + len(body), channel_id, len(body)) + body
            )
        self._write(b"".join(parts))
        self._chunk_indexes.append(
            ChunkIndex(
                message_start_time=self._chunk_start,
                message_end_time=self._chunk_end,
                chunk_start_offset=start,
                chunk_length=chunk_length,
                message_index_offsets=offsets,
                message_index_length=self._pos - index_start,
                compression=self._compression,
                compressed_size=len(payload),
                uncompressed_size=len(records),
            )
        )
        if self._start_time is None or self._chunk_start < self._start_time:
            self._start_time = self._chunk_start
        self._end_time = max(self._end_time, self._chunk_end)
        self._message_count += self._chunk_messages
        self._chunk = bytearray()
        self._chunk_messages = 0
        self._index = {}

    def flush(self) -> None:
        """Close the chunk in progress (if it has messages) and flush the stream."""
        self._finalize_chunk()
        self._stream.flush()

    def finish(self) -> None:
        """Write the last chunk, the summary section and the footer."""
        if self.finished:
            return
        self._finalize_chunk()
        self._write(_record(DataEnd(data_section_crc=0)))
        summary_start = self._pos
        offsets: list[SummaryOffset] = []
        groups = (
            (Opcode.SCHEMA, list(self._schemas.values())),
            (Opcode.CHANNEL, list(self._channels.values())),
            (
                Opcode.STATISTICS,
                [
                    Statistics(
                        attachment_count=0,
                        channel_count=len(self._channels),
                        channel_message_counts=dict(self._counts),
                        chunk_count=len(self._chunk_indexes),
                        message_count=self._message_count,
                        metadata_count=len(self._metadata_indexes),
                        message_start_time=self._start_time or 0,
                        message_end_time=self._end_time,
                        schema_count=len(self._schemas),
                    )
                ],
            ),
            (Opcode.CHUNK_INDEX, self._chunk_indexes),
            (Opcode.METADATA_INDEX, self._metadata_indexes),
        )
        summary = bytearray()
        for opcode, records in groups:
            if not records:
                continue
            group_start = summary_start + len(summary)
            for record in records:
                summary += _record(record)
            offsets.append(
                SummaryOffset(
                    group_opcode=opcode,
                    group_start=group_start,
                    group_length=summary_start + len(summary) - group_start,
                )
            )
        summary_offset_start = summary_start + len(summary)
        for offset in offsets:
            summary += _record(offset)
        crc = zlib.crc32(bytes(summary))
        crc = zlib.crc32(
            struct.pack("<BQQQ", Opcode.FOOTER, 20, summary_start, summary_offset_start), crc
        )
        self._write(bytes(summary))
        self._write(
            _record(
                Footer(
                    summary_start=summary_start,
                    summary_offset_start=summary_offset_start,
                    summary_crc=crc,
                )
            )
        )
        self._write(MAGIC)
        self._stream.flush()
        self.finished = True

    @property
    def message_count(self) -> int:
        """Messages added so far."""
        return self._message_count + self._chunk_messages
