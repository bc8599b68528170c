"""A consumer's side of one link: which producer step it sees, and the InputSample it gets."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from services.runtime.links import LinkFates, VisibleStep
from services.runtime.participant import InputSample


@dataclass(frozen=True, slots=True)
class Rejected:
    """A message that arrived for a step but failed decoding; its reason, never its content."""

    reason: str


class InputPort:
    """One input of a participant, fed by one link, with its fates and zero-order hold."""

    __slots__ = ("port", "link", "visible", "producer_period", "_initial", "age_sum", "age_max",
                 "samples", "rejected")

    def __init__(self, link, seed: int, producer_period: int) -> None:
        self.port = link.dst_port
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
