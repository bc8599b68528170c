"""Our MCAP writer and reader against the mcap package, the reference implementation."""

from __future__ import annotations

import io

import pytest
from mcap.reader import make_reader
from mcap.stream_reader import StreamReader
from mcap.writer import CompressionType, Writer

from cosim.messages.mcapfile import (
    McapFormatError,
    McapWriter,
    count_checked_messages,
    read_batches,
    read_statistics,
)


def _our_file(chunk_size: int = 4096, messages: int = 500, compression: str = "zstd") -> bytes:
    stream = io.BytesIO()
    writer = McapWriter(stream, chunk_size=chunk_size, compression=compression)
    writer.add_metadata("cosim", {"run_id": "r1", "dt": "0.001"})
    schema = writer.register_schema("cosim.JointState", "jsonschema", b'{"type":"object"}')
    first = writer.register_channel("plant.state", "json", schema, {"type": "JointState"})
    second = None
    for k in range(messages):
        if k == messages // 3:  # a channel registered mid-file, in a later chunk
            second = writer.register_channel("plant.status", "json", schema, {"type": "X"})
        writer.add_message(first, k * 1000, b'{"k":%d}' % k, sequence=k)
        if second is not None:
            writer.add_message(second, k * 1000 + 1, b'{"k":%d,"s":1}' % k, sequence=k)
    writer.finish()
    return stream.getvalue()


def _reference_messages(data: bytes) -> list[tuple[str, int, int, int, bytes]]:
    out = []
    for _schema, channel, message in make_reader(io.BytesIO(data)).iter_messages(
            log_time_order=False):
        out.append((channel.topic, message.log_time, message.publish_time, message.sequence,
                    message.data))
    return out


def _our_messages(data: bytes) -> list[tuple[str, int, bytes]]:
    topics: dict[int, str] = {}
    out = []
    for batch in read_batches(io.BytesIO(data)):
        topics.update({c.id: c.topic for c in batch.channels})
        for cid, items in batch.messages.items():
            out += [(topics[cid], t, d) for t, d in zip(batch.log_times[cid], items, strict=True)]
    return out


@pytest.mark.parametrize("compression", ["zstd", ""])
def test_the_reference_reader_reads_our_file_through_its_index_and_crcs(compression):
    data = _our_file(compression=compression)
    reader = make_reader(io.BytesIO(data))
    summary = reader.get_summary()
    assert summary.statistics.message_count == 500 + 500 - 500 // 3
    assert summary.statistics.chunk_count == len(summary.chunk_indexes) > 3
    assert {c.topic for c in summary.channels.values()} == {"plant.state", "plant.status"}
    assert [m.name for m in reader.iter_metadata()] == ["cosim"]
    assert next(reader.iter_metadata()).metadata == {"run_id": "r1", "dt": "0.001"}
    # indexed reading (chunk indexes, message indexes) and a linear pass with CRCs checked
    indexed = _reference_messages(data)
    linear = [r for r in StreamReader(io.BytesIO(data), validate_crcs=True).records
              if type(r).__name__ == "Message"]
    assert len(indexed) == len(linear) == summary.statistics.message_count
    state = [m for m in indexed if m[0] == "plant.state"]
    assert [m[1] for m in state] == [k * 1000 for k in range(500)]
    assert all(m[1] == m[2] for m in indexed)  # publish time defaults to log time
    assert [m[3] for m in state] == list(range(500))
    assert state[7][4] == b'{"k":7}'


def test_our_reader_gives_what_the_reference_reader_gives():
    data = _our_file()
    ours = sorted(_our_messages(data))
    reference = sorted((topic, t, d) for topic, t, _p, _s, d in _reference_messages(data))
    assert ours == reference


@pytest.mark.parametrize("compression", [CompressionType.ZSTD, CompressionType.LZ4,
                                         CompressionType.NONE])
def test_our_reader_reads_the_reference_writers_file(compression):
    stream = io.BytesIO()
    writer = Writer(stream, compression=compression, chunk_size=2048)
    writer.start()
    schema = writer.register_schema("s", "jsonschema", b"{}")
    channel = writer.register_channel("a.b", "json", schema, {"type": "T"})
    for k in range(300):
        writer.add_message(channel, log_time=k, data=b"[%d]" % k, publish_time=k)
    writer.finish()
    data = stream.getvalue()
    assert sorted(_our_messages(data)) == [("a.b", k, b"[%d]" % k) for k in range(300)]
    assert read_statistics(io.BytesIO(data)).message_count == 300
    assert count_checked_messages(io.BytesIO(data)) == 300


def test_an_empty_recording_is_valid_for_both_readers():
    stream = io.BytesIO()
    McapWriter(stream).finish()
    data = stream.getvalue()
    assert make_reader(io.BytesIO(data)).get_summary().statistics.message_count == 0
    assert list(read_batches(io.BytesIO(data))) == []
    assert count_checked_messages(io.BytesIO(data)) == 0


def test_a_flipped_byte_in_a_chunk_is_refused_by_the_crc_checks():
    data = bytearray(_our_file(compression=""))
    at = data.index(b'{"k":123}') + 5
    data[at] ^= 0x01  # still valid JSON, still the same length: only a CRC can see it
    with pytest.raises(McapFormatError, match="CRC does not match"):
        list(read_batches(io.BytesIO(bytes(data))))
    with pytest.raises(McapFormatError, match="CRC does not match"):
        count_checked_messages(io.BytesIO(bytes(data)))


def test_a_truncated_file_is_refused_with_where_it_ends():
    data = _our_file()
    cut = data[: len(data) // 2]
    with pytest.raises(McapFormatError, match="does not end in the MCAP magic"):
        read_statistics(io.BytesIO(cut))
    with pytest.raises(McapFormatError, match="truncated"):
        list(read_batches(io.BytesIO(cut)))
    with pytest.raises(McapFormatError, match="truncated"):
        count_checked_messages(io.BytesIO(cut))


def test_not_an_mcap_file_is_named_as_such():
    with pytest.raises(McapFormatError, match="not an MCAP file"):
        list(read_batches(io.BytesIO(b"PK\x03\x04 a zip, say")))


def test_the_message_count_comes_from_the_indexes_and_matches_the_statistics():
    data = _our_file(chunk_size=1000)
    assert count_checked_messages(io.BytesIO(data)) == read_statistics(
        io.BytesIO(data)).message_count == 500 + 500 - 500 // 3
