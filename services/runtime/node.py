"""The participant runtime over Zenoh: join a run, handshake, step within grants, report.

One process hosts one participant. Every inbound message (data on each input, control from
the orchestrator, the orchestrator's liveliness) lands in one queue that the main thread
drains, so the step loop blocks in exactly one place and an abort reaches it wherever it
waits.
"""

from __future__ import annotations

import contextlib
import gc
import logging
import os
import socket
import threading
import time
from collections.abc import Callable, Iterator
from typing import Any

import zenoh

from cosim import messages
from cosim.messages.errors import RuntimeFailure
from cosim.services.runtime import bus
from cosim.services.runtime.core import (
    InputSide,
    Member,
    OutputSide,
    Record,
    Seen,
    phase_call,
    schedule,
)
from cosim.services.runtime.experiment import Experiment
from cosim.services.runtime.inputs import Rejected, input_record
from cosim.services.runtime.memory import peak_rss_mb
from cosim.services.runtime.pacing import (
    Pacer,
    background,
    monotonic_from_wall,
    prompt_gil_handover,
    sleep_until,
)
from cosim.services.runtime.participant import Participant

log = logging.getLogger("cosim.node")

_INBOX_CAPACITY = 16384
_REPORT_SECONDS = 0.25
_PROBE_SECONDS = 0.02
# Real time reports every this many steps (lock-step: a quarter of the grant window). The
# records are encoded in each step's slack, so a report is only a put; small frequent puts
# spread that cost evenly, where one put of 64 steps cost 5-20 ms at once and overran
# (quickstart at 1 kHz: 8.6 % of steps overran at 64, 1.2 % at 8).
_REALTIME_REPORT_EVERY = 8
# A real-time start further than this from now (the orchestrator gives it 0.2 s ahead) says
# the two hosts' wall clocks differ.
_CLOCK_SKEW_LIMIT = 5.0
# Zenoh 1.x sends a put of 3 KB or more to a peer on the same host through shared memory and
# builds that pool lazily: a put some 10 ms after the first such put spends 6-10 ms of CPU
# in it, once (measured with zenoh alone, a client and a router). In real time that put was
# a participant's second report, and every distributed run started 20-30 ms late. So a
# real-time participant makes those puts during start-up: this many, this far apart.
_WARM_UP_PUTS = 6
_WARM_UP_GAP = 0.01
_WARM_UP_BYTES = 4096
# How long a participant waits, before closing its session, for the orchestrator to confirm
# that its final report arrived (a completed run; one that was aborted)
_DELIVERY_SECONDS = 10.0
_DELIVERY_SECONDS_ABORTED = 2.0


@contextlib.contextmanager
def quiet_gc() -> Iterator[None]:
    """Keep the cyclic garbage collector off the step loop's back while stepping.

    Each step allocates a few dozen short-lived objects and no reference cycles, so the
    default threshold (a generation-0 pass every 700 allocations) runs the collector every
    few steps for nothing; everything built before stepping is frozen out of its scans.
    Measured on the quickstart: 3,000 -> 3,700 steps/s distributed.
    """
    threshold = gc.get_threshold()
    gc.collect()
    gc.freeze()
    gc.set_threshold(50_000, 20, 20)
    try:
        yield
    finally:
        gc.set_threshold(*threshold)
        gc.unfreeze()


class RunAborted(RuntimeFailure):
    """The orchestrator aborted the run, or vanished."""


class ClockSkew(RuntimeFailure):
    """This host's wall clock and the orchestrator's differ too much for real time."""


class Hosted:
    """One participant a node hosts: its member of the step core and what it hands up."""

    __slots__ = ("name", "build", "participant", "member", "records", "seen", "ready", "up",
                 "encode", "records_bodies")

    def __init__(self, name: str, build: Callable[[], Participant]) -> None:
        self.name = name
        self.build = build
        self.participant: Participant | None = None
        self.member: Member | None = None
        # its recorded outputs and what it saw on its inputs: appended by the step loop,
        # handed over by Node._report (slice and delete, so the status thread and the step
        # loop never lose or double a record)
        self.records: list[Record] = []
        self.seen: list[Seen] = []
        # records already in their recorded bytes, waiting for the next report (in real time
        # each step's are encoded in its slack, so a report is one put, not a burst of work)
        self.ready: list[tuple[str, int, bytes]] = []
        self.up: zenoh.Publisher | None = None
        self.encode: Callable[[Any, str, int], bytes] | None = None
        # a recorded output no transport encodes (consumed only in this process): its
        # records are message bodies until Node._report encodes them
        self.records_bodies = False


class Node:
    """Runs the participants of one process of an experiment inside an open Zenoh session.

    Usually one participant; a ``[placement]`` group puts several in one process, and then
    the links between them are calls through the step core (services/runtime/core.py), as
    in-process, while links to other processes go over the bus. Towards the orchestrator
    each hosted participant still speaks for itself (its hello, reports, status, liveliness
    and services); everything addressed to any of them arrives on one inbox, its lead's.
    """

    def __init__(self, session: zenoh.Session, exp: Experiment, run_id: str, name: str,
                 build: Callable[[], Participant] | None = None, *,
                 builds: dict[str, Callable[[], Participant]] | None = None) -> None:
        """``name`` is the process (a participant's name, or a placement group's); ``build``
        builds its one participant, or ``builds`` each of a group's, by name."""
        self.session = session
        self.exp = exp
        self.run_id = run_id
        self.name = name
        if builds is None:
            if build is None:
                raise TypeError("Node needs build (one participant) or builds (a group)")
            builds = {name: build}
        # The caller knows the kinds; the runtime only calls these, inside its error
        # handling, so a participant that fails to build is reported like one that fails.
        self.hosted = [Hosted(n, builds[n]) for n in exp.participants if n in builds]
        self.names = [h.name for h in self.hosted]
        self.lead = self.names[0]
        self.keys = bus.Keys(run_id)
        self.busy_wait = exp.busy_wait
        self.grant = 0
        self.k = -1
        self.last_done = -1
        self.phase = "starting"
        self.waiting_on = ""
        self.current = self.lead  # the hosted participant whose code runs (failure messages)
        # The status callback may flush records from a Zenoh thread while the main thread
        # is stuck; the lock keeps every record in exactly one batch.
        self.records_lock = threading.Lock()
        self.counters = {"undecodable": 0, "foreign": 0, "late": 0}
        self.probed: dict[int, bool] = {}  # id(input side) -> heard a probe, remote inputs
        self._entities: list[Any] = []
        # real time: the shared schedule, from the orchestrator's Pace (None until then)
        self.realtime = exp.mode == "realtime"
        self.pacer: Pacer | None = None

    # the one-participant view, which most callers and tests use
    @property
    def member(self) -> Member | None:
        return self.hosted[0].member

    @property
    def participant(self) -> Participant | None:
        return self.hosted[0].participant

    # -- wiring -----------------------------------------------------------------------
    def _declare(self) -> None:
        s = self.session
        exp = self.exp
        here = set(self.names)
        # One FIFO inbox for everything addressed to this process, received by blocking
        # recv() on the main thread: no Python callback thread competes for the GIL on the
        # hot path (measured: ~25% more round trips than callback + queue).
        self.inbox = s.declare_subscriber(self.keys.inbox(self.lead),
                                          zenoh.handlers.FifoChannel(_INBOX_CAPACITY))
        self._entities.append(self.inbox)
        self.routes: dict[tuple[str, str], list[InputSide]] = {}
        side_of_link: dict[str, InputSide] = {}
        for hosted in self.hosted:
            for side in hosted.member.inputs:
                side_of_link[side.link.name] = side
                if side.link.src not in here:
                    self.routes.setdefault((side.link.src, side.link.src_port), []).append(side)
                    self.probed[id(side)] = False
        control_key = self.keys.control(self.lead)
        gone = messages.encode(messages.Abort(
            reason="the orchestrator vanished (its Zenoh session closed)",
            participant=bus.ORCHESTRATOR, step=-1), run=self.run_id, src=bus.ORCHESTRATOR)

        def on_orchestrator(sample: zenoh.Sample) -> None:
            # Rare event on a Zenoh thread: turn it into an inbox message for the main thread.
            if sample.kind == zenoh.SampleKind.DELETE:
                try:
                    s.put(control_key, gone)
                except zenoh.ZError:
                    pass  # our own session is closing: nobody is left to tell

        # With history: a Zenoh client (a secured run) is told of a token that went away only
        # if it was told of it first; a peer is told either way.
        self._entities.append(s.liveliness().declare_subscriber(
            self.keys.alive(bus.ORCHESTRATOR), on_orchestrator, history=True))
        # Every (participant, port) -> its publishers, one per consuming process (to that
        # process's lead, which routes it to each of its members that takes it).
        self.publishers: dict[tuple[str, str], list[zenoh.Publisher]] = {}
        for hosted in self.hosted:
            name = hosted.name
            leads: dict[str, set[str]] = {}
            for link in exp.outputs_of(name):
                if link.dst not in here:
                    leads.setdefault(link.src_port, set()).add(exp.lead_of(link.dst))
            for port, dsts in leads.items():
                self.publishers[(name, port)] = [
                    bus.declare_reliable_publisher(s, self.keys.data(dst, name, port))
                    for dst in sorted(dsts)]
            hosted.up = bus.declare_reliable_publisher(s, self.keys.up(name))
            hosted.encode = _encoder(self.run_id, name)
            sides = {}
            cfg = exp.participants[name]
            for port in cfg.ports.outputs:
                channel = f"{name}.{port}"
                channel = channel if exp.recording.records(channel) else None
                pubs = tuple(self.publishers.get((name, port), ()))
                local = [side_of_link[link.name] for link in exp.outputs_of(name)
                         if link.src_port == port and link.dst in here]
                if not pubs and channel is None and not local:
                    continue  # nobody consumes or records it: not even encoded
                if not pubs and channel is not None:
                    hosted.records_bodies = True
                sides[port] = OutputSide(name, port, channel, cfg.fault, hosted.records, local,
                                         remote=_fan_out(pubs) if pubs else None,
                                         encode=hosted.encode)
            hosted.member.wire_outputs(sides)
            self._entities.append(s.declare_queryable(self.keys.status(name),
                                                      self._status_handler(name)))
            for query_name, handler in hosted.participant.queries().items():
                self._entities.append(s.declare_queryable(
                    self.keys.query(name, query_name),
                    self._query_handler(name, query_name, handler)))
            self._entities.append(s.liveliness().declare_token(self.keys.alive(name)))

    def _status_handler(self, name: str):
        key = self.keys.status(name)

        def on_status(query: zenoh.Query) -> None:
            # Runs on a Zenoh thread: it answers even while the main thread is stuck in the
            # law, which is how the orchestrator tells a hung participant from one that
            # waits on it.
            status = messages.Status(participant=name, step=self.k, last_done=self.last_done,
                                     phase=self.phase, waiting_on=self.waiting_on)
            query.reply(key, messages.encode(status, run=self.run_id, src=name))
            # Only a stalled run asks for status: hand over what is recorded so far, so the
            # recording keeps every step this participant completed even if it never
            # recovers.
            self._report()

        return on_status

    def _query_handler(self, name: str, query_name: str, handler):
        key = self.keys.query(name, query_name)

        def answer(query: zenoh.Query) -> None:
            request = query.payload.to_bytes() if query.payload is not None else b""
            try:
                reply = handler(request)
            except Exception as err:  # a bad request must never take the participant down
                self.counters["query_errors"] = self.counters.get("query_errors", 0) + 1
                query.reply_err(f"{name}/{query_name}: {type(err).__name__}: {err}")
                return
            query.reply(key, reply)

        return answer

    def _send_up(self, hosted: Hosted, body: Any) -> None:
        if hosted.up is None:
            raise RuntimeError(f"{hosted.name}: nothing declared yet to report on")
        hosted.up.put(messages.encode(body, run=self.run_id, src=hosted.name))

    # -- inbound ----------------------------------------------------------------------
    def _handle(self, data: bytes) -> None:
        try:
            env = messages.decode(data)
        except messages.DecodeError as err:
            self._on_malformed(err)
            return
        if env.run != self.run_id:
            self.counters["foreign"] += 1
            return
        body = env.body
        if env.src == bus.ORCHESTRATOR:
            if type(body) is messages.Grant:
                if body.until > self.grant:
                    self.grant = body.until
            elif type(body) is messages.Pace:
                if self.realtime and self.pacer is None:
                    exp = self.exp
                    t0 = monotonic_from_wall(body.start_us)
                    ahead = t0 - time.monotonic()
                    if abs(ahead) > _CLOCK_SKEW_LIMIT:
                        # the start is told on the orchestrator's wall clock: this host's
                        # differs, and it would sleep (or race) that long unnoticed
                        raise ClockSkew(
                            f"the run's real-time start is {ahead:+.1f} s from now on this "
                            f"host's clock ({socket.gethostname()}): its clock and the "
                            "orchestrator's differ; synchronise them (NTP)")
                    self.pacer = Pacer(t0, exp.dt / exp.realtime_factor)
            elif type(body) is messages.Abort:
                raise RunAborted(body.reason)
            return
        indices = self.routes.get((env.src, env.port))
        if indices is None:
            self.counters["foreign"] += 1
            return
        if type(body) is messages.Probe:
            for side in indices:
                self.probed[id(side)] = True
            return
        for side in indices:
            expected = side.link.message_type
            if type(body) is not expected:
                self._store(side, env.k, Rejected(
                    f"t: expected {expected.__name__}, got {type(body).__name__}"))
            else:
                self._store(side, env.k, body)

    def _on_malformed(self, err: messages.DecodeError) -> None:
        header = err.header
        indices = self.routes.get((header.get("src"), header.get("port")))
        k = header.get("k")
        if header.get("run") == self.run_id and indices and isinstance(k, int) and k >= 0:
            # Header intact: the consumer knows which step it spoilt, and the law gets a
            # rejected sample instead of the content.
            for side in indices:
                self._store(side, k, Rejected(str(err)))
            return
        self.counters["undecodable"] += 1
        if self.counters["undecodable"] <= 3:
            log.warning("%s: undecodable message rejected: %s", self.name, err)

    def _store(self, side: InputSide, k: int, entry: Any) -> None:
        if not side.store(k, entry):
            self.counters["late"] += 1

    def _pump(self) -> None:
        """Wait until one message arrives and handle it.

        For up to ``busy_wait`` seconds the inbox is polled, yielding the CPU between polls,
        before blocking: a process that sleeps in recv() wakes on a cold core and then runs
        its next step several times slower (measured: decode 5 µs in a loop, 25-30 µs after
        each wake). Polling with sched_yield keeps the core warm without starving Zenoh's
        own threads, which a plain spin does on two cores.
        """
        inbox = self.inbox
        sample = inbox.try_recv()
        if sample is None and self.busy_wait > 0.0:
            clock = time.perf_counter
            limit = clock() + self.busy_wait
            yield_cpu = os.sched_yield
            while sample is None and clock() < limit:
                yield_cpu()
                sample = inbox.try_recv()
        if sample is None:
            sample = inbox.recv()
        self._handle(sample.payload.to_bytes())

    def _drain(self) -> bool:
        """Handle whatever has arrived without blocking; False when nothing had."""
        sample = self.inbox.try_recv()
        if sample is None:
            return False
        while sample is not None:
            self._handle(sample.payload.to_bytes())
            sample = self.inbox.try_recv()
        return True

    # -- phases -----------------------------------------------------------------------
    def _handshake(self) -> None:
        """Probe every linked output until the orchestrator's first grant says all can hear."""
        probes = [(pub, messages.encode(messages.Probe(nonce=os.getpid()), run=self.run_id,
                                        src=name, port=port))
                  for (name, port), pubs in self.publishers.items() for pub in pubs]
        hello_sent = False
        next_probe = 0.0
        self.phase = "handshake"
        # (real time: the Pace comes before the first Grant, on the same route)
        while self.grant == 0 or (self.realtime and self.pacer is None):
            now = time.monotonic()
            if now >= next_probe:
                for pub, probe in probes:
                    pub.put(probe)
                next_probe = now + _PROBE_SECONDS
            if not hello_sent and all(self.probed.values()):
                for hosted in self.hosted:
                    self._send_up(hosted, self._hello(hosted.name, ready=True))
                hello_sent = True
            if not self._drain():
                time.sleep(0.002)  # start-up only: the inbox has no timed wait

    def _warm_up_transport(self) -> None:
        """Puts of report size to a key nobody reads, so that Zenoh's one-off set-up of its
        shared-memory path is paid now and not in a report once the clock runs."""
        key = self.keys.warmup(self.lead)
        payload = bytes(_WARM_UP_BYTES)
        self.phase = "warm-up"
        for _ in range(_WARM_UP_PUTS):
            self.session.put(key, payload)
            time.sleep(_WARM_UP_GAP)

    def _hello(self, name: str, ready: bool) -> messages.Hello:
        return messages.Hello(participant=name, pid=os.getpid(), host=socket.gethostname(),
                              ready=ready, versions={"schema": str(messages.SCHEMA_VERSION)})

    def _wait_for(self, member: Member, side: InputSide, j: int) -> None:
        """The core's waiter: take in messages until producer step j's is there."""
        self.phase = "waiting"
        self.waiting_on = f"{side.link.src}.{side.link.src_port}@{j}"
        t0 = time.perf_counter()
        buffer = side.buffer
        while j not in buffer:
            self._pump()
        member.timing.wait_s += time.perf_counter() - t0
        self.phase = "running"
        self.waiting_on = ""

    def _report(self, final: bool = False) -> None:
        # Taken and sent under one lock: a status query's report (a Zenoh thread) and the
        # step loop's must reach the orchestrator in the order they were taken, or the later
        # lags would arrive first and the earlier be refused as out of order.
        with self.records_lock:
            done = self.last_done
            lags = self.pacer.take() if self.pacer is not None else None
            for hosted in self.hosted:
                self._encode_records(hosted)
                records = hosted.ready
                hosted.ready = []
                if lags is not None and lags[1]:
                    # before the StepDone of those steps, on the same route: the orchestrator
                    # has a step's lags by the time it knows the step done
                    self._send_up(hosted, messages.StepLags(
                        participant=hosted.name, first=lags[0], lags=messages.array(lags[1])))
                stats = self.stats(hosted) if final else {}
                self._send_up(hosted, messages.StepDone(participant=hosted.name, k=done,
                                                        final=final, records=tuple(records),
                                                        stats=stats))

    def _encode_records(self, hosted: Hosted) -> None:
        """Moves what the step loop appended into ``hosted.ready``, encoded; the caller holds
        records_lock (slice and delete: the step loop may append meanwhile)."""
        run = self.run_id
        records = hosted.records[:]
        del hosted.records[:len(records)]
        seen = hosted.seen[:]
        del hosted.seen[:len(seen)]
        src = hosted.name
        ready = hosted.ready
        if hosted.records_bodies:
            # An output consumed only inside this process is recorded as the message
            # itself (no transport encoded it): encoded here, the same bytes.
            encode = hosted.encode
            ready.extend((channel, k, data if type(data) is bytes
                          else encode(data, channel.split(".", 1)[1], k))
                         for channel, k, data in records)
        else:
            ready.extend(records)
        ready.extend((channel, k, messages.encode(input_record(sample), run=run,
                                                  src=src, port=channel, k=k))
                     for channel, k, sample in seen)

    def stats(self, hosted: Hosted | None = None) -> dict[str, float]:
        hosted = hosted or self.hosted[0]
        out: dict[str, float] = {}
        if hosted.member is not None:
            out.update({k: float(v) for k, v in hosted.member.timing.as_dict().items()})
        # the process's counters and memory, the same for every participant it hosts
        out.update({k: float(v) for k, v in self.counters.items()})
        out["peak_rss_mb"] = peak_rss_mb()
        if len(self.hosted) > 1:
            out["process_participants"] = float(len(self.hosted))
        if hosted.member is not None:
            out.update(hosted.member.stats())
        if hosted.participant is not None:
            try:
                out.update({k: float(v) for k, v in hosted.participant.diagnostics().items()})
            except Exception as err:  # diagnostics must not lose the final report
                log.warning("%s: diagnostics() failed: %s", hosted.name, err)
        return out

    def _steps(self) -> None:
        exp = self.exp
        members = {h.name: h.member for h in self.hosted}
        for member in members.values():
            member.waiter = self._wait_for
        plan = [(member.period, member.name, phase_call(phase, member))
                for phase, member in schedule(exp, members)]
        single = len(members) == 1
        period = self.hosted[0].member.period
        calls = [call for _, _, call in plan]
        report_every = 1 if exp.mode == "strict" else max(1, exp.grant_window // 4)
        if exp.mode == "realtime":
            report_every = min(report_every, _REALTIME_REPORT_EVERY)
        next_report = report_every
        last_report_time = time.monotonic()
        pacer = self.pacer
        records_lock = self.records_lock
        for k in range(exp.steps):
            self.k = k
            if k >= self.grant:
                self.phase = "granted-wait"
                while k >= self.grant:
                    self._pump()
            if pacer is not None:
                self.phase = "paced-wait"
                background.open()  # the slack is the background work's
                sleep_until(pacer.start_of(k), self._drain)
                background.close()
            self.phase = "running"
            if single:
                if k % period == 0:
                    for call in calls:
                        call(k)
            else:
                for every, name, call in plan:
                    if k % every == 0:
                        self.current = name
                        call(k)
            if pacer is not None:
                with records_lock:  # a status query's report takes lags and step together
                    pacer.finished(k, time.monotonic())
                    self.last_done = k
                    # in this step's slack, not in a burst at the report that would make
                    # the steps after it late
                    for hosted in self.hosted:
                        self._encode_records(hosted)
            else:
                self.last_done = k
            if k + 1 >= next_report:
                next_report = k + 1 + report_every
                last_report_time = time.monotonic()
                self._report()
            elif k & 15 == 0 and time.monotonic() - last_report_time > _REPORT_SECONDS:
                last_report_time = time.monotonic()
                next_report = k + 1 + report_every
                self._report()
            # Take in what has arrived without blocking: grants and aborts are seen promptly.
            self._drain()
        self.phase = "finished"

    def run(self) -> int:
        """Build, handshake, step; returns the process exit code."""
        self.phase = "building"
        try:
            for hosted in self.hosted:
                self.current = hosted.name
                hosted.participant = hosted.build()
                hosted.member = Member(self.exp, hosted.name, hosted.participant, hosted.seen)
            self.current = self.lead
            self._declare()
            if self.realtime:
                self._warm_up_transport()
            for hosted in self.hosted:
                self._send_up(hosted, self._hello(hosted.name, ready=False))
            self._handshake()
            # Zenoh peers linked to this process's session (the orchestrator, and in a mesh
            # or an insecure run its neighbours; none for a client of the star): the
            # summary shows whether the links are direct.
            peers = len(list(self.session.info.peers_zid()))
            if peers:
                self.counters["zenoh_peers"] = peers
            log.debug("%s: stepping; Zenoh peers: %d", self.name, peers)
            try:
                with quiet_gc(), (prompt_gil_handover() if self.realtime
                                  else contextlib.nullcontext()):
                    self._steps()
            finally:
                background.open()
            self._report(final=True)
            self._await_delivery(_DELIVERY_SECONDS)
            return 0
        except RunAborted as err:
            log.error("%s: run aborted: %s", self.name, err)
            self._flush_quietly()
            return 3
        except KeyboardInterrupt:
            self._flush_quietly()
            return 130
        except Exception as err:
            failed = self.current
            log.exception("%s failed at step %d", failed, self.k)
            try:
                hosted = next(h for h in self.hosted if h.name == failed)
                # (one that failed to build has declared nothing: its exit code and log say it)
                self._send_up(hosted, messages.Abort(
                    reason=f"participant {failed!r} failed at step {self.k}: "
                    f"{type(err).__name__}: {err}", participant=failed, step=self.k))
            except Exception:
                log.exception("could not report the failure")
            self._flush_quietly()
            return 1
        finally:
            for hosted in self.hosted:
                if hosted.participant is not None:
                    try:
                        hosted.participant.close()
                    except Exception:
                        log.exception("closing %s failed", hosted.name)

    def _flush_quietly(self) -> None:
        try:
            if all(h.up is not None for h in self.hosted):
                self._report(final=True)
                self._await_delivery(_DELIVERY_SECONDS_ABORTED)
        except Exception:
            log.exception("%s: final report failed", self.name)

    def _await_delivery(self, timeout: float) -> None:
        """Ask the orchestrator a question and wait for its answer (up to ``timeout``).

        Closing the session drops what is still queued in it; on a slow link the final report
        can still be queued when the run ends. The question travels behind it on the same
        route, so its answer means the report has arrived. No answer (the orchestrator is
        gone) only costs the wait."""
        try:
            for _reply in self.session.get(self.keys.delivered(), timeout=timeout):
                break
        except zenoh.ZError as err:
            log.debug("%s: no delivery answer: %s", self.name, err)


def _encoder(run: str, src: str) -> Callable[[Any, str, int], bytes]:
    def encode(body: Any, port: str, k: int) -> bytes:
        return messages.encode(body, run=run, src=src, port=port, k=k)

    return encode


def join_run(session: zenoh.Session, run_id: str | None, name: str,
           timeout: float) -> messages.Configure:
    """Ask the orchestrator for the run to join; retried while the connection comes up."""
    key = bus.Keys.lobby(run_id or "*", name)
    deadline = time.monotonic() + timeout
    last_error = "no orchestrator answered"
    while time.monotonic() < deadline:
        for reply in session.get(key, timeout=1.0):
            if reply.ok is not None:
                try:
                    return messages.decode_as(reply.ok.payload.to_bytes(),
                                              messages.Configure).body
                except messages.DecodeError as err:
                    last_error = f"malformed answer from the orchestrator: {err}"
            else:
                last_error = reply.err.payload.to_string()
                raise RunAborted(f"the orchestrator refused {name!r}: {last_error}")
        time.sleep(0.05)  # the peer link is still coming up; nothing to wait on but time
    raise RunAborted(f"{last_error} within {timeout:g} s on {key}")


def _fan_out(publishers: tuple[zenoh.Publisher, ...]):
    """The transport of one output port: the same bytes to each consumer's key."""
    if len(publishers) == 1:
        return lambda k, data, put=publishers[0].put: put(data)

    def put_all(k: int, data: bytes) -> None:
        for publisher in publishers:
            publisher.put(data)

    return put_all
