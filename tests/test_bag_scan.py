"""`msg_schemas.bag_scan` against the mcap library's own reader, on files the library writes."""

from __future__ import annotations

import io
import random

import pytest
from mcap.reader import make_reader
from mcap.writer import CompressionType, Writer

from msg_schemas.bag_scan import SCAN_ERRORS, channel_messages

TOPICS = ("/rig/sensors", "/rig/applied", "/rig/excitation", "/clock", "/ident/definition")


def _write(compression: CompressionType, chunk_size: int) -> bytes:
    """Messages of five channels in random order and sizes, as a recorder interleaves them."""
    rng = random.Random(7)
    buffer = io.BytesIO()
    writer = Writer(buffer, chunk_size=chunk_size, compression=compression)
    writer.start(profile="ros2", library="test")
    schema = writer.register_schema("std_msgs/msg/String", "ros2msg", b"string data")
    channels = [writer.register_channel(t, "cdr", schema) for t in TOPICS]
    for n in range(3000):
        channel = rng.choice(channels)
        data = rng.randbytes(rng.randint(0, 200))
        writer.add_message(channel, log_time=n * 500_000, data=data, publish_time=n, sequence=n)
    writer.finish()
    return buffer.getvalue()


@pytest.mark.parametrize("compression", list(CompressionType))
@pytest.mark.parametrize("chunk_size", [1, 4096, 1 << 20])
def test_the_wanted_channels_messages_are_the_librarys(compression, chunk_size):
    stream = io.BytesIO(_write(compression, chunk_size))
    reader = make_reader(stream)
    summary = reader.get_summary()
    ids = {cid for cid, c in summary.channels.items() if c.topic in TOPICS[:2] + TOPICS[4:]}
    expected = [
        (m.channel_id, m.sequence, m.log_time, m.publish_time, bytes(m.data))
        for _, channel, m in reader.iter_messages(log_time_order=False)
        if channel.id in ids
    ]
    got = [tuple(m) for m in channel_messages(stream, summary.chunk_indexes, ids)]
    assert len(expected) > 1000 and got == expected


def test_a_corrupt_chunk_raises_instead_of_yielding_wrong_messages():
    raw = bytearray(_write(CompressionType.NONE, 1 << 20))
    summary = make_reader(io.BytesIO(bytes(raw))).get_summary()
    (index,) = summary.chunk_indexes
    raw[index.chunk_start_offset + 200] ^= 0xFF  # one byte inside the chunk's records
    ids = set(summary.channels)
    with pytest.raises(SCAN_ERRORS, match="crc validation failed"):
        list(channel_messages(io.BytesIO(bytes(raw)), summary.chunk_indexes, ids))


def test_chunks_without_the_wanted_channels_are_not_read():
    # one message per chunk: damage every chunk of /clock, then read the other channels
    raw = bytearray(_write(CompressionType.NONE, 1))
    summary = make_reader(io.BytesIO(bytes(raw))).get_summary()
    clock = next(cid for cid, c in summary.channels.items() if c.topic == "/clock")
    damaged = [ci for ci in summary.chunk_indexes if set(ci.message_index_offsets) == {clock}]
    for index in damaged:
        raw[index.chunk_start_offset + index.chunk_length - 1] ^= 0xFF
    others = set(summary.channels) - {clock}
    got = list(channel_messages(io.BytesIO(bytes(raw)), summary.chunk_indexes, others))
    assert len(damaged) > 100 and len(got) == len(summary.chunk_indexes) - len(damaged)
    with pytest.raises(SCAN_ERRORS):
        list(channel_messages(io.BytesIO(bytes(raw)), summary.chunk_indexes, {clock}))
