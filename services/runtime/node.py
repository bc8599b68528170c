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
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import zenoh

import messages
from services.registry import get_kind
from services.runtime import bus, faults
from services.runtime.inputs import InputPort, Rejected, input_channel, input_record
from services.runtime.params import ExperimentError

log = logging.getLogger("cosim.node")

_INBOX_CAPACITY = 16384
_REPORT_SECONDS = 0.25
_PROBE_SECONDS = 0.02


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


class RunAborted(Exception):
    """The orchestrator aborted the run, or vanished."""


class Node:
    """Runs one participant of an experiment inside an open Zenoh session."""

    def __init__(self, session: zenoh.Session, exp, run_id: str, name: str) -> None:
        self.session = session
        self.exp = exp
        self.run_id = run_id
        self.name = name
        self.keys = bus.Keys(run_id)
        cfg = exp.participants[name]
        self.cfg = cfg
        self.period = cfg.period
        self.fault = cfg.fault
        self.moore = not cfg.ports.feedthrough
        self.inputs = [
            InputPort(link, exp.seed, exp.participants[link.src].period,
                      input_channel(name, link.dst_port)
                      if exp.recording.records(input_channel(name, link.dst_port)) else None)
            for link in exp.inputs_of(name)]
        self.input_log: list[tuple[str, int, Any]] = []
        self.buffers: list[dict[int, Any]] = [{} for _ in self.inputs]
        self.oldest = [0 for _ in self.inputs]
        self.probed = [False for _ in self.inputs]
        self.busy_wait = exp.busy_wait
        self.grant = 0
        self.k = -1
        self.last_done = -1
        self.phase = "starting"
        self.waiting_on = ""
        self.records: list[tuple[str, int, bytes]] = []
        # The status callback may flush records from a Zenoh thread while the main thread
        # is stuck; the lock keeps every record in exactly one batch.
        self.records_lock = threading.Lock()
        self.counters = {"undecodable": 0, "foreign": 0, "late": 0}
        self.compute_s = 0.0
        self.compute_max_s = 0.0
        self.wait_s = 0.0
        self.executed = 0
        self.participant = None
        self._entities: list[Any] = []

    # -- wiring -----------------------------------------------------------------------
    def _declare(self) -> None:
        s = self.session
        # One FIFO inbox for everything addressed to this participant, received by blocking
        # recv() on the main thread: no Python callback thread competes for the GIL on the
        # hot path (measured: ~25% more round trips than callback + queue).
        self.inbox = s.declare_subscriber(self.keys.inbox(self.name),
                                          zenoh.handlers.FifoChannel(_INBOX_CAPACITY))
        self._entities.append(self.inbox)
        self.routes: dict[tuple[str, str], list[int]] = {}
        for index, port in enumerate(self.inputs):
            self.routes.setdefault((port.link.src, port.link.src_port), []).append(index)
        control_key = self.keys.control(self.name)
        gone = messages.encode(messages.Abort(
            reason="the orchestrator vanished (its Zenoh session closed)",
            participant=bus.ORCHESTRATOR, step=-1), run=self.run_id, src=bus.ORCHESTRATOR)

        def on_orchestrator(sample: zenoh.Sample) -> None:
            # Rare event on a Zenoh thread: turn it into an inbox message for the main thread.
            if sample.kind == zenoh.SampleKind.DELETE:
                s.put(control_key, gone)

        self._entities.append(s.liveliness().declare_subscriber(
            self.keys.alive(bus.ORCHESTRATOR), on_orchestrator))
        consumers: dict[str, set[str]] = {}
        for link in self.exp.outputs_of(self.name):
            consumers.setdefault(link.src_port, set()).add(link.dst)
        self.publishers = {
            port: [bus.declare_reliable_publisher(s, self.keys.data(dst, self.name, port))
                   for dst in sorted(dsts)]
            for port, dsts in consumers.items()
        }
        self.up = bus.declare_reliable_publisher(s, self.keys.up(self.name))
        self.channels = {port: f"{self.name}.{port}" for port in self.cfg.ports.outputs
                         if self.exp.recording.records(f"{self.name}.{port}")}
        self._entities.append(s.declare_queryable(self.keys.status(self.name), self._on_status))
        for query_name, handler in self.participant.queries().items():
            self._entities.append(s.declare_queryable(
                self.keys.query(self.name, query_name), self._query_handler(query_name, handler)))
        self._entities.append(s.liveliness().declare_token(self.keys.alive(self.name)))

    def _on_status(self, query: zenoh.Query) -> None:
        # Runs on a Zenoh thread: it answers even while the main thread is stuck in the law,
        # which is how the orchestrator tells a hung participant from one that waits on it.
        status = messages.Status(participant=self.name, step=self.k, last_done=self.last_done,
                                 phase=self.phase, waiting_on=self.waiting_on)
        query.reply(self.keys.status(self.name),
                    messages.encode(status, run=self.run_id, src=self.name))
        # Only a stalled run asks for status: hand over what is recorded so far, so the
        # recording keeps every step this participant completed even if it never recovers.
        self._report()

    def _query_handler(self, query_name: str, handler):
        key = self.keys.query(self.name, query_name)

        def answer(query: zenoh.Query) -> None:
            request = query.payload.to_bytes() if query.payload is not None else b""
            try:
                reply = handler(request)
            except Exception as err:  # a bad request must never take the participant down
                self.counters["query_errors"] = self.counters.get("query_errors", 0) + 1
                query.reply_err(f"{self.name}/{query_name}: {type(err).__name__}: {err}")
                return
            query.reply(key, reply)

        return answer

    def _send_up(self, body: Any) -> None:
        self.up.put(messages.encode(body, run=self.run_id, src=self.name))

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
            elif type(body) is messages.Abort:
                raise RunAborted(body.reason)
            return
        indices = self.routes.get((env.src, env.port))
        if indices is None:
            self.counters["foreign"] += 1
            return
        if type(body) is messages.Probe:
            for index in indices:
                self.probed[index] = True
            return
        for index in indices:
            expected = self.inputs[index].link.message_type
            if type(body) is not expected:
                self._store(index, env.k, Rejected(
                    f"t: expected {expected.__name__}, got {type(body).__name__}"))
            else:
                self._store(index, env.k, body)

    def _on_malformed(self, err: messages.DecodeError) -> None:
        header = err.header
        indices = self.routes.get((header.get("src"), header.get("port")))
        k = header.get("k")
        if header.get("run") == self.run_id and indices and isinstance(k, int) and k >= 0:
            # Header intact: the consumer knows which step it spoilt, and the law gets a
            # rejected sample instead of the content.
            for index in indices:
                self._store(index, k, Rejected(str(err)))
            return
        self.counters["undecodable"] += 1
        if self.counters["undecodable"] <= 3:
            log.warning("%s: undecodable message rejected: %s", self.name, err)

    def _store(self, index: int, k: int, entry: Any) -> None:
        if k < self.oldest[index]:
            self.counters["late"] += 1
            return
        self.buffers[index][k] = entry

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
        probe = {port: messages.encode(messages.Probe(nonce=os.getpid()), run=self.run_id,
                                       src=self.name, port=port) for port in self.publishers}
        hello_sent = False
        next_probe = 0.0
        self.phase = "handshake"
        while self.grant == 0:
            now = time.monotonic()
            if now >= next_probe:
                for port, pubs in self.publishers.items():
                    for pub in pubs:
                        pub.put(probe[port])
                next_probe = now + _PROBE_SECONDS
            if not hello_sent and all(self.probed):
                self._send_up(self._hello(ready=True))
                hello_sent = True
            if not self._drain():
                time.sleep(0.002)  # start-up only: the inbox has no timed wait

    def _hello(self, ready: bool) -> messages.Hello:
        return messages.Hello(participant=self.name, pid=os.getpid(), host=socket.gethostname(),
                              ready=ready, versions={"schema": str(messages.SCHEMA_VERSION)})

    def _gather(self, k: int) -> dict[str, Any]:
        samples = {}
        for index, port in enumerate(self.inputs):
            j = port.visible.at(k)
            entry = None
            if j >= 0:
                buffer = self.buffers[index]
                if j not in buffer:
                    self.phase = "waiting"
                    self.waiting_on = f"{port.link.src}.{port.link.src_port}@{j}"
                    t0 = time.perf_counter()
                    while j not in buffer:
                        self._pump()
                    self.wait_s += time.perf_counter() - t0
                    self.phase = "running"
                    self.waiting_on = ""
                entry = buffer[j]
                oldest = self.oldest[index]
                if j > oldest:
                    step = port.producer_period
                    while oldest < j:
                        buffer.pop(oldest, None)
                        oldest += step
                    self.oldest[index] = oldest
            sample = samples[port.port] = port.sample(k, j, entry)
            if port.channel is not None:
                # Encoded at report time, off the path from input to output.
                with self.records_lock:
                    self.input_log.append((port.channel, k, sample))
        return samples

    def _publish(self, k: int, outputs: dict[str, Any]) -> None:
        fault = self.fault
        for port, body in outputs.items():
            if fault is not None:
                body = faults.spoil_value(fault, k, port, body)
            pubs = self.publishers.get(port)
            channel = self.channels.get(port)
            if pubs is None and channel is None:
                continue
            data = messages.encode(body, run=self.run_id, src=self.name, port=port, k=k)
            if channel is not None:
                with self.records_lock:
                    self.records.append((channel, k, data))
            if pubs is not None:
                if fault is not None:
                    data = faults.spoil_bytes(fault, k, port, data)
                for pub in pubs:
                    pub.put(data)

    def _report(self, final: bool = False) -> None:
        stats: dict[str, float] = {}
        if final:
            stats = self.stats()
        with self.records_lock:
            records, self.records = self.records, []
            log_, self.input_log = self.input_log, []
            run, src = self.run_id, self.name
            records.extend((channel, k, messages.encode(input_record(sample), run=run, src=src,
                                                        port=channel, k=k))
                           for channel, k, sample in log_)
            done = messages.StepDone(participant=self.name, k=self.last_done, final=final,
                                     records=tuple(records), stats=stats)
        self._send_up(done)

    def stats(self) -> dict[str, float]:
        out = {
            "steps_executed": float(self.executed),
            "compute_total_s": self.compute_s,
            "compute_mean_us": self.compute_s / self.executed * 1e6 if self.executed else 0.0,
            "compute_max_us": self.compute_max_s * 1e6,
            "wait_total_s": self.wait_s,
        }
        out.update({k: float(v) for k, v in self.counters.items()})
        for port in self.inputs:
            out.update(port.stats())
        if self.participant is not None:
            try:
                out.update({k: float(v) for k, v in self.participant.diagnostics().items()})
            except Exception as err:  # diagnostics must not lose the final report
                log.warning("%s: diagnostics() failed: %s", self.name, err)
        return out

    def _steps(self) -> None:
        exp = self.exp
        participant = self.participant
        clock = time.perf_counter
        mode = exp.mode
        report_every = 1 if mode in ("strict", "realtime") else max(1, exp.grant_window // 4)
        next_report = report_every
        last_report_time = time.monotonic()
        for k in range(exp.steps):
            self.k = k
            if k >= self.grant:
                self.phase = "granted-wait"
                while k >= self.grant:
                    self._pump()
            self.phase = "running"
            if k % self.period == 0:
                faults.before_step(self.fault, self.name, k)
                if self.moore:
                    t0 = clock()
                    out = participant.output(k)
                    spent = clock() - t0
                    self._publish(k, out)
                    samples = self._gather(k)
                    t0 = clock()
                    participant.advance(k, samples)
                    spent += clock() - t0
                else:
                    samples = self._gather(k)
                    t0 = clock()
                    out = participant.step(k, samples)
                    spent = clock() - t0
                    self._publish(k, out)
                self.compute_s += spent
                if spent > self.compute_max_s:
                    self.compute_max_s = spent
                self.executed += 1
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
            kind = get_kind(self.cfg.kind)
            self.participant = kind.build(self.cfg.params, self.exp.context(self.name))
            self._declare()
            self._send_up(self._hello(ready=False))
            self._handshake()
            log.debug("%s: stepping; Zenoh peers: %d", self.name,
                      len(list(self.session.info.peers_zid())))
            with quiet_gc():
                self._steps()
            self._report(final=True)
            return 0
        except RunAborted as err:
            log.error("%s: run aborted: %s", self.name, err)
            self._flush_quietly()
            return 3
        except KeyboardInterrupt:
            self._flush_quietly()
            return 130
        except Exception as err:
            log.exception("%s failed at step %d", self.name, self.k)
            try:
                self._send_up(messages.Abort(
                    reason=f"participant {self.name!r} failed at step {self.k}: "
                    f"{type(err).__name__}: {err}", participant=self.name, step=self.k))
            except Exception:
                log.exception("could not report the failure")
            self._flush_quietly()
            return 1
        finally:
            if self.participant is not None:
                try:
                    self.participant.close()
                except Exception:
                    log.exception("closing %s failed", self.name)

    def _flush_quietly(self) -> None:
        try:
            if hasattr(self, "up"):
                self._report(final=True)
        except Exception:
            log.exception("%s: final report failed", self.name)


def _lobby(session: zenoh.Session, run_id: str | None, name: str,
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


def serve(name: str, experiment_path: Path, *, connect: str, listen: str = "tcp/127.0.0.1:0",
          run_id: str | None = None, timeout: float = 60.0) -> int:
    """`cosim serve`: host one participant of an experiment; returns the exit code."""
    from orchestrator.config import load_experiment, load_experiment_text

    try:
        local = load_experiment(experiment_path)
    except ExperimentError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    if name not in local.participants:
        print(f"error: {experiment_path} has no participant {name!r}; participants: "
              f"{', '.join(local.participants)}", file=sys.stderr)
        return 2
    try:
        session = bus.open_session([listen], [connect])
    except bus.BusError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    try:
        try:
            configure = _lobby(session, run_id, name, timeout)
        except RunAborted as err:
            print(f"error: {err}", file=sys.stderr)
            return 2
        # The orchestrator's copy wins: it carries --set and --seed; paths resolve here.
        try:
            exp = load_experiment_text(configure.experiment_toml,
                                       base_dir=experiment_path.resolve().parent,
                                       source=f"{experiment_path} (from the orchestrator)")
        except ExperimentError as err:
            print(f"error: {err}", file=sys.stderr)
            return 2
        node = Node(session, exp, configure.run_id, name)
        return node.run()
    finally:
        session.close()
