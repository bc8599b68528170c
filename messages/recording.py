"""Run recordings: every port as JSON messages in an MCAP file (Foxglove), and a numpy loader.

Each channel is named after the port ("plant.state"); a message is the port's value with
its producer step ``k`` added, logged at simulated time k·dt (nanoseconds), sequence k.
JSON floats are written with the shortest text that reads back to the same float64, so
finite values survive bit-exactly; non-finite values are written as null (JSON has no NaN)
and read back as NaN.
"""

from __future__ import annotations

import json
import logging
from collections.abc import Callable, Iterable, Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import msgpack
import numpy as np
import orjson

from cosim import messages
from cosim.messages.errors import AuthorError
from cosim.messages.mcapfile import (
    CHUNK_SIZE,
    McapFormatError,
    McapWriter,
    read_batches,
    read_chunk,
    read_summary,
)

log = logging.getLogger("cosim.recording")

SPILL_NAME = "recording.spill"


class RecordSpill:
    """Raw record batches appended to ``recording.spill`` as they arrive during a run.

    The MCAP file is written once the run is over; until then this append-only file of
    msgpack [channel, step, message bytes] triples is what survives if the orchestrator
    itself is killed. ``recover_spill`` turns it into recording.mcap.
    """

    def __init__(self, path: Path) -> None:
        self.path = Path(path)
        self._file = open(self.path, "ab")  # noqa: SIM115 - closed in close()
        self._pack = msgpack.Packer(use_bin_type=True).pack
        self.size = self._file.tell()  # bytes on disk, through the last complete batch

    def extend(self, records) -> None:
        write = self._file.write
        pack = self._pack
        for channel, k, data in records:
            write(pack((channel, k, data)))
        self._file.flush()
        self.size = self._file.tell()

    def close(self) -> None:
        if not self._file.closed:
            self._file.close()

    def remove(self) -> None:
        self.close()
        self.path.unlink(missing_ok=True)


def read_spill(path: Path, start: int = 0):
    """The (channel, step, bytes) records of a spill file from byte ``start`` (a size the
    spill had after a batch); a torn last record is ignored."""
    with open(path, "rb") as stream:
        stream.seek(start)
        unpacker = msgpack.Unpacker(stream, raw=False, use_list=False)
        try:
            for item in unpacker:
                if isinstance(item, tuple) and len(item) == 3:
                    yield item
        except (msgpack.ExtraData, msgpack.FormatError, ValueError) as err:
            log.warning("%s ends in a damaged record (%s); kept what came before", path, err)


def recover_spill(run_dir: Path, dt: float | None = None) -> Path:
    """Write recording.mcap from the spill left by a run whose orchestrator died.

    ``dt`` defaults to the one in the folder's experiment.resolved.toml.
    """
    run_dir = Path(run_dir)
    spill = run_dir / SPILL_NAME
    if dt is None:
        dt = _resolved_dt(run_dir)
    writer = RecordingWriter(run_dir / "recording.mcap", dt, {"recovered_from": SPILL_NAME})
    decoder = RecordDecoder()
    try:
        writer.add_many(decoder(read_spill(spill)))
    finally:
        writer.close()
    if decoder.malformed:
        log.warning("%d malformed records left out of the recovered recording",
                    decoder.malformed)
    return run_dir / "recording.mcap"


class RecordDecoder:
    """Turns raw (channel, step, bytes) records into (channel, step, body), leaving out and
    counting in ``malformed`` each whose bytes do not decode."""

    def __init__(self) -> None:
        self.malformed = 0

    def __call__(self, records: Iterable[tuple[str, int, bytes]]
                 ) -> Iterator[tuple[str, int, Any]]:
        decode, failed = messages.decode, messages.DecodeError
        for channel, k, data in records:
            try:
                body = decode(data).body
            except failed:
                self.malformed += 1
                continue
            yield channel, k, body


# Uncompressed bytes per chunk of a recording (tests make it small to get many chunks).
CHUNK_BYTES = CHUNK_SIZE
# A real-time run that writes its recording while it steps (in one process) compresses a
# chunk within a step's slack: a 1 MiB chunk took 7-9 ms, five steps at 1 kHz.
REALTIME_CHUNK_BYTES = 1 << 16


class RecordingWriter:
    """Writes messages to recording.mcap as they come; ``close`` leaves a complete file."""

    def __init__(self, path: Path, dt: float, metadata: Mapping[str, str] | None = None,
                 chunk_bytes: int | None = None) -> None:
        self.path = Path(path)
        self.dt = dt
        # Written under a temporary name: recording.mcap exists only once it is complete.
        self._partial = self.path.with_name(self.path.name + ".part")
        self._file = open(self._partial, "wb")  # noqa: SIM115 - closed in close()
        self._writer = McapWriter(self._file, library="cosim",
                                  chunk_size=CHUNK_BYTES if chunk_bytes is None else chunk_bytes)
        if metadata:
            self._writer.add_metadata("cosim", {str(k): str(v) for k, v in metadata.items()})
        self._channels: dict[str, int] = {}
        self._schemas: dict[type, int] = {}
        self.count = 0
        self._closed = False

    def _channel(self, channel: str, body_type: type) -> int:
        schema = self._schemas.get(body_type)
        if schema is None:
            data = messages.json_schema(body_type)
            data.setdefault("properties", {})["k"] = {"type": "integer"}
            schema = self._writer.register_schema(
                name=f"cosim.{body_type.__name__}", encoding="jsonschema",
                data=json.dumps(data).encode(),
            )
            self._schemas[body_type] = schema
        cid = self._writer.register_channel(
            topic=channel, message_encoding="json", schema_id=schema,
            metadata={"type": body_type.__name__},
        )
        self._channels[channel] = cid
        return cid

    def add(self, channel: str, k: int, body: Any) -> None:
        self.add_many(((channel, k, body),))

    def add_many(self, items: Iterable[tuple[str, int, Any]]) -> None:
        self._add(items, messages.to_json_bytes, None)

    def add_json_many(self, body_type: type, items: Iterable[tuple[str, int, bytes]]) -> None:
        """Records already in their JSON form (``to_json_bytes`` of a ``body_type``)."""
        self._add(items, None, body_type)

    def _add(self, items: Iterable[tuple[str, int, Any]],
             to_json: Callable[[Any, int], bytes] | None, body_type: type | None) -> None:
        # the one loop every record of a run goes through: bodies turned into JSON here
        # (``to_json``), or JSON already (``body_type`` names the channel's schema)
        channels, dt, add_message, count = self._channels, self.dt, self._writer.add_message, 0
        try:
            for channel, k, body in items:
                cid = channels.get(channel)
                if cid is None:
                    cid = self._channel(channel, body_type or type(body))
                add_message(cid, round(k * dt * 1e9), body if to_json is None
                            else to_json(body, k), None, k & 0xFFFFFFFF)
                count += 1
        finally:
            self.count += count

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        self._writer.finish()
        self._file.close()
        self._partial.replace(self.path)


@dataclass
class Channel:
    """One recorded port as arrays: ``k`` (steps) and one array per field (rows = messages).

    A NamedVector channel is also a table: ``columns`` holds one 1-D array per name
    (``values[:, i]`` under ``names[i]``), and ``channel["age"]`` reads a column by name.
    A field of the message (``names``, ``values``) wins over a column of the same name.
    """

    name: str
    type: str
    k: np.ndarray
    fields: dict[str, Any]
    columns: dict[str, np.ndarray] = field(default_factory=dict)

    def __getitem__(self, key: str) -> Any:
        if key in self.fields:
            return self.fields[key]
        if key in self.columns:
            return self.columns[key]
        known = [*self.fields, *self.columns]
        raise KeyError(f"{self.name} has no field or column {key!r}; it has "
                       f"{', '.join(known) or '(nothing)'}")

    def __contains__(self, key: object) -> bool:
        return key in self.fields or key in self.columns

    def __len__(self) -> int:
        return len(self.k)


def _named_columns(fields: Mapping[str, Any]) -> dict[str, np.ndarray]:
    """The columns of a NamedVector channel whose names are the same in every message."""
    names, values = fields.get("names"), fields.get("values")
    if not isinstance(names, list) or not isinstance(values, np.ndarray) or values.ndim != 2:
        return {}
    first = names[0]
    if any(row != first for row in names) or len(first) != values.shape[1]:
        return {}  # names change along the run: no single table to offer
    return {name: values[:, i] for i, name in enumerate(first)}


def _resolved_dt(run_dir: Path) -> float:
    import tomllib

    try:
        resolved = tomllib.loads((run_dir / "experiment.resolved.toml").read_text())
        return float(resolved.get("dt", 1e-3))
    except (OSError, tomllib.TOMLDecodeError, TypeError, ValueError):
        return 1e-3


def _json_rows(data: list[bytes], path: Path) -> list[dict[str, Any]]:
    """The JSON messages ``data`` as dicts, decoded in one call."""
    try:
        rows = orjson.loads(b"[" + b",".join(data) + b"]")
    except orjson.JSONDecodeError:
        for item in data:  # name the first message that is not JSON
            try:
                orjson.loads(item)
            except orjson.JSONDecodeError as err:
                raise McapFormatError(f"{path}: a message is not JSON ({err}): "
                                      f"{bytes(item[:60])!r}") from None
        raise
    for row in rows:
        if type(row) is not dict or "k" not in row:
            raise McapFormatError(f"{path}: a message is not a JSON object with a step k: "
                                  f"{str(row)[:60]}")
    return rows


def _column(values: list[Any]) -> Any:
    first = values[0]
    if isinstance(first, list) and (not first or not isinstance(first[0], str)):
        try:
            # numpy reads null (None) as NaN in a float64 array
            return np.array(values, dtype=np.float64)
        except (ValueError, TypeError):  # rows of different widths: keep them as rows
            return [[np.nan if x is None else x for x in row] for row in values]
    if isinstance(first, (int, float)) and not isinstance(first, bool):
        return np.array(values)
    # Names and modes repeat row after row: one object for a run of equal rows, so a long
    # recording costs a pointer per row for them, not a fresh list of strings.
    shared, previous = [], object()
    for value in values:
        if value != previous:
            previous = value
        shared.append(previous)
    return shared


class RecordingNotBuilt(AuthorError, FileNotFoundError):
    """A run folder holds only the spill of a run whose orchestrator died: recover it first."""


def _recording_file(path: str | Path) -> Path:
    """recording.mcap of a run folder (or the file itself); RecordingNotBuilt for a folder
    that holds only the spill."""
    path = Path(path)
    if path.is_dir():
        if not (path / "recording.mcap").exists() and (path / SPILL_NAME).exists():
            raise RecordingNotBuilt(
                f"{path} has no recording.mcap, only {SPILL_NAME} (its run ended before "
                f"writing the recording: was the orchestrator killed?); `cosim recover {path}` "
                "rebuilds the recording from it")
        path = path / "recording.mcap"
    return path


def load_recording(path: str | Path) -> dict[str, Channel]:
    """Every channel of a recording (a run folder or its recording.mcap) as numpy arrays.

    Reading never writes: a folder whose orchestrator died before writing recording.mcap
    holds only recording.spill, and RecordingNotBuilt says to run ``cosim recover``.
    """
    path = _recording_file(path)
    builders: dict[str, _ChannelBuilder] = {}
    by_id: dict[int, _ChannelBuilder] = {}
    with open(path, "rb") as stream:
        # Chunk by chunk in file order: one chunk is held at a time, each channel's messages
        # of it decoded in one call; the stable sort by step at the end gives what reading
        # in log-time order did.
        for batch in read_batches(stream):
            for record in batch.channels:
                if record.id in by_id:
                    continue
                builder = builders.get(record.topic)
                if builder is None:
                    builder = builders[record.topic] = _ChannelBuilder(
                        record.metadata.get("type", ""))
                by_id[record.id] = builder
            for channel_id, data in batch.messages.items():
                builder = by_id.get(channel_id)
                if builder is None:
                    raise McapFormatError(f"{path}: messages on channel {channel_id}, which "
                                          "no channel record defines")
                builder.add_rows(_json_rows(data, path))
    out: dict[str, Channel] = {}
    for topic, builder in builders.items():
        k, fields = builder.result()
        columns = _named_columns(fields) if builder.type == "NamedVector" else {}
        out[topic] = Channel(topic, builder.type, k, fields, columns)
    return out


# Rows are turned into arrays this many at a time while reading, so a long recording costs
# about what its arrays do, not a Python dict per message (~1.4 KB each: 500 MB to summarise
# a 60,000-step quickstart).
_CHUNK_ROWS = 4096


class _ChannelBuilder:
    """One channel's rows, converted to columns chunk by chunk, sorted by step at the end."""

    def __init__(self, message_type: str) -> None:
        self.type = message_type
        self.names: list[str] | None = None
        self.steps: list[np.ndarray] = []
        self.pending_steps: list[int] = []
        self.pending: dict[str, list[Any]] = {}
        self.chunks: dict[str, list[Any]] = {}

    def add_rows(self, rows: list[dict[str, Any]]) -> None:
        if not rows:
            return
        if self.names is None:
            self.names = [key for key in rows[0] if key != "k"]
            self.pending = {name: [] for name in self.names}
            self.chunks = {name: [] for name in self.names}
        self.pending_steps += [row["k"] for row in rows]
        for name in self.names:
            self.pending[name] += [row[name] for row in rows]
        if len(self.pending_steps) >= _CHUNK_ROWS:
            self._flush()

    def _flush(self) -> None:
        if self.pending_steps:
            self.steps.append(np.array(self.pending_steps, dtype=np.int64))
            self.pending_steps = []
        for name, values in self.pending.items():
            if values:
                self.chunks[name].append(_column(values))
                self.pending[name] = []

    def raw(self) -> tuple[np.ndarray, dict[str, Any]]:
        """(k, fields) in the order the rows came."""
        self._flush()
        k = np.concatenate(self.steps) if self.steps else np.zeros(0, dtype=np.int64)
        return k, {name: _joined(self.chunks.pop(name)) for name in list(self.chunks)}

    def result(self) -> tuple[np.ndarray, dict[str, Any]]:
        return _in_step_order(*self.raw())


def _in_step_order(k: np.ndarray, fields: dict[str, Any]) -> tuple[np.ndarray, dict[str, Any]]:
    """(k, fields) sorted by step, stably, as the sort of rows by step it replaces: equal
    steps keep their order; rows already in step order (the usual case) are not copied."""
    if bool(np.all(k[1:] >= k[:-1])):
        return k, fields
    order = np.argsort(k, kind="stable")
    return k[order], {name: _reorder(column, order) for name, column in fields.items()}


def _joined(chunks: list[Any]) -> Any:
    if all(isinstance(c, np.ndarray) for c in chunks):
        try:
            return np.concatenate(chunks)
        except ValueError:  # rows of another width in another chunk: keep them as rows
            pass
    return [row for chunk in chunks
            for row in (chunk.tolist() if isinstance(chunk, np.ndarray) else chunk)]


def _reorder(column: Any, order: np.ndarray) -> Any:
    if isinstance(column, np.ndarray):
        return column[order]
    return [column[i] for i in order]


# Records per window of ``read_windows``: a few MB of arrays whatever the run's length.
WINDOW_RECORDS = 1 << 15


@dataclass
class _Piece:
    """One chunk's rows of one channel, in step order, with their log times and the chunk's
    offset (file order, which equal steps keep)."""

    log_time: np.ndarray
    k: np.ndarray
    fields: dict[str, Any]
    offset: int


def read_windows(path: str | Path, *, window_records: int = WINDOW_RECORDS
                 ) -> Iterator[dict[str, Channel]]:
    """The recording as consecutive windows of steps, each a dict of Channels as
    ``load_recording`` gives for the whole (only the channels with rows in the window).

    The windows do not overlap in steps and each channel's rows are in step order, so the
    windows joined are ``load_recording``'s channels, while about ``window_records`` records
    are held at a time. Chunks are read in the order of their first log time (the chunk
    index); a window is handed out once no chunk still to read starts before its end.
    A file without a summary (another writer's) is handed out whole, as one window.
    """
    path = _recording_file(path)
    with open(path, "rb") as stream:
        summary = read_summary(stream)
        if summary is None or not summary.chunks or not summary.channels:
            yield load_recording(path)
            return
        spans = sorted(summary.chunks, key=lambda span: (span.start_time, span.offset))
        pending: dict[int, list[_Piece]] = {}
        held = read = 0
        for i, span in enumerate(spans):
            batch = read_chunk(stream, span.offset)
            for channel_id, data in batch.messages.items():
                channel = summary.channels.get(channel_id)
                if channel is None:
                    raise McapFormatError(f"{path}: messages on channel {channel_id}, which "
                                          "the summary does not define")
                builder = _ChannelBuilder(channel.metadata.get("type", ""))
                builder.add_rows(_json_rows(data, path))
                k, fields = builder.raw()
                log_time = np.array(batch.log_times[channel_id], dtype=np.uint64)
                if not bool(np.all(k[1:] >= k[:-1])):
                    order = np.argsort(k, kind="stable")
                    k, log_time = k[order], log_time[order]
                    fields = {name: _reorder(column, order) for name, column in fields.items()}
                if not bool(np.all(log_time[1:] >= log_time[:-1])):
                    raise McapFormatError(
                        f"{path}: on {channel.topic} the log times do not grow with the step k "
                        "(not written by cosim?); load_recording reads such a file whole")
                pending.setdefault(channel_id, []).append(
                    _Piece(log_time, k, fields, span.offset))
                held += len(data)
                read += len(data)
            last = i + 1 == len(spans)
            if held >= window_records or last:
                # every record logged before the next chunk's first log time has been read
                bound = None if last else spans[i + 1].start_time
                window, held = _window(summary.channels, pending, bound)
                if window:
                    yield window
        counted = summary.statistics.message_count if summary.statistics else read
        if counted != read:
            raise McapFormatError(f"{path}: the chunks hold {read} messages, the statistics "
                                  f"count {counted} (messages outside chunks?)")


def _window(channels: Mapping[int, Any], pending: dict[int, list[_Piece]], bound: int | None
            ) -> tuple[dict[str, Channel], int]:
    """The pending rows logged before ``bound`` (all with None) as Channels; the rest stay
    pending. Returns (window, records still pending)."""
    out: dict[str, Channel] = {}
    left = 0
    for channel_id, pieces in list(pending.items()):
        taken: list[_Piece] = []
        kept: list[_Piece] = []
        for piece in pieces:
            if bound is None or piece.log_time[-1] < bound:
                taken.append(piece)
                continue
            before = piece.log_time < bound
            if not before.any():
                kept.append(piece)
                continue
            taken.append(_rows_where(piece, before))
            kept.append(_rows_where(piece, ~before))
        if kept:
            pending[channel_id] = kept
            left += sum(len(piece.k) for piece in kept)
        else:
            del pending[channel_id]
        if not taken:
            continue
        taken.sort(key=lambda piece: piece.offset)  # file order: equal steps keep it
        k = np.concatenate([piece.k for piece in taken])
        names = list(taken[0].fields)
        k, fields = _in_step_order(k, {name: _joined([piece.fields[name] for piece in taken])
                                       for name in names})
        record = channels[channel_id]
        message_type = record.metadata.get("type", "")
        columns = _named_columns(fields) if message_type == "NamedVector" else {}
        out[record.topic] = Channel(record.topic, message_type, k, fields, columns)
    return out, left


def _masked(fields: Mapping[str, Any], mask: np.ndarray) -> dict[str, Any]:
    """Each field's rows where ``mask`` is true (arrays indexed, lists of rows filtered)."""
    return {name: (column[mask] if isinstance(column, np.ndarray)
                   else [row for row, keep in zip(column, mask, strict=True) if keep])
            for name, column in fields.items()}


def channel_rows(channel: Channel, mask: np.ndarray) -> Channel:
    """The rows of ``channel`` where ``mask`` is true, as a Channel of their own."""
    fields = _masked(channel.fields, mask)
    columns = _named_columns(fields) if channel.type == "NamedVector" else {}
    return Channel(channel.name, channel.type, channel.k[mask], fields, columns)


def joined_channels(parts: list[Channel]) -> Channel:
    """Consecutive pieces of one channel (windows of ``read_windows``, in order) as one."""
    first = parts[0]
    fields = {name: _joined([part.fields[name] for part in parts]) for name in first.fields}
    columns = _named_columns(fields) if first.type == "NamedVector" else {}
    return Channel(first.name, first.type, np.concatenate([part.k for part in parts]),
                   fields, columns)


def recorded_rows(path: str | Path) -> int:
    """The most messages any one channel of a recording holds (from its statistics; 0 when
    the file has none)."""
    with open(_recording_file(path), "rb") as stream:
        summary = read_summary(stream)
    if summary is None or summary.statistics is None:
        return 0
    return max(summary.statistics.channel_message_counts.values(), default=0)


def _rows_where(piece: _Piece, mask: np.ndarray) -> _Piece:
    return _Piece(piece.log_time[mask], piece.k[mask], _masked(piece.fields, mask),
                  piece.offset)
