"""MCAP files (https://mcap.dev/spec, major version 0): a chunked, indexed writer and a reader.

Written for recordings: the writer appends each message to an in-memory chunk with one
``struct`` call and compresses the chunk with zstd once it is full; the reader walks the data
section chunk by chunk and hands back each chunk's messages grouped by channel, so that a
caller decodes a chunk's messages in one batch. Both are a small fraction of the per-message
cost of the pure-Python ``mcap`` package (whose files this reader reads, and which reads the
files this writer writes: tests/unit/test_mcapfile.py checks both directions).
"""

from __future__ import annotations

import struct
import zlib
from collections import deque
from collections.abc import Iterator, Mapping
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass, field
from typing import BinaryIO

import zstandard

MAGIC = b"\x89MCAP0\r\n"
# closed chunks that may wait for the packing thread before the writer waits for it: their
# memory is bounded (a few chunks), and the caller never waits while packing keeps up
_PACKING_AHEAD = 3

OP_HEADER = 0x01
OP_FOOTER = 0x02
OP_SCHEMA = 0x03
OP_CHANNEL = 0x04
OP_MESSAGE = 0x05
OP_CHUNK = 0x06
OP_MESSAGE_INDEX = 0x07
OP_CHUNK_INDEX = 0x08
OP_ATTACHMENT = 0x09
OP_STATISTICS = 0x0B
OP_METADATA = 0x0C
OP_METADATA_INDEX = 0x0D
OP_SUMMARY_OFFSET = 0x0E
OP_DATA_END = 0x0F

_RECORD = struct.Struct("<BQ")  # opcode, content length
# a message record's opcode, length, channel_id, sequence, log_time, publish_time
_MESSAGE = struct.Struct("<BQHIQQ")
_MESSAGE_FIXED = 22  # bytes of a message's content before its data
_U16 = struct.Struct("<H")
_U32 = struct.Struct("<I")
_U64 = struct.Struct("<Q")
_CHUNK_FIXED = struct.Struct("<QQQI")  # start, end, uncompressed size, uncompressed CRC
_FOOTER = struct.Struct("<BQQQI")  # opcode, length, summary_start, summary_offset_start, crc
_FOOTER_SIZE = _FOOTER.size

# Uncompressed bytes per chunk: large enough that zstd compresses well and the per-chunk
# records (index, message indexes) are a small share; small enough to hold in memory.
CHUNK_SIZE = 1 << 20


class McapFormatError(ValueError):
    """The bytes are not a well-formed MCAP file; the message says what and at which offset."""


def _string(text: str) -> bytes:
    data = text.encode()
    return _U32.pack(len(data)) + data


def _string_map(items: Mapping[str, str]) -> bytes:
    body = b"".join(_string(str(k)) + _string(str(v)) for k, v in items.items())
    return _U32.pack(len(body)) + body


def _record(op: int, content: bytes) -> bytes:
    return _RECORD.pack(op, len(content)) + content


@dataclass
class _OpenChunk:
    """The chunk being filled: its records and, per channel, (log_time, offset) pairs."""

    records: bytearray = field(default_factory=bytearray)
    index: dict[int, list[int]] = field(default_factory=dict)
    start: int = 0
    end: int = 0
    messages: int = 0


class McapWriter:
    """Writes an MCAP file to a binary stream: chunks compressed with zstd, fully indexed.

    Schemas and channels are written into the chunk open when they are registered (so they
    precede their first message, as the spec requires) and again in the summary; ``finish``
    writes the summary (schemas, channels, statistics, metadata and chunk indexes, each group
    located by a summary offset record) and the footer.
    """

    def __init__(self, stream: BinaryIO, *, profile: str = "", library: str = "cosim",
                 chunk_size: int = CHUNK_SIZE, compression: str = "zstd") -> None:
        if compression not in ("zstd", ""):
            raise ValueError(f"compression must be 'zstd' or '' (none), not {compression!r}")
        self._stream = stream
        self._chunk_size = chunk_size
        self._compression = compression
        self._compressor = zstandard.ZstdCompressor() if compression else None
        self._position = 0
        self._crc = 0  # of every byte of the data section written so far
        self._schemas: dict[int, bytes] = {}
        self._channels: dict[int, bytes] = {}
        self._channel_counts: dict[int, int] = {}
        self._chunk_indexes: list[bytes] = []
        self._metadata_indexes: list[bytes] = []
        self._chunk = _OpenChunk()
        # closed chunks being packed, oldest first; the thread is started at the first one
        self._packing: deque[tuple[Future, _OpenChunk, int]] = deque()
        self._packer: ThreadPoolExecutor | None = None
        self.message_count = 0
        self._start_time: int | None = None
        self._end_time = 0
        self._finished = False
        self._write(MAGIC + _record(OP_HEADER, _string(profile) + _string(library)))

    def _write(self, data: bytes) -> None:
        self._stream.write(data)
        self._position += len(data)
        self._crc = zlib.crc32(data, self._crc)

    def _check_open(self) -> None:
        if self._finished:
            raise ValueError("the MCAP file is finished: nothing more can be added")

    def register_schema(self, name: str, encoding: str, data: bytes) -> int:
        self._check_open()
        schema_id = len(self._schemas) + 1  # 0 means "no schema"
        if schema_id > 0xFFFF:
            raise ValueError("an MCAP file holds at most 65,535 schemas")
        record = _record(OP_SCHEMA, _U16.pack(schema_id) + _string(name) + _string(encoding)
                         + _U32.pack(len(data)) + data)
        self._schemas[schema_id] = record
        self._chunk.records += record
        return schema_id

    def register_channel(self, topic: str, message_encoding: str, schema_id: int,
                         metadata: Mapping[str, str] | None = None) -> int:
        self._check_open()
        channel_id = len(self._channels) + 1
        if channel_id > 0xFFFF:
            raise ValueError("an MCAP file holds at most 65,535 channels")
        if schema_id != 0 and schema_id not in self._schemas:
            raise ValueError(f"schema {schema_id} was never registered")
        record = _record(OP_CHANNEL, _U16.pack(channel_id) + _U16.pack(schema_id)
                         + _string(topic) + _string(message_encoding)
                         + _string_map(metadata or {}))
        self._channels[channel_id] = record
        self._channel_counts[channel_id] = 0
        self._chunk.records += record
        return channel_id

    def add_metadata(self, name: str, metadata: Mapping[str, str]) -> None:
        self._check_open()
        record = _record(OP_METADATA, _string(name) + _string_map(metadata))
        self._flush_chunk()  # metadata lives in the data section, outside chunks
        self._write_all_packed()
        offset = self._position
        self._write(record)
        self._metadata_indexes.append(_record(
            OP_METADATA_INDEX, _U64.pack(offset) + _U64.pack(len(record)) + _string(name)))

    def add_message(self, channel_id: int, log_time: int, data: bytes,
                    publish_time: int | None = None, sequence: int = 0) -> None:
        chunk = self._chunk
        index = chunk.index.get(channel_id)
        if index is None:
            self._check_open()
            if channel_id not in self._channels:
                raise ValueError(f"channel {channel_id} was never registered")
            index = chunk.index[channel_id] = []
        # checked before anything is appended: a refused message leaves the chunk whole
        head = _MESSAGE.pack(OP_MESSAGE, _MESSAGE_FIXED + len(data), channel_id, sequence,
                             log_time, log_time if publish_time is None else publish_time)
        if type(data) is not bytes:
            data = bytes(data)  # a str raises TypeError here, before the chunk changes
        records = chunk.records
        offset = len(records)
        records += head
        records += data
        index += (log_time, offset)
        if chunk.messages == 0:
            chunk.start = chunk.end = log_time
        elif log_time < chunk.start:
            chunk.start = log_time
        elif log_time > chunk.end:
            chunk.end = log_time
        chunk.messages += 1
        if len(records) >= self._chunk_size:
            self._flush_chunk()

    def _flush_chunk(self) -> None:
        """Close the open chunk: it is checksummed and compressed on the packing thread, and
        written (with its message indexes) once packed, always in the order of closing."""
        chunk = self._chunk
        if not chunk.records:
            return
        self._chunk = _OpenChunk()
        records = bytes(chunk.records)
        if self._packer is None:
            self._packer = ThreadPoolExecutor(max_workers=1, thread_name_prefix="cosim-mcap")
        # zlib and zstd release the GIL on a buffer this size, so the packing runs beside the
        # caller's next records, on another core (in-process runs: ~10 % of a step's time).
        self._packing.append((self._packer.submit(self._pack, records), chunk, len(records)))
        while len(self._packing) > _PACKING_AHEAD:
            self._write_oldest_packed()
        while self._packing and self._packing[0][0].done():
            self._write_oldest_packed()

    def _pack(self, records: bytes) -> tuple[int, bytes]:
        crc = zlib.crc32(records)
        return crc, self._compressor.compress(records) if self._compressor else records

    def _write_all_packed(self) -> None:
        """Wait for every closed chunk and write it: before anything else is written."""
        while self._packing:
            self._write_oldest_packed()

    def _write_oldest_packed(self) -> None:
        """Write the oldest closed chunk once packed. It leaves the queue only as it is
        written: a wait cut short (Ctrl-C in ``result``) loses nothing, and a later call
        writes it."""
        future, chunk, size = self._packing[0]
        crc, packed = future.result()
        chunk_start = self._position
        content = (_CHUNK_FIXED.pack(chunk.start, chunk.end, size, crc)
                   + _string(self._compression) + _U64.pack(len(packed)))
        head = _RECORD.pack(OP_CHUNK, len(content) + len(packed)) + content
        chunk_length = len(head) + len(packed)
        index_start = chunk_start + chunk_length
        indexes, index_offsets = [], []
        for channel_id, pairs in chunk.index.items():
            index_offsets.append(_U16.pack(channel_id)
                                 + _U64.pack(index_start + sum(map(len, indexes))))
            entries = struct.pack(f"<{len(pairs)}Q", *pairs)
            indexes.append(_record(OP_MESSAGE_INDEX, _U16.pack(channel_id)
                                   + _U32.pack(len(entries)) + entries))
        indexes_bytes = b"".join(indexes)
        self._packing.popleft()
        self._write(b"".join((head, packed, indexes_bytes)))
        for channel_id, pairs in chunk.index.items():
            self._channel_counts[channel_id] += len(pairs) // 2
        offsets = b"".join(index_offsets)
        self._chunk_indexes.append(_record(
            OP_CHUNK_INDEX, _U64.pack(chunk.start) + _U64.pack(chunk.end)
            + _U64.pack(chunk_start) + _U64.pack(chunk_length)
            + _U32.pack(len(offsets)) + offsets + _U64.pack(len(indexes_bytes))
            + _string(self._compression) + _U64.pack(len(packed)) + _U64.pack(size)))
        if chunk.messages:
            self.message_count += chunk.messages
            self._start_time = (chunk.start if self._start_time is None
                                else min(self._start_time, chunk.start))
            self._end_time = max(self._end_time, chunk.end)

    def finish(self) -> None:
        """Write the last chunk, the summary and the footer; the stream is left open."""
        if self._finished:
            return
        self._flush_chunk()
        try:
            self._write_all_packed()  # (finished only once done: a wait may be cut short)
        finally:
            if self._packer is not None:
                self._packer.shutdown(wait=False)  # what it was given still completes
        self._finished = True
        self._write(_record(OP_DATA_END, _U32.pack(self._crc)))
        summary_start = self._position
        counts = b"".join(_U16.pack(cid) + _U64.pack(n) for cid, n in self._channel_counts.items())
        statistics = _record(OP_STATISTICS, _U64.pack(self.message_count)
                             + _U16.pack(len(self._schemas)) + _U32.pack(len(self._channels))
                             + _U32.pack(0) + _U32.pack(len(self._metadata_indexes))
                             + _U32.pack(len(self._chunk_indexes))
                             + _U64.pack(self._start_time or 0) + _U64.pack(self._end_time)
                             + _U32.pack(len(counts)) + counts)
        groups = [(OP_SCHEMA, list(self._schemas.values())),
                  (OP_CHANNEL, list(self._channels.values())),
                  (OP_STATISTICS, [statistics]),
                  (OP_METADATA_INDEX, self._metadata_indexes),
                  (OP_CHUNK_INDEX, self._chunk_indexes)]
        summary_crc = 0
        offsets = []
        for op, records in groups:
            if not records:
                continue
            data = b"".join(records)
            offsets.append(_record(OP_SUMMARY_OFFSET, bytes([op]) + _U64.pack(self._position)
                                   + _U64.pack(len(data))))
            self._write(data)
            summary_crc = zlib.crc32(data, summary_crc)
        summary_offset_start = self._position
        data = b"".join(offsets)
        self._write(data)
        summary_crc = zlib.crc32(data, summary_crc)
        footer_head = _FOOTER.pack(OP_FOOTER, 20, summary_start, summary_offset_start, 0)[:-4]
        summary_crc = zlib.crc32(footer_head, summary_crc)
        self._write(footer_head + _U32.pack(summary_crc) + MAGIC)


# --------------------------------------------------------------------------------------------
# Reading


@dataclass(frozen=True)
class Channel:
    """A channel record: its id, topic, message encoding, schema id and metadata."""

    id: int
    topic: str
    message_encoding: str
    schema_id: int
    metadata: dict[str, str]


@dataclass(frozen=True)
class Schema:
    """A schema record."""

    id: int
    name: str
    encoding: str
    data: bytes


@dataclass
class Batch:
    """The messages of one chunk (or one run of unchunked messages), grouped by channel.

    ``messages[channel_id]`` lists the data of each message in file order; ``log_times`` the
    matching log times. ``channels`` and ``schemas`` are those that appeared in the batch.
    """

    messages: dict[int, list[bytes]] = field(default_factory=dict)
    log_times: dict[int, list[int]] = field(default_factory=dict)
    channels: list[Channel] = field(default_factory=list)
    schemas: list[Schema] = field(default_factory=list)

    def count(self) -> int:
        return sum(map(len, self.messages.values()))


@dataclass(frozen=True)
class Statistics:
    """The counts of a Statistics record that callers use."""

    message_count: int
    channel_count: int
    chunk_count: int
    channel_message_counts: dict[int, int]


def _read_string(buf: memoryview | bytes, pos: int, where: str) -> tuple[str, int]:
    (n,) = _U32.unpack_from(buf, pos)
    end = pos + 4 + n
    if end > len(buf):
        raise McapFormatError(f"{where}: a string runs past its record")
    return bytes(buf[pos + 4:end]).decode("utf-8", errors="replace"), end


def _read_map(buf: memoryview | bytes, pos: int, where: str) -> tuple[dict[str, str], int]:
    (n,) = _U32.unpack_from(buf, pos)
    end = pos + 4 + n
    if end > len(buf):
        raise McapFormatError(f"{where}: a map runs past its record")
    out: dict[str, str] = {}
    pos += 4
    while pos < end:
        key, pos = _read_string(buf, pos, where)
        value, pos = _read_string(buf, pos, where)
        out[key] = value
    return out, end


def _parse_channel(content: memoryview | bytes, where: str) -> Channel:
    channel_id, schema_id = struct.unpack_from("<HH", content, 0)
    topic, pos = _read_string(content, 4, where)
    encoding, pos = _read_string(content, pos, where)
    metadata, _ = _read_map(content, pos, where)
    return Channel(channel_id, topic, encoding, schema_id, metadata)


def _parse_schema(content: memoryview | bytes, where: str) -> Schema:
    (schema_id,) = _U16.unpack_from(content, 0)
    name, pos = _read_string(content, 2, where)
    encoding, pos = _read_string(content, pos, where)
    (n,) = _U32.unpack_from(content, pos)
    if pos + 4 + n > len(content):
        raise McapFormatError(f"{where}: a schema's data runs past its record")
    return Schema(schema_id, name, encoding, bytes(content[pos + 4:pos + 4 + n]))


def _decompress(compression: str, data: bytes, size: int, where: str) -> bytes:
    if compression == "":
        return data
    # Never more than the chunk says plus one byte, whatever its frames claim: a corrupt
    # or hostile chunk cannot make the reader allocate more than the size it announces.
    try:
        if compression == "zstd":
            declared = zstandard.frame_content_size(data)
            if declared not in (-1, size):
                raise McapFormatError(f"{where}: the chunk's zstd frame holds {declared} bytes, "
                                      f"its header says {size}")
            decompressor = zstandard.ZstdDecompressor()
            with decompressor.stream_reader(data, read_across_frames=True) as reader:
                return reader.read(size + 1)
        if compression == "lz4":
            import lz4.frame  # only files from other writers use it; the mcap package needs it

            return lz4.frame.LZ4FrameDecompressor().decompress(data, max_length=size + 1)
    except McapFormatError:
        raise
    except ImportError:
        raise McapFormatError(f"{where}: lz4 chunks need the lz4 package") from None
    except Exception as err:  # zstd and lz4 raise their own error types
        raise McapFormatError(f"{where}: the chunk does not decompress ({err})") from None
    raise McapFormatError(f"{where}: unknown chunk compression {compression!r}")


def _inner_records(records: bytes, batch: Batch, where: str) -> None:
    """Parse the records of a decompressed chunk into ``batch``."""
    messages, log_times = batch.messages, batch.log_times
    unpack_record = _RECORD.unpack_from
    unpack_message = _MESSAGE.unpack_from
    pos, size = 0, len(records)
    view = memoryview(records)
    while pos < size:
        if pos + 9 > size:
            raise McapFormatError(f"{where}: a record header is cut off at offset {pos}")
        op, length = unpack_record(records, pos)
        end = pos + 9 + length
        if end > size:
            raise McapFormatError(f"{where}: a record at offset {pos} runs past the chunk")
        if op == OP_MESSAGE:
            if length < _MESSAGE_FIXED:
                raise McapFormatError(f"{where}: a message at offset {pos} is too short")
            _, _, channel_id, _, log_time, _ = unpack_message(records, pos)
            data = records[pos + 31:end]
            found = messages.get(channel_id)
            if found is None:
                found = messages[channel_id] = []
                log_times[channel_id] = []
            found.append(data)
            log_times[channel_id].append(log_time)
        elif op == OP_CHANNEL:
            batch.channels.append(_parse_channel(view[pos + 9:end], where))
        elif op == OP_SCHEMA:
            batch.schemas.append(_parse_schema(view[pos + 9:end], where))
        pos = end


def _data_section(stream: BinaryIO) -> Iterator[tuple[int, bytes, bytes, str]]:
    """(opcode, header bytes, content, where) of each record after the leading magic through
    the Data End record, the last one yielded (a file without one, header then footer,
    ends at its footer). Raises McapFormatError when the file is torn before that."""
    start = stream.tell()
    size = stream.seek(0, 2) - start
    stream.seek(start)
    head = stream.read(8)
    if head != MAGIC:
        raise McapFormatError(f"not an MCAP file: it starts with {head[:8]!r}")
    offset = 8
    while True:
        header = stream.read(9)
        if len(header) < 9:
            raise McapFormatError(f"the file ends at offset {offset} before its Data End "
                                  "record (truncated?)")
        op, length = _RECORD.unpack(header)
        where = f"record at offset {offset}"
        if length > size - offset - 9:  # checked before reading: lengths can be anything
            raise McapFormatError(f"{where}: {length} bytes announced, "
                                  f"{max(0, size - offset - 9)} left in the file (truncated?)")
        if op == OP_FOOTER:
            if offset + 9 + length + 8 == size:  # no Data End: the spec's smallest files
                return
            raise McapFormatError(f"{where}: a footer before the end of the file")
        content = stream.read(length)
        offset += 9 + length
        yield op, header, content, where
        if op == OP_DATA_END:
            return


def _short_record(err: struct.error) -> McapFormatError:
    return McapFormatError(f"a record is shorter than its fields ({err})")


def read_batches(stream: BinaryIO, *, validate_crcs: bool = True) -> Iterator[Batch]:
    """The data section of an MCAP file, one Batch per chunk, in file order.

    Holds one chunk at a time. Raises McapFormatError on bad magic, a torn record, a chunk
    whose CRC or size does not match, or a file that ends before its Data End record.
    """
    loose = Batch()  # messages, channels and schemas written outside chunks
    for op, header, content, where in _data_section(stream):
        try:
            if op == OP_CHUNK:
                if loose.messages or loose.channels or loose.schemas:
                    yield loose
                    loose = Batch()
                batch = _chunk_batch(content, where, validate_crcs)
            elif op in (OP_MESSAGE, OP_CHANNEL, OP_SCHEMA):
                _inner_records(header + content, loose, where)
                continue
            else:  # header, message index, metadata, attachment: no messages in them
                continue
        except struct.error as err:
            raise _short_record(err) from None
        yield batch
    if loose.messages or loose.channels or loose.schemas:
        yield loose


def _chunk_batch(content: bytes, where: str, validate_crc: bool) -> Batch:
    batch = Batch()
    _inner_records(_chunk_records(content, where, validate_crc), batch, where)
    return batch


def _chunk_records(content: bytes, where: str, validate_crc: bool) -> bytes:
    """The decompressed records of a chunk record's content, its size and CRC checked."""
    if len(content) < _CHUNK_FIXED.size + 4:
        raise McapFormatError(f"{where}: the chunk record is too short")
    _start, _end, size, crc = _CHUNK_FIXED.unpack_from(content, 0)
    compression, pos = _read_string(content, _CHUNK_FIXED.size, where)
    (packed_size,) = _U64.unpack_from(content, pos)
    packed = content[pos + 8:pos + 8 + packed_size]
    if len(packed) != packed_size:
        raise McapFormatError(f"{where}: the chunk's records run past it")
    records = _decompress(compression, packed, size, where)
    if len(records) != size:
        raise McapFormatError(f"{where}: the chunk holds {len(records)} bytes, its header "
                              f"says {size}")
    if validate_crc and crc and zlib.crc32(records) != crc:
        raise McapFormatError(f"{where}: the chunk's CRC does not match its records")
    return records


@dataclass(frozen=True)
class ChunkSpan:
    """A chunk index entry: where the chunk record starts and the log times it covers."""

    offset: int
    start_time: int
    end_time: int


@dataclass(frozen=True)
class Summary:
    """What a file's summary section says: its statistics, channels and chunk index."""

    statistics: Statistics | None
    channels: dict[int, Channel]
    chunks: list[ChunkSpan]


def read_statistics(stream: BinaryIO) -> Statistics | None:
    """The Statistics record of the summary, found through the footer; None when the file
    has no summary or no statistics. Raises McapFormatError when the end of the file is not
    a footer and magic (a torn or truncated file) or the summary's CRC does not match."""
    summary = read_summary(stream)
    return None if summary is None else summary.statistics


def read_summary(stream: BinaryIO) -> Summary | None:
    """The summary section, found through the footer; None when the file has none. Raises
    McapFormatError as ``read_statistics`` does."""
    try:
        return _read_summary(stream)
    except struct.error as err:
        raise _short_record(err) from None


def _read_summary(stream: BinaryIO) -> Summary | None:
    stream.seek(0, 2)
    size = stream.tell()
    if size < 8 + _FOOTER_SIZE + 8:
        raise McapFormatError(f"the file is {size} bytes, too short to end in a footer")
    stream.seek(size - _FOOTER_SIZE - 8)
    tail = stream.read(_FOOTER_SIZE + 8)
    if tail[-8:] != MAGIC:
        raise McapFormatError("the file does not end in the MCAP magic (truncated?)")
    op, length, summary_start, summary_offset_start, crc = _FOOTER.unpack_from(tail, 0)
    if op != OP_FOOTER or length != 20:
        raise McapFormatError("the file does not end in a footer record (truncated?)")
    if summary_start == 0:
        return None
    footer_at = size - _FOOTER_SIZE - 8
    if not 8 <= summary_start <= footer_at:
        raise McapFormatError(f"the footer points at a summary at offset {summary_start}, "
                              "outside the file")
    stream.seek(summary_start)
    summary = stream.read(footer_at - summary_start)
    if crc and zlib.crc32(tail[:-12], zlib.crc32(summary)) != crc:
        raise McapFormatError("the summary's CRC does not match")
    end = (summary_offset_start or footer_at) - summary_start
    statistics: Statistics | None = None
    channels: dict[int, Channel] = {}
    chunks: list[ChunkSpan] = []
    pos = 0
    while pos < end:
        op, length = _RECORD.unpack_from(summary, pos)
        content = summary[pos + 9:pos + 9 + length]
        if len(content) != length:
            raise McapFormatError(f"summary record at offset {summary_start + pos} runs past "
                                  "the summary")
        if op == OP_STATISTICS:
            messages, _schemas, n_channels, _att, _meta, n_chunks = struct.unpack_from(
                "<QHIIII", content, 0)
            counts: dict[int, int] = {}
            (n,) = _U32.unpack_from(content, 42)
            for i in range(n // 10):
                channel_id, count = struct.unpack_from("<HQ", content, 46 + 10 * i)
                counts[channel_id] = count
            statistics = Statistics(messages, n_channels, n_chunks, counts)
        elif op == OP_CHANNEL:
            channel = _parse_channel(content, f"summary record at offset {summary_start + pos}")
            channels[channel.id] = channel
        elif op == OP_CHUNK_INDEX:
            start_time, end_time, offset = struct.unpack_from("<QQQ", content, 0)
            chunks.append(ChunkSpan(offset, start_time, end_time))
        pos += 9 + length
    return Summary(statistics, channels, chunks)


def read_chunk(stream: BinaryIO, offset: int, *, validate_crcs: bool = True) -> Batch:
    """The messages of the chunk record at ``offset`` (from a ChunkSpan), as a Batch."""
    where = f"record at offset {offset}"
    size = stream.seek(0, 2)
    stream.seek(offset)
    header = stream.read(9)
    if len(header) < 9:
        raise McapFormatError(f"{where}: the chunk index points past the end of the file")
    op, length = _RECORD.unpack(header)
    if op != OP_CHUNK:
        raise McapFormatError(f"{where}: the chunk index points at a record of opcode "
                              f"{op:#04x}, not a chunk")
    if length > size - offset - 9:
        raise McapFormatError(f"{where}: {length} bytes announced, "
                              f"{max(0, size - offset - 9)} left in the file (truncated?)")
    try:
        return _chunk_batch(stream.read(length), where, validate_crcs)
    except struct.error as err:
        raise _short_record(err) from None


def _count_messages(records: bytes, where: str) -> int:
    """Message records among a chunk's records, by their headers alone."""
    pos, count, size = 0, 0, len(records)
    while pos < size:
        if pos + 9 > size:
            raise McapFormatError(f"{where}: a record header is cut off at offset {pos}")
        op, length = _RECORD.unpack_from(records, pos)
        count += op == OP_MESSAGE
        pos += 9 + length
    if pos != size:
        raise McapFormatError(f"{where}: the last record runs past the chunk")
    return count


def count_checked_messages(stream: BinaryIO) -> int:
    """The number of messages in an MCAP file, every byte of its data section checked.

    The data section's CRC (in its Data End record) and every chunk's CRC are checked, and
    messages are counted through the message index records after each chunk (plus any
    message written outside a chunk), so no message is parsed; a chunk without message
    indexes (other writers may omit them) is counted by its record headers. Raises
    McapFormatError when a CRC does not match or the data section is torn.
    """
    crc, count = zlib.crc32(MAGIC), 0
    unindexed: tuple[bytes, str] | None = None  # the last chunk, until its indexes show
    try:
        for op, header, content, where in _data_section(stream):
            if op != OP_MESSAGE_INDEX and unindexed is not None:
                count += _count_messages(*unindexed)
                unindexed = None
            if op == OP_DATA_END:
                (expected,) = _U32.unpack_from(content, 0)
                if expected and expected != crc:
                    raise McapFormatError(f"{where}: the data section's CRC does not match")
                break
            crc = zlib.crc32(content, zlib.crc32(header, crc))
            if op == OP_CHUNK:
                unindexed = (_chunk_records(content, where, validate_crc=True), where)
            elif op == OP_MESSAGE_INDEX:
                unindexed = None
                (n,) = _U32.unpack_from(content, 2)
                count += n // 16  # (log_time, offset) pairs
            elif op == OP_MESSAGE:
                count += 1
    except struct.error as err:
        raise _short_record(err) from None
    if unindexed is not None:
        count += _count_messages(*unindexed)
    return count
