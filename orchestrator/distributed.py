"""The orchestrator over Zenoh: launch or await participants, grant steps, watch, abort, reap.

The orchestrator is off the critical path in lock-step mode: participants wait on each
other's data, and the grant window (``grant_window`` steps ahead of the slowest
participant) only bounds the skew. In strict mode every step is a barrier through the
orchestrator; in real-time mode grants are paced on the wall clock.
"""

from __future__ import annotations

import logging
import os
import queue
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import zenoh

import messages
from orchestrator.config import Experiment, to_toml
from orchestrator.netprobe import LatencyProbe, probe_period
from orchestrator.outcome import RunOutcome
from orchestrator.recording import SPILL_NAME, RecordingWriter, RecordSpill
from services.runtime import bus

log = logging.getLogger("cosim.orchestrator")

_UP = 1
_ALIVE = 2
_VANISH_GRACE = 0.3
_ABORT_FLUSH = 0.5
_EXIT_GRACE = 3.0


class _Peer:
    """What the orchestrator knows about one participant."""

    def __init__(self, name: str) -> None:
        self.name = name
        self.process: subprocess.Popen | None = None
        self.log_path: Path | None = None
        self.pid = 0
        self.host = ""
        self.configured = False
        self.ready = False
        self.done = -1
        self.final = False
        self.stats: dict[str, float] = {}
        self.vanished_at = 0.0
        self.exit_code: int | None = None
        self.exit_note = ""
        self.reported_failure = ""


class Orchestrator:
    """Runs one experiment with each participant in its own process."""

    def __init__(self, exp: Experiment, run_id: str, recorder: RecordingWriter, folder: Path,
                 *, progress=None, external: bool = False, listen: str | None = None) -> None:
        self.exp = exp
        self.run_id = run_id
        self.keys = bus.Keys(run_id)
        self.recorder = recorder
        self.folder = folder
        self.progress = progress
        self.external = external
        self.endpoint = listen or bus.free_tcp_endpoint()
        self.peers = {name: _Peer(name) for name in exp.participants}
        self.queue: queue.SimpleQueue = queue.SimpleQueue()
        self.outcome = RunOutcome()
        self.batches: list[tuple[str, int, bytes]] = []
        self.spill = RecordSpill(folder / SPILL_NAME)
        self.experiment_toml = to_toml(exp.raw)
        self.grant = 0
        self.window = 1 if exp.mode == "strict" else exp.grant_window
        self.min_done = -1
        self.min_done_changed = time.monotonic()
        self.realtime: dict[str, Any] = {}

    # -- zenoh callbacks (Zenoh threads) ---------------------------------------------
    def _on_lobby(self, query: zenoh.Query) -> None:
        name = str(query.key_expr).rsplit("/", 1)[-1]
        peer = self.peers.get(name)
        if peer is None:
            query.reply_err(f"this run has no participant {name!r}; participants: "
                            f"{', '.join(self.peers)}")
            return
        if peer.configured and self.external:
            query.reply_err(f"participant {name!r} has already joined this run")
            return
        peer.configured = True
        body = messages.Configure(run_id=self.run_id, participant=name,
                                  experiment_toml=self.experiment_toml)
        query.reply(bus.Keys.lobby(self.run_id, name),
                    messages.encode(body, run=self.run_id, src=bus.ORCHESTRATOR))

    # -- processes ----------------------------------------------------------------------
    def _launch(self) -> None:
        logs = self.folder / "logs"
        logs.mkdir(exist_ok=True)
        source = Path(self.exp.source)
        for name, peer in self.peers.items():
            peer.log_path = logs / f"{name}.log"
            cmd = [sys.executable, "-m", "orchestrator.cli", "serve", name,
                   "--experiment", str(source), "--connect", self.endpoint,
                   "--run-id", self.run_id, "--timeout", str(self.exp.startup_timeout)]
            with open(peer.log_path, "wb") as out:
                # Own session: Ctrl-C in the terminal reaches the orchestrator only, which
                # then ends the participants itself, in order.
                peer.process = subprocess.Popen(cmd, stdout=out, stderr=subprocess.STDOUT,
                                                stdin=subprocess.DEVNULL,
                                                start_new_session=True)
            peer.pid = peer.process.pid
            log.info("started %s (pid %d)", name, peer.pid)

    def _log_tail(self, peer: _Peer, lines: int = 12) -> str:
        if peer.log_path is None or not peer.log_path.exists():
            return ""
        text = peer.log_path.read_text(errors="replace").strip().splitlines()
        return "\n".join("    | " + line for line in text[-lines:])

    def _check_processes(self) -> None:
        for peer in self.peers.values():
            proc = peer.process
            if proc is None or peer.exit_note:
                continue
            code = proc.poll()
            if code is None:
                continue
            peer.exit_code = code
            if code < 0:
                peer.exit_note = f"killed by signal {signal.Signals(-code).name}"
            else:
                peer.exit_note = f"exited with code {code}"
            if not peer.final or code != 0:
                if not peer.vanished_at:
                    peer.vanished_at = time.monotonic()

    def _reap(self) -> None:
        """Every process this run started is gone when this returns."""
        procs = [p for p in self.peers.values() if p.process is not None]
        deadline = time.monotonic() + _EXIT_GRACE
        for peer in procs:
            try:
                peer.process.wait(timeout=max(0.0, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                pass
        for sig in (signal.SIGTERM, signal.SIGKILL):
            alive = [p for p in procs if p.process.poll() is None]
            if not alive:
                break
            for peer in alive:
                log.warning("%s (pid %d) still running: sending %s", peer.name, peer.pid,
                            sig.name)
                try:
                    os.kill(peer.pid, sig)
                except ProcessLookupError:
                    pass
            for peer in alive:
                try:
                    peer.process.wait(timeout=2.0)
                except subprocess.TimeoutExpired:
                    pass

    # -- inbound --------------------------------------------------------------------
    def _handle(self, item: tuple[int, Any]) -> None:
        kind, payload = item
        if kind == _ALIVE:
            name, deleted = payload
            peer = self.peers.get(name)
            if peer is not None and deleted and not peer.final and not peer.vanished_at:
                peer.vanished_at = time.monotonic()
            return
        try:
            env = messages.decode(payload)
        except messages.DecodeError as err:
            log.warning("malformed message to the orchestrator rejected: %s", err)
            return
        if env.run != self.run_id:
            return
        peer = self.peers.get(env.src)
        if peer is None:
            return
        body = env.body
        if isinstance(body, messages.StepDone):
            if body.records:
                self.batches.extend(body.records)
                self.spill.extend(body.records)
            if body.k > peer.done:
                peer.done = body.k
            if body.final:
                peer.final = True
                peer.stats = dict(body.stats)
        elif isinstance(body, messages.Hello):
            peer.pid = peer.pid or body.pid
            peer.host = body.host
            if body.ready and not peer.ready:
                peer.ready = True
                log.info("%s is ready (pid %d on %s)", peer.name, body.pid, body.host)
        elif isinstance(body, messages.Abort):
            peer.reported_failure = body.reason
            self.outcome.abort(body.reason, participant=peer.name)

    def _drain(self, timeout: float) -> None:
        try:
            item = self.queue.get(timeout=timeout)
        except queue.Empty:
            return
        self._handle(item)
        while True:
            try:
                item = self.queue.get_nowait()
            except queue.Empty:
                return
            self._handle(item)

    # -- failure detection -----------------------------------------------------------
    def _vanished(self) -> _Peer | None:
        now = time.monotonic()
        for peer in self.peers.values():
            if not peer.vanished_at or peer.final:
                continue
            # A process that died with an error sends nothing more; only a clean exit or a
            # closed session may still have its final report in flight.
            grace = 0.0 if peer.exit_code not in (None, 0) else _VANISH_GRACE
            if now - peer.vanished_at >= grace:
                return peer
        return None

    def _blame_stall(self, session: zenoh.Session) -> tuple[str, str]:
        """Who stopped stepping: ask everyone's status; the one computing (or silent) is it."""
        statuses: dict[str, messages.Status] = {}
        try:
            for reply in session.get(self.keys.status_all, timeout=0.3):
                if reply.ok is None:
                    continue
                try:
                    env = messages.decode_as(reply.ok.payload.to_bytes(), messages.Status)
                except messages.DecodeError:
                    continue
                statuses[env.body.participant] = env.body
        except zenoh.ZError as err:
            log.warning("status query failed: %s", err)
        for status in statuses.values():
            peer = self.peers.get(status.participant)
            if peer is not None and status.last_done > peer.done:
                peer.done = status.last_done
        silent = [n for n, p in self.peers.items() if n not in statuses and not p.final]
        computing = [s for s in statuses.values() if s.phase == "running"]
        if computing:
            s = computing[0]
            return s.participant, f"stuck in step {s.step} of its own code"
        if silent:
            return silent[0], "not answering at all (stopped or frozen)"
        waiting = [s for s in statuses.values() if s.phase == "waiting"]
        if waiting:
            s = min(waiting, key=lambda s: s.step)
            return s.participant, f"waiting for {s.waiting_on} that never came"
        name = min(self.peers.values(), key=lambda p: p.done).name
        return name, "no progress"

    # -- the run ----------------------------------------------------------------------
    def _send(self, down: list[zenoh.Publisher], body: Any) -> None:
        """One message to every participant's inbox."""
        data = messages.encode(body, run=self.run_id, src=bus.ORCHESTRATOR)
        for publisher in down:
            publisher.put(data)

    def _wait_ready(self, down: list[zenoh.Publisher]) -> bool:
        deadline = time.monotonic() + self.exp.startup_timeout
        if self.external:
            hint = " ".join(
                f"\n  cosim serve {name} --experiment {self.exp.source} --connect "
                f"{self.endpoint}" for name in self.peers)
            print(f"orchestrator listening on {self.endpoint}; waiting for: "
                  f"{', '.join(self.peers)}. Start each with:{hint}", file=sys.stderr,
                  flush=True)
        while not all(p.ready for p in self.peers.values()):
            if self.outcome.status != "running":
                return False
            self._drain(0.05)
            self._check_processes()
            for peer in self.peers.values():
                if peer.exit_note and not peer.ready:
                    tail = self._log_tail(peer)
                    self.outcome.abort(
                        f"participant {peer.name!r} {peer.exit_note} before it was ready"
                        + (f"; its log ends:\n{tail}" if tail else ""), participant=peer.name)
                    return False
            if time.monotonic() > deadline:
                missing = [p.name for p in self.peers.values() if not p.ready]
                joined = [p.name for p in self.peers.values()
                          if p.configured and not p.ready]
                detail = "" if not joined else f" ({', '.join(joined)} joined but never " \
                    "heard all its inputs)"
                self.outcome.abort(
                    f"participant(s) {', '.join(missing)} never announced themselves within "
                    f"{self.exp.startup_timeout:g} s{detail}", participant=missing[0])
                return False
        return True

    def _update_progress(self) -> None:
        done = min(p.done for p in self.peers.values())
        if done != self.min_done:
            self.min_done = done
            self.min_done_changed = time.monotonic()
            if self.progress is not None and done >= 0:
                self.progress(done)

    def _grant_target(self, now: float, t0: float) -> int:
        exp = self.exp
        if exp.mode == "strict":
            target = self.min_done + 2
        else:
            target = self.min_done + 1 + self.window
        if exp.mode == "realtime":
            paced = int((now - t0) * exp.realtime_factor / exp.dt) + 1
            target = min(target, paced)
        return min(target, exp.steps)

    def _track_realtime(self, t0: float, previous_done: int) -> None:
        """Count steps completed after their wall-clock deadline; fail if told to."""
        exp = self.exp
        rt = self.realtime
        now = time.monotonic()
        step_wall = exp.dt / exp.realtime_factor
        for k in range(previous_done + 1, self.min_done + 1):
            lag = now - (t0 + (k + 1) * step_wall)
            if lag > step_wall:  # later than one whole step: an overrun
                rt["overruns"] = rt.get("overruns", 0) + 1
            if lag > rt.get("max_lag_s", 0.0):
                rt["max_lag_s"] = lag
            if exp.max_lag is not None and lag > exp.max_lag:
                self.outcome.abort(f"fell behind real time by {lag * 1000:.1f} ms at step {k} "
                                   f"(max_lag {exp.max_lag * 1000:g} ms)")
                return

    def _step_loop(self, session: zenoh.Session, down: list[zenoh.Publisher]) -> None:
        exp = self.exp
        t0 = time.monotonic()
        self.outcome.stepping_started_at = time.time()
        self.min_done_changed = t0
        last_grant_sent = 0.0
        realtime = exp.mode == "realtime"
        if realtime:
            self.realtime = {"realtime_factor": exp.realtime_factor, "overruns": 0,
                             "max_lag_s": 0.0}
        while self.outcome.status == "running":
            now = time.monotonic()
            target = self._grant_target(now, t0)
            # Re-sent now and then: a grant lost before a subscriber was known is repaired.
            if target > self.grant or now - last_grant_sent > 0.2:
                self.grant = max(self.grant, target)
                self._send(down, messages.Grant(until=self.grant))
                last_grant_sent = now
            timeout = 0.05
            if realtime and self.grant < exp.steps:
                next_step_at = t0 + self.grant * exp.dt / exp.realtime_factor
                timeout = min(timeout, max(0.0, next_step_at - time.monotonic()))
            self._drain(timeout)
            previous = self.min_done
            self._update_progress()
            if realtime and self.min_done > previous:
                self._track_realtime(t0, previous)
            if all(p.final for p in self.peers.values()):
                self.outcome.status = "completed"
                self.outcome.stepping_finished_at = time.time()
                return
            self._check_processes()
            gone = self._vanished()
            if gone is not None:
                how = gone.exit_note or "vanished (its Zenoh session closed)"
                reason = gone.reported_failure or (
                    f"participant {gone.name!r} {how} after completing step {gone.done}")
                tail = self._log_tail(gone)
                if tail and not gone.reported_failure:
                    reason += f"; its log ends:\n{tail}"
                self.outcome.abort(reason, participant=gone.name)
                return
            if time.monotonic() - self.min_done_changed > exp.step_deadline:
                name, why = self._blame_stall(session)
                peer = self.peers[name]
                self.outcome.abort(
                    f"participant {name!r} stopped stepping: no progress for "
                    f"{exp.step_deadline:g} s, {why} (last completed step {peer.done})",
                    participant=name)
                return

    def _abort_participants(self, down: list[zenoh.Publisher]) -> None:
        """Tell everyone, then give the live ones a moment to flush their recordings."""
        body = messages.Abort(reason=self.outcome.reason,
                              participant=self.outcome.failed_participant,
                              step=self.min_done)
        deadline = time.monotonic() + _ABORT_FLUSH
        sent = 0.0
        while time.monotonic() < deadline:
            now = time.monotonic()
            if now - sent > 0.1:
                self._send(down, body)
                sent = now
            self._drain(0.02)
            self._check_processes()
            live = [p for p in self.peers.values() if not p.final and not p.vanished_at
                    and not p.exit_note]
            if not live:
                break

    def run(self) -> RunOutcome:
        outcome = self.outcome
        try:
            session = bus.open_session([self.endpoint], [])
        except bus.BusError as err:
            outcome.abort(str(err))
            print(f"run aborted: {err}", file=sys.stderr, flush=True)
            outcome.finished_at = time.time()
            self.spill.close()
            return outcome
        log.info("run %s: orchestrator on %s", self.run_id, self.endpoint)
        entities: list[Any] = []
        down = None
        probe: LatencyProbe | None = None
        try:
            put = self.queue.put
            entities.append(session.declare_subscriber(
                self.keys.up_all, lambda s: put((_UP, s.payload.to_bytes()))))
            entities.append(session.liveliness().declare_subscriber(
                self.keys.alive_all,
                lambda s: put((_ALIVE, (str(s.key_expr).rsplit("/", 1)[-1],
                                        s.kind == zenoh.SampleKind.DELETE)))))
            entities.append(session.declare_queryable(f"cosim/lobby/{self.run_id}/*",
                                                      self._on_lobby))
            down = [bus.declare_reliable_publisher(session, self.keys.control(name))
                    for name in self.peers]
            entities.append(session.liveliness().declare_token(
                self.keys.alive(bus.ORCHESTRATOR)))
            if not self.external:
                self._launch()
            if self._wait_ready(down):
                probe = LatencyProbe(session, self.keys, list(self.peers),
                                     probe_period(self.external))
                probe.start()
                self._step_loop(session, down)
        except KeyboardInterrupt:
            outcome.abort(f"interrupted (Ctrl-C) after step {self.min_done}",
                          status="interrupted")
        finally:
            try:
                if outcome.status != "completed" and down is not None:
                    self._update_progress()
                    print(f"run aborted: {outcome.reason}\n  last step completed by every "
                          f"participant: {self.min_done}", file=sys.stderr, flush=True)
                    self._abort_participants(down)
            except KeyboardInterrupt:
                pass
            finally:
                if probe is not None:
                    probe.stop()
                session.close()
                self._reap()
        self._update_progress()
        outcome.last_completed = self.min_done
        outcome.finished_at = time.time()
        outcome.realtime = self.realtime
        for name, peer in self.peers.items():
            info: dict[str, Any] = {"kind": self.exp.participants[name].kind, "pid": peer.pid,
                                    "host": peer.host, "last_completed_step": peer.done}
            info.update(peer.stats)
            if probe is not None:
                info.update(probe.figures(name))
            if peer.exit_note:
                info["exit"] = peer.exit_note
            outcome.participants[name] = info
        self._write_records()
        return outcome

    def _write_records(self) -> None:
        bad = 0
        for channel, k, data in self.batches:
            try:
                body = messages.decode(data).body
            except messages.DecodeError:
                bad += 1
                continue
            self.recorder.add(channel, k, body)
        if bad:
            self.outcome.notes.append(f"{bad} recorded messages were malformed and left out")
        self.batches = []
        # The MCAP is complete once the recorder closes; run.execute removes the spill then.
        self.spill.close()
