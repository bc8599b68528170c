"""What a consumer saw on a link, as recorded, and a message withheld for failing to decode."""

from __future__ import annotations

import math
from dataclasses import dataclass

import orjson

from cosim import messages
from cosim.services.runtime.participant import InputSample

INPUT_RECORD_NAMES = ("source_step", "age", "rejected")


def input_channel(consumer: str, port: str) -> str:
    """Recording channel of what a consumer saw on an input: "controller.in.state"."""
    return f"{consumer}.in.{port}"


def input_record(sample: InputSample) -> messages.NamedVector:
    """What the consumer saw at a step: the producer step, its age (NaN before anything
    was visible) and whether it was rejected (1) — latency made visible in the recording."""
    age = math.nan if sample.age is None else float(sample.age)
    return messages.NamedVector(INPUT_RECORD_NAMES, messages.array(
        [float(sample.source_step), age, 0.0 if sample.rejected is None else 1.0]))


# input_record's JSON up to its values: taken from the JSON writer itself, so the two
# cannot drift apart ('{"names":[...],"values":').
_PROBE_JSON = messages.to_json_bytes(
    messages.NamedVector(INPUT_RECORD_NAMES, messages.array([0.0, 0.0, 0.0])), 0)
_JSON_HEAD = _PROBE_JSON[:_PROBE_JSON.index(b'"values":') + len(b'"values":')]


def input_record_json(sample: InputSample, k: int) -> bytes:
    """``messages.to_json_bytes(input_record(sample), k)``, the same bytes, without building
    the NamedVector: the in-process recorder writes one per input per step."""
    age = math.nan if sample.age is None else float(sample.age)
    values = orjson.dumps([float(sample.source_step), age,
                           0.0 if sample.rejected is None else 1.0])
    return b'%s%s,"k":%d}' % (_JSON_HEAD, values, k)


@dataclass(frozen=True, slots=True)
class Rejected:
    """A message that arrived for a step but failed decoding; its reason, never its content."""

    reason: str
