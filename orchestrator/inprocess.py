"""All participants in one process on a local bus: the same semantics, no Zenoh, much faster.

The step itself is the runtime's step core (services/runtime/core.py), the same one each
Zenoh node runs for its participant: here every participant is a member of one group, so
every link is a function call into the consumer's input buffer. What this engine adds is
the loop over steps, progress, and a watchdog for a participant that never returns.
"""

from __future__ import annotations

import contextlib
import logging
import threading
import time
from collections.abc import Callable, Iterable, Iterator
from typing import Any, Protocol

from cosim.messages import NamedVector
from cosim.orchestrator.config import Experiment
from cosim.orchestrator.outcome import RunOutcome
from cosim.services.registry import get_kind
from cosim.services.runtime.core import (
    Member,
    OutputSide,
    Record,
    Seen,
    phase_call,
    schedule,
)
from cosim.services.runtime.inputs import input_record, input_record_json
from cosim.services.runtime.memory import peak_rss_mb
from cosim.services.runtime.node import quiet_gc
from cosim.services.runtime.pacing import (
    LagBook,
    Pacer,
    background,
    prompt_gil_handover,
    sleep_until,
)

log = logging.getLogger("cosim.inprocess")

# Every 4096 steps what was recorded goes to the recording's sink, so memory stays flat.
_FLUSH_MASK = 4095
# Real time flushes every 32 steps: a flush of 4096 steps took 140-160 ms of the step loop
# (the quickstart at 1 kHz fell that far behind every 4.1 s); 32 steps' worth fits the slack.
_REALTIME_FLUSH_MASK = 31
# Real time: every 64 steps the steps' lags are counted and max_lag judged.
_LAG_MASK = 63


class RecordSink(Protocol):
    """Where an in-process run's records go as it runs (messages.recording.RecordingWriter)."""

    def add_many(self, items: Iterable[Record]) -> None: ...

    def add_json_many(self, body_type: type, items: Iterable[tuple[str, int, bytes]]) -> None:
        ...


class RecordingSinkFailed(Exception):
    """Writing the recording failed during the run (a full disk): the run stops there."""

    def __init__(self, error: OSError) -> None:
        super().__init__(str(error))
        self.error = error


def build_members(exp: Experiment, records: list[Record], seen: list[Seen]) -> dict[str, Member]:
    """Every participant of ``exp`` built and wired as members of one group."""
    members = {}
    for name, cfg in exp.participants.items():
        participant = get_kind(cfg.kind).build(cfg.params, exp.context(name))
        members[name] = Member(exp, name, participant, seen)
    side_of_link = {side.link.name: side for m in members.values() for side in m.inputs}
    for member in members.values():
        sides = {}
        for port in member.output_ports:
            channel = f"{member.name}.{port}"
            local = [side_of_link[link.name] for link in exp.outputs_of(member.name)
                     if link.src_port == port]
            side = OutputSide(member.name, port,
                              channel if exp.recording.records(channel) else None,
                              member.fault, records, local)
            if side.needed:
                sides[port] = side
        member.wire_outputs(sides)
    return members


class InProcessRun:
    """Runs an experiment to the end (or to the first failure) in the calling process."""

    def __init__(self, exp: Experiment, records: list[Record],
                 progress: Callable[[int], None] | None = None,
                 sink: RecordSink | None = None) -> None:
        self.exp = exp
        self.records = records
        self.seen: list[Seen] = []
        self.progress = progress
        # where recorded messages go as the run goes; None keeps them all in ``records``
        self.sink = sink
        self.write_error: OSError | None = None
        self.outcome = RunOutcome()
        self.members = build_members(exp, records, self.seen)
        self.plan = [(member.period, member.name, phase_call(phase, member))
                     for phase, member in schedule(exp, self.members)]
        # Who is stepping: the watchdog and the failure message read these. Two plain
        # attributes, not a (name, k) tuple built for every phase of every step.
        self.current_name = ""
        self.k = -1
        self.last_completed = -1

    def flush(self) -> None:
        """Hand what was recorded so far to the sink and forget it."""
        if self.sink is None:
            return
        records, seen = self.records[:], self.seen[:]
        del self.records[:len(records)]
        del self.seen[:len(seen)]
        try:
            self.sink.add_many(records)
            # what each consumer saw, written straight to JSON (no NamedVector per record)
            self.sink.add_json_many(NamedVector, ((channel, k, input_record_json(sample, k))
                                                  for channel, k, sample in seen))
        except OSError as err:
            raise RecordingSinkFailed(err) from None

    @property
    def current(self) -> tuple[str, int]:
        """(participant, step) being stepped: ("", -1) before the first step, ("", k) while
        a real-time step k waits for its start."""
        return self.current_name, self.k

    def recorded(self, upto: int | None = None) -> Iterator[Record]:
        """Everything recorded, outputs and what each consumer saw, up to step ``upto``."""
        for record in list(self.records):
            if upto is None or record[1] <= upto:
                yield record
        for channel, k, sample in list(self.seen):
            if upto is None or k <= upto:
                yield channel, k, input_record(sample)

    def run(self) -> RunOutcome:
        exp = self.exp
        outcome = self.outcome
        plan = self.plan
        watchdog = _Watchdog(self, exp.step_compute_limit)
        watchdog.start()
        outcome.stepping_started_at = time.time()
        gc_quiet = quiet_gc()
        gc_quiet.__enter__()
        gil = prompt_gil_handover() if exp.mode == "realtime" else contextlib.nullcontext()
        gil.__enter__()
        # Every participant at every step (no period > 1): no modulo per phase.
        every_step = [(name, call) for period, name, call in plan] \
            if all(period == 1 for period, _, _ in plan) else None
        progress = self.progress
        pacer = book = None
        flush_mask = _FLUSH_MASK
        if exp.mode == "realtime":
            flush_mask = _REALTIME_FLUSH_MASK
            period = exp.dt / exp.realtime_factor
            pacer = Pacer(time.monotonic(), period)
            book = LagBook(exp.steps, period, exp.realtime_factor, exp.max_lag)
        try:
            for k in range(exp.steps):
                self.k = k
                if pacer is not None:
                    # nobody's code runs while the step waits for its start on the clock, so
                    # the watchdog does not count that time against anyone
                    self.current_name = ""
                    background.open()  # the slack is the background work's
                    sleep_until(pacer.start_of(k))
                    background.close()
                if every_step is not None:
                    for name, call in every_step:
                        self.current_name = name
                        call(k)
                else:
                    for period, name, call in plan:
                        if k % period == 0:
                            self.current_name = name
                            call(k)
                self.last_completed = k
                if pacer is not None:
                    pacer.finished(k, time.monotonic())
                    if k & _LAG_MASK == _LAG_MASK and self._too_late(pacer, book, k):
                        break
                if progress is not None and k & 255 == 0:
                    progress(k)
                if k & flush_mask == flush_mask:
                    if k & _FLUSH_MASK == _FLUSH_MASK:
                        outcome.note_pace(k + 1)
                    self.flush()
            if book is not None:
                self._too_late(pacer, book, self.last_completed)  # the last < 64 steps
            if outcome.status == "running":
                outcome.status = "completed"
                outcome.stepping_finished_at = time.time()
        except KeyboardInterrupt:
            outcome.abort(f"interrupted (Ctrl-C) during step {self.last_completed + 1}",
                          status="interrupted")
        except RecordingSinkFailed as failed:
            # the caller reports it (run._fail_on_write): the disk, not a participant
            self.write_error = failed.error
            outcome.abort("", status="failed")
        except Exception as err:  # any participant failure ends the run, loudly
            name, k = self.current
            log.exception("participant %s failed at step %d", name, k)
            outcome.abort(f"participant {name!r} failed at step {k}: "
                          f"{type(err).__name__}: {err}", participant=name)
        finally:
            background.open()
            gil.__exit__(None, None, None)
            gc_quiet.__exit__(None, None, None)
            watchdog.stop()
            if book is not None:
                self._too_late(pacer, book, self.last_completed)
                outcome.realtime = book.distribution()
            outcome.stepping_peak_rss_mb = peak_rss_mb()
            outcome.last_completed = self.last_completed
            outcome.finished_at = time.time()
            self._collect()
        return outcome

    def _too_late(self, pacer: Pacer, book: LagBook, done: int) -> bool:
        """Count the steps timed since the last call; abort if one broke max_lag."""
        first, lags = pacer.take()
        book.add(first, lags)
        late = book.settle(done)
        if late and self.outcome.status == "running":
            self.outcome.abort(late)
        return bool(late)

    def _collect(self) -> None:
        for member in self.members.values():
            info: dict[str, Any] = {"kind": self.exp.participants[member.name].kind}
            info.update(member.timing.as_dict())
            try:
                info.update(member.participant.diagnostics())
            except Exception as err:  # a broken diagnostics() must not lose the run
                info["diagnostics_error"] = str(err)
            info.update(member.stats())
            self.outcome.participants[member.name] = info
            try:
                member.participant.close()
            except Exception:
                log.exception("closing %s failed", member.name)
class _Watchdog:
    """Notices a participant that stops stepping in-process, where nothing can interrupt it.

    In one process every participant is always either computing or done: there is no
    silence to tell a frozen participant by, so the limit is ``step_compute_limit`` on one
    step of one participant (``step_deadline`` is for silence between processes). Python
    cannot pre-empt a hung call in the main thread, so on a missed limit the watchdog saves
    what was computed (through ``hang_handler``) and ends the process itself.
    """

    def __init__(self, run: InProcessRun, deadline: float) -> None:
        self.run = run
        self.deadline = deadline
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._watch, name="cosim-watchdog", daemon=True)
        self.on_hang: Callable[[str, int], None] | None = None

    def start(self) -> None:
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()

    def _watch(self) -> None:
        last = (self.run.current, self.run.last_completed)
        since = time.monotonic()
        while not self._stop.wait(min(0.05, self.deadline / 4)):
            now = (self.run.current, self.run.last_completed)
            if now != last or not now[0][0]:
                # progress, or no participant's code running: before the first step, or a
                # real-time step waiting for its start (a step period may be longer than
                # step_compute_limit)
                last, since = now, time.monotonic()
                continue
            if time.monotonic() - since > self.deadline:
                name, k = self.run.current
                handler = hang_handler
                if handler is not None:
                    handler(self.run, name, k, self.deadline)
                return


# Set by the CLI: writes the recording and summary, then ends the process (see _Watchdog).
hang_handler: Callable[[InProcessRun, str, int, float], None] | None = None
