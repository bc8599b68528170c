"""One run from start to run folder: resolve, execute (in-process or distributed), summarise."""

from __future__ import annotations

import json
import logging
import os
import secrets
import subprocess
import sys
import time
from dataclasses import dataclass
from importlib import metadata
from pathlib import Path
from typing import Any

from orchestrator import inprocess
from orchestrator.config import Experiment, to_toml
from orchestrator.metrics import (
    force_metrics,
    plot_forces,
    plot_tracking,
    prediction_metrics,
    torque_metrics,
    tracking_metrics,
)
from orchestrator.outcome import RunOutcome
from orchestrator.recording import SPILL_NAME, RecordingWriter, load_recording

log = logging.getLogger("cosim.run")

_PACKAGES = ("cosim", "eclipse-zenoh", "mujoco", "pin", "proxsuite", "fmpy", "numpy", "msgpack",
             "mcap")


def package_versions() -> dict[str, str]:
    out = {}
    for name in _PACKAGES:
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = "not installed"
    return out


def git_commit() -> str:
    """The commit of the cosim source tree (with '+dirty' for local changes), or 'unknown'."""
    here = Path(__file__).resolve().parent.parent
    try:
        commit = subprocess.run(["git", "rev-parse", "HEAD"], cwd=here, capture_output=True,
                                text=True, timeout=5, check=True).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"],
                               cwd=here, capture_output=True, text=True, timeout=5).stdout.strip()
        return commit + ("+dirty" if dirty else "")
    except (OSError, subprocess.SubprocessError):
        return "unknown"


def new_run_id(exp: Experiment) -> str:
    return f"{exp.name}-{time.strftime('%Y%m%d-%H%M%S')}-{secrets.token_hex(3)}"


@dataclass
class RunFolder:
    path: Path

    @property
    def recording(self) -> Path:
        return self.path / "recording.mcap"

    @property
    def summary(self) -> Path:
        return self.path / "summary.json"

    @property
    def resolved(self) -> Path:
        return self.path / "experiment.resolved.toml"

    @property
    def plot(self) -> Path:
        return self.path / "tracking.png"

    @property
    def force_plot(self) -> Path:
        return self.path / "forces.png"


def resolved_toml(exp: Experiment, run_id: str, mode: str) -> str:
    """The experiment as run (after --set and --seed), with what it resolved to."""
    resolved = {
        "run_id": run_id,
        "execution": mode,
        "steps": exp.steps,
        "dt": exp.dt,
        "git_commit": git_commit(),
        "python": sys.version.split()[0],
        "versions": package_versions(),
        "links": {
            name: {"delay_steps": link.delay_steps, "delay": link.delay_note or "0 steps"}
            for name, link in exp.links.items()
        },
    }
    raw = dict(exp.raw)
    raw.pop("resolved", None)
    header = (f"# Resolved experiment of run {run_id} (from {exp.source}).\n"
              "# The [resolved] table is written by cosim and ignored when read back.\n")
    return header + to_toml({**raw, "resolved": resolved}) + "\n"


class Progress:
    """Step, rate and ETA on stderr: one updating line on a terminal, a line every 2 s else."""

    def __init__(self, total: int, enabled: bool = True) -> None:
        self.total = total
        self.enabled = enabled
        self.tty = sys.stderr.isatty()
        self.start = 0.0
        self.last = 0.0
        self.interval = 0.5 if self.tty else 2.0

    def __call__(self, k: int) -> None:
        if not self.enabled:
            return
        now = time.perf_counter()
        if not self.start:
            # Counted from the first completed step: start-up is not stepping.
            self.start = self.last = now
            return
        if now - self.last < self.interval:
            return
        self.last = now
        done = k + 1
        rate = done / max(now - self.start, 1e-9)
        eta = (self.total - done) / rate if rate > 0 else float("inf")
        line = (f"step {done}/{self.total} ({100 * done / self.total:.0f}%)  "
                f"{rate:,.0f} steps/s  ETA {eta:.1f} s")
        if self.tty:
            sys.stderr.write("\r" + line.ljust(70))
        else:
            sys.stderr.write(line + "\n")
        sys.stderr.flush()

    def finish(self) -> None:
        if self.enabled and self.tty:
            sys.stderr.write("\n")
            sys.stderr.flush()


def summarise(exp: Experiment, outcome: RunOutcome, folder: RunFolder, run_id: str,
              execution: str) -> dict[str, Any]:
    completed = outcome.last_completed + 1
    stepping = 0.0
    if outcome.stepping_started_at:
        end = outcome.stepping_finished_at or outcome.finished_at
        stepping = end - outcome.stepping_started_at
    summary: dict[str, Any] = {
        "status": outcome.status,
        "reason": outcome.reason,
        "failed_participant": outcome.failed_participant,
        "run_id": run_id,
        "experiment": exp.name,
        "source": exp.source,
        "execution": execution,
        "mode": exp.mode,
        "seed": exp.seed,
        "dt": exp.dt,
        "steps_total": exp.steps,
        "steps_completed": completed,
        "last_completed_step": outcome.last_completed,
        "wall_time_s": outcome.finished_at - outcome.started_at,
        "stepping_time_s": stepping,
        "steps_per_second": completed / stepping if stepping > 0 else 0.0,
        "aborted_at": outcome.aborted_at or None,
        "participants": outcome.participants,
        "links": {
            name: {
                "from": link.key, "to": f"{link.dst}.{link.dst_port}",
                "delay_steps": link.delay_steps,
                "jitter": None if link.jitter is None else {
                    "dist": link.jitter.dist, **dict(link.jitter.params),
                    **({"values": list(link.jitter.values)} if link.jitter.values else {}),
                },
                "drop": link.drop,
            }
            for name, link in exp.links.items()
        },
        "notes": [*exp.notes, *outcome.notes],
    }
    if outcome.realtime:
        summary["realtime"] = outcome.realtime
    metrics: dict[str, Any] = {}
    if folder.recording.exists():
        try:
            channels = load_recording(folder.recording)
            metrics["tracking"] = tracking_metrics(exp, channels)
            forces = force_metrics(channels)
            if forces:
                metrics["force"] = forces
            torques = torque_metrics(channels)
            if torques:
                metrics["torque"] = torques
            predictions = prediction_metrics(exp, channels)
            if predictions:
                metrics["prediction"] = predictions
            if exp.recording.plot and plot_tracking(exp, channels, folder.plot):
                summary["plot"] = folder.plot.name
            if exp.recording.plot and plot_forces(exp, channels, folder.force_plot):
                summary["force_plot"] = folder.force_plot.name
        except Exception as err:  # metrics must never cost the user the run folder
            log.exception("computing metrics failed")
            metrics["error"] = f"{type(err).__name__}: {err}"
    summary["metrics"] = metrics
    folder.summary.write_text(json.dumps(summary, indent=2, allow_nan=False, default=str) + "\n")
    return summary


def execute(exp: Experiment, out_dir: Path | None, *, in_process: bool = False,
            external: bool = False, listen: str | None = None, quiet: bool = False,
            run_id: str | None = None) -> tuple[int, RunFolder, dict[str, Any]]:
    """Run ``exp``; returns (exit code, run folder, summary). Exit 0 = completed."""
    run_id = run_id or new_run_id(exp)
    folder = RunFolder(Path(out_dir) if out_dir else Path("runs") / run_id)
    folder.path.mkdir(parents=True, exist_ok=True)
    execution = "in_process" if in_process else ("external" if external else "processes")
    folder.resolved.write_text(resolved_toml(exp, run_id, execution))
    recorder = RecordingWriter(folder.recording, exp.dt,
                               {"run_id": run_id, "experiment": exp.name, "dt": repr(exp.dt)})
    progress = Progress(exp.steps, enabled=not quiet)
    try:
        if in_process:
            outcome = _in_process(exp, recorder, progress, folder, run_id)
        else:
            from orchestrator.distributed import Orchestrator

            orch = Orchestrator(exp, run_id, recorder, folder.path, progress=progress,
                                external=external, listen=listen)
            outcome = orch.run()
    finally:
        progress.finish()
        recorder.close()
        # recording.mcap is complete now: the crash-safety copy has done its job
        (folder.path / SPILL_NAME).unlink(missing_ok=True)
    summary = summarise(exp, outcome, folder, run_id, execution)
    if outcome.ok:
        return 0, folder, summary
    return (130 if outcome.status == "interrupted" else 1), folder, summary


def _in_process(exp: Experiment, recorder: RecordingWriter, progress: Progress,
                folder: RunFolder, run_id: str) -> RunOutcome:
    records: list[tuple[str, int, Any]] = []
    run = inprocess.InProcessRun(exp, records, progress)

    def on_hang(run_: inprocess.InProcessRun, name: str, k: int, deadline: float) -> None:
        # The main thread is stuck inside a participant: save everything up to the last
        # completed step from this thread, then end the process with a failure code.
        outcome = run_.outcome
        outcome.abort(f"participant {name!r} stopped stepping: no progress for {deadline:g} s "
                      f"in step {k} (last completed step {run_.last_completed})",
                      participant=name)
        outcome.last_completed = run_.last_completed
        outcome.finished_at = time.time()
        log.error("%s", outcome.reason)
        recorder.add_many(r for r in list(records) if r[1] <= run_.last_completed)
        recorder.close()
        summarise(exp, outcome, folder, run_id, "in_process")
        logging.shutdown()
        sys.stderr.flush()
        os._exit(1)

    inprocess.hang_handler = on_hang
    outcome = run.run()
    recorder.add_many(records)
    return outcome
