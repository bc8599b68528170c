"""The orchestrator over Zenoh: launch or await participants, grant steps, watch, abort, reap.

The orchestrator is off the critical path in lock-step mode: participants wait on each
other's data, and the grant window (``grant_window`` steps ahead of the slowest
participant) only bounds the skew. In strict mode every step is a barrier through the
orchestrator; in real-time mode the participants pace themselves on the wall clock from the
start the orchestrator gives (its Pace) and report how late they finished each step.
"""

from __future__ import annotations

import logging
import math
import os
import queue
import signal
import subprocess
import sys
import threading
import time
from collections import deque
from pathlib import Path
from typing import Any

import zenoh

from cosim import messages
from cosim.messages.recording import (
    SPILL_NAME,
    RecordDecoder,
    RecordingWriter,
    RecordSpill,
    read_spill,
)
from cosim.orchestrator.config import Experiment, to_toml
from cosim.orchestrator.netprobe import LatencyProbe, probe_period
from cosim.orchestrator.outcome import DiskWriteError, RunOutcome, print_failure
from cosim.orchestrator.runfolder import os_reason
from cosim.services.runtime import access, bus
from cosim.services.runtime.memory import peak_rss_mb
from cosim.services.runtime.pacing import LagBook

log = logging.getLogger("cosim.orchestrator")

_UP = 1
_ALIVE = 2
_FORWARD_FAILED = 3
# reports waiting on zenoh's side for the thread that takes them in (a full channel would
# hold the router's link, so it is far larger than a run ever has outstanding)
_UP_CAPACITY = 1 << 16
_VANISH_GRACE = 0.3
# Stall watch: after this long without a completed step the orchestrator starts asking
# everyone's status, at most once per period, each query waiting at most the timeout. The
# verdicts themselves use step_deadline (silence) and step_compute_limit (one long step).
_STALL_WATCH_AFTER = 1.0
_ABORT_FLUSH_HEALTHY = 10.0
_EXIT_REPORT_GRACE = 1.0
# Recorded batches are turned into MCAP during the run in slices of this many seconds of
# the orchestrator's loop, only while every participant is over half a grant window ahead
# of needing a new grant; at most BACKLOG_LIMIT records wait in memory for it.
_CONVERT_SLICE = 0.01
BACKLOG_LIMIT = 100_000
_STATUS_QUERY_PERIOD = 0.25
# Real time: step 0 starts this long after the first grant is sent, so that every
# participant has the Pace and the grant before its first step is due. 0.02 s let step 0
# start 12-26 ms late. (Zenoh's one-off shared-memory set-up, 6-10 ms inside a put of 3 KB
# or more, is paid in the participants' start-up puts: node.py, _warm_up_transport.)
_PACE_LEAD = 0.2
_STATUS_QUERY_TIMEOUT = 0.5
# Silence is blamed only after this many status queries in a row went unanswered, as well as
# step_deadline of silence: one late reply (a loaded machine) is not a frozen participant.
_SILENT_QUERIES = 3
# A step-loop turn normally takes at most ~0.05 s plus a status query. A longer gap means the
# orchestrator itself was not running (a stalled machine): it saw nothing in that time, so the
# stall watch's clocks skip the excess instead of blaming whoever it looks at first on waking.
_OVERSLEEP = 1.0
_ABORT_FLUSH = 0.5
_EXIT_GRACE = 3.0


def _forward_up(subscriber: zenoh.Subscriber, put: Any) -> None:
    """Moves every report into the loop's queue until the subscriber is undeclared."""
    try:
        for sample in subscriber:
            put((_UP, sample.payload.to_bytes()))
    except zenoh.ZError:  # the session closed under the blocking receive
        pass
    except Exception as err:  # the run cannot go on without its reports: say so, stop it
        log.exception("the thread taking in the participants' reports failed")
        put((_FORWARD_FAILED, f"{type(err).__name__}: {err}"))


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
        self.lags_next = 0  # real time: the first step whose lag it has not sent yet
        self.final = False
        self.stats: dict[str, float] = {}
        self.vanished_at = 0.0
        self.exit_code: int | None = None
        self.exit_note = ""
        self.reported_failure = ""
        # Stall watch: when it last answered a status query (or reported anything), and the
        # step it has been computing since when, as first seen by a status query.
        self.heard_at = 0.0
        self.unanswered = 0  # status queries in a row it did not answer
        self.busy_step = -1
        self.busy_since = 0.0
        # The input it has been waiting for ("producer.port@step") since when, as first seen
        # by a status query: one snapshot of a wait proves nothing on a loaded machine, where
        # two participants often wait at once for messages still in flight.
        self.waiting_on = ""
        self.waiting_since = 0.0

    def note_phase(self, status: messages.Status, now: float) -> None:
        """Track how long it has been computing one step, or waiting for one message."""
        if status.phase == "running":
            if self.busy_step != status.step:
                self.busy_step, self.busy_since = status.step, now
        else:
            self.busy_step = -1
        if status.phase == "waiting":
            if self.waiting_on != status.waiting_on:
                self.waiting_on, self.waiting_since = status.waiting_on, now
        else:
            self.waiting_on = ""

    def waited_for(self, now: float) -> float:
        """Seconds it has been waiting for the same message (0 when it is not waiting)."""
        return now - self.waiting_since if self.waiting_on else 0.0

    def heard(self, now: float) -> None:
        self.heard_at = now
        self.unanswered = 0

    def skip(self, seconds: float) -> None:
        """The orchestrator was not running for ``seconds``: its clocks of us skip them."""
        self.heard_at += seconds
        self.busy_since += seconds
        self.waiting_since += seconds


class Orchestrator:
    """Runs one experiment with each participant in its own process."""

    def __init__(self, exp: Experiment, run_id: str, recorder: RecordingWriter, folder: Path,
                 *, progress=None, external: bool = False, listen: str | None = None,
                 secure: bool = True, tls: Path | None = None, mesh: bool = False) -> None:
        self.exp = exp
        self.run_id = run_id
        self.keys = bus.Keys(run_id)
        self.recorder = recorder
        self.folder = folder
        self.progress = progress
        self.external = external
        self.endpoint = listen or bus.free_tcp_endpoint()
        # Secured (the default): the run's own credentials and access rules, see access.py.
        self.secure = secure
        self.tls = Path(tls) if tls is not None else None
        # a secured mesh: the participants link directly (bus.py, access.mesh_acl)
        self.mesh = mesh
        if mesh and (self.tls is None or not secure):
            raise ValueError("a mesh is secured and needs TLS: give tls, not secure=False")
        if self.tls is not None:
            self.endpoint = bus.tls_endpoint(self.endpoint)
        # one process per participant, or per [placement] group: credentials, logs and
        # inboxes are per process
        self.processes = exp.processes()
        self.access = access.RunAccess(run_id, self.processes) if secure else None
        self.peers = {name: _Peer(name) for name in exp.participants}
        self.queue: queue.SimpleQueue = queue.SimpleQueue()
        self.outcome = RunOutcome()
        # Record batches go straight to the spill file as they arrive: if the orchestrator
        # is killed, `cosim recover` rebuilds the recording from it; its memory does not
        # grow with the run (it held every batch before: ~2.3 KB a step).
        self.spill = RecordSpill(folder / SPILL_NAME)
        self.spill_failed = False
        # Spilled batches are also kept here until the step loop, while the participants
        # are well inside their grant, turns them into MCAP: a run that ends (or fails) then
        # has only the last of them left to convert. [0, converted_upto) of the spill is in
        # the MCAP; past BACKLOG_LIMIT records the rest waits in the spill instead.
        self.convert_while_stepping = exp.mode == "lockstep" and exp.grant_window >= 16
        self.backlog: deque[tuple[tuple, int]] = deque()
        self.backlog_records = 0
        self.backlog_dropped = False
        self.converted_upto = 0
        self.decoder = RecordDecoder()  # counts the recorded messages that do not decode
        self.record_error: OSError | None = None
        # messages refused by reason (summary.json "rejected_messages"), and when each reason
        # was last logged
        self.rejected: dict[str, int] = {}
        self._rejection_logged: dict[str, float] = {}
        self.experiment_toml = to_toml(exp.raw)
        self.grant = 0
        self.window = 1 if exp.mode == "strict" else exp.grant_window
        self.min_done = -1
        self.min_done_changed = time.monotonic()
        self._last_status_query = 0.0
        self._busy_noted: set[tuple[str, int]] = set()
        # real time: every step's lag behind its end on the wall clock (8 bytes a step)
        self.lagbook = LagBook(exp.steps, exp.dt / exp.realtime_factor, exp.realtime_factor,
                               exp.max_lag) if exp.mode == "realtime" else None
        self.pace: messages.Pace | None = None
        self.up_channel: zenoh.Subscriber | None = None

    # -- zenoh callbacks (Zenoh threads) ---------------------------------------------
    def _on_lobby(self, query: zenoh.Query) -> None:
        name = str(query.key_expr).rsplit("/", 1)[-1]
        members = self.processes.get(name)
        if members is None:
            where = ""
            if name in self.peers:
                where = f" on its own: it is placed in group {self.exp.process_of(name)!r}"
            query.reply_err(f"this run has no process {name!r}{where}; processes (a "
                            f"participant, or a [placement] group): "
                            f"{', '.join(self.processes)}")
            return
        if self.external and any(self.peers[m].configured for m in members):
            query.reply_err(f"{name!r} has already joined this run")
            return
        for member in members:
            self.peers[member].configured = True
        body = messages.Configure(run_id=self.run_id, participant=name,
                                  experiment_toml=self.experiment_toml)
        query.reply(bus.Keys.lobby(self.run_id, name),
                    messages.encode(body, run=self.run_id, src=bus.ORCHESTRATOR))

    # -- processes ----------------------------------------------------------------------
    def _launch(self) -> None:
        logs = self.folder / "logs"
        logs.mkdir(exist_ok=True)
        source = Path(self.exp.source)
        for name, members in self.processes.items():
            log_path = logs / f"{name}.log"
            cmd = [sys.executable, "-m", "cosim.orchestrator.cli", "serve", name,
                   "--experiment", str(source), "--connect", self.endpoint,
                   "--run-id", self.run_id, "--timeout", str(self.exp.startup_timeout),
                   "-q"]
            env = dict(os.environ)
            if self.access is None:
                cmd.append("--insecure")
            else:
                # The path of its credentials, not the password: `ps` shows command lines
                # (and /proc/PID/environ is readable only by the same user).
                env[access.CREDENTIALS_ENV] = str(access.RunAccess.path(self.folder, name))
            if self.tls is not None:
                cmd += ["--tls", str(self.tls)]
            if self.mesh:
                # its own listener, on a port the kernel picks; gossip tells its peers
                cmd += ["--mesh", "--listen", "tls/127.0.0.1:0"]
            with open(log_path, "wb") as out:
                # Own session: Ctrl-C in the terminal reaches the orchestrator only, which
                # then ends the participants itself, in order.
                process = subprocess.Popen(cmd, stdout=out, stderr=subprocess.STDOUT,
                                           stdin=subprocess.DEVNULL, env=env,
                                           start_new_session=True)
            for member in members:
                peer = self.peers[member]
                peer.log_path, peer.process, peer.pid = log_path, process, process.pid
            hosts = "" if members == (name,) else f" ({', '.join(members)})"
            log.info("started %s%s (pid %d)", name, hosts, process.pid)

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
        # one per process: a placement group's members share theirs
        procs = list({p.pid: p for p in self.peers.values() if p.process is not None}.values())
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
        if kind == _FORWARD_FAILED:
            self.outcome.abort(f"the orchestrator stopped taking in reports: {payload}")
            return
        if kind == _ALIVE:
            name, deleted = payload
            peer = self.peers.get(name)
            if peer is not None and deleted and not peer.final and not peer.vanished_at:
                peer.vanished_at = time.monotonic()
            return
        try:
            env = messages.decode(payload)
        except messages.DecodeError as err:
            self._reject("undecodable", str(err))
            return
        if env.run != self.run_id:
            self._reject("another run's id", f"run {env.run!r} from {env.src!r}")
            return
        peer = self.peers.get(env.src)
        if peer is None:
            self._reject("unknown sender", repr(env.src))
            return
        body = env.body
        if isinstance(body, messages.StepDone):
            problem = self._report_problem(peer, body)
            if problem:
                self._reject("impossible progress report", f"from {peer.name!r}: {problem}")
                return
        elif isinstance(body, messages.StepLags):
            problem = self._lags_problem(peer, body)
            if problem:
                self._reject("impossible step lags", f"from {peer.name!r}: {problem}")
                return
            self.lagbook.add(body.first, body.lags)
            peer.lags_next = body.first + len(body.lags)
        peer.heard(time.monotonic())
        if isinstance(body, messages.StepDone):
            if body.records and not self.spill_failed:
                try:
                    self.spill.extend(body.records)
                except OSError as err:
                    # The disk is full (or gone): stop the run now rather than step on
                    # with nowhere to keep what it computes.
                    self.spill_failed = True
                    self.outcome.abort(f"cannot write {self.spill.path}: {os_reason(err)}; "
                                       "the run stopped")
                else:
                    self._keep_for_conversion(body.records)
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

    def _report_problem(self, peer: _Peer, body: messages.StepDone) -> str:
        """Why a progress report cannot be true ("" when it can): it changes nothing then.

        Nobody completes a step the orchestrator has not granted, reports for someone else,
        or records a step outside the run or on another participant's channels.
        """
        if body.participant != peer.name:
            return f"it claims to be {body.participant!r}"
        if not -1 <= body.k < min(self.grant, self.exp.steps):
            return f"step {body.k} completed, but steps up to {self.grant - 1} were granted"
        own = peer.name + "."
        for channel, k, _data in body.records:
            if not (isinstance(channel, str) and channel.startswith(own)):
                return f"it records on {channel!r}, not a channel of its own"
            if not (isinstance(k, int) and 0 <= k < self.exp.steps):
                return f"it records step {k!r}, outside the run's 0..{self.exp.steps - 1}"
        return ""

    def _lags_problem(self, peer: _Peer, body: messages.StepLags) -> str:
        """Why a participant's step lags cannot be true ("" when they can)."""
        if self.lagbook is None:
            return "this run is not in real time"
        if body.participant != peer.name:
            return f"it claims to be {body.participant!r}"
        end = body.first + len(body.lags)
        # in order and without gaps: a status reply may have moved peer.done past them
        if body.first != peer.lags_next or end > min(self.grant, self.exp.steps):
            return (f"lags of steps {body.first}..{end - 1}, but its next were those of step "
                    f"{peer.lags_next} and steps up to {self.grant - 1} were granted")
        return ""

    def _lags_done(self) -> int:
        """The last step whose lag every participant has sent (real time)."""
        return min(p.lags_next for p in self.peers.values()) - 1

    def _reject(self, reason: str, detail: str) -> None:
        """Count a rejected message by reason; log each reason at most once a second."""
        self.rejected[reason] = self.rejected.get(reason, 0) + 1
        now = time.monotonic()
        if now - self._rejection_logged.get(reason, -math.inf) >= 1.0:
            self._rejection_logged[reason] = now
            log.warning("message to the orchestrator rejected (%s, %d so far): %s", reason,
                        self.rejected[reason], detail)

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
                # Its liveliness travels apart from its reports: its final one may still be
                # in zenoh's channel or in the forwarding thread's hands. Take them in first.
                self._take_in_pending_reports()
                if not peer.final:
                    return peer
        return None

    def _take_in_pending_reports(self) -> None:
        up = self.up_channel
        for _ in range(3):
            time.sleep(0.002)  # (the forwarding thread finishes a put it is in the middle of)
            self._drain(0.0)
            while up is not None and (sample := up.try_recv()) is not None:
                self._handle((_UP, sample.payload.to_bytes()))

    def _query_statuses(self, session: zenoh.Session) -> dict[str, messages.Status]:
        """Everyone's status, answered from each participant's Zenoh thread."""
        statuses: dict[str, messages.Status] = {}
        try:
            for reply in session.get(self.keys.status_all, timeout=_STATUS_QUERY_TIMEOUT):
                if reply.ok is None:
                    continue
                try:
                    env = messages.decode_as(reply.ok.payload.to_bytes(), messages.Status)
                except messages.DecodeError:
                    continue
                statuses[env.body.participant] = env.body
        except zenoh.ZError as err:
            log.warning("status query failed: %s", err)
        now = time.monotonic()
        for name, peer in self.peers.items():
            if name not in statuses and not peer.final:
                peer.unanswered += 1
        for status in statuses.values():
            peer = self.peers.get(status.participant)
            if peer is None:
                continue
            peer.heard(now)
            if status.last_done > peer.done:
                peer.done = status.last_done
            peer.note_phase(status, now)
        return statuses

    def _judge_stall(self, session: zenoh.Session,
                     stalled_for: float) -> tuple[str, str] | None:
        """Tell a busy participant from a hung one: (whom to blame, why), or None to wait on.

        A participant that answers status queries while inside its own code is computing: it
        may take up to ``step_compute_limit`` for one step. Silence (no answer to any query)
        for ``step_deadline`` means stopped or frozen. Everyone answering and nobody
        computing means a message that never came: that fails once one participant has waited
        for the same message for ``step_deadline``.
        """
        exp = self.exp
        now = time.monotonic()
        if now - self._last_status_query < _STATUS_QUERY_PERIOD:
            return None
        self._last_status_query = now
        statuses = self._query_statuses(session)
        now = time.monotonic()
        stall_start = now - stalled_for
        unanswered = False
        for name, peer in self.peers.items():
            if peer.final or name in statuses:
                continue
            unanswered = True
            silent_for = now - max(peer.heard_at, stall_start)
            if silent_for > exp.step_deadline and peer.unanswered >= _SILENT_QUERIES:
                return name, (
                    f"participant {name!r} stopped answering: no step completed and no reply "
                    f"to status queries for {silent_for:.1f} s, over step_deadline = "
                    f"{exp.step_deadline:g} s (stopped or frozen; last completed step "
                    f"{peer.done}). Raise step_deadline if it can be unresponsive longer")
        computing = [self.peers[s.participant] for s in statuses.values()
                     if s.phase == "running" and s.participant in self.peers]
        for peer in computing:
            busy_for = now - peer.busy_since
            if busy_for > exp.step_compute_limit:
                return peer.name, (
                    f"participant {peer.name!r} stopped stepping: busy in step "
                    f"{peer.busy_step} of its own code for {busy_for:.1f} s, over "
                    f"step_compute_limit = {exp.step_compute_limit:g} s (last completed step "
                    f"{peer.done}). Raise step_compute_limit if one step is meant to compute "
                    "that long")
            if (peer.name, peer.busy_step) not in self._busy_noted:
                self._busy_noted.add((peer.name, peer.busy_step))
                log.info("%s is busy computing step %d (no step completed for %.1f s); "
                         "waiting up to step_compute_limit = %g s", peer.name, peer.busy_step,
                         stalled_for, exp.step_compute_limit)
        # One that has not answered this time (a loaded machine, a long call holding the
        # GIL) may be the one computing: no verdict on the others until it answers or its
        # silence passes step_deadline.
        if computing or unanswered or stalled_for <= exp.step_deadline:
            return None
        if any(s.phase == "paced-wait" for s in statuses.values()):
            return None  # real time slower than step_deadline a step: on schedule
        waiting = [s for s in statuses.values() if s.phase == "waiting"]
        if waiting:
            # Blame a wait only once it has lasted step_deadline on the same message.
            stuck = [s for s in waiting if s.participant in self.peers
                     and self.peers[s.participant].waited_for(now) > exp.step_deadline]
            if not stuck:
                return None
            s = min(stuck, key=lambda s: s.step)
            return s.participant, (
                f"participant {s.participant!r} stopped stepping: waiting for {s.waiting_on} "
                f"for {self.peers[s.participant].waited_for(now):.1f} s, over step_deadline = "
                f"{exp.step_deadline:g} s; it never came (last completed step "
                f"{self.peers[s.participant].done})")
        peer = min(self.peers.values(), key=lambda p: p.done)
        return peer.name, (
            f"participant {peer.name!r} stopped stepping: no progress for {stalled_for:.1f} s, "
            f"over step_deadline = {exp.step_deadline:g} s (last completed step {peer.done})")

    def _send(self, down: list[zenoh.Publisher], body: Any) -> None:
        """One message to every participant's inbox."""
        data = messages.encode(body, run=self.run_id, src=bus.ORCHESTRATOR)
        for publisher in down:
            publisher.put(data)

    def _wait_ready(self, down: list[zenoh.Publisher]) -> bool:
        deadline = time.monotonic() + self.exp.startup_timeout
        if self.external:
            tls = f" --tls {self.tls}" if self.tls is not None else ""
            tls += " --mesh" if self.mesh else ""
            if self.access is None:
                hint = " ".join(
                    f"\n  cosim serve {name} --experiment {self.exp.source} --connect "
                    f"{self.endpoint} --insecure{tls}" for name in self.processes)
            else:
                hint = " ".join(
                    f"\n  cosim serve {name} --experiment {self.exp.source} --connect "
                    f"{self.endpoint} --credentials "
                    f"{access.RunAccess.path(self.folder, name)}{tls}"
                    for name in self.processes)
                hint += (f"\n(credentials of this run, one file per participant, mode 0600: "
                         f"{self.folder / access.ACCESS_FOLDER}; copy each to its host)")
            print(f"orchestrator listening on {self.endpoint}; waiting for: "
                  f"{', '.join(self.processes)}. Start each with:{hint}", file=sys.stderr,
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
            self.outcome.note_pace(done + 1)

    def _grant_target(self) -> int:
        exp = self.exp
        if exp.mode == "strict":
            target = self.min_done + 2
        else:
            target = self.min_done + 1 + self.window
        return min(target, exp.steps)

    def _skip(self, seconds: float) -> None:
        """The step loop did not run for ``seconds`` beyond a normal turn: nothing was watched
        then, so no stall clock counts that time."""
        log.debug("the orchestrator did not run for %.1f s: the stall watch skips it", seconds)
        self.min_done_changed += seconds
        for peer in self.peers.values():
            peer.skip(seconds)

    # -- the run ----------------------------------------------------------------------
    def _step_loop(self, session: zenoh.Session, down: list[zenoh.Publisher]) -> None:
        exp = self.exp
        t0 = time.monotonic()
        self.outcome.stepping_started_at = time.time()
        self.min_done_changed = t0
        last_grant_sent = 0.0
        lagbook = self.lagbook
        if lagbook is not None:
            self.pace = messages.Pace(start_us=round((time.time() + _PACE_LEAD) * 1e6))
        turn_at = t0
        while self.outcome.status == "running":
            now = time.monotonic()
            if now - turn_at > _OVERSLEEP:
                self._skip(now - turn_at - _OVERSLEEP)
            turn_at = now
            target = self._grant_target()
            # Re-sent now and then: a grant lost before a subscriber was known is repaired.
            repair = now - last_grant_sent > 0.2
            if target > self.grant or repair:
                self.grant = max(self.grant, target)
                if self.pace is not None and (repair or self.min_done < 0):
                    # The same start every time, until everyone has stepped, then only with
                    # the repairs: not one message more per grant per process.
                    self._send(down, self.pace)
                self._send(down, messages.Grant(until=self.grant))
                last_grant_sent = now
            self._drain(0.05)
            self._update_progress()
            if self.backlog and self.grant - self.min_done > self.window // 2:
                self._convert_backlog(time.monotonic() + _CONVERT_SLICE)
            if lagbook is not None:
                late = lagbook.settle(self._lags_done())
                if late:
                    self.outcome.abort(late)
                    continue  # not "completed" by the same batch's final reports
            if all(p.final for p in self.peers.values()):
                self.outcome.status = "completed"
                self.outcome.stepping_finished_at = time.time()
                self.outcome.stepping_peak_rss_mb = peak_rss_mb()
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
            stalled_for = time.monotonic() - self.min_done_changed
            if stalled_for > min(_STALL_WATCH_AFTER, exp.step_deadline):
                verdict = self._judge_stall(session, stalled_for)
                if verdict is not None:
                    name, reason = verdict
                    self.outcome.abort(reason, participant=name)
                    return

    def _abort_participants(self, down: list[zenoh.Publisher]) -> None:
        """Tell everyone, then give the live ones a moment to flush their recordings."""
        body = messages.Abort(reason=self.outcome.reason,
                              participant=self.outcome.failed_participant,
                              step=self.min_done)
        start = time.monotonic()
        sent = 0.0
        while True:
            now = time.monotonic()
            if now - sent > 0.1:
                self._send(down, body)
                sent = now
            self._drain(0.02)
            self._check_processes()
            now = time.monotonic()
            live = [p for p in self.peers.values() if not p.final and (
                not p.vanished_at
                # a process that exited by itself sent its last report just before: it may
                # still be on its way (a killed one sends nothing)
                or (p.exit_code is not None and p.exit_code >= 0
                    and now - p.vanished_at < _EXIT_REPORT_GRACE))]
            # The healthy ones get a generous limit (on a loaded machine their last report
            # may take a while, and it carries their last completed step); the failed one,
            # dead or hung, gets only a moment.
            healthy = [p for p in live if p.name != self.outcome.failed_participant]
            waited = time.monotonic() - start
            # (one that exited by itself stays in `live` only for its report's grace)
            hung_only = not healthy and not any(p.vanished_at for p in live)
            if not live or waited > _ABORT_FLUSH_HEALTHY or (hung_only
                                                             and waited > _ABORT_FLUSH):
                break

    def _security(self) -> bus.Security | None:
        """The orchestrator's session security; writes the run's credentials files."""
        if self.access is None:
            return None
        run_access = self.access
        adminspace = probe_period(self.external) > 0
        run_access.write(self.folder, adminspace=adminspace)
        exp = self.exp
        # A producer puts once per consuming process, on that process's lead inbox; links
        # inside a process never reach the bus.
        produces: dict[str, set[str]] = {name: set() for name in self.peers}
        for link in exp.bus_links():
            produces[link.src].add(self.keys.data(exp.lead_of(link.dst), link.src,
                                                  link.src_port))
        # every participant acts with its process's credentials (and certificate)
        users = {bus.ORCHESTRATOR: run_access.user(bus.ORCHESTRATOR),
                 **{name: run_access.user(exp.process_of(name)) for name in self.peers}}
        cert_names = None
        tls = None
        if self.tls is not None:
            tls = access.TlsFiles.from_folder(self.tls, bus.ORCHESTRATOR)
            cert_names = {name: exp.process_of(name) for name in self.peers}
        acl = access.run_acl(self.run_id, users,
                             {name: sorted(keys) for name, keys in produces.items()},
                             cert_names, adminspace,
                             lobby={name: exp.process_of(name) for name in self.peers},
                             mesh=self.mesh)
        mine = run_access.credentials[bus.ORCHESTRATOR]
        # (a mesh has no passwords: its sessions are known by their certificates)
        return bus.Security(mine.user, mine.password,
                            dictionary=None if self.mesh else
                            self.folder / access.ACCESS_FOLDER / access.DICTIONARY,
                            acl=acl, tls=tls, mesh=self.mesh)

    def run(self) -> RunOutcome:
        outcome = self.outcome
        try:
            try:
                security = self._security()
            except (OSError, access.AccessError) as err:
                raise bus.BusError(f"cannot set up the run's credentials: {err}") from None
            session = bus.open_session([self.endpoint], [], security)
        except bus.BusError as err:
            outcome.abort(str(err))
            print_failure(str(err), -1)
            outcome.finished_at = time.time()
            self.spill.close()
            if self.access is not None:
                access.remove_access(self.folder)
            return outcome
        log.info("run %s: orchestrator on %s", self.run_id, self.endpoint)
        entities: list[Any] = []
        down = None
        probe: LatencyProbe | None = None
        try:
            put = self.queue.put
            # Reports wait in a channel on zenoh's side and a thread of ours takes them in:
            # a Python callback would hold the link that also carries the participants'
            # data to each other (every message passes this router) until it got the GIL.
            up = session.declare_subscriber(self.keys.up_all,
                                            zenoh.handlers.FifoChannel(_UP_CAPACITY))
            entities.append(up)
            self.up_channel = up
            threading.Thread(target=_forward_up, args=(up, put), name="cosim-up",
                             daemon=True).start()
            if self.lagbook is not None:
                # A real-time participant's start-up puts need a subscriber to be sent at all
                # (node.py, _warm_up_transport); a ring of one keeps the last and is never
                # read: no Python on a Zenoh thread, nothing that can fill up.
                entities.append(session.declare_subscriber(
                    self.keys.warmup_all, zenoh.handlers.RingChannel(1)))
            entities.append(session.liveliness().declare_subscriber(
                self.keys.alive_all,
                lambda s: put((_ALIVE, (str(s.key_expr).rsplit("/", 1)[-1],
                                        s.kind == zenoh.SampleKind.DELETE)))))
            # A participant's last question before it closes its session: the answer can only
            # come after its earlier messages (one route, in order), so once it has the
            # answer, its final report has arrived and closing loses nothing.
            entities.append(session.declare_queryable(
                self.keys.delivered(), lambda q: q.reply(q.key_expr, b"delivered")))
            entities.append(session.declare_queryable(bus.Keys.lobby(self.run_id, "*"),
                                                      self._on_lobby))
            # one control key per process: its lead's (grants and aborts are for all of it)
            down = [bus.declare_reliable_publisher(session, self.keys.control(members[0]))
                    for members in self.processes.values()]
            entities.append(session.liveliness().declare_token(
                self.keys.alive(bus.ORCHESTRATOR)))
            if not self.external:
                self._launch()
            if self._wait_ready(down):
                probe = LatencyProbe(session, self.keys, list(self.peers),
                                     probe_period(self.external),
                                     node="peer" if self.access is None or self.mesh
                                     else "client")
                probe.start()
                try:
                    self._step_loop(session, down)
                finally:
                    # An aborted run stops stepping too: its peak is as telling as a
                    # completed one's (0.0 said "not measured" as if it were a figure).
                    if outcome.status != "completed":
                        outcome.stepping_peak_rss_mb = peak_rss_mb()
        except KeyboardInterrupt:
            outcome.abort(f"interrupted (Ctrl-C) after step {self.min_done}",
                          status="interrupted")
        finally:
            try:
                if outcome.status != "completed" and down is not None:
                    self._update_progress()
                    print_failure(outcome.reason, self.min_done)
                    began = time.monotonic()
                    self._abort_participants(down)
                    log.debug("abort: the others' last reports took %.3f s",
                              time.monotonic() - began)
            except KeyboardInterrupt:
                pass
            finally:
                if probe is not None:
                    probe.stop()
                # Reaped first, closed after: a participant asks, just before it exits,
                # whether its final report arrived (Keys.delivered), and needs us to answer.
                began = time.monotonic()
                self._reap()
                reaped = time.monotonic()
                session.close()
                log.debug("end: reaping the processes %.3f s, closing the session %.3f s",
                          reaped - began, time.monotonic() - reaped)
                if self.access is not None:
                    access.remove_access(self.folder)
        self._update_progress()
        outcome.last_completed = self.min_done
        outcome.finished_at = time.time()
        outcome.rejected = dict(self.rejected)
        if self.lagbook is not None:
            # Whatever came after the step loop's last turn (a run that ended early) is counted;
            # a completed run's lags were all judged there, each before its final report.
            self.lagbook.settle(self._lags_done())
            outcome.realtime = self.lagbook.distribution()
        for name, peer in self.peers.items():
            info: dict[str, Any] = {"kind": self.exp.participants[name].kind, "pid": peer.pid,
                                    "host": peer.host, "last_completed_step": peer.done}
            if self.exp.process_of(name) != name:
                info["process"] = self.exp.process_of(name)
            info.update(peer.stats)
            if probe is not None:
                info.update(probe.figures(name))
            if peer.exit_note:
                info["exit"] = peer.exit_note
            outcome.participants[name] = info
        self._write_records()
        return outcome

    def _keep_for_conversion(self, records: tuple) -> None:
        if not self.convert_while_stepping or self.backlog_dropped:
            return
        self.backlog.append((records, self.spill.size))
        self.backlog_records += len(records)
        if self.backlog_records > BACKLOG_LIMIT:
            # conversion fell behind: memory stays flat, the rest is read from the spill
            self.backlog.clear()
            self.backlog_records = 0
            self.backlog_dropped = True

    def _convert_backlog(self, until: float) -> None:
        """Turn spilled batches into MCAP until the monotonic time ``until``."""
        try:
            while self.backlog and time.monotonic() < until:
                records, spill_size = self.backlog.popleft()
                self.backlog_records -= len(records)
                self._add_records(records)
                self.converted_upto = spill_size
        except OSError as err:
            self.record_error = err
            self.backlog.clear()
            self.backlog_dropped = True
            # the reason is run._fail_on_write's, once _write_records raises DiskWriteError
            self.outcome.abort("", status="failed")

    def _add_records(self, records) -> None:
        self.recorder.add_many(self.decoder(records))

    def _write_records(self) -> None:
        # The MCAP is complete once the recorder closes; run.execute removes the spill then.
        try:
            self.spill.close()
        except OSError:
            self.spill_failed = True  # its last buffered bytes are lost; what is on disk reads
        part = self.recorder.path.name + ".part"
        if self.record_error is not None:
            raise DiskWriteError(part, self.record_error, self.outcome)
        try:
            if self.spill_failed or self.backlog_dropped or not self.convert_while_stepping:
                self._add_records(read_spill(self.spill.path, self.converted_upto))
            else:
                while self.backlog:
                    self._add_records(self.backlog.popleft()[0])
        except OSError as err:
            raise DiskWriteError(part, err, self.outcome) from None
        if self.decoder.malformed:
            self.outcome.notes.append(
                f"{self.decoder.malformed} recorded messages were malformed and left out")
