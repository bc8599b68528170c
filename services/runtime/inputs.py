"""A consumer's side of one link: which producer step it sees, and the InputSample it gets."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import messages
from services.runtime.links import LinkFates, VisibleStep
from services.runtime.participant import InputSample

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


@dataclass(frozen=True, slots=True)
class Rejected:
    """A message that arrived for a step but failed decoding; its reason, never its content."""

    reason: str


class InputPort:
    """One input of a participant, fed by one link, with its fates and zero-order hold."""

    __slots__ = ("port", "link", "visible", "producer_period", "_initial", "age_sum", "age_max",
                 "samples", "rejected", "channel", "_last_rejected")

    def __init__(self, link, seed: int, producer_period: int, channel: str | None = None) -> None:
        self.port = link.dst_port
        self.channel = channel
        self._last_rejected = -1
        self.link = link
        self.producer_period = producer_period
        self.visible = VisibleStep(
            LinkFates(seed, link.name, link.delay_steps, link.jitter, link.drop, producer_period)
        )
        self._initial = InputSample(link.initial, -1, None, None)
        self.age_sum = 0
        self.age_max = 0
        self.samples = 0
        self.rejected = 0

    def sample(self, k: int, j: int, entry: Any) -> InputSample:
        """The sample at consumer step k given the newest visible step j and its entry."""
        if j < 0:
            return self._initial
        age = k - j
        self.samples += 1
        self.age_sum += age
        if age > self.age_max:
            self.age_max = age
        if type(entry) is Rejected:
            if j != self._last_rejected:  # a held rejected message counts once
                self._last_rejected = j
                self.rejected += 1
            return InputSample(None, j, age, entry.reason)
        return InputSample(entry, j, age, None)

    def stats(self) -> dict[str, float]:
        mean = self.age_sum / self.samples if self.samples else 0.0
        return {
            f"input.{self.port}.age_mean": mean,
            f"input.{self.port}.age_max": float(self.age_max),
            f"input.{self.port}.rejected": float(self.rejected),
        }
