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


def _small_file() -> bytes:
    stream = io.BytesIO()
    writer = McapWriter(stream, chunk_size=120)
    writer.add_metadata("cosim", {"a": "b"})
    schema = writer.register_schema("S", "jsonschema", b"{}")
    first = writer.register_channel("a", "json", schema, {"type": "T"})
    for k in range(6):
        writer.add_message(first, k, b'{"k":%d}' % k)
    writer.finish()
    return stream.getvalue()


def _reference_unchunked() -> bytes:
    stream = io.BytesIO()
    writer = Writer(stream, use_chunking=False, enable_crcs=False)
    writer.start()
    channel = writer.register_channel("a", "json", writer.register_schema("s", "jsonschema",
                                                                          b"{}"))
    for k in range(3):
        writer.add_message(channel, log_time=k, data=b"[%d]" % k, publish_time=k)
    writer.finish()
    return stream.getvalue()


READERS = {
    "read_batches": lambda stream: [batch.count() for batch in read_batches(stream)],
    "read_statistics": read_statistics,
    "count_checked_messages": count_checked_messages,
}


@pytest.mark.parametrize("source", [_small_file, _reference_unchunked])
def test_torn_or_flipped_files_raise_only_the_format_error(source):
    # every truncation and every byte flipped: whatever is wrong, one error type with a
    # message (no struct.error, OverflowError, MemoryError or UnicodeDecodeError)
    data = source()
    variants = [data[:cut] for cut in range(len(data))]
    for i in range(len(data)):
        for flip in (0x01, 0x80, 0xFF):
            changed = bytearray(data)
            changed[i] ^= flip
            variants.append(bytes(changed))
    for variant in variants:
        for name, read in READERS.items():
            try:
                read(io.BytesIO(variant))
            except McapFormatError as err:
                assert str(err), name


def test_a_huge_announced_length_is_refused_before_reading():
    data = bytearray(_small_file())
    data[9:17] = (1 << 62).to_bytes(8, "little")  # the header record's length
    with pytest.raises(McapFormatError, match="bytes announced"):
        count_checked_messages(io.BytesIO(bytes(data)))


def test_a_chunk_that_inflates_past_its_announced_size_is_refused():
    import struct

    import zstandard

    stream = io.BytesIO()
    writer = McapWriter(stream, compression="")
    writer.finish()
    bomb = zstandard.ZstdCompressor().compress(b"\0" * 5_000_000)  # ~200 bytes, 5 MB inside
    content = (struct.pack("<QQQI", 0, 0, 10, 0) + struct.pack("<I", 4) + b"zstd"
               + struct.pack("<Q", len(bomb)) + bomb)
    data = stream.getvalue()
    at = data.index(b"\x0f" + struct.pack("<Q", 4))  # before the Data End record
    forged = data[:at] + struct.pack("<BQ", 0x06, len(content)) + content + data[at:]
    with pytest.raises(McapFormatError, match="holds 5000000 bytes, its header says 10"):
        list(read_batches(io.BytesIO(forged)))


def test_a_refused_message_leaves_the_file_whole():
    stream = io.BytesIO()
    writer = McapWriter(stream)
    channel = writer.register_channel("a", "json", 0)
    writer.add_message(channel, 1, b"{}")
    with pytest.raises(ValueError, match="never registered"):
        writer.add_message(channel + 1, 2, b"{}")
    with pytest.raises(TypeError):
        writer.add_message(channel, 3, "not bytes")
    with pytest.raises(ValueError, match="schema 42 was never registered"):
        writer.register_channel("b", "json", 42)
    writer.finish()
    with pytest.raises(ValueError, match="finished"):
        writer.add_message(channel, 4, b"{}")
    data = stream.getvalue()
    assert count_checked_messages(io.BytesIO(data)) == 1 == len(_reference_messages(data))


def test_the_smallest_file_header_then_footer_is_empty():
    stream = io.BytesIO()
    writer = Writer(stream, use_summary_offsets=False, use_statistics=False,
                    repeat_channels=False, repeat_schemas=False)
    writer.start()
    writer.finish()
    data = stream.getvalue()
    data = data[:data.index(b"\x0f")] + data[data.index(b"\x02", data.index(b"\x0f")):]
    assert list(read_batches(io.BytesIO(data))) == []


def test_chunks_without_message_indexes_are_counted_by_their_records():
    from mcap.writer import IndexType

    stream = io.BytesIO()
    writer = Writer(stream, index_types=IndexType.NONE, chunk_size=256)
    writer.start()
    channel = writer.register_channel("a", "json", writer.register_schema("s", "j", b"{}"))
    for k in range(50):
        writer.add_message(channel, log_time=k, data=b"[%d]" % k, publish_time=k)
    writer.finish()
    assert count_checked_messages(io.BytesIO(stream.getvalue())) == 50


def test_chunks_packed_on_the_packing_thread_make_the_file_packing_inline_makes(monkeypatch):
    # Chunks are compressed on a thread while the caller goes on; waiting for every chunk at
    # once (nothing may wait ahead) must give the very same bytes, chunks in closing order.
    import cosim.messages.mcapfile as mcapfile

    ahead = _our_file(chunk_size=300, messages=2000)
    monkeypatch.setattr(mcapfile, "_PACKING_AHEAD", 0)
    inline = _our_file(chunk_size=300, messages=2000)
    assert ahead == inline
    assert count_checked_messages(io.BytesIO(ahead)) == 2000 + 2000 - 2000 // 3


def test_a_wait_for_a_packed_chunk_cut_short_by_ctrl_c_loses_no_chunk(monkeypatch):
    # Ctrl-C lands where the writer waits for the packing thread: the chunk stays queued and
    # the next call writes it (it had been taken off the queue first, and was lost).
    import cosim.messages.mcapfile as mcapfile

    class CutShortOnce:
        def __init__(self, inner) -> None:
            self.inner, self.cut = inner, False

        def done(self) -> bool:
            return False

        def result(self):
            if not self.cut:
                self.cut = True
                raise KeyboardInterrupt
            return self.inner.result()

    monkeypatch.setattr(mcapfile, "_PACKING_AHEAD", 1000)  # every closed chunk stays queued
    stream = io.BytesIO()
    writer = McapWriter(stream, chunk_size=300)
    channel = writer.register_channel("p", "json", writer.register_schema("s", "jsonschema",
                                                                         b"{}"))
    for k in range(500):
        writer.add_message(channel, k, b'{"k":%d}' % k, sequence=k)
    future, chunk, size = writer._packing[0]
    writer._packing[0] = (CutShortOnce(future), chunk, size)
    with pytest.raises(KeyboardInterrupt):
        writer.finish()
    writer.finish()
    assert count_checked_messages(io.BytesIO(stream.getvalue())) == 500
    assert [m[1] for m in _reference_messages(stream.getvalue())] == list(range(500))
