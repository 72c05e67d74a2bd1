"""The messages of chosen channels of an MCAP file, without building the others.

The mcap library reads a chunk by building a record object for every message in it
(``mcap.stream_reader.breakup_chunk``), and its ``iter_messages`` then orders them through a
heap.  An identification bag holds some 15 topics, of which its readers want two or three, so
most of that work is thrown away: reading the main job's F -> z1 bag (1.9 million messages,
58 MB) took 10.5 s there and takes 1.3 s here.  `channel_messages` lets the library find, decompress
and CRC-check each chunk (``mcap.stream_reader.get_chunk_data_stream``) and walks the
decompressed records itself, reading only a record's opcode, length and channel id unless it
is one of the wanted channels' messages.  Messages come in file order, which is the order the
recorder wrote them in.  ``benchmarks/bag_read.py`` measures both readers on the same bag.
"""

from __future__ import annotations

import struct
from collections.abc import Collection, Iterator
from typing import BinaryIO, NamedTuple

import zstandard
from mcap.data_stream import ReadDataStream
from mcap.exceptions import McapError
from mcap.opcode import Opcode
from mcap.records import Chunk, ChunkIndex
from mcap.stream_reader import get_chunk_data_stream

__all__ = ["SCAN_ERRORS", "RawMessage", "channel_messages", "chunk_messages", "may_hold"]

#: What reading a damaged chunk raises: a CRC mismatch (the library's ``CRCValidationError``, a
#: ValueError), records that run past the chunk's end, the decompressors' own errors
#: (``zstandard.ZstdError``, lz4's RuntimeError).
SCAN_ERRORS = (McapError, ValueError, EOFError, struct.error, RuntimeError, zstandard.ZstdError)

_RECORD_HEAD = struct.Struct("<BQ")  # opcode, content length
#: a message record's content: channel id, sequence, log time, publish time, then the data
_MESSAGE_HEAD = struct.Struct("<HIQQ")


class RawMessage(NamedTuple):
    """One message record: its header fields and its serialised (CDR) data."""

    channel_id: int
    sequence: int
    log_time_ns: int
    publish_time_ns: int
    data: bytes


def chunk_messages(
    stream: BinaryIO, index: ChunkIndex, channel_ids: Collection[int]
) -> Iterator[RawMessage]:
    """The wanted channels' messages in one chunk.

    Parameters
    ----------
    stream : binary file
        The open MCAP file (seekable).
    index : mcap.records.ChunkIndex
        The chunk's entry in the file's summary.
    channel_ids : collection of int
        Channels whose messages are returned.

    Raises
    ------
    Exception
        One of `SCAN_ERRORS`, for a chunk that cannot be read.
    """
    stream.seek(index.chunk_start_offset + _RECORD_HEAD.size)  # past the opcode and the length
    chunk = Chunk.read(ReadDataStream(stream))
    data_stream, length = get_chunk_data_stream(chunk, validate_crc=True)
    data = data_stream.read(length)
    position = 0
    while position < length:
        opcode, size = _RECORD_HEAD.unpack_from(data, position)
        start = position + _RECORD_HEAD.size
        position = start + size
        if position > length:
            raise EOFError(f"a record of {size} bytes runs past the chunk's end")
        if opcode == Opcode.MESSAGE:
            head = _MESSAGE_HEAD.unpack_from(data, start)
            if head[0] in channel_ids:
                yield RawMessage(*head, data[start + _MESSAGE_HEAD.size : position])


def may_hold(index: ChunkIndex, channel_ids: Collection[int]) -> bool:
    """Whether a chunk may hold messages of the channels: its summary entry indexes one of
    them, or indexes no channel at all (a chunk written without message indexes)."""
    indexed = index.message_index_offsets
    return not indexed or any(cid in indexed for cid in channel_ids)


def channel_messages(
    stream: BinaryIO, chunk_indexes: Collection[ChunkIndex], channel_ids: Collection[int]
) -> Iterator[RawMessage]:
    """The wanted channels' messages, in file order.

    Chunks that cannot hold any of the channels (`may_hold`) are not read.
    """
    wanted = frozenset(channel_ids)
    for index in sorted(chunk_indexes, key=lambda ci: ci.chunk_start_offset):
        if may_hold(index, wanted):
            yield from chunk_messages(stream, index, wanted)
