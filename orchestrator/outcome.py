"""What a run produced besides its recording: status, who failed, timing per participant."""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any


@dataclass
class ParticipantTiming:
    """Wall-clock cost of one participant, accumulated over its steps."""

    steps: int = 0
    compute_s: float = 0.0
    compute_max_s: float = 0.0
    wait_s: float = 0.0

    def add(self, compute: float, wait: float = 0.0) -> None:
        self.steps += 1
        self.compute_s += compute
        self.wait_s += wait
        if compute > self.compute_max_s:
            self.compute_max_s = compute

    def as_dict(self) -> dict[str, float]:
        mean = self.compute_s / self.steps if self.steps else 0.0
        return {
            "steps_executed": self.steps,
            "compute_total_s": self.compute_s,
            "compute_mean_us": mean * 1e6,
            "compute_max_us": self.compute_max_s * 1e6,
            "wait_total_s": self.wait_s,
        }


@dataclass
class RunOutcome:
    """How a run ended. ``last_completed`` is the last step every participant completed."""

    status: str = "running"  # completed | aborted | interrupted
    reason: str = ""
    failed_participant: str = ""
    last_completed: int = -1
    started_at: float = field(default_factory=time.time)
    stepping_started_at: float = 0.0
    stepping_finished_at: float = 0.0  # last step done (before shutdown and writing files)
    finished_at: float = 0.0
    aborted_at: float = 0.0
    participants: dict[str, dict[str, Any]] = field(default_factory=dict)
    realtime: dict[str, Any] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)

    def abort(self, reason: str, participant: str = "", status: str = "aborted") -> None:
        if self.status != "running":
            return
        self.status = status
        self.reason = reason
        self.failed_participant = participant
        self.aborted_at = time.time()
        if self.stepping_started_at and not self.stepping_finished_at:
            self.stepping_finished_at = self.aborted_at

    @property
    def ok(self) -> bool:
        return self.status == "completed"
