"""`cosim bench recording`: our MCAP recording against the mcap package, per record.

The same records (a bench arm's step: joint state, a 3-name status vector, a command) go
through our writer and reader (messages/mcapfile.py with orjson) and through the mcap
package's writer and stream reader with the stdlib's JSON, in one invocation, so the
ratios hold whatever the machine's load. Each side runs ``rounds`` times, interleaved;
the best round is reported.
"""

from __future__ import annotations

import io
import json
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from cosim import messages
from cosim.messages.recording import RecordingWriter, load_recording
from cosim.orchestrator.runfolder import verify_recording

MCAP_INSTALL = "install the dev extra in the checkout: pip install -e '.[dev]'"


def _records(count: int) -> list[tuple[str, int, Any]]:
    rng = np.random.default_rng(5)
    out: list[tuple[str, int, Any]] = []
    for k in range(count // 3):
        out += [("plant.state", k, messages.JointState(rng.normal(size=2), rng.normal(size=2),
                                                       rng.normal(size=2), rng.normal(size=3))),
                ("controller.in.state", k, messages.NamedVector(
                    ("source_step", "age", "rejected"), np.array([float(k), 0.0, 0.0]))),
                ("controller.command", k, messages.JointCommand("torque",
                                                                rng.normal(size=2)))]
    return out


def _ours(records: list, folder: Path) -> dict[str, float]:
    path = folder / "ours.mcap"
    start = time.perf_counter()
    writer = RecordingWriter(path, 0.001)
    writer.add_many(records)
    writer.close()
    wrote = time.perf_counter()
    problem = verify_recording(path, len(records))
    verified = time.perf_counter()
    if problem:
        raise RuntimeError(problem)
    load_recording(path)
    loaded = time.perf_counter()
    return {"write": wrote - start, "verify": verified - wrote, "read": loaded - verified,
            "bytes": path.stat().st_size}


def _mcap_package(records: list) -> dict[str, float]:
    """What the recorder did before messages/mcapfile.py: the package's writer and stream
    reader, the stdlib's json."""
    from mcap.records import Message
    from mcap.stream_reader import StreamReader
    from mcap.writer import CompressionType, Writer

    stream = io.BytesIO()
    start = time.perf_counter()
    writer = Writer(stream, compression=CompressionType.ZSTD)
    writer.start(profile="", library="bench")
    schema = writer.register_schema(name="s", encoding="jsonschema", data=b"{}")
    channels: dict[str, int] = {}
    for channel, k, body in records:
        cid = channels.get(channel)
        if cid is None:
            cid = channels[channel] = writer.register_channel(
                topic=channel, message_encoding="json", schema_id=schema)
        obj = messages.to_jsonable(body)
        obj["k"] = k
        stamp = k * 1_000_000
        writer.add_message(cid, log_time=stamp, data=json.dumps(obj, separators=(",", ":"))
                           .encode(), publish_time=stamp, sequence=k)
    writer.finish()
    wrote = time.perf_counter()
    stream.seek(0)
    count = sum(1 for r in StreamReader(stream, validate_crcs=True).records
                if isinstance(r, Message))
    verified = time.perf_counter()
    stream.seek(0)
    rows = [json.loads(r.data) for r in StreamReader(stream).records if isinstance(r, Message)]
    loaded = time.perf_counter()
    if count != len(records) or len(rows) != len(records):
        raise RuntimeError("the mcap package read back another number of messages")
    return {"write": wrote - start, "verify": verified - wrote, "read": loaded - verified,
            "bytes": len(stream.getvalue())}


def bench_recording(count: int = 60_000, rounds: int = 3) -> dict[str, Any]:
    """µs per record to write, verify and read a recording, ours against the mcap package."""
    records = _records(count)
    best: dict[str, dict[str, float]] = {}
    not_measured: dict[str, str] = {}
    with tempfile.TemporaryDirectory(prefix="cosim-bench-rec-") as tmp:
        for _ in range(rounds):
            sides = {"ours": lambda: _ours(records, Path(tmp)),
                     "mcap_package": lambda: _mcap_package(records)}
            for name, measure in sides.items():
                if name in not_measured:
                    continue
                try:
                    figures = measure()
                except ImportError as err:
                    not_measured[name] = f"mcap is not installed ({err}); {MCAP_INSTALL}"
                    continue
                kept = best.setdefault(name, figures)
                for key in ("write", "verify", "read"):
                    kept[key] = min(kept[key], figures[key])
    n = len(records)
    result: dict[str, Any] = {"records": n, "not_measured": not_measured}
    for name, figures in best.items():
        result[name] = {f"{key}_us_per_record": figures[key] / n * 1e6
                        for key in ("write", "verify", "read")}
        result[name]["bytes_per_record"] = figures["bytes"] / n
    if "mcap_package" in best:
        result["speedup"] = {key: best["mcap_package"][key] / best["ours"][key]
                             for key in ("write", "verify", "read")}
    return result


def format_table(result: dict[str, Any]) -> str:
    lines = [f"recording benchmark: {result['records']:,} records "
             "(joint state, status vector, command), µs per record, best of the rounds",
             f"  {'':14s} {'write':>8s} {'verify':>8s} {'read':>8s} {'bytes':>7s}"]
    for name in ("ours", "mcap_package"):
        if name not in result:
            lines.append(f"  {name:14s} not measured: {result['not_measured'].get(name, '')}")
            continue
        row = result[name]
        lines.append(f"  {name:14s} {row['write_us_per_record']:8.2f} "
                     f"{row['verify_us_per_record']:8.2f} {row['read_us_per_record']:8.2f} "
                     f"{row['bytes_per_record']:7.1f}")
    if "speedup" in result:
        s = result["speedup"]
        lines.append(f"  {'speed-up':14s} {s['write']:7.1f}x {s['verify']:7.1f}x "
                     f"{s['read']:7.1f}x")
    return "\n".join(lines)
