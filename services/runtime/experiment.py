"""The experiment as frozen types: what the orchestrator parsed and the runtime runs.

Parsing and validation live in cosim.orchestrator.config; this module holds only the
types, so the runtime and the kinds can take an Experiment without importing the
orchestrator.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from cosim.services.runtime.participant import BuildContext, PortTable


@dataclass(frozen=True, slots=True)
class Jitter:
    """A jitter distribution, parameters already in (fractional) steps."""

    dist: str
    params: tuple[tuple[str, float], ...] = ()
    values: tuple[float, ...] = ()

    def param(self, name: str) -> float:
        return dict(self.params)[name]


@dataclass(frozen=True, slots=True)
class LinkConfig:
    """One link from a producer's output to a consumer's input."""

    name: str
    src: str
    src_port: str
    dst: str
    dst_port: str
    message_type: type
    delay_steps: int
    delay_note: str
    jitter: Jitter | None
    drop: float
    initial: Any

    @property
    def key(self) -> str:
        return f"{self.src}.{self.src_port}"


@dataclass(frozen=True, slots=True)
class Fault:
    """A fault to inject into a participant (for testing how a run fails)."""

    kind: str
    at_step: int
    port: str = ""
    seconds: float = 0.0  # 'busy': how long the step computes


@dataclass(frozen=True, slots=True)
class ParticipantConfig:
    """A configured participant: its kind, its parsed parameters and its declared ports."""

    name: str
    kind: str
    period: int
    params: Any
    ports: PortTable
    fault: Fault | None


@dataclass(frozen=True, slots=True)
class RecordingConfig:
    enabled: bool = True
    ports: tuple[str, ...] = ("*",)
    plot: bool = True

    def records(self, channel: str) -> bool:
        """Whether a channel such as "plant.state" is recorded (patterns: "*", "plant.*")."""
        if not self.enabled:
            return False
        for pattern in self.ports:
            if pattern == "*" or pattern == channel:
                return True
            if pattern.endswith(".*") and channel.startswith(pattern[:-1]):
                return True
        return False


@dataclass(frozen=True, slots=True)
class LinkWindow:
    """A change of one link for the messages produced in steps [first, until).

    Exactly one of: ``outage`` (every such message is lost), ``delay_steps`` (their fixed
    delay instead of the link's), ``drop`` (their drop probability instead of the link's),
    which change the messages' fates; or ``stuck`` (each carries the value of the newest
    message the consumer saw from before the window, with its own step), ``noise_std``
    (Gaussian noise of that std added to its float arrays, only ``noise_fields`` if given),
    which change what the consumer reads (links.SensorWindows).
    """

    first: int
    until: int
    outage: bool = False
    delay_steps: int | None = None
    drop: float | None = None
    stuck: bool = False
    noise_std: float | None = None
    noise_fields: tuple[str, ...] = ()

    @property
    def changes_fate(self) -> bool:
        """Whether the window changes when (or whether) messages arrive, not their values."""
        return not self.stuck and self.noise_std is None


@dataclass(frozen=True, slots=True)
class EventConfig:
    """One scenario event of ``[[events]]``: what changes, and the step it takes effect.

    A participant event sets parameters of one participant before its step ``step`` (the
    first step at or after the event's time at which the participant works); a link event
    changes one link for a window of producer steps.
    """

    index: int
    step: int
    participant: str = ""
    parameters: tuple[tuple[str, Any], ...] = ()
    link: str = ""
    window: LinkWindow | None = None

    @property
    def target(self) -> str:
        return self.participant or f"link {self.link}"

    def describe(self) -> str:
        if self.participant:
            return ", ".join(f"{self.participant}.{k} = {v!r}" for k, v in self.parameters)
        w = self.window
        if w.stuck:
            what = "stuck sensor (the value last seen before the window)"
        elif w.noise_std is not None:
            what = (f"noisy sensor (std {w.noise_std:g} on "
                    f"{', '.join(w.noise_fields) if w.noise_fields else 'every float field'})")
        else:
            what = ("outage" if w.outage else f"delay {w.delay_steps} steps"
                    if w.delay_steps is not None else f"drop {w.drop:g}")
        return f"link {self.link}: {what} for messages of steps {w.first}..{w.until - 1}"


@dataclass(frozen=True)
class Experiment:
    """A whole experiment, validated; ``raw`` is the TOML table it came from (after --set)."""

    name: str
    description: str
    dt: float
    steps: int
    seed: int
    mode: str
    realtime_factor: float
    max_lag: float | None
    step_deadline: float
    startup_timeout: float
    step_compute_limit: float
    grant_window: int
    busy_wait: float
    recording: RecordingConfig
    participants: Mapping[str, ParticipantConfig]
    links: Mapping[str, LinkConfig]
    raw: Mapping[str, Any]
    base_dir: Path
    source: str
    notes: tuple[str, ...] = field(default=())
    events: tuple[EventConfig, ...] = field(default=())
    # valid but probably not meant (a delay rounded to nothing, a delay past the end, ...)
    warnings: tuple[str, ...] = field(default=())
    # [placement]: process name -> the participants one process hosts in a distributed run
    # (links inside a process are calls through the step core, not the bus); a participant
    # in no group has a process of its own, named after it. In-process runs ignore it.
    placement: Mapping[str, tuple[str, ...]] = field(default_factory=dict)

    def processes(self) -> dict[str, tuple[str, ...]]:
        """Every process of a distributed run and the participants it hosts, in the order
        of the participants (a group where its first member comes)."""
        out: dict[str, tuple[str, ...]] = {}
        for name in self.participants:
            process = self.process_of(name)
            if process not in out:
                out[process] = self.placement.get(process, (name,))
        return out

    def process_of(self, name: str) -> str:
        """The process hosting participant ``name``."""
        for process, members in self.placement.items():
            if name in members:
                return process
        return name

    def lead_of(self, name: str) -> str:
        """The member of ``name``'s process on whose inbox that process receives: every
        message to any member of a process goes to one inbox, so one queue wakes it."""
        process = self.process_of(name)
        return self.placement[process][0] if process in self.placement else name

    def events_of(self, name: str) -> list[EventConfig]:
        """The parameter events of participant ``name``, in the order they take effect."""
        return sorted((e for e in self.events if e.participant == name),
                      key=lambda e: (e.step, e.index))

    def windows_of(self, link: str) -> list[LinkWindow]:
        return [e.window for e in self.events if e.link == link and e.window is not None]

    def context(self, name: str) -> BuildContext:
        return BuildContext(
            name=name, dt=self.dt, steps=self.steps, seed=self.seed, base_dir=self.base_dir,
            period=self.participants[name].period,
        )

    def inputs_of(self, name: str) -> list[LinkConfig]:
        return [link for link in self.links.values() if link.dst == name]

    def outputs_of(self, name: str) -> list[LinkConfig]:
        return [link for link in self.links.values() if link.src == name]

    def bus_links(self) -> list[LinkConfig]:
        """The links between two processes of a distributed run: the ones on the bus, each
        put on the consuming process's lead inbox (links inside a process are calls)."""
        return [link for link in self.links.values()
                if self.process_of(link.src) != self.process_of(link.dst)]
