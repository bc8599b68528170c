"""All participants in one process on a local bus: the same semantics, no Zenoh, much faster.

Per step k the schedule is fixed: participants without feedthrough publish their step-k
outputs first, then feedthrough participants step in the topological order of the
zero-delay links between them, then the participants without feedthrough integrate with
their step-k inputs. Links use the same fates (services.runtime.links) as the distributed
runtime, and messages are the same objects the codec round-trips bit-exactly, so both give
identical recordings.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable
from typing import Any

import messages
from orchestrator.config import Experiment
from orchestrator.outcome import ParticipantTiming, RunOutcome
from services.registry import get_kind
from services.runtime import faults
from services.runtime.inputs import InputPort, Rejected, input_channel, input_record
from services.runtime.node import quiet_gc

log = logging.getLogger("cosim.inprocess")

Record = tuple[str, int, Any]


def feedthrough_order(exp: Experiment) -> list[str]:
    """Feedthrough participants sorted so each comes after its zero-delay producers."""
    feed = [n for n, p in exp.participants.items() if p.ports.feedthrough]
    deps = {n: set() for n in feed}
    for link in exp.links.values():
        if link.delay_steps == 0 and link.src in deps and link.dst in deps:
            deps[link.dst].add(link.src)
    order: list[str] = []
    ready = [n for n in feed if not deps[n]]
    while ready:
        node = ready.pop(0)
        order.append(node)
        for other in feed:
            if node in deps[other]:
                deps[other].discard(node)
                if not deps[other] and other not in order and other not in ready:
                    ready.append(other)
    if len(order) != len(feed):  # config rejects algebraic loops; this guards the invariant
        raise RuntimeError("algebraic loop among " + ", ".join(sorted(set(feed) - set(order))))
    return order


class _Node:
    """One participant inside the in-process run."""

    def __init__(self, exp: Experiment, name: str) -> None:
        cfg = exp.participants[name]
        self.name = name
        self.period = cfg.period
        self.fault = cfg.fault
        self.participant = get_kind(cfg.kind).build(cfg.params, exp.context(name))
        self.moore = not cfg.ports.feedthrough
        self.inputs = [
            InputPort(link, exp.seed, exp.participants[link.src].period,
                      input_channel(name, link.dst_port)
                      if exp.recording.records(input_channel(name, link.dst_port)) else None)
            for link in exp.inputs_of(name)
        ]
        self.timing = ParticipantTiming()
        self.channels = {
            port: f"{name}.{port}" for port in cfg.ports.outputs
            if exp.recording.records(f"{name}.{port}")
        }


class InProcessRun:
    """Runs an experiment to the end (or to the first failure) in the calling process."""

    def __init__(self, exp: Experiment, records: list[Record],
                 progress: Callable[[int], None] | None = None) -> None:
        self.exp = exp
        self.records = records
        self.progress = progress
        self.outcome = RunOutcome()
        self.nodes = {name: _Node(exp, name) for name in exp.participants}
        order = feedthrough_order(exp)
        self.moore = [self.nodes[n] for n in exp.participants if self.nodes[n].moore]
        self.feed = [self.nodes[n] for n in order]
        # mailbox per link: producer step -> message (or Rejected)
        self.mailboxes: dict[str, dict[int, Any]] = {name: {} for name in exp.links}
        self.routes: dict[tuple[str, str], list[dict[int, Any]]] = {}
        for link in exp.links.values():
            self.routes.setdefault((link.src, link.src_port), []).append(
                self.mailboxes[link.name])
        for node in self.nodes.values():
            # (input port, its visible-step function, its mailbox, oldest kept step)
            node.plan = [[port, port.visible.at, self.mailboxes[port.link.name], 0]
                         for port in node.inputs]
        # Per node and output port: (recorded channel or None, mailboxes it feeds), resolved
        # once so the step loop does no lookups by name.
        for node in self.nodes.values():
            node.out_routes = {
                port: (node.channels.get(port), self.routes.get((node.name, port), []))
                for port in exp.participants[node.name].ports.outputs
            }
        self.current: tuple[str, int] = ("", -1)
        self.last_completed = -1

    def _deliver(self, node: _Node, k: int, outputs: dict[str, Any]) -> None:
        fault = node.fault
        routes = node.out_routes
        append = self.records.append
        for port, body in outputs.items():
            if fault is not None:
                body = faults.spoil_value(fault, k, port, body)
            channel, boxes = routes[port]
            if channel is not None:
                append((channel, k, body))
            if not boxes:
                continue
            entry: Any = body
            if fault is not None and fault.kind == "corrupt" and fault.port == port \
                    and k == fault.at_step:
                # Go through the real codec so the consumer sees the very error it would
                # see on the bus.
                data = faults.spoil_bytes(fault, k, port, messages.encode(
                    body, run="in-process", src=node.name, port=port, k=k))
                try:
                    entry = messages.decode(data).body
                except messages.DecodeError as err:
                    entry = Rejected(str(err))
            for box in boxes:
                box[k] = entry

    def _samples(self, node: _Node, k: int) -> dict[str, Any]:
        out = {}
        for entry in node.plan:
            port, visible_at, box, oldest = entry
            j = visible_at(k)
            sample = out[port.port] = port.sample(k, j, box.get(j) if j >= 0 else None)
            if port.channel is not None:
                self.records.append((port.channel, k, input_record(sample)))
            if j > oldest:
                # Nothing older than the newest visible message is ever needed again.
                step = port.producer_period
                while oldest < j:
                    box.pop(oldest, None)
                    oldest += step
                entry[3] = oldest
        return out

    def run(self) -> RunOutcome:
        exp = self.exp
        outcome = self.outcome
        steps = exp.steps
        clock = time.perf_counter
        watchdog = _Watchdog(self, exp.step_deadline)
        watchdog.start()
        outcome.stepping_started_at = time.time()
        gc_quiet = quiet_gc()
        gc_quiet.__enter__()
        try:
            for k in range(steps):
                for node in self.moore:
                    if k % node.period == 0:
                        self.current = (node.name, k)
                        if node.fault is not None:
                            faults.before_step(node.fault, node.name, k)
                        t0 = clock()
                        outputs = node.participant.output(k)
                        node.timing.compute_s += clock() - t0
                        self._deliver(node, k, outputs)
                for node in self.feed:
                    if k % node.period == 0:
                        self.current = (node.name, k)
                        if node.fault is not None:
                            faults.before_step(node.fault, node.name, k)
                        samples = self._samples(node, k)
                        t0 = clock()
                        outputs = node.participant.step(k, samples)
                        node.timing.add(clock() - t0)
                        self._deliver(node, k, outputs)
                for node in self.moore:
                    if k % node.period == 0:
                        self.current = (node.name, k)
                        samples = self._samples(node, k)
                        t0 = clock()
                        node.participant.advance(k, samples)
                        node.timing.add(clock() - t0)
                self.last_completed = k
                if self.progress is not None and k & 255 == 0:
                    self.progress(k)
            outcome.status = "completed"
            outcome.stepping_finished_at = time.time()
        except KeyboardInterrupt:
            outcome.abort(f"interrupted (Ctrl-C) during step {self.last_completed + 1}",
                          status="interrupted")
        except Exception as err:  # any participant failure ends the run, loudly
            name, k = self.current
            log.exception("participant %s failed at step %d", name, k)
            outcome.abort(f"participant {name!r} failed at step {k}: "
                          f"{type(err).__name__}: {err}", participant=name)
        finally:
            gc_quiet.__exit__(None, None, None)
            watchdog.stop()
            outcome.last_completed = self.last_completed
            outcome.finished_at = time.time()
            self._collect()
        return outcome

    def _collect(self) -> None:
        for node in self.nodes.values():
            info: dict[str, Any] = {"kind": self.exp.participants[node.name].kind}
            info.update(node.timing.as_dict())
            try:
                info.update(node.participant.diagnostics())
            except Exception as err:  # a broken diagnostics() must not lose the run
                info["diagnostics_error"] = str(err)
            for port in node.inputs:
                info.update(port.stats())
            self.outcome.participants[node.name] = info
            try:
                node.participant.close()
            except Exception:
                log.exception("closing %s failed", node.name)


class _Watchdog:
    """Notices a participant that stops stepping in-process, where nothing can interrupt it.

    Python cannot pre-empt a hung call in the main thread, so on a missed deadline the
    watchdog saves what was computed (through ``on_hang``) and ends the process itself.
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
            if now != last:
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
