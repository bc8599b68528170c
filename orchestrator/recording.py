"""Run recordings: every port as JSON messages in an MCAP file (Foxglove), and a numpy loader.

Each channel is named after the port ("plant.state"); a message is the port's value with
its producer step ``k`` added, logged at simulated time k·dt (nanoseconds), sequence k.
JSON floats are written with Python's shortest round-trip repr, so finite float64 values
survive bit-exactly; non-finite values are written as null (JSON has no NaN) and read
back as NaN.
"""

from __future__ import annotations

import json
import logging
import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import msgpack
import numpy as np
from mcap.reader import make_reader
from mcap.writer import CompressionType, Writer

import messages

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

    def extend(self, records) -> None:
        write = self._file.write
        pack = self._pack
        for channel, k, data in records:
            write(pack((channel, k, data)))
        self._file.flush()

    def close(self) -> None:
        if not self._file.closed:
            self._file.close()

    def remove(self) -> None:
        self.close()
        self.path.unlink(missing_ok=True)


def read_spill(path: Path):
    """The (channel, step, bytes) records of a spill file; a torn last record is ignored."""
    with open(path, "rb") as stream:
        unpacker = msgpack.Unpacker(stream, raw=False, use_list=False)
        try:
            for item in unpacker:
                if isinstance(item, tuple) and len(item) == 3:
                    yield item
        except (msgpack.ExtraData, msgpack.FormatError, ValueError) as err:
            log.warning("%s ends in a damaged record (%s); kept what came before", path, err)


def recover_spill(run_dir: Path, dt: float) -> Path:
    """Write recording.mcap from the spill left by a run whose orchestrator died."""
    run_dir = Path(run_dir)
    spill = run_dir / SPILL_NAME
    writer = RecordingWriter(run_dir / "recording.mcap", dt, {"recovered_from": SPILL_NAME})
    bad = 0
    try:
        for channel, k, data in read_spill(spill):
            try:
                writer.add(channel, k, messages.decode(data).body)
            except messages.DecodeError:
                bad += 1
    finally:
        writer.close()
    if bad:
        log.warning("%d malformed records left out of the recovered recording", bad)
    return run_dir / "recording.mcap"


def _finite_or_none(value: Any) -> Any:
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, list):
        return [_finite_or_none(v) for v in value]
    if isinstance(value, dict):
        return {k: _finite_or_none(v) for k, v in value.items()}
    return value


def _json_bytes(k: int, body: Any) -> bytes:
    obj = messages.to_jsonable(body)
    obj["k"] = k
    try:
        return json.dumps(obj, separators=(",", ":"), allow_nan=False).encode()
    except ValueError:
        return json.dumps(_finite_or_none(obj), separators=(",", ":")).encode()


class RecordingWriter:
    """Writes messages to recording.mcap as they come; ``close`` leaves a complete file."""

    def __init__(self, path: Path, dt: float, metadata: Mapping[str, str] | None = None) -> None:
        self.path = Path(path)
        self.dt = dt
        # Written under a temporary name: recording.mcap exists only once it is complete.
        self._partial = self.path.with_name(self.path.name + ".part")
        self._file = open(self._partial, "wb")  # noqa: SIM115 - closed in close()
        self._writer = Writer(self._file, compression=CompressionType.ZSTD)
        self._writer.start(profile="", library="cosim")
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
        cid = self._channels.get(channel)
        if cid is None:
            cid = self._channel(channel, type(body))
        stamp = round(k * self.dt * 1e9)
        self._writer.add_message(cid, log_time=stamp, data=_json_bytes(k, body),
                                 publish_time=stamp, sequence=k & 0xFFFFFFFF)
        self.count += 1

    def add_many(self, items: Iterable[tuple[str, int, Any]]) -> None:
        for channel, k, body in items:
            self.add(channel, k, body)

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        self._writer.finish()
        self._file.close()
        self._partial.replace(self.path)


@dataclass
class Channel:
    """One recorded port as arrays: ``k`` (steps) and one array per field (rows = messages)."""

    name: str
    type: str
    k: np.ndarray
    fields: dict[str, Any]

    def __getitem__(self, field: str) -> Any:
        return self.fields[field]

    def __len__(self) -> int:
        return len(self.k)


def _resolved_dt(run_dir: Path) -> float:
    import tomllib

    try:
        resolved = tomllib.loads((run_dir / "experiment.resolved.toml").read_text())
        return float(resolved.get("dt", 1e-3))
    except (OSError, tomllib.TOMLDecodeError, TypeError, ValueError):
        return 1e-3


def _column(values: list[Any]) -> Any:
    first = values[0]
    if isinstance(first, list) and (not first or not isinstance(first[0], str)):
        return np.array([[np.nan if x is None else x for x in row] for row in values],
                        dtype=np.float64)
    if isinstance(first, (int, float)) and not isinstance(first, bool):
        return np.array(values)
    return values


def load_recording(path: str | Path) -> dict[str, Channel]:
    """Every channel of a recording (a run folder or its recording.mcap) as numpy arrays."""
    path = Path(path)
    if path.is_dir():
        if not (path / "recording.mcap").exists() and (path / SPILL_NAME).exists():
            # The orchestrator died before writing the MCAP: rebuild it from the spill.
            recover_spill(path, _resolved_dt(path))
        path = path / "recording.mcap"
    rows: dict[str, list[dict[str, Any]]] = {}
    types: dict[str, str] = {}
    with open(path, "rb") as stream:
        reader = make_reader(stream)
        for _schema, channel, message in reader.iter_messages(log_time_order=False):
            rows.setdefault(channel.topic, []).append(json.loads(message.data))
            types[channel.topic] = channel.metadata.get("type", "")
    out: dict[str, Channel] = {}
    for topic, items in rows.items():
        items.sort(key=lambda row: row["k"])
        k = np.array([row["k"] for row in items], dtype=np.int64)
        names = [key for key in items[0] if key != "k"]
        fields = {name: _column([row[name] for row in items]) for name in names}
        out[topic] = Channel(topic, types[topic], k, fields)
    return out
